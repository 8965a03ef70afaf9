"""Property-based tests of the agents' configs from outside: ``--set FIELD=VALUE`` (make_config, _parse, the
command line's parsing of the pairs), with unknown fields, wrong types, NaN, infinities, huge ints, empty text."""

import math
from dataclasses import asdict, fields

import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines import known_task_sac, modular_pearl, pearl
from mtbench.cli import _overrides
from tests.fuzz import assert_clear_error, scalars

AGENTS = {"pearl": pearl.make_config, "modular-pearl": modular_pearl.make_config,
          "known-task-sac": known_task_sac.make_config}
CONFIGS = {"pearl": pearl.PEARLConfig, "modular-pearl": modular_pearl.ModularPEARLConfig,
           "known-task-sac": known_task_sac.KnownTaskSACConfig}
ENVS = ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/HalfCheetahVel-v0", "mtbench/MetaWorldML10-v0"]
PRESETS = sorted(pearl.PRESETS)

# Text that --set values get wrong, beside the str() of any scalar.
ODD_TEXT = ["nan", "NaN", "inf", "-inf", "1e999", "-1e999", "9" * 30, "-" + "9" * 30, "", " ", "0x10", "1_000",
            "1e3", "1.5", "-1", "0", "true", "False", "yes", "none", "None", "[1]", "{}", "cuda:-1", "fp16",
            "１２", "\x00"]


def values() -> st.SearchStrategy:
    return st.one_of(st.sampled_from(ODD_TEXT), scalars().map(str), st.text(max_size=10))


@st.composite
def overrides(draw, algo):
    names = [f.name for f in fields(CONFIGS[algo])]
    keys = draw(st.lists(st.one_of(st.sampled_from(names), st.sampled_from(names).map(str.upper),
                                   st.text(max_size=6)), max_size=3, unique=True))
    return {k: draw(values()) for k in keys}


def _sane(cfg) -> None:
    """Every field of a made config has its declared type, and every number is finite."""
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        kind = {"int": int, "float": float, "bool": bool, "str": str}[f.type]
        assert type(value) is kind or (kind is float and type(value) is int), (f.name, value)
        if kind in (int, float):
            assert math.isfinite(value), (f.name, value)


@given(st.sampled_from(sorted(AGENTS)), st.sampled_from(ENVS), st.sampled_from(PRESETS), st.data())
def test_set_overrides_make_a_sane_config_or_a_clear_error(algo, env_id, preset, data):
    sets = data.draw(overrides(algo))
    try:
        cfg = AGENTS[algo](env_id, preset, sets)
    except ValueError as error:
        assert_clear_error(error)
        return
    _sane(cfg)
    for name, text in sets.items():  # what was set is what the config holds
        kind = type(getattr(CONFIGS[algo](), name))
        assert getattr(cfg, name) == pearl._parse(name, kind, text)


@given(st.sampled_from(sorted(AGENTS)), st.sampled_from(ENVS), st.sampled_from(PRESETS))
def test_a_config_written_as_set_text_reads_back_the_same(algo, env_id, preset):
    """What a sweep does: every field's value as text (the sweep's _as_text) through --set gives the same config."""
    from mtbench.sweep import _as_text
    cfg = AGENTS[algo](env_id, preset)
    refused = set(known_task_sac.ENCODER_FIELDS) if algo == "known-task-sac" else set()
    text = {k: _as_text(k, v) for k, v in asdict(cfg).items() if k not in refused}
    assert asdict(AGENTS[algo](env_id, preset, text)) == asdict(cfg)


@given(st.sampled_from(["int", "float", "bool", "str"]), st.text(max_size=8) | st.sampled_from(ODD_TEXT))
def test_parse_gives_a_finite_value_of_its_kind_or_a_clear_error(kind_name, text):
    kind = {"int": int, "float": float, "bool": bool, "str": str}[kind_name]
    try:
        value = pearl._parse("field", kind, text)
    except ValueError as error:
        assert_clear_error(error)
        assert f"--set field={text}:" in str(error)
        return
    assert type(value) is kind
    if kind in (int, float):
        assert math.isfinite(value)


@given(st.lists(st.text(max_size=12) | st.sampled_from(["a=b", "=x", "noeq", "k==v", " k = v ", "k="]), max_size=4))
def test_set_pairs_parse_or_refuse_clearly(pairs):
    try:
        out = _overrides(pairs)
    except ValueError as error:
        assert_clear_error(error)
        return
    for pair in pairs:
        name, _, value = pair.partition("=")
        assert name.strip() in out
    assert all(k == k.strip() and k for k in out)


@pytest.mark.parametrize("field", ["policy_lr", "qf_lr", "vf_lr", "context_lr", "reward_scale", "kl_lambda",
                                   "policy_mean_reg_weight", "policy_std_reg_weight", "task_supervision_weight"])
@pytest.mark.parametrize("text", ["nan", "inf", "-inf"])
def test_no_float_field_takes_nan_or_infinity(field, text):
    with pytest.raises(ValueError, match=field) as caught:
        pearl.make_config("mtbench/PointDir-v0", "smoke", {field: text})
    assert_clear_error(caught.value)


@pytest.mark.parametrize("field", ["graph_lr", "graph_kl_weight", "accept_rate_start", "accept_rate_end"])
@pytest.mark.parametrize("text", ["nan", "inf"])
def test_no_modular_float_field_takes_nan_or_infinity(field, text):
    with pytest.raises(ValueError, match=field) as caught:
        modular_pearl.make_config("mtbench/PointDir-v0", "smoke", {field: text})
    assert_clear_error(caught.value)
