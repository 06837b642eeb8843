"""Properties of the three encodings (openess_lite.encodings) over random inputs (hypothesis).

* voxel grid: the numba kernel, the numpy fallback and the paper's equation written as a loop give
  one grid; its mass per pixel is the pixel's polarity sum; shape and dtype as documented;
* reconstruction inputs: ``recon_input``'s chunks hold every event (mass p/2), leaky integration
  equals the filter stepped event by event;
* spikes: Poisson codes take values in {-1, 0, +1} with the sign of their input;

and invalid arguments raise a ``ValueError`` that names the argument.
"""
import math

import numpy as np
import pytest
import torch
from event_strategies import event_windows
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from openess_lite import events as E
from openess_lite.encodings import (ess_voxel_chunks, leaky_integration, numba_available, poisson_encode,
                                    recon_input, time_coordinates, voxel_grid, voxel_grid_reference)
from openess_lite.encodings.recon import leaky_integration_reference

BACKENDS = ["numpy"] + (["numba"] if numba_available() else [])
num_bins = st.integers(1, 6)
# windows whose timestamps sit anywhere in int64, their span far below its limit
wide_windows = event_windows(min_n=1, max_n=30, t0_range=(-2 ** 62, 2 ** 62))
# windows of a few µs: many ties and events exactly on bin centres
dense_windows = event_windows(min_n=1, max_n=30, max_step=2)


def pixel_polarity_sums(ev, h, w):
    return np.bincount(ev["y"].astype(int) * w + ev["x"].astype(int), weights=ev["p"].astype(float),
                       minlength=h * w).reshape(h, w)


# ----------------------------------------------------------------------------- voxel grid
@settings(max_examples=80)
@given(st.one_of(event_windows(min_n=1, max_n=30), wide_windows, dense_windows), num_bins)
def test_voxel_backends_equal_the_paper_equation(window, bins):
    ev, h, w = window
    ref = voxel_grid_reference(ev, bins, h, w)
    for backend in BACKENDS:
        grid = voxel_grid(ev, bins, h, w, backend=backend)
        assert grid.dtype == torch.float32 and tuple(grid.shape) == (bins, h, w)
        np.testing.assert_allclose(grid.numpy(), ref, atol=1e-5, err_msg=backend)
    if len(BACKENDS) == 2:
        np.testing.assert_allclose(voxel_grid(ev, bins, h, w, backend="numba").numpy(),
                                   voxel_grid(ev, bins, h, w, backend="numpy").numpy(), atol=1e-6)


@settings(max_examples=80)
@given(st.one_of(event_windows(min_n=1, max_n=40), wide_windows, dense_windows), num_bins)
def test_voxel_mass_per_pixel_is_its_polarity_sum(window, bins):
    ev, h, w = window
    grid = voxel_grid(ev, bins, h, w).numpy().astype(np.float64)
    sums = pixel_polarity_sums(ev, h, w)
    np.testing.assert_allclose(grid.sum(axis=0), sums, atol=1e-5)
    assert grid.sum() == pytest.approx(ev["p"].astype(int).sum(), abs=1e-4)
    assert np.abs(grid).sum() <= len(ev) + 1e-4                  # each event gives |p| = 1 in all
    events_at = np.bincount(ev["y"].astype(int) * w + ev["x"].astype(int), minlength=h * w).reshape(h, w)
    assert np.all(grid[:, events_at == 0] == 0)                 # a pixel without events stays empty


@settings(max_examples=40)
@given(event_windows(min_n=1, max_n=40), num_bins)
def test_normalized_grid_keeps_zeros_and_centres_the_rest(window, bins):
    ev, h, w = window
    for backend in BACKENDS:
        # the same backend's raw grid: where events cancel exactly (a bin's +1 and -1 shares), float32
        # rounding leaves 0 on one backend and a few 1e-8 on the other, and normalisation centres what
        # is not exactly 0 (both backends agree to 1e-6 before normalising; test_voxel_kernel)
        raw = voxel_grid(ev, bins, h, w, backend=backend)
        norm = voxel_grid(ev, bins, h, w, normalize=True, backend=backend)
        assert torch.all(norm[raw == 0] == 0)                    # "nothing happened" stays 0
        nonzero = raw != 0
        if nonzero.sum() > 1 and raw[nonzero].std() > 1e-3:
            assert abs(float(norm[nonzero].mean())) < 1e-4


