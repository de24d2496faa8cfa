"""data/runs: every study on disk is what the current presets would produce, with its provenance.

If a preset changes (a scale field, a component default), this fails until the study is regenerated
with the command in its manifest, so the book never shows runs of a config it no longer describes.
"""
import json

import pandas as pd
import pytest

from roser_lib.config import preset
from roser_lib.provenance import REPO_ROOT
from roser_lib.trainer import LOG_COLUMNS, load_run

STUDIES = sorted(p.parent for p in (REPO_ROOT / "data" / "runs").glob("*/manifest.json"))


def test_there_is_a_study():
    assert STUDIES, "data/runs holds no study"


@pytest.mark.parametrize("study", STUDIES, ids=lambda p: p.name)
def test_study_cells_match_the_current_presets_and_results(study):
    man = json.loads((study / "manifest.json").read_text())
    assert {"command", "git_commit", "versions", "hardware", "scale", "overrides", "cells"} <= set(man)
    assert man["command"].startswith("python -m roser_lib sweep") and "--shard" not in man["command"]
    frames = []
    for cell in man["cells"]:
        cfg, log = load_run(study / "cells" / cell["exp_name"] / cell["env"].replace(":", "_") / f"seed{cell['seed']}")
        expected = preset(cfg.run.exp_name, man["scale"], env=cfg.run.env, seed=cfg.run.seed, **man["overrides"])
        assert cfg == expected, f"{cell} was made by an older config: regenerate with {man['command']}"
        assert cell["config_hash"] == expected.hash()
        frames.append(log)
    results = pd.read_csv(study / "results.csv")
    assert list(results.columns) == LOG_COLUMNS
    pd.testing.assert_frame_equal(results, pd.concat(frames, ignore_index=True)[LOG_COLUMNS], check_like=False)
