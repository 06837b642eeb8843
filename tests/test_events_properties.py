"""Properties of the event array (openess_lite.events) over random inputs (hypothesis).

Valid inputs keep the documented invariants (validation passes, fields survive a round trip,
slices are the windows a scan finds); invalid inputs, one broken field at a time, raise a
``ValueError`` whose message names that field.
"""
import numpy as np
import pytest
from event_strategies import INT64_MAX, INT64_MIN, event_windows
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from openess_lite import events as E

FIELD_WORD = {"x": r"\bx\b", "y": r"\by\b", "t": r"\bt\b", "p": r"\bp\b"}


def columns(ev):
    return {f: ev[f].copy() for f in ("x", "y", "t", "p")}


# ----------------------------------------------------------------------------- valid inputs
@settings(max_examples=60)
@given(event_windows())
def test_make_events_round_trips_valid_columns(window):
    ev, h, w = window
    built = E.make_events(ev["x"], ev["y"], ev["t"], ev["p"], height=h, width=w)
    assert built.dtype == E.EVENT_DTYPE and np.array_equal(built, ev)
    assert E.validate(built, height=h, width=w) is built
    # the same numbers as Python lists, as whole floats (t within float64's exact range), as 0/1 polarity
    assert np.array_equal(E.make_events(*(ev[f].tolist() for f in "xytp")), ev)
    floats = E.make_events(ev["x"].astype(float), ev["y"].astype(float), ev["t"].astype(float),
                           ev["p"].astype(float))
    assert np.array_equal(floats["t"], ev["t"].astype(float).round().astype(np.int64))
    assert np.array_equal(E.make_events(ev["x"], ev["y"], ev["t"], ev["p"] > 0), ev)


@settings(max_examples=60)
@given(event_windows(), st.randoms(use_true_random=False))
def test_sort_true_is_a_stable_sort_by_t(window, rnd):
    ev, h, w = window
    order = list(range(len(ev)))
    rnd.shuffle(order)
    shuffled = ev[order]
    built = E.make_events(shuffled["x"], shuffled["y"], shuffled["t"], shuffled["p"], sort=True)
    assert np.array_equal(built, shuffled[np.argsort(shuffled["t"], kind="stable")])
    assert np.all(np.diff(built["t"]) >= 0)


@settings(max_examples=40)
@given(event_windows(), st.sampled_from(["tonic", "dsec", "reordered"]))
def test_from_structured_keeps_the_events(window, style):
    ev, h, w = window
    pdtype = {"tonic": np.bool_, "dsec": np.uint8, "reordered": np.int8}[style]
    fields = [("x", np.int16), ("y", np.int16), ("t", np.int64), ("p", pdtype)]
    if style == "reordered":
        fields = fields[::-1] + [("extra", np.float32)]
    arr = np.zeros(len(ev), fields)
    arr["x"], arr["y"], arr["t"] = ev["x"], ev["y"], ev["t"]
    arr["p"] = ev["p"] if style == "reordered" else ev["p"] > 0
    assert np.array_equal(E.from_structured(arr, height=h, width=w), ev)


@settings(max_examples=60)
@given(event_windows(max_step=50), st.data())
def test_slice_time_is_the_half_open_window_a_scan_finds(window, data):
    ev, _, _ = window
    lo = int(ev["t"][0]) - 5 if len(ev) else 0
    hi = int(ev["t"][-1]) + 5 if len(ev) else 10
    t0 = data.draw(st.integers(lo, hi))
    t1 = data.draw(st.integers(t0, hi + 1))
    got = E.slice_time(ev, t0, t1)
    assert np.array_equal(got, ev[(ev["t"] >= t0) & (ev["t"] < t1)])
    assert np.shares_memory(got, ev) or len(got) == 0        # a view, no copy
    assert np.array_equal(E.slice_time(ev, t0, t1, check_sorted=False), got)
    if t1 > t0:
        with pytest.raises(ValueError, match="t0_us"):
            E.slice_time(ev, t1, t0)


@settings(max_examples=60)
@given(event_windows(max_step=50), st.data())
def test_slice_count_is_the_last_n_events_before_the_end(window, data):
    ev, _, _ = window
    t_end = data.draw(st.integers(int(ev["t"][0]) - 5, int(ev["t"][-1]) + 5) if len(ev) else st.integers(-5, 5))
    n = data.draw(st.integers(0, len(ev) + 3))
    got = E.slice_count(ev, n, t_end)
    before = ev[ev["t"] < t_end]
    assert np.array_equal(got, before[len(before) - min(n, len(before)):])
    assert len(got) <= n and (len(got) == 0 or got["t"][-1] < t_end)
    with pytest.raises(ValueError, match=r"\bn\b"):
        E.slice_count(ev, -1 - n, t_end)


@settings(max_examples=40)
@given(event_windows())
def test_event_frame_sums_polarity_and_counts_events(window):
    ev, h, w = window
    signed, counts = E.event_frame(ev, h, w), E.event_frame(ev, h, w, signed=False)
    assert signed.shape == counts.shape == (h, w)
    assert signed.sum() == ev["p"].astype(int).sum() and counts.sum() == len(ev)
    assert np.all(np.abs(signed) <= counts)