@settings(max_examples=60)
@given(st.one_of(event_windows(min_n=1, max_n=30), wide_windows), num_bins)
def test_time_coordinates_run_from_zero_to_the_last_bin(window, bins):
    ev, _, _ = window
    tstar = time_coordinates(ev["t"], bins)
    assert tstar.shape == (len(ev),) and tstar[0] == 0
    assert np.all(np.diff(tstar) >= 0) and np.all((tstar >= 0) & (tstar <= bins - 1 + 1e-9))
    if ev["t"][-1] > ev["t"][0]:
        assert tstar[-1] == pytest.approx(bins - 1)
    else:
        assert np.all(tstar == 0)


@settings(max_examples=40)
@given(event_windows(min_n=1, max_n=30), st.integers(1, 4), st.integers(1, 8), num_bins)
def test_ess_chunks_hold_the_last_events_newest_last(window, chunks, per_chunk, bins):
    ev, h, w = window
    out = ess_voxel_chunks(ev, chunks, per_chunk, bins, h, w, stack="chunks")
    assert tuple(out.shape) == (chunks, bins, h, w)
    used = ev[-chunks * per_chunk:]
    assert float(out.sum()) == pytest.approx(used["p"].astype(int).sum(), abs=1e-4)
    newest = ev[-per_chunk:]
    np.testing.assert_allclose(out[-1].numpy(), voxel_grid(newest, bins, h, w).numpy())
    flat = ess_voxel_chunks(ev, chunks, per_chunk, bins, h, w)
    assert torch.equal(flat, out.reshape(chunks * bins, h, w))


@settings(max_examples=60)
@given(event_windows(min_n=1, max_n=10), st.data())
def test_voxel_arguments_out_of_range_are_named(window, data):
    ev, h, w = window
    name = data.draw(st.sampled_from(["num_bins", "height", "width"]))
    value = data.draw(st.one_of(st.integers(-5, 0), st.just(2.5), st.just(True), st.none()))
    args = {"num_bins": 3, "height": h, "width": w, name: value}
    with pytest.raises(ValueError, match=rf"^{name} must"):
        voxel_grid(ev, args["num_bins"], args["height"], args["width"])
    with pytest.raises(ValueError, match=rf"^{name} must"):
        ess_voxel_chunks(ev, 2, 3, args["num_bins"], args["height"], args["width"])


@settings(max_examples=60)
@given(event_windows(min_n=2, max_n=20), st.sampled_from(["x", "y", "t", "p"]), st.sampled_from(BACKENDS),
       st.data())
def test_voxel_grid_refuses_a_broken_event_naming_the_field(window, field, backend, data):
    ev, h, w = window
    bad = ev.copy()
    i = data.draw(st.integers(0, len(ev) - 1))
    if field == "x":
        bad["x"][i] = w + data.draw(st.integers(0, 100))
    elif field == "y":
        bad["y"][i] = h + data.draw(st.integers(0, 100))
    elif field == "t":
        assume(i + 1 < len(ev))
        bad["t"][i] = ev["t"][i + 1] + data.draw(st.integers(1, 100))   # above its successor
    else:
        bad["p"][i] = data.draw(st.sampled_from([0, 2, -2, 127]))
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        voxel_grid(bad, 3, h, w, backend=backend)


def test_voxel_grid_refuses_an_empty_window():
    with pytest.raises(ValueError, match="empty"):
        voxel_grid(E.empty(), 3, 2, 2)


# ----------------------------------------------------------------------------- reconstruction inputs
@settings(max_examples=40)
@given(event_windows(max_n=30), st.integers(1, 4), num_bins)
def test_recon_input_holds_every_event_at_half_weight(window, steps, bins):
    ev, h, w = window
    x = recon_input(ev, h, w, num_steps=steps, num_bins=bins)
    assert tuple(x.shape) == (steps, bins, h, w) and x.dtype == torch.float32
    assert float(x.sum()) == pytest.approx(0.5 * ev["p"].astype(int).sum(), abs=1e-4)
    np.testing.assert_allclose(x.sum(dim=(0, 1)).numpy(), 0.5 * pixel_polarity_sums(ev, h, w), atol=1e-5)


