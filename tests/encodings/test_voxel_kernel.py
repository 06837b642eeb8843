"""The chunked voxel kernel: windows longer than one chunk, events on bin centres, and
invalid events found in a later chunk, each backend against a slow loop over the paper's equation."""
from fractions import Fraction

import numpy as np
import pytest

from openess_lite import events as E
from openess_lite.encodings import voxel as V
from openess_lite.encodings import voxel_grid

BACKENDS = ["numpy"] + (["numba"] if V.numba_available() else [])
CHUNK = 4096  # the kernel's chunk length (``_voxel_numba.CHUNK``); windows below cross it


def exact_voxel(ev, num_bins, height, width):
    """The paper's equation in exact rational arithmetic: t* = (B-1)(t-t0)/ΔT as a Fraction,
    V(x, y, b) = Σ p·max(0, 1 - |b - t*|). Exact, so a cell no event reaches is exactly 0."""
    out = np.zeros((num_bins, height, width), np.float64)
    t0, span = int(ev["t"][0]), int(ev["t"][-1]) - int(ev["t"][0])
    for x, y, t, p in zip(ev["x"], ev["y"], ev["t"], ev["p"]):
        tstar = Fraction((num_bins - 1) * (int(t) - t0), span) if span > 0 else Fraction(0)
        lower = int(tstar)                       # floor, t* >= 0
        frac = tstar - lower
        out[lower, y, x] += int(p) * float(1 - frac)
        if frac:
            out[lower + 1, y, x] += int(p) * float(frac)
    return out


def test_the_library_reference_matches_the_exact_equation():
    ev = random_events(600, 6, 7, 997, seed=5)           # a span with no common factor with B - 1
    for num_bins in (1, 3, 5):
        np.testing.assert_allclose(V.voxel_grid_reference(ev, num_bins, 6, 7), exact_voxel(ev, num_bins, 6, 7),
                                   atol=1e-12)


def random_events(n, height, width, span_us, seed):
    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, width, n), rng.integers(0, height, n),
                         np.sort(rng.integers(0, span_us, n)), rng.choice([-1, 1], n))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n", [CHUNK - 1, CHUNK, CHUNK + 1, 2 * CHUNK + 777])
def test_windows_across_chunk_boundaries_match_the_equation(backend, n):
    ev = random_events(n, 9, 13, 123_457, seed=n)
    got = voxel_grid(ev, 5, 9, 13, backend=backend).numpy()
    np.testing.assert_allclose(got, exact_voxel(ev, 5, 9, 13), atol=2e-5)


@pytest.mark.parametrize("backend", BACKENDS)
# Spans where the rounded (B-1)/ΔT puts a bin centre one rounding step above it (5, 364: k = 3;
# 9, 728: k = 3, 6, 7) or below it (5, 196 and 3, 98: every k, the last event included).
@pytest.mark.parametrize("num_bins, span", [(5, 364), (9, 728), (5, 196), (3, 98), (5, 4_000_000)])
def test_events_on_bin_centres_leave_no_crumbs(backend, num_bins, span):
    # Timestamps on every bin centre (t* integer) and between them: a cell that no event reaches
    # must be exactly 0 (the rounded (B-1)/ΔT must not leak ~1e-16 into the next bin), and every
    # value must match exact arithmetic.
    step = span // (num_bins - 1)
    rng = np.random.default_rng(span)
    centres = np.arange(num_bins) * step
    t = np.sort(np.concatenate([centres, centres, rng.integers(0, span + 1, 40)]))
    t[0], t[-1] = 0, span
    n = len(t)
    ev = E.make_events(rng.integers(0, 6, n), rng.integers(0, 3, n), t, rng.choice([-1, 1], n))
    got = voxel_grid(ev, num_bins, 3, 6, backend=backend).numpy()
    want = exact_voxel(ev, num_bins, 3, 6)
    reached = np.zeros(want.shape, bool)                   # cells some event gives a weight > 0
    tstar = [Fraction((num_bins - 1) * int(ti), span) for ti in t]
    for (x, y), ts in zip(zip(ev["x"], ev["y"]), tstar):
        reached[int(ts), y, x] = True
        if ts != int(ts):
            reached[int(ts) + 1, y, x] = True
    assert (got[~reached] == 0).all(), "a cell no event reaches is not exactly 0"
    np.testing.assert_allclose(got, want, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("at", [5, CHUNK - 1, CHUNK, CHUNK + 3, 2 * CHUNK + 100])
@pytest.mark.parametrize("defect, match", [("unsorted", "not sorted"), ("polarity", "polarity"),
                                           ("x", "outside a sensor of width"),
                                           ("y", "outside a sensor of height")])
def test_an_invalid_event_in_any_chunk_raises(backend, at, defect, match):
    ev = random_events(2 * CHUNK + 500, 9, 13, 1_000_000, seed=at).copy()
    if defect == "unsorted":
        ev["t"][at] = ev["t"][at - 1] - 1
    elif defect == "polarity":
        ev["p"][at] = 0
    elif defect == "x":
        ev["x"][at] = 13
    else:
        ev["y"][at] = 9
    with pytest.raises(ValueError, match=match):
        voxel_grid(ev, 5, 9, 13, backend=backend)


@pytest.mark.skipif(not V.numba_available(), reason="numba not installed")
def test_backends_agree_on_a_long_window_with_a_large_time_offset():
    # Absolute DSEC-like timestamps (~1e15 µs): only t - t0 may enter the arithmetic.
    ev = random_events(3 * CHUNK + 11, 20, 30, 50_000, seed=11).copy()
    ev["t"] += 1_600_000_000_000_000
    a = voxel_grid(ev, 5, 20, 30, backend="numba").numpy()
    b = voxel_grid(ev, 5, 20, 30, backend="numpy").numpy()
    np.testing.assert_allclose(a, b, atol=1e-5)
    np.testing.assert_array_equal(a != 0, b != 0)