@settings(max_examples=60)
@given(st.integers(INT64_MIN, INT64_MAX), st.integers(INT64_MIN, INT64_MAX))
def test_time_span_is_exact_or_refused(a, b):
    first, last = min(a, b), max(a, b)
    if last - first <= INT64_MAX:
        assert E.time_span_us(np.int64(first), np.int64(last)) == last - first
    else:
        with pytest.raises(ValueError, match="span"):
            E.time_span_us(np.int64(first), np.int64(last))


# ----------------------------------------------------------------------------- invalid inputs
@settings(max_examples=60)
@given(event_windows(min_n=2), st.data())
def test_unsorted_timestamps_are_refused_naming_t(window, data):
    ev, h, w = window
    assume(ev["t"][0] < ev["t"][-1])
    i = data.draw(st.integers(0, len(ev) - 2))
    assume(ev["t"][i] < ev["t"][i + 1])
    cols = columns(ev)
    cols["t"][[i, i + 1]] = cols["t"][[i + 1, i]]           # one decreasing pair
    with pytest.raises(ValueError, match=r"timestamps t are not sorted"):
        E.make_events(*cols.values())
    bad = ev.copy()
    bad["t"] = cols["t"]
    for call in (E.validate, lambda e: E.slice_time(e, 0, 1), lambda e: E.slice_count(e, 1, 0)):
        with pytest.raises(ValueError, match=r"timestamps t are not sorted"):
            call(bad)


@settings(max_examples=60)
@given(event_windows(min_n=1), st.sampled_from(["x", "y"]), st.data())
def test_coordinates_outside_the_sensor_are_refused_naming_them(window, field, data):
    ev, h, w = window
    size = w if field == "x" else h
    cols = columns(ev)
    i = data.draw(st.integers(0, len(ev) - 1))
    cols[field][i] = data.draw(st.integers(size, np.iinfo(np.uint16).max))
    with pytest.raises(ValueError, match=FIELD_WORD[field]):
        E.make_events(*cols.values(), height=h, width=w)
    bad = ev.copy()
    bad[field] = cols[field]
    with pytest.raises(ValueError, match=FIELD_WORD[field]):
        E.validate(bad, height=h, width=w)


@settings(max_examples=80)
@given(event_windows(min_n=1), st.sampled_from(["x", "y", "t", "p"]),
       st.sampled_from(["nan", "negative", "fraction", "text", "huge", "zero_p", "objects"]), st.data())
def test_a_broken_field_is_refused_naming_it(window, field, kind, data):
    ev, h, w = window
    cols = {f: ev[f].astype(np.float64) if kind in ("nan", "fraction") else ev[f].astype(object if kind == "objects" else np.int64)
            for f in "xytp"}
    i = data.draw(st.integers(0, len(ev) - 1))
    if kind == "nan":
        cols[field][i] = np.nan
    elif kind == "negative":
        assume(field in "xy")                                # negative t and p = -1 are valid
        cols[field][i] = -data.draw(st.integers(1, 10 ** 6))
    elif kind == "fraction":
        assume(field in "xy")                                # fractional t is rounded, by contract
        cols[field][i] += 0.5
    elif kind == "text":
        cols[field] = cols[field].astype(str)
    elif kind == "huge":
        assume(field != "p")
        cols[field] = cols[field].astype(np.float64)
        cols[field][i] = data.draw(st.sampled_from([1e30, -1e30, 2.0 ** 63, 7e4 if field != "t" else 1e19]))
    elif kind == "zero_p":                                   # p = 0 beside p = -1 (all 0/1 is DSEC's valid encoding)
        assume(field == "p" and (np.delete(ev["p"], i) == -1).any())
        cols["p"][i] = 0
    elif kind == "objects":
        cols[field][i] = None
    with pytest.raises(ValueError, match=FIELD_WORD[field]):
        E.make_events(*cols.values())


@settings(max_examples=30)
@given(event_windows(min_n=1), st.sampled_from(["x", "y", "t", "p"]))
def test_a_missing_field_is_named(window, field):
    ev, _, _ = window
    kept = [f for f in ev.dtype.names if f != field]
    arr = np.zeros(len(ev), [(f, ev.dtype[f]) for f in kept])
    for f in kept:
        arr[f] = ev[f]
    for call in (E.from_structured, E.validate):
        with pytest.raises(ValueError, match=rf"missing field\(s\) \['{field}'\]"):
            call(arr)


@settings(max_examples=30)
@given(event_windows(min_n=1), st.sampled_from(["x", "y", "t", "p"]), st.sampled_from([np.float64, np.int32]))
def test_validate_refuses_another_dtype_and_says_how_to_convert(window, field, dtype):
    ev, _, _ = window
    fields = [(f, dtype if f == field else ev.dtype[f]) for f in ev.dtype.names]
    arr = np.zeros(len(ev), fields)
    for f in ev.dtype.names:
        arr[f] = ev[f]
    with pytest.raises(ValueError, match="from_structured"):
        E.validate(arr)
    assert np.array_equal(E.from_structured(arr), ev)        # ... which converts it


@settings(max_examples=30)
@given(st.integers(0, 5), st.integers(1, 5))
def test_columns_of_different_lengths_are_refused(n, extra):
    with pytest.raises(ValueError, match="one length"):
        E.make_events(np.zeros(n), np.zeros(n + extra), np.arange(n), np.ones(n))
