"""DDD17-Seg loader (ESS's processed format), tested on a recording written in that format."""
import shutil

import numpy as np
import pytest
import torch

from openess_lite.datasets import ddd17
from openess_lite.datasets.fixtures import write_ddd17_directory


@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    return write_ddd17_directory(tmp_path_factory.mktemp("ddd17"), "dir0")


@pytest.fixture(scope="module")
def rec(fx):
    return ddd17.DDD17Directory(fx.dir)


def test_fixture_is_in_the_processed_format(fx):
    assert (fx.dir / "events.dat.t").stat().st_size == 8 * len(fx.t_ns)
    assert (fx.dir / "events.dat.xyp").stat().st_size == 6 * len(fx.t_ns)
    for ms in (10, 50, 250):
        rows = np.load(fx.dir / "index" / f"index_{ms}ms.npy")
        assert rows.shape[1] == 3 and (rows[:, 1] >= rows[:, 2]).all()
    assert sorted(p.name for p in (fx.dir / "segmentation_masks").iterdir())[0] == f"segmentation_{fx.frame_numbers[0]:08d}.png"


def _expected_window(fx, number, n):
    """Brute force: events whose time is before frame ``number``'s index time, the last n of them."""
    t_frame = fx.index[50][number - 1, 0]
    before = np.nonzero(fx.t_ns < t_frame)[0][-n:]
    return fx.t_ns[before] // 1000, fx.xyp[before]


def test_events_before_a_label_are_exactly_those_written(rec, fx):
    for k in range(len(rec)):
        for n in (1, ddd17.EVENTS_PER_CHUNK, 10**8):
            ev = rec.events_before(k, n)
            t_us, xyp = _expected_window(fx, fx.frame_numbers[k], n)
            np.testing.assert_array_equal(ev["t"], t_us)
            np.testing.assert_array_equal(ev["x"], xyp[:, 0])
            np.testing.assert_array_equal(ev["y"], xyp[:, 1])
            np.testing.assert_array_equal(ev["p"], 2 * xyp[:, 2] - 1)  # 0/1 -> -1/+1
            assert len(ev) == 0 or ev["t"][-1] < rec.label_timestamp_us(k)


def test_labels_and_frames_are_read_back_exactly(rec, fx):
    assert len(rec) == len(fx.labels)
    for k, number in enumerate(fx.frame_numbers):
        np.testing.assert_array_equal(rec.label(k), fx.labels[k])
        np.testing.assert_array_equal(rec.frame(k), fx.frames[number - 1])
        assert rec.label_timestamp_ns(k) == fx.index[50][number - 1, 0]
    assert set(np.unique(fx.labels)) <= set(range(6))


def test_cv2_nearest_rule_on_a_hand_worked_example():
    # cv2 INTER_NEAREST, 4 -> 6 columns: src = floor(dst * 4 / 6) = 0, 0, 1, 2, 2, 3
    row = np.array([[10, 11, 12, 13]], np.uint8)
    np.testing.assert_array_equal(ddd17.resize_nearest_cv2(row, 1, 6), [[10, 10, 11, 12, 12, 13]])


def test_bilinear_resize_matches_torch_align_corners():
    img = np.random.default_rng(0).random((26, 34)).astype(np.float32)
    ours = ddd17.resize_bilinear_align_corners(img, 26, 35)
    ref = torch.nn.functional.interpolate(torch.from_numpy(img)[None, None], size=(26, 35), mode="bilinear",
                                          align_corners=True)[0, 0].numpy()
    np.testing.assert_allclose(ours, ref, atol=1e-5)


def test_ess_grid_is_352_by_200(rec):
    ev = rec.ess_events(0)
    assert ev["y"].max() < 200 and ev["x"].max() <= 351
    assert ddd17.ess_x(np.array([0, 345]))[1] == 351 and ddd17.ess_x(np.array([0]))[0] == 0
    assert rec.ess_frame(0).shape == (200, 352, 3) and rec.ess_label(0).shape == (200, 352)
    np.testing.assert_array_equal(rec.ess_label(0), ddd17.resize_nearest_cv2(rec.label(0), 200, 352))


def test_ess_sample_voxel_grid(rec):
    from openess_lite import encodings
    if not hasattr(encodings, "voxel_grid"):
        pytest.skip("openess_lite.encodings.voxel_grid not written yet")
    s = rec.sample(1, num_events=ddd17.EVENTS_PER_CHUNK, num_bins=5)
    assert tuple(s["voxel"].shape) == (5, 200, 352) and s["labels"].shape == (200, 352)
    direct = encodings.voxel_grid(s["events"], 5, 260, 346)
    ref = torch.nn.functional.interpolate(direct[None].float(), size=(260, 352), mode="bilinear",
                                          align_corners=True)[0, :, :200]
    torch.testing.assert_close(s["voxel"], ref)


# ------------------------------------------------------------------ errors ----

def _copy(fx, tmp_path):
    d = tmp_path / "dir0"
    shutil.copytree(fx.dir, d)
    return d


def test_truncated_events_file_is_an_error(fx, tmp_path):
    d = _copy(fx, tmp_path)
    xyp = d / "events.dat.xyp"
    xyp.write_bytes(xyp.read_bytes()[:-600])
    with pytest.raises(ValueError, match="truncated"):
        ddd17.DDD17Directory(d)


def test_masks_without_index_rows_are_an_error(fx, tmp_path):
    d = _copy(fx, tmp_path)
    shutil.copy(d / "segmentation_masks" / f"segmentation_{fx.frame_numbers[0]:08d}.png",
                d / "segmentation_masks" / "segmentation_00009999.png")
    with pytest.raises(ValueError, match="labels without timestamps"):
        ddd17.DDD17Directory(d)


def test_missing_frames_point_to_the_video(fx, tmp_path):
    d = _copy(fx, tmp_path)
    shutil.rmtree(d / "imgs")
    (d / "video.mp4").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="ffmpeg -i"):
        ddd17.DDD17Directory(d).frame(0)


def test_ess_split_needs_the_seven_recordings(fx):
    assert ddd17.split_dirs(fx.dir.parent) == [fx.dir]
    with pytest.raises(ValueError, match="only 1"):
        ddd17.split_dirs(fx.dir.parent, "test")
