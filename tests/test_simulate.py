"""Tests of the ESIM-style simulator (openess_lite.simulate), by properties and against its slow
reference (``simulate.frames_to_events_reference``, itself checked on a hand-worked ramp)."""
import numpy as np
import pytest

from openess_lite import events as E
from openess_lite import simulate as S

EPS = 1e-3


def frames_from_log(L):
    """Intensity frames whose log(eps + I) is L (float64)."""
    return np.exp(np.asarray(L, dtype=np.float64)) - EPS


def random_clip(rng, t=12, h=9, w=11, lo=0.05, hi=0.95):
    frames = rng.uniform(lo, hi, size=(t, h, w))
    ts = np.cumsum(rng.integers(200, 3000, size=t)).astype(np.int64)
    return frames, ts


# ----------------------------------------------------------------------------- the model
@pytest.mark.parametrize("k", [1, 2, 3, 5])
@pytest.mark.parametrize("sign", [1, -1])
def test_log_step_of_k_thresholds_gives_k_events(k, sign):
    C = 0.2
    L0 = np.full((4, 5), np.log(EPS + 0.3))
    L1 = L0 + sign * k * C
    L1[0, 0] = L0[0, 0]  # one pixel stays put: no events there
    frames = frames_from_log(np.stack([L0, L1]))
    assert frames.min() >= 0 and frames.max() <= 1
    ev = S.frames_to_events(frames, [1000, 3000], contrast_threshold=C)
    counts = E.event_frame(ev, 4, 5, signed=False)
    expected = np.full((4, 5), k)
    expected[0, 0] = 0
    np.testing.assert_array_equal(counts, expected)
    assert (ev["p"] == sign).all()
    assert ((ev["t"] > 1000) & (ev["t"] <= 3000)).all()
    # linear interpolation: the j-th of k crossings at t0 + j/k of the interval
    one = ev[(ev["x"] == 1) & (ev["y"] == 0)]
    np.testing.assert_array_equal(one["t"], 1000 + np.rint(2000 * np.arange(1, k + 1) / k))


def test_step_just_below_threshold_gives_nothing_and_memory_accumulates():
    C = 0.25
    L = np.log(EPS + 0.2) + np.array([0.0, 0.6 * C, 0.9 * C, 1.1 * C])[:, None, None] * np.ones((1, 2, 3))
    ev = S.frames_to_events(frames_from_log(L), [0, 10, 20, 30], contrast_threshold=C)
    # each step alone is below C, but the reference remembers the first frame
    assert len(ev) == 6 and (ev["p"] == 1).all() and ((ev["t"] > 20) & (ev["t"] <= 30)).all()


def test_static_input_gives_no_events():
    rng = np.random.default_rng(1)
    frame = rng.uniform(0, 1, size=(7, 8))
    ev = S.frames_to_events(np.stack([frame] * 5), np.arange(5) * 1000, threshold_sigma=0.05)
    assert len(ev) == 0 and ev.dtype == E.EVENT_DTYPE


def test_polarity_sum_tracks_log_change_within_threshold():
    rng = np.random.default_rng(2)
    frames, ts = random_clip(rng, t=30, h=12, w=10)
    C = 0.15
    ev = S.frames_to_events(frames, ts, contrast_threshold=C)
    E.validate(ev, height=12, width=10)
    assert (np.diff(ev["t"]) >= 0).all()
    assert ev["t"].min() > ts[0] and ev["t"].max() <= ts[-1]
    net = E.event_frame(ev, 12, 10, signed=True)
    dL = np.log(EPS + frames[-1]) - np.log(EPS + frames[0])
    assert np.abs(net * C - dL).max() < C + 1e-9
    assert len(ev) > 100  # the test is not vacuous


def test_asymmetric_thresholds_track_with_their_own_steps():
    rng = np.random.default_rng(3)
    frames, ts = random_clip(rng, t=25)
    cp, cn = 0.1, 0.3
    ev = S.frames_to_events(frames, ts, contrast_threshold=cp, contrast_threshold_neg=cn)
    on = E.event_frame(ev[ev["p"] > 0], 9, 11, signed=False)
    off = E.event_frame(ev[ev["p"] < 0], 9, 11, signed=False)
    dL = np.log(EPS + frames[-1]) - np.log(EPS + frames[0])
    err = on * cp - off * cn - dL
    assert (err > -cp - 1e-9).all() and (err < cn + 1e-9).all()


def test_threshold_spread_is_per_pixel_clamped_and_fixed():
    sim = S.EventSimulator(50, 60, 0.2, threshold_sigma=0.1, seed=4)
    assert sim.threshold_pos.min() >= S.MIN_THRESHOLD
    assert sim.threshold_pos.std() > 0.05
    assert not np.array_equal(sim.threshold_pos, sim.threshold_neg)
    before = sim.threshold_pos.copy()
    rng = np.random.default_rng(0)
    sim.reset(rng.uniform(0, 1, (50, 60)), 0)
    sim.step(rng.uniform(0, 1, (50, 60)), 100)
    np.testing.assert_array_equal(sim.threshold_pos, before)


