"""The report generator: run folders in, ``report.md``, ``report.html`` and ``figures/`` out.

It reads only run folders (DESIGN.md "Runs"), so any agent that writes them can be compared; it
depends on neither ``baselines`` nor torch.
"""

from mtbench.report.build import make_report
from mtbench.report.runs import ReportError, RunData, SkippedRun, load_run, load_runs

__all__ = ["ReportError", "RunData", "SkippedRun", "load_run", "load_runs", "make_report"]
