"""The DSEC and DDD17 loaders against files written from the published formats, by other code.

tests/datasets/test_dsec.py and tests/datasets/test_ddd17.py read files written by ``openess_lite.datasets.fixtures``,
which shares the loaders' assumptions. Here the files come from tests/published_formats.py
(h5py / hdf5plugin / numpy / PIL straight from the formats' documentation), and every expected
value is computed in this file by brute force (boolean masks over everything written, per-pixel
ray projections, per-event loops), never by the kit.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from published_formats import (DAVIS_H, DAVIS_W, EVENT_H, EVENT_W, INTERVALS_MS, LABEL_H,  # noqa: E402
                               ms_to_idx_by_definition, write_ddd17, write_dsec)

from openess_lite.datasets import align, ddd17, dsec  # noqa: E402

RAW_NAME, ESS_NAME = "zurich_city_14_c", "zurich_city_05_a"


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("dsec_published")
    return root, {"raw": write_dsec(root, RAW_NAME, "test", "raw", seed=0),
                  "ess": write_dsec(root, ESS_NAME, "train", "ess", seed=1)}


@pytest.fixture(scope="module")
def sequences(written):
    root, w = written
    seqs = {"raw": dsec.DSECSequence(root, RAW_NAME), "ess": dsec.DSECSequence(root, ESS_NAME)}
    yield seqs
    for s in seqs.values():
        s.close()


def _frame_clock(w):
    """Everything written, on the image clock: (x, y, t + t_offset, p as ±1), int64."""
    return (w.x.astype(np.int64), w.y.astype(np.int64), w.t.astype(np.int64) + w.t_offset,
            2 * w.p.astype(np.int64) - 1)


def _assert_events(got, x, y, t, p, what=""):
    assert len(got) == len(t), f"{what}: {len(got)} events, expected {len(t)}"
    np.testing.assert_array_equal(got["x"].astype(np.int64), x, err_msg=what)
    np.testing.assert_array_equal(got["y"].astype(np.int64), y, err_msg=what)
    np.testing.assert_array_equal(got["t"].astype(np.int64), t, err_msg=what)
    np.testing.assert_array_equal(got["p"].astype(np.int64), p, err_msg=what)


# ------------------------------------------------------------------------------- DSEC events ----
@pytest.mark.parametrize("layout", ["raw", "ess"])
def test_dsec_reads_every_event_on_the_image_clock(written, sequences, layout):
    w, s = written[1][layout], sequences[layout]
    x, y, t, p = _frame_clock(w)
    assert s.events.num_events == len(t) and s.events.t_offset == w.t_offset
    _assert_events(s.events.read(0, len(t)), x, y, t, p, "all events")
    assert s.events.time_range_us == (t[0], t[-1])
    np.testing.assert_array_equal(s.events.ms_to_idx, w.ms_to_idx.astype(np.int64))


def test_dsec_ms_to_idx_rule_matches_the_definition(written):
    w = written[1]["raw"]
    np.testing.assert_array_equal(dsec.ms_to_idx_rule(w.t), ms_to_idx_by_definition(w.t))


def _windows(w):
    """Windows on the image clock: ms bounds, bounds on events, the burst, the gap, both ends."""
    off, t = w.t_offset, w.t.astype(np.int64)
    burst_t = int(np.bincount(t - t[0]).argmax() + t[0])
    rng = np.random.default_rng(5)
    wins = [(off + t[0], off + t[-1] + 1), (off + 100_000, off + 101_000), (off + t[7], off + t[70_000]),
            (off + burst_t, off + burst_t + 1), (off + burst_t - 3, off + burst_t),     # the burst, exactly
            (off + 150_200, off + 157_000), (off + 149_500, off + 158_200),             # inside / across the gap
            (off - 10**9, off + t[0] + 500), (off + t[-1] - 700, off + t[-1] + 10**9),  # past both ends
            (off + 5, off + 5), (off + 300_000, off + 300_000)]                         # empty
    wins += [tuple(sorted(map(int, rng.integers(off, off + t[-1] + 2000, 2)))) for _ in range(30)]
    return wins


@pytest.mark.parametrize("layout", ["raw", "ess"])
def test_dsec_time_windows_equal_a_brute_force_selection(written, sequences, layout):
    w, s = written[1][layout], sequences[layout]
    x, y, t, p = _frame_clock(w)
    for t0, t1 in _windows(w):
        keep = (t >= t0) & (t < t1)
        _assert_events(s.events.window(t0, t1), x[keep], y[keep], t[keep], p[keep], f"window [{t0}, {t1})")


def test_dsec_last_events_before_label_times(written, sequences):
    w, s = written[1]["raw"], sequences["raw"]
    x, y, t, p = _frame_clock(w)
    for t_end in list(w.label_timestamps) + [w.t_offset + int(w.t[0]), w.t_offset + int(w.t[-1]) + 1]:
        before = np.nonzero(t < t_end)[0]
        for n in (0, 1, 25_000, 10**7):
            idx = before[len(before) - min(n, len(before)):]
            _assert_events(s.events.last_events(int(t_end), n), x[idx], y[idx], t[idx], p[idx], f"{n} before {t_end}")


def test_dsec_rectify_map_is_read_as_written(written, sequences):
    w, s = written[1]["raw"], sequences["raw"]
    np.testing.assert_array_equal(s.rectify_map, w.rectify_map)
    # the map undistorts cam0: pixels move (by several pixels near the corners), some leave the frame
    ys, xs = np.mgrid[0:EVENT_H, 0:EVENT_W]
    shift = np.hypot(w.rectify_map[..., 0] - xs, w.rectify_map[..., 1] - ys)
    assert shift.max() > 5


@pytest.mark.parametrize("layout", ["raw", "ess"])
def test_dsec_events_before_a_label_are_rectified_and_cropped(written, sequences, layout):
    w, s = written[1][layout], sequences[layout]
    x, y, t, p = _frame_clock(w)
    n = 30_000
    for i in (0, len(w.label_timestamps) - 1):
        idx = np.nonzero(t < w.label_timestamps[i])[0][-n:]
        kept = []
        for k in idx:   # per event: the rectified position, rounded half up, inside 640 x 440
            xr, yr = (float(v) for v in w.rectify_map[y[k], x[k]])
            xi, yi = int(np.floor(xr + 0.5)), int(np.floor(yr + 0.5))
            if 0 <= xi < EVENT_W and 0 <= yi < LABEL_H:
                kept.append((xi, yi, t[k], p[k]))
        kept = np.array(kept, np.int64).reshape(-1, 4)
        assert 0 < len(kept) < len(idx)
        _assert_events(s.events_before(i, n), *kept.T, f"label {i}")


# ------------------------------------------------------------------------------- DSEC labels ----
@pytest.mark.parametrize("layout", ["raw", "ess"])
def test_dsec_labels_in_both_layouts(written, layout):
    root, ws = written
    w, name = ws[layout], (RAW_NAME if layout == "raw" else ESS_NAME)
    for classes, stack in ((11, w.labels11), (19, w.labels19)):
        s = dsec.DSECSequence(root, name, num_classes=classes)
        try:
            assert s.labels.layout == layout and len(s) == len(stack)
            np.testing.assert_array_equal(s.labels.timestamps_us, w.label_timestamps)
            for i, lab in enumerate(stack):
                got = s.label(i)
                assert got.shape == (LABEL_H, EVENT_W) and got.dtype == np.uint8
                np.testing.assert_array_equal(got, lab)
        finally:
            s.close()


def test_dsec_ess_readme_layout_and_a_sequence_without_split_folder(written, tmp_path):
    """ESS's README puts labels under semantic/left/; a sequence may also sit right under the root."""
    w = written[1]["ess"]
    seq = tmp_path / ESS_NAME
    shutil.copytree(w.seq_dir, seq)
    (seq / "semantic" / "left").mkdir()
    for c in (11, 19):
        shutil.move(seq / "semantic" / f"{c}classes", seq / "semantic" / "left" / f"{c}classes")
    s = dsec.DSECSequence(tmp_path, ESS_NAME)
    try:
        assert s.labels.layout == "ess" and s.dir == seq
        np.testing.assert_array_equal(s.label(len(s) - 1), w.labels11[-1])
        np.testing.assert_array_equal(s.labels.timestamps_us, w.label_timestamps)
    finally:
        s.close()


