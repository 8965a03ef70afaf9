"""The report's filmstrips: those ``mtbench render`` left in run folders (hand-written here), inlined in report.html."""

import base64
import json
import warnings

import numpy as np

from mtbench import film
from mtbench.report import SkippedRun, make_report
from tests.report.test_report import write_run


def write_render(run, tasks=(0, 1)):
    """A render folder as baselines/render.py writes it: a filmstrip per task, indexed by render.json."""
    folder = run / "render"
    folder.mkdir()
    entries = []
    for i in tasks:
        frames = [np.full((16, 16, 3), 40 * (i + k), np.uint8) for k in range(3)]
        strip = film.filmstrip(frames, ["step 0", "step 10", "step 20"], folder / f"test{i}_dir_filmstrip.png",
                               f"test task {i}")
        entries.append({"task_index": i, "task_type": "dir", "title": f"test task {i} (dir: direction 0.50 rad)",
                        "video": f"test{i}_dir.mp4", "filmstrip": strip.name, "frames": 42, "episodes": []})
    (folder / "render.json").write_text(json.dumps({"iteration": 3, "every": 1, "fps": 20, "size": 16,
                                                    "format": "mp4", "tasks": entries}))
    return folder


def test_a_rendered_run_s_filmstrips_are_embedded_and_a_run_without_has_none(tmp_path):
    root = tmp_path / "runs"
    folder = write_render(write_run(root, "pearl-s0"))
    write_run(root, "pearl-s1", seed=1)
    out = tmp_path / "out"
    text = make_report([root], out).read_text()
    assert "## Filmstrips" in text
    for i in (0, 1):
        name = f"figures/filmstrip_pearl-s0_test{i}_dir_filmstrip.png"
        assert f"({name})" in text and f"test task {i} (dir: direction 0.50 rad)" in text
        assert f"pearl-s0/render/test{i}_dir.mp4" in text
        png = (folder / f"test{i}_dir_filmstrip.png").read_bytes()
        assert (out / name).read_bytes() == png
        assert base64.b64encode(png).decode() in (out / "report.html").read_text(), "inlined: the html stands alone"
    assert "pearl-s1/render" not in text
    bare = make_report([root / "pearl-s1"], tmp_path / "bare").read_text()
    assert "Filmstrips" not in bare and not list((tmp_path / "bare" / "figures").glob("filmstrip_*"))


def test_a_corrupt_index_or_a_missing_file_costs_only_those_filmstrips(tmp_path):
    root = tmp_path / "runs"
    (write_render(write_run(root, "pearl-s0")) / "test1_dir_filmstrip.png").unlink()
    (write_render(write_run(root, "pearl-s1", seed=1)) / "render.json").write_text('{"tasks": [{"video"')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        text = make_report([root], tmp_path / "out").read_text()
    messages = [str(w.message) for w in caught if issubclass(w.category, SkippedRun)]
    assert any("pearl-s0" in m and "names missing files ['test1_dir_filmstrip.png']" in m for m in messages), messages
    assert any("pearl-s1" in m and "render/render.json is corrupt" in m for m in messages), messages
    assert "filmstrip_pearl-s0_test0_dir_filmstrip.png" in text and "test1_dir_filmstrip" not in text
    assert "| WheelDirGoal-v0 [balanced] | pearl | all | 2 |" in text, "both runs are still scored"


def test_filmstrip_names_follow_the_run_folder_so_a_new_run_renames_none(tmp_path):
    root = tmp_path / "runs"
    write_render(write_run(root, "pearl-s1", seed=1), tasks=(0,))
    before = make_report([root], tmp_path / "one").read_text()
    write_render(write_run(root, "pearl-s0"), tasks=(0,))  # sorts first: its list index would be 0
    after = make_report([root], tmp_path / "two").read_text()
    kept = "figures/filmstrip_pearl-s1_test0_dir_filmstrip.png"
    assert f"({kept})" in before and f"({kept})" in after
    assert "(figures/filmstrip_pearl-s0_test0_dir_filmstrip.png)" in after


def test_two_rendered_runs_of_one_folder_name_get_two_files(tmp_path):
    for parent, seed in (("a", 0), ("b", 1)):
        write_render(write_run(tmp_path / parent, "pearl-s0", seed=seed), tasks=(0,))
    out = tmp_path / "out"
    text = make_report([tmp_path / "a", tmp_path / "b"], out).read_text()
    strips = sorted(p.name for p in (out / "figures").glob("filmstrip_*"))
    assert len(strips) == 2 and all(f"(figures/{n})" in text for n in strips), strips
