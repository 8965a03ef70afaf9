"""PEARL learns: on PointDir-v0 it beats the random policy by a wide margin on the test tasks.

The settings are the `fast` preset with smaller networks (64 units, context encoder 64, batch 64)
and 4000 gradient steps; about two minutes on 2 cores. Measured at seed 0 (baselines/README.md):
normalised test return 0.61 (12.5 against the oracle's 20 and the random policy's 0) after 4000
steps, after dipping to 0.16-0.20 around 2000-2500 steps. The test asserts the mean of the last two
evaluations reaches 0.3 of the oracle's margin over random, half of what was measured.
"""

import csv
import json

import numpy as np
import pytest

from baselines.pearl import plugin

SETTINGS = {"net_size": "64", "encoder_size": "64", "batch_size": "64", "num_train_steps_per_itr": "250",
            "num_iterations": "16", "eval_every": "2"}


@pytest.mark.slow
def test_pearl_beats_random_on_point_dir(tmp_path):
    run = plugin.train("mtbench/PointDir-v0", "fast", 0, tmp_path / "run", SETTINGS)
    with open(run / "progress.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["return_test"]]
    refs = json.loads((run / "references.json").read_text())
    last = np.mean([float(r["return_test"]) for r in rows[-2:]])
    margin = refs["oracle"] - refs["random"]
    assert margin > 10.0
    assert (last - refs["random"]) / margin >= 0.3, (last, refs)