# ------------------------------------------------------------------ DSEC frames and calibration ----
def test_dsec_frames_and_their_timestamps(written, sequences):
    w, s = written[1]["raw"], sequences["raw"]
    paths, ts = s.images
    np.testing.assert_array_equal(ts, w.image_timestamps)
    assert len(paths) == len(w.images)
    for j in (0, len(paths) - 1):
        np.testing.assert_array_equal(s.frame(j), w.images[j])
    for t_query in [int(v) for v in w.label_timestamps] + [int(w.image_timestamps[3]) + 24_999,
                                                           int(w.image_timestamps[3]) + 25_001]:
        nearest = min(range(len(ts)), key=lambda j: abs(int(w.image_timestamps[j]) - t_query))
        assert s.frame_index(t_query) == nearest
    # labels sit on image times (the same clock)
    assert set(w.label_timestamps.tolist()) <= set(w.image_timestamps.tolist())


def _project(calib, xe: float, ye: float) -> tuple[float, float]:
    """Rectified event pixel -> rectified frame pixel at infinite depth, one ray at a time."""
    fx0, fy0, cx0, cy0 = calib["intrinsics"]["camRect0"]["camera_matrix"]
    fx1, fy1, cx1, cy1 = calib["intrinsics"]["camRect1"]["camera_matrix"]
    ray_rect0 = np.array([(xe - cx0) / fx0, (ye - cy0) / fy0, 1.0])
    ray_cam0 = np.asarray(calib["extrinsics"]["R_rect0"]).T @ ray_rect0   # rectified cam0 -> cam0
    ray_cam1 = np.asarray(calib["extrinsics"]["T_10"])[:3, :3] @ ray_cam0   # cam0 -> cam1 (rotation only)
    ray_rect1 = np.asarray(calib["extrinsics"]["R_rect1"]) @ ray_cam1       # cam1 -> rectified cam1
    return fx1 * ray_rect1[0] / ray_rect1[2] + cx1, fy1 * ray_rect1[1] / ray_rect1[2] + cy1


