"""Shared pieces of the property-based tests of what comes from outside (hypothesis).

The settings profiles live in ``tests/conftest.py``. Here: strategies for garbage values, and the
check that an error is the project's own clear refusal rather than a traceback from deep inside.
"""

from __future__ import annotations

import linecache
import math
import traceback
from pathlib import Path

import gymnasium
from hypothesis import settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
# Code whose explicit `raise` of a ValueError or TypeError is a clear refusal: ours, and gymnasium's
# own checks of gym.make's arguments (max_episode_steps).
_OWN = (str(ROOT / "mtbench"), str(ROOT / "baselines"), str(Path(gymnasium.__file__).parent))

HUGE_INTS = st.sampled_from([2**31, 2**63, 2**64 + 1, 10**30, -(10**30)])
ODD_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0])


def scalars() -> st.SearchStrategy:
    """Numbers and strings that configs, options and files get wrong: NaN, infinities, huge ints, empty text."""
    return st.one_of(st.none(), st.booleans(), st.integers(-5, 5), HUGE_INTS, ODD_FLOATS,
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8), st.just(""))


def garbage(max_leaves: int = 6) -> st.SearchStrategy:
    """Any JSON-like value: scalars, and lists and dicts of them."""
    return st.recursive(scalars(), lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                           st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                        max_leaves=max_leaves)


def few(fraction: float, at_least: int = 2) -> settings:
    """Settings with ``fraction`` of the loaded profile's examples, for a property whose example is slow."""
    return settings(max_examples=max(at_least, int(settings.default.max_examples * fraction)))


def assert_clear_error(error: BaseException, types: tuple[type, ...] = (ValueError,)) -> None:
    """``error`` is one of ``types``, raised by a ``raise`` statement of our code (or of gymnasium's own
    argument checks), with a message: not a KeyError, TypeError or IndexError escaping from internals."""
    assert isinstance(error, types), f"{type(error).__name__} leaked: {error!r}"
    frame = traceback.extract_tb(error.__traceback__)[-1]
    line = linecache.getline(frame.filename, frame.lineno).strip()
    assert frame.filename.startswith(_OWN) and line.startswith("raise"), (
        f"{type(error).__name__}({error}) came from {frame.filename}:{frame.lineno} ({line!r}), not a refusal of ours")
    assert str(error), f"{type(error).__name__} without a message"
