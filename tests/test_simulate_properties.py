"""Properties of the event simulator (openess_lite.simulate) over random tiny clips (hypothesis).

Both backends give, event for event, what the model written as loops
(:func:`~openess_lite.simulate.frames_to_events_reference`) gives; every result is a valid event
array (sorted, inside the sensor, polarity ±1, inside the clip's time span); invalid clips and
parameters raise a ``ValueError`` that names them.
"""
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from event_strategies import INT64_MAX, INT64_MIN
from hypothesis import strategies as st

from openess_lite import events as E
from openess_lite import simulate as S

BACKENDS = ["numpy"] + (["numba"] if S.resolve_backend("auto") == "numba" else [])


@st.composite
def clips(draw, *, max_frames: int = 4, max_side: int = 4):
    """``(frames, timestamps_us)``: 2..max_frames gray frames, uint8 or float32/float64 in [0, 1]."""
    n = draw(st.integers(2, max_frames))
    h, w = draw(st.integers(1, max_side)), draw(st.integers(1, max_side))
    dtype = draw(st.sampled_from([np.uint8, np.float32, np.float64]))
    if dtype == np.uint8:
        values = st.integers(0, 255)
    else:
        values = st.floats(0.0, 1.0, width=32 if dtype == np.float32 else 64)
    frames = np.array(draw(st.lists(values, min_size=n * h * w, max_size=n * h * w)), dtype).reshape(n, h, w)
    steps = draw(st.lists(st.integers(1, 5000), min_size=n - 1, max_size=n - 1))
    start = draw(st.one_of(st.integers(-10 ** 9, 10 ** 9), st.integers(INT64_MIN, INT64_MAX - 5000 * n)))
    ts = start + np.concatenate([[0], np.cumsum(steps)])    # anywhere in int64
    return frames, ts


thresholds = st.floats(0.05, 0.6)


@settings(max_examples=60)
@given(clips(), thresholds, st.one_of(st.none(), thresholds), st.sampled_from([0, 0, 300, 2000]),
       st.sampled_from([0.0, 0.05]), st.integers(0, 100))
def test_both_backends_equal_the_model_written_as_loops(clip, c_pos, c_neg, refractory, sigma, seed):
    frames, ts = clip
    h, w = frames.shape[1:]
    kw = dict(contrast_threshold=c_pos, contrast_threshold_neg=c_neg, threshold_sigma=sigma,
              refractory_us=refractory, seed=seed)
    sim = S.EventSimulator(h, w, **kw)
    slow = S.frames_to_events_reference(frames, ts, sim.threshold_pos.reshape(h, w),
                                        sim.threshold_neg.reshape(h, w), refractory)
    for backend in BACKENDS:
        np.testing.assert_array_equal(S.frames_to_events(frames, ts, backend=backend, **kw), slow,
                                      err_msg=backend)


@settings(max_examples=60)
@given(clips(max_frames=5), thresholds, st.sampled_from([0.0, 200.0]), st.integers(0, 100))
def test_events_are_a_valid_sorted_window_of_the_clip(clip, c, noise_hz, seed):
    frames, ts = clip
    h, w = frames.shape[1:]
    runs = [S.frames_to_events(frames, ts, c, noise_rate_hz=noise_hz, seed=seed, backend=b) for b in BACKENDS]
    ev = runs[0]
    assert E.validate(ev, height=h, width=w) is ev                  # sorted, inside, p = ±1
    assert len(ev) == 0 or (ev["t"][0] > ts[0] and ev["t"][-1] <= ts[-1])
    for other in runs[1:]:
        np.testing.assert_array_equal(other, ev)


@settings(max_examples=40)
@given(clips(), thresholds)
def test_streaming_gives_the_clips_events(clip, c):
    frames, ts = clip
    h, w = frames.shape[1:]
    sim = S.EventSimulator(h, w, c)
    sim.reset(frames[0], ts[0])
    streamed = [sim.step(f, t) for f, t in zip(frames[1:], ts[1:])]
    np.testing.assert_array_equal(np.concatenate(streamed), S.frames_to_events(frames, ts, c))