@settings(max_examples=60)
@given(event_windows(max_n=30, max_step=20_000), st.floats(0.01, 1.0), st.floats(0.0, 50.0), st.integers(0, 10 ** 5))
def test_leaky_integration_equals_the_filter_stepped_event_by_event(window, contrast, cutoff, extra):
    ev, h, w = window
    t_end = int(ev["t"][-1]) + extra if len(ev) else None
    got = leaky_integration(ev, h, w, contrast=contrast, cutoff_hz=cutoff, t_end_us=t_end)
    assert got.shape == (h, w) and got.dtype == np.float32 and np.isfinite(got).all()
    if len(ev):
        ref = leaky_integration_reference(ev, h, w, contrast=contrast, cutoff_hz=cutoff, t_end_us=t_end)
        np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(leaky_integration(ev, h, w, contrast=contrast, cutoff_hz=0.0),
                               contrast * pixel_polarity_sums(ev, h, w), rtol=1e-5, atol=1e-6)


@settings(max_examples=40)
@given(event_windows(min_n=1, max_n=5), st.sampled_from(["contrast", "cutoff_hz"]),
       st.sampled_from([math.nan, math.inf, -math.inf, -1.0]))
def test_leaky_integration_refuses_a_bad_parameter_naming_it(window, name, value):
    ev, h, w = window
    with pytest.raises(ValueError, match=rf"^{name} must"):
        leaky_integration(ev, h, w, **{name: value})


@settings(max_examples=60)
@given(event_windows(max_n=5), st.data())
def test_recon_input_arguments_out_of_range_are_named(window, data):
    ev, h, w = window
    name = data.draw(st.sampled_from(["num_steps", "num_bins", "height", "width"]))
    value = data.draw(st.one_of(st.integers(-5, 0), st.just(1.5), st.just(False), st.just("3")))
    args = {"height": h, "width": w, name: value}
    with pytest.raises(ValueError, match=rf"^{name} must"):
        recon_input(ev, **args)


# ----------------------------------------------------------------------------- spikes
intensities = st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=20).map(lambda v: torch.tensor(v))


@settings(max_examples=60)
@given(intensities, st.integers(1, 30), st.integers(0, 2 ** 31), st.sampled_from([int, np.int64, np.int32]))
def test_poisson_codes_are_signed_spikes_of_their_input(x, steps, seed, integer):
    s = poisson_encode(x, integer(steps), generator=torch.Generator().manual_seed(seed))
    assert tuple(s.shape) == (steps, len(x)) and s.dtype == torch.float32
    assert set(s.unique().tolist()) <= {-1.0, 0.0, 1.0}
    assert torch.all((s == 0) | (torch.sign(s) == torch.sign(x)))   # a spike has its input's sign
    assert torch.all(s[:, x == 0] == 0) and torch.all(s[:, x.abs() == 1] == torch.sign(x[x.abs() == 1]))
    again = poisson_encode(x, steps, generator=torch.Generator().manual_seed(seed))
    assert torch.equal(s, again)                                     # seeded: reproducible


@settings(max_examples=40)
@given(intensities, st.one_of(st.integers(-5, 0), st.just(2.5), st.just(True), st.none(), st.just("3")))
def test_poisson_encode_refuses_bad_step_counts(x, steps):
    with pytest.raises(ValueError, match="num_steps"):
        poisson_encode(x, steps)


@settings(max_examples=40)
@given(intensities, st.sampled_from([math.nan, math.inf, -math.inf, 1.5, -3.0]), st.data())
def test_poisson_encode_refuses_non_finite_or_out_of_range_intensities(x, value, data):
    x = x.clone()
    x[data.draw(st.integers(0, len(x) - 1))] = value
    if math.isfinite(value):                                         # |x| > 1: refused only without clamp
        assert poisson_encode(x, 3).abs().max() <= 1
        with pytest.raises(ValueError, match=r"\|x\|"):
            poisson_encode(x, 3, clamp=False)
    else:
        with pytest.raises(ValueError, match="NaN or infinite"):
            poisson_encode(x, 3)