def test_same_seed_same_events_different_seed_different():
    rng = np.random.default_rng(5)
    frames, ts = random_clip(rng)
    kw = dict(threshold_sigma=0.05, noise_rate_hz=50.0, refractory_us=300)
    a = S.frames_to_events(frames, ts, seed=7, **kw)
    b = S.frames_to_events(frames, ts, seed=7, **kw)
    c = S.frames_to_events(frames, ts, seed=8, **kw)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rgb_input_equals_its_luma_as_gray():
    rng = np.random.default_rng(6)
    rgb = rng.integers(0, 256, size=(6, 8, 9, 3), dtype=np.uint8)
    ts = np.arange(6) * 500
    # uint8 is read in float32 (the documented precision); float64 RGB stays float64
    for f in (rgb.astype(np.float32) / np.float32(255), rgb / 255.0):
        w = f.dtype.type
        luma = w(0.299) * f[..., 0] + w(0.587) * f[..., 1] + w(0.114) * f[..., 2]
        ev_rgb = S.frames_to_events(f, ts)
        assert len(ev_rgb) > 100
        np.testing.assert_array_equal(ev_rgb, S.frames_to_events(luma, ts))
    np.testing.assert_array_equal(S.frames_to_events(rgb, ts), S.frames_to_events(rgb.astype(np.float32) / np.float32(255), ts))


def test_streaming_equals_whole_clip():
    rng = np.random.default_rng(7)
    frames, ts = random_clip(rng)
    kw = dict(threshold_sigma=0.03, refractory_us=100, noise_rate_hz=20.0, seed=3)
    whole = S.frames_to_events(frames, ts, **kw)
    sim = S.EventSimulator(9, 11, **kw)
    sim.reset(frames[0], ts[0])
    parts = [sim.step(f, t) for f, t in zip(frames[1:], ts[1:])]
    np.testing.assert_array_equal(whole, np.concatenate(parts))


def test_refractory_drops_close_events_but_reference_moves():
    C = 0.2
    L0 = np.full((1, 1), np.log(EPS + 0.1))
    L = np.stack([L0, L0 + 4 * C, L0 + 4 * C + 1.5 * C])
    frames, ts = frames_from_log(L), [0, 1000, 2000]
    free = S.frames_to_events(frames, ts, C)
    np.testing.assert_array_equal(free["t"], [250, 500, 750, 1000, 1667])
    ev = S.frames_to_events(frames, ts, C, refractory_us=400)
    np.testing.assert_array_equal(ev["t"], [250, 750, 1667])  # 500 and 1000 come too soon
    # the dropped crossings still moved the reference: one crossing in the second interval
    sim = S.EventSimulator(1, 1, C, refractory_us=400)
    sim.reset(frames[0], 0)
    sim.step(frames[1], 1000)
    assert sim.reference[0] == pytest.approx(L0[0, 0] + 4 * C)


def test_noise_events_rate_and_range():
    frame = np.full((20, 25), 0.5)
    ts = np.arange(11) * 10_000          # 0.1 s
    ev = S.frames_to_events(np.stack([frame] * 11), ts, noise_rate_hz=100.0, seed=1)
    expected = 100.0 * 20 * 25 * 0.1     # 5000
    assert abs(len(ev) - expected) < 5 * np.sqrt(expected)
    E.validate(ev, height=20, width=25)
    assert ev["t"].min() > 0 and ev["t"].max() <= ts[-1]
    assert 0.4 < (ev["p"] > 0).mean() < 0.6


# ----------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize("frames, ts, match", [
    (np.zeros((4, 5)), [0, 1, 2, 3], "frames must be"),                        # wrong ndim
    (np.zeros((2, 4, 5, 2)), [0, 1], "frames must be"),                         # not RGB
    (np.zeros((3, 4, 5)), [0, 2, 1], "strictly increasing"),
    (np.zeros((3, 4, 5)), [0, 1, 1], "strictly increasing"),
    (np.zeros((3, 4, 5)), [0, 1], "3 frames but 2 timestamps"),
    (np.zeros((3, 4, 5)), [[0, 1, 2]], "1-D"),
    (np.zeros((0, 4, 5)), [], "empty"),
    (np.full((2, 4, 5), np.nan), [0, 1], "NaN"),
    (np.full((2, 4, 5), 1.5), [0, 1], r"\[0, 1\]"),
    (np.full((2, 4, 5), -0.1), [0, 1], r"\[0, 1\]"),
    (np.zeros((2, 4, 5)), [0.0, 0.5], "whole microseconds"),
    (np.zeros((2, 4, 5), dtype=np.int32), [0, 1], "uint8"),
])
def test_bad_inputs_raise(frames, ts, match):
    with pytest.raises(ValueError, match=match):
        S.frames_to_events(frames, ts)


