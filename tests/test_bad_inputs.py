"""Bad inputs give one clear error (or a warning and a rebuild), and nothing is lost (issue 16, item 5)."""
import numpy as np
import pytest

from openess_lite import events as E


def unsorted_events():
    # sorted except one event moved to the end: a binary search on it can miss the window's events
    t = np.array([100, 200, 300, 400, 500, 600, 700, 800, 900, 150])
    ev = E.empty(len(t))
    ev["t"], ev["p"] = t, 1
    return ev


def slow_slice_time(ev, t0, t1):
    return ev[(ev["t"] >= t0) & (ev["t"] < t1)]


@pytest.mark.parametrize("call", [lambda ev: E.slice_time(ev, 120, 250), lambda ev: E.slice_count(ev, 2, 250)],
                         ids=["slice_time", "slice_count"])
def test_slices_refuse_unsorted_timestamps(call):
    ev = unsorted_events()
    before = ev.copy()
    with pytest.raises(ValueError, match=r"not sorted: t\[8\]=900 > t\[9\]=150"):
        call(ev)
    assert np.array_equal(ev, before)                      # nothing changed in the caller's array
    # without the check the search answers quietly and wrongly: the reason for the check
    unchecked = E.slice_time(ev, 120, 250, check_sorted=False)
    assert len(unchecked) != len(slow_slice_time(ev, 120, 250))


def test_slices_agree_with_a_scan_on_sorted_events():
    rng = np.random.default_rng(3)
    t = np.sort(rng.integers(0, 1000, 500))
    ev = E.make_events(rng.integers(0, 9, 500), rng.integers(0, 9, 500), t, rng.choice([-1, 1], 500))
    for t0, t1 in [(0, 1000), (250, 251), (400, 300 + 400), (-5, 3), (999, 2000), (500, 500)]:
        for check in (True, False):
            assert np.array_equal(E.slice_time(ev, t0, t1, check_sorted=check), slow_slice_time(ev, t0, t1))
            before = ev[ev["t"] < t1]
            assert np.array_equal(E.slice_count(ev, 7, t1, check_sorted=check), before[-7:])
