"""Voxel grid tests: every implementation against ``voxel_grid_reference`` (the equation as a plain
Python loop over events), and the reference itself against hand-worked grids."""
import numpy as np
import pytest
import torch

from openess_lite import events as E
from openess_lite.encodings import voxel as V
from openess_lite.encodings import VoxelEncoder, ess_voxel_chunks, voxel_grid

BACKENDS = ["numpy"] + (["numba"] if V.numba_available() else [])


def random_events(n, height=12, width=17, span_us=10_000, seed=0):
    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, width, n), rng.integers(0, height, n),
                         np.sort(rng.integers(0, span_us, n)), rng.choice([-1, 1], n))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("num_bins", [1, 2, 5, 9])
def test_random_events_match_reference(backend, num_bins):
    ev = random_events(800, seed=num_bins)
    got = voxel_grid(ev, num_bins, 12, 17, backend=backend)
    assert got.dtype == torch.float32 and got.shape == (num_bins, 12, 17)
    np.testing.assert_allclose(got.numpy(), V.voxel_grid_reference(ev, num_bins, 12, 17), atol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_edge_cases_match_reference(backend):
    cases = {
        "one event": E.make_events([3], [2], [123], [-1]),
        "all at one time": E.make_events([0, 1, 1, 4], [0, 2, 2, 3], [50] * 4, [1, -1, 1, 1]),
        "on bin edges": E.make_events([1, 2, 3, 4, 5], [0] * 5, [0, 250, 500, 750, 1000], [1] * 5),
        "last bin edge only": E.make_events([0, 6], [1, 1], [0, 10], [1, -1]),
    }
    for name, ev in cases.items():
        got = voxel_grid(ev, 5, 4, 8, backend=backend).numpy()
        np.testing.assert_allclose(got, V.voxel_grid_reference(ev, 5, 4, 8), atol=1e-6, err_msg=name)


def test_hand_worked_example():
    # t* = 4 * [0, 0.375, 1] = [0, 1.5, 4]: event 2 splits half/half between bins 1 and 2.
    ev = E.make_events([0, 1, 2], [0, 0, 0], [0, 375, 1000], [1, -1, 1])
    expected = np.zeros((5, 3))
    expected[0, 0] = 1
    expected[1, 1] = expected[2, 1] = -0.5
    expected[4, 2] = 1
    np.testing.assert_allclose(voxel_grid(ev, 5, 1, 3).numpy()[:, 0, :], expected, atol=1e-7)
    np.testing.assert_array_equal(V.voxel_grid_reference(ev, 5, 1, 3)[:, 0, :], expected)   # the reference too


def test_normalize_reference_hand_worked():
    # non-zero cells 1, -1, 3: mean 1, Bessel std sqrt((0 + 4 + 4) / 2) = 2
    grid = torch.tensor([[[1.0, 0.0], [-1.0, 3.0]]])
    np.testing.assert_allclose(V.normalize_nonzero_reference(grid), [[[0.0, 0.0], [-1.0, 1.0]]])
    np.testing.assert_allclose(V.normalize_nonzero_reference(torch.tensor([[[0.0, 4.0]]])), [[[0.0, 0.0]]])


def test_zero_span_puts_everything_in_bin_zero_without_nan():
    ev = E.make_events([0, 1, 2], [0, 0, 0], [7, 7, 7], [1, 1, -1])
    g = voxel_grid(ev, 5, 1, 3)
    assert torch.isfinite(g).all()
    assert g[0].sum() == 1 and g[1:].abs().sum() == 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_polarity_is_conserved(backend):
    # Each event's two weights sum to 1, so the grid sums to Σ p.
    ev = random_events(5000, 30, 40, seed=3)
    g = voxel_grid(ev, 5, 30, 40, backend=backend)
    assert abs(float(g.sum()) - int(ev["p"].astype(int).sum())) < 1e-2
    assert float(g.abs().sum()) <= len(ev) + 1e-2          # |V| sums to at most N (cancellation)


@pytest.mark.skipif(not V.numba_available(), reason="numba not installed")
def test_numba_and_numpy_paths_agree():
    ev = random_events(200_000, 60, 80, span_us=1_000_000, seed=5)
    a = voxel_grid(ev, 5, 60, 80, backend="numba")
    b = voxel_grid(ev, 5, 60, 80, backend="numpy")
    assert torch.allclose(a, b, atol=1e-3, rtol=1e-5)


def test_fallback_when_numba_is_absent(monkeypatch):
    ev = random_events(300, seed=7)
    expected = V.voxel_grid_reference(ev, 5, 12, 17)
    monkeypatch.setattr(V, "_NUMBA_KERNEL", False)   # what the module records when the import fails
    assert not V.numba_available()
    np.testing.assert_allclose(voxel_grid(ev, 5, 12, 17).numpy(), expected, atol=1e-5)
    with pytest.raises(ValueError, match="numba is not installed"):
        voxel_grid(ev, 5, 12, 17, backend="numba")


def test_normalize_standardises_nonzero_cells_only():
    ev = random_events(500, seed=2)
    raw = voxel_grid(ev, 5, 12, 17)
    g = voxel_grid(ev, 5, 12, 17, normalize=True)
    nz = raw != 0
    assert (g[~nz] == 0).all()                                # empty cells stay empty
    assert abs(float(g[nz].mean())) < 1e-5
    assert abs(float(g[nz].std()) - 1) < 1e-4


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("case", ["random", "single", "equal", "empty"])
def test_normalize_backends_match_float64_reference(backend, case):
    if backend == "numba" and not V.numba_available():
        pytest.skip("numba not installed")
    raw = {"random": lambda: voxel_grid(random_events(3000, seed=4), 5, 12, 17),
           "single": lambda: voxel_grid(E.make_events([1], [1], [5], [1]), 3, 2, 2),
           "equal": lambda: voxel_grid(E.make_events([0, 1], [0, 0], [5, 5], [1, 1]), 3, 2, 2),
           "empty": lambda: torch.zeros(2, 3, 4)}[case]()
    expected = V.normalize_nonzero_reference(raw)
    out = V.normalize_nonzero(raw.clone(), backend=backend)
    np.testing.assert_allclose(out.numpy(), expected, rtol=1e-5, atol=1e-6)
    assert (out[raw == 0] == 0).all()                         # empty cells stay empty


@pytest.mark.parametrize("seed", range(5))
def test_normalize_backends_agree_bit_for_bit(seed):
    """The numba passes keep torch's reductions and per-cell float32 arithmetic: grids equal exactly
    (so training inputs, and the bundled runs, do not depend on whether numba is installed)."""
    if not V.numba_available():
        pytest.skip("numba not installed")
    raw = voxel_grid(random_events(200 + 3000 * seed, height=31, width=45, seed=seed), 5, 31, 45)
    assert torch.equal(V.normalize_nonzero(raw.clone(), backend="numba"),
                       V.normalize_nonzero(raw.clone(), backend="numpy"))


def test_normalize_numba_backend_refuses_what_it_cannot_take():
    if not V.numba_available():
        pytest.skip("numba not installed")
    with pytest.raises(ValueError, match="contiguous float32"):
        V.normalize_nonzero(torch.ones(2, 3, 4, dtype=torch.float64), backend="numba")
    with pytest.raises(ValueError, match="backend must be one of"):
        V.normalize_nonzero(torch.ones(2, 3, 4), backend="gpu")


def test_normalize_with_zero_std_is_finite():
    one = E.make_events([1], [1], [5], [1])                   # a single non-zero cell
    g = voxel_grid(one, 3, 2, 2, normalize=True)
    assert torch.isfinite(g).all()
    same = E.make_events([0, 1], [0, 0], [5, 5], [1, 1])      # two equal cells: std = 0
    g = voxel_grid(same, 3, 2, 2, normalize=True)
    assert torch.isfinite(g).all() and g.abs().sum() == 0


@pytest.mark.parametrize("bad, match", [
    (dict(ev=E.empty(0)), "empty event window"),
    (dict(num_bins=0), "num_bins must be a positive integer"),
    (dict(height=-1), "height must be a positive integer"),
    (dict(width=5), "outside a sensor of width 5"),
    (dict(backend="cuda"), "backend must be one of"),
    (dict(ev=np.zeros(3)), "expected a structured event array"),
])
def test_bad_inputs_raise(bad, match):
    kwargs = dict(ev=random_events(50), num_bins=5, height=12, width=17)
    kwargs.update(bad)
    with pytest.raises(ValueError, match=match):
        voxel_grid(**kwargs)


@pytest.mark.parametrize("backend", BACKENDS)
def test_unsorted_and_bad_polarity_raise(backend):
    ev = random_events(50)
    unsorted = ev.copy()
    unsorted["t"][10], unsorted["t"][11] = unsorted["t"][11] + 1, unsorted["t"][10]
    with pytest.raises(ValueError, match="not sorted"):
        voxel_grid(unsorted, 5, 12, 17, backend=backend)
    badp = ev.copy()
    badp["p"][3] = 0
    with pytest.raises(ValueError, match="polarity"):
        voxel_grid(badp, 5, 12, 17, backend=backend)


def test_ess_chunks_are_separate_grids():
    ev = random_events(1000, seed=4)
    out = ess_voxel_chunks(ev, 4, 200, 5, 12, 17, stack="chunks")
    assert out.shape == (4, 5, 12, 17)
    last = ev[-800:]
    for k in range(4):
        np.testing.assert_allclose(out[k].numpy(), V.voxel_grid_reference(last[200 * k:200 * (k + 1)], 5, 12, 17), atol=1e-5)
    flat = ess_voxel_chunks(ev, 4, 200, 5, 12, 17)
    assert flat.shape == (20, 12, 17) and torch.equal(flat[5:10], out[1])


def test_ess_chunks_short_window_leaves_oldest_chunks_empty():
    ev = random_events(250, seed=6)
    out = ess_voxel_chunks(ev, 4, 100, 5, 12, 17, stack="chunks")
    assert out[0].abs().sum() == 0                               # no events that old
    np.testing.assert_allclose(out[1].numpy(), V.voxel_grid_reference(ev[:50], 5, 12, 17), atol=1e-5)
    np.testing.assert_allclose(out[3].numpy(), V.voxel_grid_reference(ev[150:], 5, 12, 17), atol=1e-5)
    with pytest.raises(ValueError, match="stack must be"):
        ess_voxel_chunks(ev, 4, 100, 5, 12, 17, stack="time")


def test_voxel_encoder_in_dataset(tmp_path):
    from openess_lite.datasets.samples import EventSegDataset, SampleWriter

    ev = random_events(400, seed=8)
    with SampleWriter(tmp_path / "s.h5", height=12, width=17, dataset="test", class_set="dsec11") as w:
        w.add(ev, np.zeros((12, 17, 3), np.uint8), np.zeros((12, 17), np.uint8), int(ev["t"][-1]) + 1)
    item = EventSegDataset(tmp_path / "s.h5", encode=VoxelEncoder(num_bins=5))[0]
    np.testing.assert_allclose(item["input"].numpy(), V.voxel_grid_reference(ev, 5, 12, 17), atol=1e-5)
    ess = VoxelEncoder(num_bins=3, num_chunks=2, events_per_chunk=100)
    assert ess(ev, 12, 17).shape == (6, 12, 17) and ess.channels == 6
    assert VoxelEncoder(empty_ok=True)(E.empty(0), 12, 17).abs().sum() == 0
    with pytest.raises(ValueError, match="empty"):
        VoxelEncoder()(E.empty(0), 12, 17)
    with pytest.raises(ValueError, match="give both num_chunks and events_per_chunk"):
        VoxelEncoder(num_chunks=2)


def test_time_coordinates():
    t = np.array([10, 20, 30])
    np.testing.assert_allclose(V.time_coordinates(t, 5), [0, 2, 4])
    np.testing.assert_allclose(V.time_coordinates(np.array([3, 3]), 5), [0, 0])
    with pytest.raises(ValueError, match="empty"):
        V.time_coordinates(np.array([], np.int64), 5)
