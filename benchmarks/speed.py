"""Helpers for the speed suites: interleaved timing of a subject against a reference in one run."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def interleaved_rates(subject: Callable[[int], None], reference: Callable[[int], None], steps: int,
                      rounds: int = 7) -> tuple[float, float]:
    """Median steps/s of ``subject`` and ``reference``, timed in alternating rounds of ``steps`` each.

    Alternating the two, rather than timing one after the other, means a burst of load from
    another process on this shared machine hits both about equally, so their ratio holds.
    """
    subject(steps // 10)  # warm up caches and lazy imports
    reference(steps // 10)
    subject_rates, reference_rates = [], []
    for _ in range(rounds):
        for fn, rates in ((subject, subject_rates), (reference, reference_rates)):
            start = time.perf_counter()
            fn(steps)
            rates.append(steps / (time.perf_counter() - start))
    return statistics.median(subject_rates), statistics.median(reference_rates)