def test_dsec_homography_and_aligned_frame_follow_the_rays(written, sequences):
    w, s = written[1]["raw"], sequences["raw"]
    rng = np.random.default_rng(2)
    pts = np.stack([rng.uniform(0, EVENT_W - 1, 50), rng.uniform(0, EVENT_H - 1, 50)], 1)
    u, v = align.apply_homography(s.homography, pts[:, 0], pts[:, 1])
    expected = np.array([_project(w.calib, px, py) for px, py in pts])
    np.testing.assert_allclose(np.stack([u, v], 1), expected, atol=1e-6)

    i = 1
    aligned, dt = s.aligned_frame(i, order=1)
    j = int(np.argmin(np.abs(w.image_timestamps - w.label_timestamps[i])))
    assert aligned.shape == (LABEL_H, EVENT_W, 3) and dt == int(w.image_timestamps[j] - w.label_timestamps[i])
    frame = w.images[j].astype(np.float64)
    checked = 0
    for ye, xe in zip(rng.integers(0, LABEL_H, 400), rng.integers(0, EVENT_W, 400)):
        fu, fv = _project(w.calib, float(xe), float(ye))
        if not (-0.5 <= fu <= frame.shape[1] - 0.5 and -0.5 <= fv <= frame.shape[0] - 0.5):
            assert (aligned[ye, xe] == 0).all(), (xe, ye)               # the ray misses the frame: black
            continue
        if not (0 <= fu < frame.shape[1] - 1 and 0 <= fv < frame.shape[0] - 1):
            continue                                                    # the half-pixel border band
        x0, y0 = int(np.floor(fu)), int(np.floor(fv))   # bilinear by hand
        ax, ay = fu - x0, fv - y0
        val = ((1 - ax) * (1 - ay) * frame[y0, x0] + ax * (1 - ay) * frame[y0, x0 + 1]
               + (1 - ax) * ay * frame[y0 + 1, x0] + ax * ay * frame[y0 + 1, x0 + 1])
        assert np.abs(aligned[ye, xe].astype(np.float64) - val).max() <= 1.0, (xe, ye)
        checked += 1
    assert checked > 200


