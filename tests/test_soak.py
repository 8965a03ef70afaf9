"""The short soak: ``benchmarks/soak.py``'s functions on a few ids, few steps and short make-and-close loops, held
to the script's thresholds (its docstring says why). The full soak is the script (``benchmarks/README.md``, Soak)."""

import pytest

from benchmarks import soak

pytestmark = pytest.mark.soak


@pytest.fixture(scope="module", autouse=True)
def _families_imported():
    """As the script does: a thread that a family's package starts at import is not an id's."""
    soak._import_families()

IDS = ["mtbench/PointDirGoal-v0", "mtbench/WheelDirGoal-v0", "mtbench/AntGoal-v0", "mtbench/PusherBlocks-v0",
       "mtbench/DMCHopper-v0", "mtbench/MetaWorldReachPush-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_an_id_soaked_stays_flat_and_finite(env_id):
    steps = 480 if env_id.startswith(("mtbench/DMC", "mtbench/MetaWorld")) else 3200
    result = soak.soak_id(env_id, steps, tasks_per_split=4)
    assert result["steps"] >= steps and result["episodes"] >= 10 and result["task_switches"] >= 20
    assert soak.problems(result) == []


def test_making_and_closing_stays_flat():
    # dm-control renders through the MuJoCo base's renderer code (released_renderer); the script covers it
    render_ids = ("mtbench/WheelGoal-v0", "mtbench/MetaWorldReachPush-v0")
    soak.first_frames(render_ids)
    results = soak.make_close_loops(times=4, render_ids=render_ids, warmup=2)
    assert [p for r in results for p in soak.problems(r)] == []


def test_actions_are_of_their_kind():
    import numpy as np
    rng = np.random.default_rng(0)
    low, high = np.full((50, 3), -1.0), np.full((50, 3), 2.0)
    assert set(np.unique(soak.actions("huge", rng, low, high))) == {-1e6, 1e6}
    assert set(np.unique(soak.actions("bounds", rng, low, high))) == {-1.0, 2.0}
    mixed = soak.actions("mixed", rng, low, high)
    assert mixed.dtype == np.float32 and {-1e6, 1e6, -1.0, 2.0, 0.0} <= set(np.unique(mixed).tolist())
    random = soak.actions("random", rng, low, high)
    assert np.all((random >= -1.0) & (random <= 2.0))