@pytest.mark.parametrize("kw, match", [
    (dict(contrast_threshold=0.0), "contrast_threshold must be a positive"),
    (dict(contrast_threshold=-0.1), "contrast_threshold must be a positive"),
    (dict(contrast_threshold_neg=0.0), "contrast_threshold_neg must be a positive"),
    (dict(contrast_threshold=float("nan")), "contrast_threshold must be a positive"),
    (dict(threshold_sigma=-1.0), "threshold_sigma"),
    (dict(refractory_us=-5), "refractory_us"),
    (dict(noise_rate_hz=-1.0), "noise_rate_hz"),
    (dict(eps=0.0), "eps"),
    (dict(height=7), "height=7"),
    (dict(width=3), "width=3"),
])
def test_bad_parameters_raise(kw, match):
    with pytest.raises(ValueError, match=match):
        S.frames_to_events(np.zeros((2, 4, 5)), [0, 1], **kw)


def test_streaming_misuse_raises():
    sim = S.EventSimulator(4, 5)
    with pytest.raises(ValueError, match="reset"):
        sim.step(np.zeros((4, 5)), 10)
    sim.reset(np.zeros((4, 5)), 10)
    with pytest.raises(ValueError, match="increase"):
        sim.step(np.zeros((4, 5)), 10)
    with pytest.raises(ValueError, match="sensor is 4x5"):
        sim.step(np.zeros((5, 4)), 20)
    with pytest.raises(ValueError, match="sensor size"):
        S.EventSimulator(0, 5)


# ----------------------------------------------------------------------------- the slow reference
BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    S.resolve_backend("auto") != "numba", reason="numba not installed"))]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("refractory_us, sigma, c_neg, dtype", [
    (0, 0.0, None, np.float64), (0, 0.04, 0.3, np.float64), (350, 0.05, None, np.float64),
    (200, 0.03, 0.25, np.float32)])
def test_vectorised_equals_slow_reference(refractory_us, sigma, c_neg, dtype, backend):
    rng = np.random.default_rng(11)
    frames, ts = random_clip(rng, t=10, h=6, w=7, lo=0.0, hi=1.0)
    frames[3] = frames[2]  # a static step in the middle
    frames = frames.astype(dtype)
    kw = dict(contrast_threshold=0.12, contrast_threshold_neg=c_neg, threshold_sigma=sigma,
              refractory_us=refractory_us, seed=5)
    ev = S.frames_to_events(frames, ts, backend=backend, **kw)
    sim = S.EventSimulator(6, 7, **kw)
    slow = S.frames_to_events_reference(frames, ts, sim.threshold_pos.reshape(6, 7),
                                        sim.threshold_neg.reshape(6, 7), refractory_us, EPS)
    assert len(slow) > 200
    np.testing.assert_array_equal(ev, slow)


def test_reference_on_a_hand_worked_ramp():
    # one pixel, log intensity -2.0 -> -1.5 -> -1.9 over 100 us steps, C = 0.2: ON crossings at
    # levels -1.8, -1.6 (t = 40, 80); the reference -1.6 then falls past -1.8, 3/4 along (t = 175)
    L = np.array([-2.0, -1.5, -1.9]).reshape(3, 1, 1)
    c = np.full((1, 1), 0.2)
    ev = S.frames_to_events_reference(frames_from_log(L), [0, 100, 200], c, c, eps=EPS)
    assert ev["t"].tolist() == [40, 80, 175] and ev["p"].tolist() == [1, 1, -1]


@pytest.mark.skipif(S.resolve_backend("auto") != "numba", reason="numba not installed")
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_numba_backend_equals_numpy_backend(dtype):
    """A larger, smoothly moving clip (many multi-event pixels) through both backends."""
    rng = np.random.default_rng(12)
    h, w, n = 40, 50, 25
    yy, xx = np.mgrid[0:h, 0:w]
    frames = np.stack([0.5 + 0.45 * np.sin((xx + 1.7 * i) / 3.0) * np.cos((yy - 0.8 * i) / 4.0)
                       for i in range(n)]).astype(dtype)
    ts = np.cumsum(rng.integers(500, 4000, size=n))
    for kw in (dict(), dict(threshold_sigma=0.05, contrast_threshold_neg=0.15, refractory_us=600,
                            noise_rate_hz=30.0, seed=9)):
        a = S.frames_to_events(frames, ts, backend="numpy", **kw)
        b = S.frames_to_events(frames, ts, backend="numba", **kw)
        assert len(a) > 5000
        np.testing.assert_array_equal(a, b)


def test_backend_choice():
    assert S.resolve_backend("numpy") == "numpy"
    assert S.resolve_backend("auto") in ("numpy", "numba")
    with pytest.raises(ValueError, match="backend must be"):
        S.EventSimulator(4, 5, backend="cuda")
