"""Property-based tests of run folders from outside: a small valid run folder, corrupted (truncated files,
reordered, repeated or dropped lines, wrong types, NaN, huge numbers, missing fields), gives a report of the
right numbers or a clear error naming the bad value, never a traceback from inside or a NaN averaged in."""

import json
import re
import shutil
import tempfile
import warnings
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mtbench.cli import main
from mtbench.report import ReportError, SkippedRun, load_run, load_runs
from mtbench.report.build import cost_table, final_table, findings, group, yardstick
from mtbench.report.runs import run_commit
from tests.fuzz import assert_clear_error, few, garbage
from tests.report.test_report import write_run

FILES = ("config.json", "progress.csv", "eval.jsonl", "references.json")
ODD_CELLS = ["nan", "NaN", "inf", "-inf", "1e999", "", "abc", "9" * 40, "-1", "1.5", "0x1", " ", "None"]
NOT_A_NUMBER = re.compile(r"\b(nan|inf)\b", re.IGNORECASE)


@pytest.fixture(scope="module")
def valid_run(tmp_path_factory):
    """One small run folder as the runner writes it (tests/report's fixture writer), made once."""
    return write_run(tmp_path_factory.mktemp("fuzz"), "pearl-s0", iterations=3)


def _lines(text: str) -> list[str]:
    return text.splitlines(keepends=True)


@st.composite
def corruptions(draw):
    """(file, how) pairs: each a function of the file's bytes to the corrupted bytes (None: delete the file)."""
    name = draw(st.sampled_from(FILES))
    how = draw(st.sampled_from(["truncate", "delete", "shuffle", "repeat", "drop", "field", "cell", "append",
                                "bytes"]))
    cut = draw(st.floats(0, 1))
    picks = draw(st.lists(st.integers(0, 10**6), min_size=3, max_size=3))
    value = draw(st.one_of(garbage(), st.sampled_from(ODD_CELLS)))
    junk = draw(st.one_of(st.binary(max_size=12), st.sampled_from([b"\x80\xff", b"{}\n", b"[1, 2]\n", b"NaN\n",
                                                                      b'{"iteration": 0}\n'])))

    def apply(data: bytes) -> bytes | None:
        text = data.decode()
        lines = _lines(text)
        if how == "delete":
            return None
        if how == "truncate":
            return data[:int(cut * len(data))]
        if how == "bytes":
            at = int(cut * len(data))
            return data[:at] + junk + data[at:]
        if how == "append":
            return data + junk
        if how in ("shuffle", "repeat", "drop") and len(lines) > 1:
            i, j = picks[0] % len(lines), picks[1] % len(lines)
            if how == "shuffle":
                lines[i], lines[j] = lines[j], lines[i]
            elif how == "repeat":
                lines.insert(j, lines[i])
            else:
                del lines[i]
            return "".join(lines).encode()
        if how == "cell" and name == "progress.csv":
            i = 1 + picks[0] % (len(lines) - 1)
            cells = lines[i].rstrip("\r\n").split(",")
            cells[picks[1] % len(cells)] = value if isinstance(value, str) else json.dumps(value)
            lines[i] = ",".join(cells) + "\r\n"
            return "".join(lines).encode()
        if name != "progress.csv":  # a JSON field set to garbage, or removed
            i = picks[0] % len(lines)
            record = json.loads(lines[i])
            target = record["tasks"][picks[2] % len(record["tasks"])] if "tasks" in record and picks[2] % 2 else record
            key = sorted(target)[picks[1] % len(target)]
            if picks[2] % 3 == 0:
                del target[key]
            else:
                target[key] = value
            lines[i] = json.dumps(record) + "\n"
            return "".join(lines).encode()
        return data
    return name, how, apply


def _corrupt(valid: Path, root: Path, corruption) -> Path:
    name, _, apply = corruption
    run = root / valid.name
    shutil.copytree(valid, run)
    data = apply((run / name).read_bytes())
    if data is None:
        (run / name).unlink()
    else:
        (run / name).write_bytes(data)
    return run


def _text_of_scores(runs) -> str:
    groups = group(runs)
    blocks = [final_table(groups), cost_table(runs)]
    table, gaps = yardstick(groups)
    cells = [c for b in blocks + ([table] if table else []) for row in b.rows for c in row]
    return _without_names(" ".join(cells + gaps + findings(groups)), runs)


def _without_names(text: str, runs) -> str:
    """``text`` without the runs' names (an algorithm or preset may be called "nan"): numbers are what is checked."""
    for run in runs:
        names = {run.label, run.setting, run.algo, run.preset, run.path.name, run_commit(run)[:10]}
        for name in sorted(names, key=len, reverse=True):
            text = text.replace(name, "")
    return text


@given(corruption=corruptions())
def test_a_corrupt_run_folder_loads_sane_data_or_is_refused_clearly(valid_run, corruption):
    with tempfile.TemporaryDirectory() as tmp:
        run = _corrupt(valid_run, Path(tmp), corruption)
        try:
            data = load_run(run)
        except Exception as error:
            assert_clear_error(error)
            with warnings.catch_warnings(record=True) as caught, pytest.raises(ReportError):
                warnings.simplefilter("always")
                load_runs([run])
            if (run / "config.json").exists():  # a folder without one is no run folder: nothing to skip
                assert [str(w.message) for w in caught] == [f"skipping run folder {run}: {error}"]
            return
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SkippedRun)
            runs = load_runs([run])
        assert [r.path for r in runs] == [data.path]
        text = _text_of_scores(runs)
        assert not NOT_A_NUMBER.search(text), text


@given(corruption=corruptions())
@few(0.25)
def test_mtbench_report_on_a_corrupt_run_folder_writes_a_clean_report_or_says_why(valid_run, corruption, capsys):
    with tempfile.TemporaryDirectory() as tmp:
        run = _corrupt(valid_run, Path(tmp) / "runs", corruption)
        # A good second run, so that a skipped corrupt one still leaves a report to make.
        shutil.copytree(valid_run, Path(tmp) / "runs" / "good")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SkippedRun)
            code = main(["report", str(run.parent), "-o", str(Path(tmp) / "report")])
        err = capsys.readouterr().err
        if code != 0:
            assert code == 2 and err.startswith("mtbench: error: ") and "Traceback" not in err, err
            return
        report = _without_names((Path(tmp) / "report" / "report.md").read_text(), load_runs([run.parent]))
        assert not NOT_A_NUMBER.search(report), report


def test_the_valid_fixture_is_loaded_and_scored(valid_run):
    """The corruptions start from a folder the report reads as it is: the properties above are not vacuous."""
    runs = load_runs([valid_run])
    assert len(runs) == 1 and runs[0].notes == []
    assert "oracle-normalised IQM" in _text_of_scores(runs)
