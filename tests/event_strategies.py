"""Hypothesis strategies shared by the property tests: small sensors and valid event windows.

Every strategy draws *valid* inputs (the documented contract of :mod:`openess_lite.events`);
the property tests break one field at a time to make invalid ones.
"""
import numpy as np
from hypothesis import strategies as st

from openess_lite import events as E

INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1


@st.composite
def sensors(draw, max_side: int = 6):
    """``(height, width)`` of a small sensor."""
    return draw(st.integers(1, max_side)), draw(st.integers(1, max_side))


@st.composite
def timestamps(draw, n: int, *, max_step: int = 1000, t0_range=(-10 ** 12, 10 ** 12)):
    """``n`` sorted int64 timestamps (µs): a start and non-negative steps (ties included)."""
    t0 = draw(st.integers(*t0_range))
    steps = draw(st.lists(st.integers(0, max_step), min_size=n, max_size=n))
    return t0 + np.cumsum(np.array(steps, np.int64)) - (steps[0] if n else 0)


@st.composite
def event_windows(draw, *, min_n: int = 0, max_n: int = 40, max_side: int = 6, max_step: int = 1000,
                  t0_range=(-10 ** 12, 10 ** 12)):
    """``(ev, height, width)``: a valid event window on a small sensor, sorted by ``t``."""
    height, width = draw(sensors(max_side))
    n = draw(st.integers(min_n, max_n))
    x = draw(st.lists(st.integers(0, width - 1), min_size=n, max_size=n))
    y = draw(st.lists(st.integers(0, height - 1), min_size=n, max_size=n))
    p = draw(st.lists(st.sampled_from([-1, 1]), min_size=n, max_size=n))
    t = draw(timestamps(n, max_step=max_step, t0_range=t0_range))
    ev = E.empty(n)
    ev["x"], ev["y"], ev["t"], ev["p"] = x, y, t, p
    return ev, height, width
