"""``mtbench train`` with a fault injected into its run folder's writes: the subprocess of test_runner.py's fault tests.

    python faulty_train.py [--stop NAME:N:BYTES --flag PATH [--go PATH]]
                           [--fill NAME:N --filler PATH [--then-resume OUT]] -- ARGS...

runs ``mtbench.cli.main(ARGS)`` with ``baselines.runner``'s ``open`` wrapped (the library carries no test
hooks), and exits with its code. On the N-th time the runner opens a file named NAME:

- ``--stop``: once BYTES bytes of it are written (0: before it is opened), sync them, create the ``--flag`` file,
  then wait for the ``--go`` file to appear and go on; without ``--go``, wait to be killed (mid-file);
- ``--fill``: first fill the disk that holds it (write ``--filler`` until the disk is full), so that writing
  the file meets a full disk. With ``--then-resume``, once ``mtbench train`` has ended: write its exit code to
  OUT/rc, copy the run folder (ARGS' ``--out``) to OUT/after, delete the filler, run ``mtbench train --resume``
  in the same process, write its code to OUT/resume-rc and copy the folder to OUT/final (one interpreter for
  both, and a mount namespace's disk seen from outside).
"""

import argparse
import errno
import os
import shutil
import sys
import time
from pathlib import Path

from baselines import runner
from mtbench.cli import main


def _nth(spec: str) -> tuple[str, int, list[str]]:
    name, n, *rest = spec.split(":")
    return name, int(n), rest


def _fill(filler: Path) -> None:
    with open(filler, "ab", buffering=0) as f:
        while True:
            try:
                f.write(b"\0" * 65536)
            except OSError as error:
                if error.errno != errno.ENOSPC:
                    raise
                return


class FileProxy:
    """An open file with its ``write`` to be replaced: everything else, the context manager included, is the file's."""

    def __init__(self, f):
        self._f = f

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self._f.__exit__(*exc)


class _Stopping(FileProxy):
    """A file that stops (see the module docstring) once ``at`` bytes have been written to it."""

    def __init__(self, f, at: int, stop):
        super().__init__(f)
        self._at, self._stop, self._written = at, stop, 0

    def write(self, data):
        n = self._f.write(data)
        self._written += len(data)
        if self._written >= self._at:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._stop()
        return n


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--stop")
    parser.add_argument("--flag", type=Path)
    parser.add_argument("--go", type=Path)
    parser.add_argument("--fill")
    parser.add_argument("--filler", type=Path)
    parser.add_argument("--then-resume", type=Path)
    parser.add_argument("args", nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    opened: dict[str, int] = {}

    def stop():
        args.flag.touch()
        while args.go is None or not args.go.exists():
            time.sleep(0.02)

    def hooked(file, *a, **k):
        name = Path(file).name
        opened[name] = opened.get(name, 0) + 1
        if args.fill and _nth(args.fill)[:2] == (name, opened[name]):
            _fill(args.filler)
        if args.stop and _nth(args.stop)[:2] == (name, opened[name]):
            at = int(_nth(args.stop)[2][0])
            if at == 0:
                stop()
            else:
                return _Stopping(open(file, *a, **k), at, stop)
        return open(file, *a, **k)

    runner.open = hooked  # the runner's module global shadows the builtin for its own calls only
    train = args.args[1:] if args.args[:1] == ["--"] else args.args
    code = main(train)
    if args.then_resume is None:
        return code
    out, run_dir = args.then_resume, train[train.index("--out") + 1]
    (out / "rc").write_text(f"{code}\n")
    shutil.copytree(run_dir, out / "after")
    args.filler.unlink()
    (out / "resume-rc").write_text(f"{main(['train', '--resume', run_dir])}\n")
    shutil.copytree(run_dir, out / "final")
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:]))
