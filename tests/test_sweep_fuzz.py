"""Property-based tests of sweep specs from outside (load_spec): random TOML structures, wrong types, unknown
keys, NaN, huge numbers, text that is not TOML."""

import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines import known_task_sac, modular_pearl, pearl
from mtbench.sweep import SPEC_KEYS, SweepError, load_spec
from tests.fuzz import HUGE_INTS, ODD_FLOATS, assert_clear_error

AGENTS = {p.name: p for p in (pearl.plugin, modular_pearl.plugin, known_task_sac.plugin)}
ENVS = ["mtbench/PointGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/NoSuch-v0", "PointGoal-v0"]
FIELDS = ["kl_lambda", "meta_batch", "num_iterations", "latent", "latent_size", "precision", "reward_mode", "device",
          "nope"]


def toml_value(value) -> str:
    """``value`` as a TOML value (strings as JSON strings, which TOML reads alike, save for lone surrogates)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"


def to_toml(spec: dict) -> str:
    """Top-level values first, then each table (and a table's tables) under its header."""
    lines, tables = [], []
    for key, value in spec.items():
        (tables if isinstance(value, dict) else lines).append((key, value))
    out = [f"{json.dumps(k)} = {toml_value(v)}" for k, v in lines]
    for name, table in tables:
        out.append(f"[{json.dumps(name)}]")
        out += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
        for sub, inner in table.items():
            if isinstance(inner, dict):
                out.append(f"[{json.dumps(name)}.{json.dumps(sub)}]")
                out += [f"{json.dumps(k)} = {toml_value(v)}" for k, v in inner.items()]
    return "\n".join(out) + "\n"


SCALARS = st.one_of(st.booleans(), st.integers(-3, 3), HUGE_INTS, ODD_FLOATS, st.floats(-10, 10),
                    st.sampled_from(["", "fast", "smoke", "pearl", "true", "0.1", "nan", "cuda:x", "bf16"]),
                    st.text(max_size=5))
ANY = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=2),
                   max_leaves=5)


def near(key: str) -> st.SearchStrategy:
    """Values close to what a spec holds under ``key``, so that most specs get past the first check."""
    return {"algos": st.lists(st.sampled_from(sorted(AGENTS) + ["sac"]), min_size=1, max_size=2),
            "envs": st.lists(st.sampled_from(ENVS), min_size=1, max_size=2),
            "presets": st.lists(st.sampled_from(["smoke", "fast", "paper", "quick"]), min_size=1, max_size=2),
            "seeds": st.lists(st.one_of(st.integers(-1, 3), HUGE_INTS), min_size=1, max_size=3),
            "threads": st.one_of(st.integers(-1, 3), HUGE_INTS),
            "set": st.dictionaries(st.sampled_from(FIELDS + sorted(AGENTS)), SCALARS | st.dictionaries(
                st.sampled_from(FIELDS), SCALARS, max_size=2), max_size=3),
            "grid": st.dictionaries(st.sampled_from(FIELDS), st.lists(SCALARS, max_size=3) | SCALARS, max_size=2)}[key]


@st.composite
def specs(draw):
    spec = {"algos": ["pearl"], "envs": ["mtbench/PointGoal-v0"], "presets": ["smoke"], "seeds": [0]}
    for key in draw(st.lists(st.sampled_from(sorted(SPEC_KEYS)), max_size=4, unique=True)):
        spec[key] = draw(near(key) | ANY) if draw(st.integers(0, 3)) else draw(ANY)
    for key in draw(st.lists(st.sampled_from(sorted(spec)), max_size=1)):
        del spec[key]
    if draw(st.integers(0, 5)) == 0:
        spec[draw(st.text(min_size=1, max_size=5))] = draw(ANY)
    return spec


def _load(text: str | bytes):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "spec.toml"
        (path.write_bytes if isinstance(text, bytes) else path.write_text)(text)
        return load_spec(path, AGENTS)


def _check(runs) -> None:
    """What a sweep needs of its runs: distinct folder names, valid seeds, every override as text."""
    names = [r.name for r in runs]
    assert len(set(names)) == len(names), f"two runs share a folder: {names}"
    for run in runs:
        assert run.algo in AGENTS and isinstance(run.seed, int) and 0 <= run.seed < 2**32
        assert all(isinstance(k, str) and isinstance(v, str) for k, v in run.overrides.items())
        AGENTS[run.algo].make_config(run.env, run.preset, run.overrides)


@given(specs())
def test_a_spec_gives_distinct_runnable_runs_or_a_sweep_error(spec):
    try:
        text = to_toml(spec)
    except UnicodeEncodeError:
        return
    try:
        runs = _load(text.encode("utf-8", "surrogatepass"))
    except Exception as error:
        assert_clear_error(error, (SweepError,))
        return
    _check(runs)


@given(st.one_of(st.text(max_size=60), st.binary(max_size=40),
                 st.sampled_from(["algos: [pearl]\nenvs: [x]\n", "- a\n- b\n", "[grid]\nkl_lambda = 1\n", "a = ",
                                  "algos = [\"pearl\"]\nalgos = [\"pearl\"]\n", "\ufeffalgos = 1"])))
def test_text_that_is_not_a_spec_is_a_sweep_error(text):
    try:
        runs = _load(text)
    except Exception as error:
        assert_clear_error(error, (SweepError,))
        return
    _check(runs)


@pytest.mark.parametrize("case", [
    ('[grid]\nkl_lambda = [0.1, "0.1"]\n', "more than once"),
    ('[set]\nkl_lambda = 0.1\n[grid]\nkl_lambda = [0.5, 1.0]\n', "both"),
    ('[grid]\ndevice = ["cuda:0", "cuda 0"]\n', None),  # refused by the config or as sharing a folder
    ("", None),
])
def test_two_grid_points_never_share_a_run_folder(case):
    extra, message = case
    text = 'algos = ["pearl"]\nenvs = ["mtbench/PointGoal-v0"]\npresets = ["smoke"]\nseeds = [0, 1]\n' + extra
    try:
        runs = _load(text)
    except SweepError as error:
        assert_clear_error(error, (SweepError,))
        assert message is None or message in str(error)
        return
    assert message is None
    _check(runs)
