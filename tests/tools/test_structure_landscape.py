"""reports/tools/structure_landscape.py: the probe's own arithmetic (its Modular PEARL side needs a checkpoint)."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).parents[2] / "reports" / "tools" / "structure_landscape.py"
_spec = importlib.util.spec_from_file_location("structure_landscape", _PATH)
landscape = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(landscape)


def test_structures_are_enumerated_once_each_and_indexed_by_their_digits():
    structures = landscape.all_structures(2, 4)
    assert structures.shape == (16, 4) and len({tuple(s) for s in structures}) == 16
    np.testing.assert_array_equal(landscape.structure_index(structures, 2), np.arange(16))
    assert landscape.structure_index(np.array([[1, 0, 2]]), 3)[0] == 9 + 2
    with pytest.raises(ValueError, match="3 edge types on 9 edges make 19683 structures"):
        landscape.all_structures(3, 9)


def test_neighbours_are_the_structures_one_edge_away():
    near = landscape.neighbours(2, 4)
    structures = landscape.all_structures(2, 4)
    for i, others in enumerate(near):
        assert len(others) == 4
        assert all((structures[i] != structures[j]).sum() == 1 for j in others)


def test_a_consistent_type_aligned_preference_reads_as_one_and_noise_as_none():
    rng = np.random.default_rng(0)
    types = ["dir", "goal"] * 20
    preferred = np.array([0 if t == "dir" else 15 for t in types])  # one structure per type
    structures = landscape.all_structures(2, 4)
    base = (structures[:, None, :] != structures[preferred][None]).sum(axis=2).astype(float)  # edges from the best
    losses = base[None] + 0.01 * rng.normal(size=(4, 16, 40))
    held = np.where(preferred == 0, 1, 14)  # one edge from the best (and level with 3 others): no local optimum
    r = landscape.summary(losses, held, types, 2, 4)
    assert r["consistency"] > 0.95 and r["batch_best_is_mean_best"] == 1.0
    assert r["mi_best"] == pytest.approx(math.log(2)) and r["mi_current"] == pytest.approx(math.log(2))
    assert 1.0 <= r["better_than_current"] <= 4.0 and r["current_is_best"] == 0.0 and r["current_is_local_optimum"] == 0.0
    assert r["best_by_type"]["dir"][0] == 20 and r["best_by_type"]["goal"][15] == 20
    at_best = landscape.summary(losses, preferred, types, 2, 4)
    assert at_best["better_than_current"] == 0.0 and at_best["current_is_local_optimum"] == 1.0
    noise = landscape.summary(rng.normal(size=(4, 16, 40)), held, types, 2, 4)
    assert abs(noise["consistency"]) < 0.1 and noise["batch_best_is_mean_best"] < 0.5
