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


# ------------------------------------------------------------------ values checked where they enter
from dataclasses import replace  # noqa: E402

from roser_lib.config import (FIELDS, PRESET_ALIASES, canonical_preset, coerce, field_help,  # noqa: E402
                              validate)


@pytest.mark.parametrize("overrides, message", [
    ({"agent.batch_size": "abc"}, "agent.batch_size='abc': expected int"),
    ({"agent.critic_lr": "abc"}, "agent.critic_lr='abc': expected float"),
    ({"total_agent_steps": 2.5}, "run.total_agent_steps=2.5: expected int"),
    ({"total_agent_steps": "2.5"}, "run.total_agent_steps='2.5': expected int"),
    ({"agent.replay_ratio": 0.5}, "agent.replay_ratio=0.5: expected int"),
    ({"rsnorm": "maybe"}, "net.rsnorm='maybe': expected bool"),
    ({"run.seed": "none"}, "run.seed='none': expected int"),
    ({"adam_betas": "a,b"}, "agent.adam_betas='a,b': expected tuple"),
    ({"agent.tau": 2}, r"agent.tau=2.0 is out of range: valid \(0, 1\]"),
    ({"agent.tau": 0}, r"agent.tau=0.0 is out of range"),
    ({"agent.tau": "nan"}, "agent.tau=nan is out of range"),
    ({"agent.discount": 1.5}, r"agent.discount=1.5 is out of range: valid \(0, 1\) or None"),
    ({"agent.discount": 1.0}, "agent.discount=1.0 is out of range"),
    ({"agent.initial_temperature": -1}, "agent.initial_temperature=-1.0 is out of range"),
    ({"agent.adam_betas": "0.9,1.0"}, "agent.adam_betas=.* is out of range"),
    ({"agent.warmup_steps": -1}, "agent.warmup_steps=-1 is out of range"),
    ({"agent.buffer_size": 8}, "agent.buffer_size=8 is smaller than agent.batch_size=16"),
    ({"rep.kind": "mrq", "rep.batch_size": 64, "agent.buffer_size": 32},
     "agent.buffer_size=32 is smaller than rep.batch_size=64"),
    ({"run.device": "tpu"}, "run.device='tpu' is not valid; choose one of 'auto', 'cpu', 'cuda'"),
])
def test_bad_values_name_the_field_the_value_and_what_is_valid(overrides, message):
    with pytest.raises(ValueError, match=message):
        preset("sac", "smoke", **overrides)


def test_values_at_the_edges_of_the_ranges_are_accepted_and_converted():
    c = preset("sac", "smoke", tau=1, discount="none", total_agent_steps="1e3", initial_temperature="0.5",
               adam_betas="0.5,0.9")
    assert c.agent.tau == 1.0 and isinstance(c.agent.tau, float)
    assert c.agent.discount is None
    assert c.run.total_agent_steps == 1000 and type(c.run.total_agent_steps) is int
    assert c.agent.adam_betas == (0.5, 0.9)
    assert coerce("agent.batch_size", 64.0) == 64 and type(coerce("agent.batch_size", 64.0)) is int


def test_validate_rechecks_a_config_changed_after_preset():
    c = preset("sac", "smoke")
    with pytest.raises(ValueError, match="agent.tau=2 is out of range"):
        validate(replace(c, agent=replace(c.agent, tau=2)))
    with pytest.raises(ValueError, match="agent.batch_size=16.0: expected int, got float"):
        validate(replace(c, agent=replace(c.agent, batch_size=16.0)))
    with pytest.raises(ValueError, match="net.rsnorm=1: expected bool"):
        validate(replace(c, net=replace(c.net, rsnorm=1)))


def test_a_field_given_twice_with_different_values_is_an_error():
    with pytest.raises(ValueError, match="run.seed is given twice: seed=1 and run.seed=2"):
        with_overrides(preset("sac", "smoke"), {"seed": 1, "run.seed": 2})
    with pytest.raises(ValueError, match="run.seed is given twice"):
        preset("sac", "smoke", seed=1, **{"run.seed": 2})
    with pytest.raises(ValueError, match="run.env is given twice"):
        preset("sac", "smoke", env="gym:Pendulum-v1", **{"run.env": "dmc:cartpole-swingup"})
    assert preset("sac", "smoke", seed=3, **{"run.seed": "3"}).run.seed == 3  # the same value twice is fine


def test_every_field_has_a_type_default_and_one_line_of_help():
    text = field_help()
    for key, spec in FIELDS.items():
        assert spec.help and "\n" not in spec.help, key
        assert key in text
        default = getattr(getattr(Config(), key.split(".")[0]), key.split(".")[1])
        assert spec.default == default, key
    assert len(FIELDS) == len(flatten(Config()))
    line = next(ln for ln in text.splitlines() if ln.split()[0] == "agent.tau")
    assert "float" in line and "0.005" in line and "Polyak" in line and "(0, 1]" in line


def test_operational_fields_do_not_change_the_hash_but_every_other_field_does():
    c = preset("roser", "smoke")
    assert with_overrides(c, {"run.checkpoint_minutes": 1, "run.tensorboard": True}).hash() == c.hash()
    for key, value in {"run.log_every": 7, "agent.tau": 0.5, "rep.horizon": 3, "run.seed": 9}.items():
        assert with_overrides(c, {key: value}).hash() != c.hash(), key


def test_from_dict_checks_types_as_every_other_entry_point():
    d = preset("sac", "smoke").to_dict()
    d["agent"]["batch_size"] = "64"  # a string in a hand-edited config.json: parsed like --set
    assert Config.from_dict(d).agent.batch_size == 64
    d["agent"]["batch_size"] = 2.5
    with pytest.raises(ValueError, match="agent.batch_size=2.5: expected int"):
        Config.from_dict(d)
    with pytest.raises(ValueError, match="unknown config sections"):
        Config.from_dict({"trainer": {}})


def test_duplicate_presets_are_aliases_of_one_config():
    assert PRESET_ALIASES == {"sac+os+rstar+uniform": "sac+os+rstar", "sac+os+rstar+relo": "roser(p)"}
    for alias, name in PRESET_ALIASES.items():
        assert canonical_preset(alias) == name and canonical_preset(name) == name
        assert preset(alias, "paper", seed=2) == preset(name, "paper", seed=2)
        assert alias not in PRESETS
    with pytest.raises(ValueError, match="Did you mean"):
        canonical_preset("sac+os+rstar+unifrom")


def test_no_two_presets_are_the_same_config():
    configs = {name: with_overrides(preset(name, "paper"), {"run.exp_name": "x"}).hash() for name in PRESETS}
    seen: dict = {}
    for name, h in configs.items():
        assert h not in seen, f"{name} is the same config as {seen.get(h)}: make it an alias"
        seen[h] = name