# -------------------------------------------------------------------------------------- DDD17 ----
@pytest.fixture(scope="module")
def ddd(tmp_path_factory):
    w = write_ddd17(tmp_path_factory.mktemp("ddd17_published"), "dir0", seed=3)
    return w, ddd17.DDD17Directory(w.dir)


def test_ddd17_memmaps_and_index_are_read_as_written(ddd):
    w, rec = ddd
    assert rec.num_events == len(w.t_ns)
    np.testing.assert_array_equal(np.asarray(rec.t_ns), w.t_ns)
    np.testing.assert_array_equal(np.asarray(rec.xyp), w.xyp)
    for interval in INTERVALS_MS:
        np.testing.assert_array_equal(ddd17.DDD17Directory(w.dir, interval).index, w.index[interval])
        # the index's second column is the same in all three files (the loader relies on it)
        np.testing.assert_array_equal(w.index[interval][:, :2], w.index[50][:, :2])


def test_ddd17_events_before_each_mask(ddd):
    w, rec = ddd
    assert len(rec) == len(w.mask_numbers)
    for k, number in enumerate(w.mask_numbers):
        t_frame = int(w.frame_t_ns[number - 1])
        assert rec.label_timestamp_ns(k) == t_frame
        assert rec.label_timestamp_us(k) == -(-t_frame // 1000)
        before = np.nonzero(w.t_ns < t_frame)[0]
        for n in (1, 32_000, 10**8):
            idx = before[-n:]
            got = rec.events_before(k, n)
            _assert_events(got, w.xyp[idx, 0].astype(np.int64), w.xyp[idx, 1].astype(np.int64),
                           w.t_ns[idx] // 1000, 2 * w.xyp[idx, 2].astype(np.int64) - 1, f"mask {number}, {n}")
            assert len(got) == 0 or int(got["t"][-1]) < rec.label_timestamp_us(k)


def test_ddd17_masks_and_frames(ddd):
    w, rec = ddd
    for k, number in enumerate(w.mask_numbers):
        lab = rec.label(k)
        assert lab.shape == (200, DAVIS_W) and lab.dtype == np.uint8
        np.testing.assert_array_equal(lab, w.masks[k])               # grey and RGB-stored masks alike
        frame = rec.frame(k)
        assert frame.shape == (DAVIS_H, DAVIS_W)
        np.testing.assert_array_equal(frame, w.frames[number - 1])   # ffmpeg's RGB PNG read as grey


def test_ddd17_ess_grid(ddd):
    w, rec = ddd
    k, number = 2, w.mask_numbers[2]
    idx = np.nonzero(w.t_ns < w.frame_t_ns[number - 1])[0][-32_000:]
    idx = idx[w.xyp[idx, 1] < 200]                                   # top 200 rows
    # columns 0..345 to ESS's 352-wide grid, corners aligned, nearest: round(x * 351 / 345)
    x352 = [int(np.floor(int(xx) * 351 / 345 + 0.5)) for xx in w.xyp[idx, 0]]
    ev = rec.ess_events(k)
    np.testing.assert_array_equal(ev["x"].astype(np.int64), x352)
    np.testing.assert_array_equal(ev["y"].astype(np.int64), w.xyp[idx, 1])
    # labels to 352 x 200 by cv2's nearest rule: column c reads source column floor(c * 346 / 352)
    lab = rec.ess_label(k)
    for c in (0, 1, 100, 175, 176, 351):
        np.testing.assert_array_equal(lab[:, c], w.masks[k][:, (c * 346) // 352])
