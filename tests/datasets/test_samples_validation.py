"""A sample file that is not what its format says is refused when it is opened, naming the file and
what is wrong, not deep inside a later read: a folder given as the file, a missing size attribute,
window offsets that go backwards, frames or labels of another size than the file declares."""
import h5py
import numpy as np
import pytest

from openess_lite import events as E
from openess_lite.datasets.samples import SampleFile, SampleWriter, check_sample_file

H, W = 8, 12


def small_file(path, n=3):
    rng = np.random.default_rng(0)
    with SampleWriter(path, height=H, width=W, dataset="synthetic", class_set="dsec11") as w:
        for i in range(n):
            t = np.sort(rng.integers(0, 1000, 20))
            ev = E.make_events(rng.integers(0, W, 20), rng.integers(0, H, 20), t, rng.choice([-1, 1], 20))
            w.add(ev, np.zeros((H, W, 3), np.uint8), np.zeros((H, W), np.uint8), timestamp_us=2000, sequence=0)
    return path


def test_a_valid_file_opens(tmp_path):
    with SampleFile(small_file(tmp_path / "ok.h5")) as sf:
        assert len(sf) == 3 and (sf.height, sf.width) == (H, W)


def test_a_folder_is_refused_as_a_folder(tmp_path):
    with pytest.raises(ValueError, match="is a folder, not a sample file"):
        check_sample_file(tmp_path)


@pytest.mark.parametrize("attr", ["height", "width"])
def test_a_missing_size_attribute_is_named(tmp_path, attr):
    path = small_file(tmp_path / "a.h5")
    with h5py.File(path, "r+") as f:
        del f.attrs[attr]
    with pytest.raises(ValueError, match=rf"a\.h5 .*{attr}"):
        SampleFile(path)


def test_offsets_that_go_backwards_are_named(tmp_path):
    path = small_file(tmp_path / "b.h5")
    with h5py.File(path, "r+") as f:
        off = f["events_offsets"][:]
        off[1], off[2] = off[2], off[1]                 # same last offset, so the counts still agree
        f["events_offsets"][...] = off
    with pytest.raises(ValueError, match=r"b\.h5.*events_offsets.*(decreas|backwards)"):
        SampleFile(path)


@pytest.mark.parametrize("name, shape", [("frames", (3, H, W + 1, 3)), ("labels", (3, H + 2, W))])
def test_frames_or_labels_of_another_size_are_named(tmp_path, name, shape):
    path = small_file(tmp_path / "c.h5")
    with h5py.File(path, "r+") as f:
        dtype = f[name].dtype
        del f[name]
        f.create_dataset(name, data=np.zeros(shape, dtype))
    with pytest.raises(ValueError, match=rf"c\.h5.*{name}.*{H}.*{W}"):
        SampleFile(path)
