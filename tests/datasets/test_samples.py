"""The shared sample-file layout: round trip, validation, atomic writes."""
import h5py
import numpy as np
import pytest

from openess_lite import events as E
from openess_lite.datasets.samples import EventSegDataset, SampleFile, SampleWriter, check_sample_file

H, W = 6, 8


def _random_sample(rng, n_events, t_end):
    t = np.sort(rng.integers(0, t_end, n_events))
    ev = E.make_events(rng.integers(0, W, n_events), rng.integers(0, H, n_events), t,
                       rng.integers(0, 2, n_events))
    frame = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    labels = rng.integers(0, 11, (H, W)).astype(np.uint8)
    labels[0, 0] = 255
    return ev, frame, labels


def test_round_trip_returns_exactly_what_was_written(tmp_path):
    rng = np.random.default_rng(0)
    written = [_random_sample(rng, n, 1000 * (i + 1)) for i, n in enumerate([5, 0, 17])]
    path = tmp_path / "s.h5"
    with SampleWriter(path, height=H, width=W, dataset="test", class_set="dsec11",
                      sequence_names=["a", "b"]) as w:
        for i, (ev, frame, labels) in enumerate(written):
            w.add(ev, frame, labels, 1000 * (i + 1), sequence=i % 2, intensity=frame[..., 0] / 255.0)
    sf = SampleFile(path)
    assert len(sf) == 3 and sf.attrs["sequence_names"] == ["a", "b"]
    for i, (ev, frame, labels) in enumerate(written):
        s = sf[i]
        np.testing.assert_array_equal(s["events"], ev)
        np.testing.assert_array_equal(s["frame"], frame)
        np.testing.assert_array_equal(s["labels"], labels)
        assert s["timestamp_us"] == 1000 * (i + 1) and s["sequence"] == i % 2
        np.testing.assert_allclose(s["intensity"], frame[..., 0] / 255.0, atol=1e-3)
    assert sf[-1]["index"] == 2
    with pytest.raises(IndexError):
        sf[3]


def test_dataset_applies_encoding_and_scales_images(tmp_path):
    rng = np.random.default_rng(1)
    ev, frame, labels = _random_sample(rng, 9, 500)
    path = tmp_path / "s.h5"
    with SampleWriter(path, height=H, width=W, dataset="test", class_set="dsec11") as w:
        w.add(ev, frame, labels, 500)
    ds = EventSegDataset(path, encode=lambda e, h, w: E.event_frame(e, h, w)[None])
    item = ds[0]
    assert item["image"].shape == (3, H, W) and float(item["image"].max()) <= 1.0
    np.testing.assert_allclose(item["image"].numpy() * 255, frame.transpose(2, 0, 1), atol=1e-3)
    assert item["labels"].dtype.is_floating_point is False and int(item["labels"][0, 0]) == 255
    assert float(item["input"].sum()) == float(ev["p"].sum())  # polarity sum is conserved


def test_interrupted_write_leaves_no_finished_file(tmp_path):
    rng = np.random.default_rng(2)
    path = tmp_path / "s.h5"
    with pytest.raises(RuntimeError):
        with SampleWriter(path, height=H, width=W, dataset="test", class_set="dsec11") as w:
            w.add(*_random_sample(rng, 4, 100), 100)
            raise RuntimeError("interrupted")
    assert not path.exists() and not list(tmp_path.glob("s.h5*.partial*"))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        SampleFile(path)
    (tmp_path / "s.h5.4242.partial").write_bytes(b"cut")      # what a killed writer (pid 4242) leaves
    with pytest.raises(FileNotFoundError, match=r"unfinished s\.h5\.4242\.partial exists: the write was interrupted"):
        SampleFile(path)


def test_bad_samples_raise_clear_errors(tmp_path):
    rng = np.random.default_rng(3)
    ev, frame, labels = _random_sample(rng, 4, 100)
    with SampleWriter(tmp_path / "s.h5", height=H, width=W, dataset="t", class_set="dsec11") as w:
        with pytest.raises(ValueError, match="before its label timestamp"):
            w.add(ev, frame, labels, int(ev["t"][-1]))
        with pytest.raises(ValueError, match="frame must be uint8"):
            w.add(ev, frame[:, :-1], labels, 100)
        with pytest.raises(ValueError, match="labels must have shape"):
            w.add(ev, frame, labels[:-1], 100)
        with pytest.raises(ValueError, match="outside a sensor"):
            w.add(E.make_events([W], [0], [1], [1]), frame, labels, 100)
        w.add(ev, frame, labels, 100)


def test_foreign_hdf5_file_is_rejected_with_reason(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(ValueError, match="not an openess-lite sample file"):
        check_sample_file(path)
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5 at all")
    with pytest.raises(ValueError, match="not a readable HDF5"):
        check_sample_file(bad)
