"""Config: presets are one-field (component-only) diffs of sac; bad combinations fail clearly."""
import json

import pytest

from roser_lib.config import PRESETS, SCALES, Config, diff, flatten, preset, with_overrides

COMPONENT_PREFIXES = ("net.backbone", "net.rsnorm", "rep.kind", "rep.bypass", "replay.rule",
                      "replay.alpha_schedule", "agent.algo")


@pytest.mark.parametrize("scale", SCALES)
def test_every_preset_differs_from_sac_only_in_its_component_fields(scale):
    base = preset("sac", scale)
    for name, fields in PRESETS.items():
        changed = {k: v[1] for k, v in diff(base, preset(name, scale)).items() if k != "run.exp_name"}
        base_values = flatten(base)
        assert changed == {k: v for k, v in fields.items() if base_values[k] != v}, name
        assert all(k in COMPONENT_PREFIXES for k in changed), name


def test_named_variants_match_the_spec_table():
    roser = preset("roser", "paper")
    assert (roser.net.backbone, roser.net.rsnorm, roser.rep.kind, roser.rep.bypass) == ("simba", True, "mrq", True)
    assert (roser.replay.rule, roser.replay.alpha_schedule) == ("relo", "u2p")
    naive = preset("naive-stack", "paper")
    assert diff(naive, roser).keys() == {"run.exp_name", "rep.bypass", "replay.alpha_schedule"}
    assert set(diff(preset("roser(p)", "paper"), roser)) == {"run.exp_name", "replay.alpha_schedule"}
    assert preset("sac+er", "paper").priority_alpha == 0.4


def test_paper_scale_is_the_papers_tables():
    c = preset("sac", "paper")
    assert (c.net.critic_hidden, c.net.actor_hidden, c.agent.batch_size, c.agent.replay_ratio) == (512, 128, 256, 2)
    assert (c.agent.actor_lr, c.agent.weight_decay, c.agent.tau, c.agent.initial_temperature) == (1e-4, 1e-2, 5e-3, 1e-2)
    assert c.agent.target_entropy_per_action_dim == -0.5 and c.agent.warmup_steps == 5000
    r = preset("sac+r", "paper").rep
    assert (r.zs_dim, r.za_dim, r.zsa_dim, r.horizon, r.update_every, r.reward_bins) == (512, 256, 512, 5, 250, 65)


@pytest.mark.parametrize("overrides, match", [
    ({"replay.alpha_schedule": "u2p"}, "u2p.*stores no priorities"),
    ({"rep.bypass": True}, "R-star.*rep.kind='mrq'"),
    ({"replay.rule": "prio"}, "replay.rule='prio'.*uniform"),
    ({"replay.is_weights": True}, "is_weights"),
    ({"net.backbone": "resnet"}, "mlp"),
    ({"replay.u2p_start_frac": 0.9}, "u2p_start_frac"),
])
def test_incompatible_combinations_name_the_conflict(overrides, match):
    with pytest.raises(ValueError, match=match):
        preset("sac", "smoke", **overrides)


def test_unknown_names_suggest_close_matches():
    with pytest.raises(ValueError, match="Did you mean roser"):
        preset("rosr")
    with pytest.raises(ValueError, match="ambiguous.*agent.batch_size.*rep.batch_size"):
        preset("sac", batch_size=3)
    with pytest.raises(ValueError, match="unknown config field 'batch_sise'"):
        preset("sac", batch_sise=3)
    with pytest.raises(ValueError, match="unknown scale"):
        preset("sac", "huge")


def test_string_overrides_are_coerced_to_field_types():
    c = with_overrides(preset("sac", "smoke"), {"rsnorm": "true", "total_agent_steps": "1000", "tau": "0.01",
                                                "replay.rule": "per", "replay.alpha": "0.5"})
    assert c.net.rsnorm is True and c.run.total_agent_steps == 1000 and c.agent.tau == 0.01
    assert c.priority_alpha == 0.5 and c.use_is_weights


def test_json_round_trip_and_hash():
    c = preset("roser", "demo", env="gym:Pendulum-v1", seed=3)
    back = Config.from_dict(json.loads(c.to_json()))
    assert back == c and back.hash() == c.hash()
    assert preset("roser", "demo", seed=4).hash() != c.hash()
    line = [ln for ln in str(c).splitlines() if ln.startswith("replay.alpha_schedule")]
    assert line and line[0].split()[-1] == "'u2p'"
    with pytest.raises(ValueError, match="unknown config fields"):
        Config.from_dict({"run": {"nope": 1}})
    assert len(flatten(c)) == len(set(flatten(c)))
