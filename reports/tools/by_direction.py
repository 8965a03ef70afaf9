"""Final normalised test return of 'dir' tasks, binned by the task's direction.

For run folders of a family whose 'dir' tasks have a ``direction`` parameter (Wheel, Point, Ant):
at each run's last evaluation, the mean normalised final-episode return of the test tasks in
each 45° bin, 0° being the robot's initial heading. Used by ``baselines/README.md``.

    python reports/tools/by_direction.py reports/runs/pearl-WheelDir-fast-bf16-s{0,1,2}
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym

import mtbench  # noqa: F401  (registers the ids)
from mtbench.report.figures import normalize

BIN = 45


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    edges = range(-180, 180, BIN)
    print("| run | " + " | ".join(f"[{e}°, {e + BIN}°)" for e in edges) + " |")
    print("| --- |" + " --- |" * len(edges))
    for run in args.runs:
        config = json.loads((run / "config.json").read_text())
        refs_path = run / "references.json"
        if not refs_path.exists():
            raise SystemExit(f"{run}: no references.json, so no normalised score (the family has no oracle)")
        refs = {t["task_index"]: t for t in json.loads(refs_path.read_text())["tasks"]}
        env = gym.make(config["env"], reward_mode=config["config"].get("reward_mode", "original"))
        tasks = env.unwrapped.task_distribution.test_tasks
        env.close()
        records = [json.loads(line) for line in (run / "eval.jsonl").read_text().splitlines() if line.strip()]
        last = max(r["iteration"] for r in records)
        bins: dict[int, list[float]] = {}
        for r in records:
            if r["iteration"] != last or r["split"] != "test" or r["task_type"] != "dir":
                continue
            ref = refs[r["task_index"]]
            score = normalize(r["final_return"], ref["oracle"], ref["random"])
            angle = (math.degrees(tasks[r["task_index"]].params["direction"]) + 180) % 360 - 180
            bins.setdefault(int((angle + 180) // BIN), []).append(score)
        cells = [f"{sum(v) / len(v):.2f} ({len(v)})" if (v := bins.get(k)) else "" for k in range(len(edges))]
        print(f"| {run.name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