@settings(max_examples=40)
@given(clips(), thresholds)
def test_without_refractory_each_pixels_polarity_sum_tracks_its_log_change(clip, c):
    frames, ts = clip
    h, w = frames.shape[1:]
    ev = S.frames_to_events(frames, ts, c)
    L = S.log_intensity(frames, rgb=False).astype(np.float64)
    change = L[-1] - L[0]
    net = E.event_frame(ev, h, w).astype(np.float64)
    # the reference of a pixel is its first log intensity plus its events' steps, and ends less than
    # one threshold (plus the crossing tolerance) from the last frame's log intensity
    assert np.all(np.abs(change - c * net) < c + 2 * S.LEVEL_TOL)


# ----------------------------------------------------------------------------- invalid inputs
@settings(max_examples=40)
@given(clips(), st.sampled_from(["nan", "inf", "above", "below"]), st.data())
def test_frames_outside_zero_one_are_refused(clip, kind, data):
    frames, ts = clip
    frames = frames.astype(np.float64)
    i = tuple(data.draw(st.integers(0, s - 1)) for s in frames.shape)
    frames[i] = {"nan": math.nan, "inf": math.inf, "above": 1.5, "below": -0.25}[kind]
    with pytest.raises(ValueError, match="frames"):
        S.frames_to_events(frames, ts)


@settings(max_examples=40)
@given(clips(), st.sampled_from(["repeat", "decrease", "count", "fraction", "nan", "text", "huge"]), st.data())
def test_bad_timestamps_are_refused_naming_them(clip, kind, data):
    frames, ts = clip
    ts = ts.copy()
    i = data.draw(st.integers(1, len(ts) - 1))
    if kind == "repeat":
        ts[i] = ts[i - 1]
    elif kind == "decrease":
        ts[i] = ts[i - 1] - data.draw(st.integers(1, 1000))
    elif kind == "count":
        ts = ts[:-1]
    elif kind == "huge":
        ts = ts.astype(np.float64)
        ts[i] = data.draw(st.sampled_from([1e19, 1e30, -1e30]))
    elif kind == "fraction":
        ts = ts.astype(np.float64)
        ts[i] += 0.5
    elif kind == "nan":
        ts = ts.astype(np.float64)
        ts[i] = math.nan
    else:
        ts = ts.astype(str)
    with pytest.raises(ValueError, match="timestamp"):
        S.frames_to_events(frames, ts)


@settings(max_examples=40)
@given(clips(), st.sampled_from(["contrast_threshold", "contrast_threshold_neg", "threshold_sigma",
                                 "noise_rate_hz", "refractory_us", "max_events"]),
       st.sampled_from([-1.0, 0.0, math.nan, math.inf]))
def test_bad_parameters_are_refused_naming_them(clip, name, value):
    frames, ts = clip
    if name in ("threshold_sigma", "noise_rate_hz", "refractory_us") and value == 0.0:
        value = -1.0                                                  # 0 is valid for these
    if name == "refractory_us" and not math.isfinite(value):
        value = -5
    if name == "max_events":
        value = int(value) if math.isfinite(value) else None
    with pytest.raises(ValueError, match=name):
        S.frames_to_events(frames, ts, **{name: value})


@settings(max_examples=30)
@given(clips(), st.sampled_from(BACKENDS))
def test_max_events_is_the_exact_limit(clip, backend):
    frames, ts = clip
    n = len(S.frames_to_events(frames, ts, 0.05, backend=backend))
    assume(n > 1)
    assert len(S.frames_to_events(frames, ts, 0.05, backend=backend, max_events=n)) == n
    with pytest.raises(ValueError, match=f"max_events={n - 1:,}"):
        S.frames_to_events(frames, ts, 0.05, backend=backend, max_events=n - 1)
