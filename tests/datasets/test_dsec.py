"""DSEC-Semantic loader and frame alignment, tested on a sequence written in the official formats."""
import shutil
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from openess_lite import events as E
from openess_lite.datasets import align, dsec
from openess_lite.datasets.fixtures import render_rgb, street_scene, write_dsec_sequence

NAME = "zurich_city_13_a"


@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    return write_dsec_sequence(tmp_path_factory.mktemp("dsec"), NAME, layout="raw")


@pytest.fixture(scope="module")
def seq(fx):
    s = dsec.DSECSequence(fx.root, NAME)
    yield s
    s.close()


# ----------------------------------------------------------------- events ----

def test_fixture_is_in_the_official_format(fx):
    with h5py.File(fx.seq_dir / "events" / "left" / "events.h5", "r") as f:
        assert {k: f[f"events/{k}"].dtype.str for k in "xytp"} == {"x": "<u2", "y": "<u2", "t": "<u4", "p": "|u1"}
        assert dsec.BLOSC_FILTER_ID in dsec._filter_names(f["events/t"])  # Blosc, as DSEC
        assert int(f["t_offset"][()]) == fx.t_offset != 0
    assert not np.allclose(fx.rectify_map[..., 0], np.arange(640)[None, :])  # not the identity


def test_reads_back_exactly_the_events_written(seq, fx):
    ev = seq.events.read(0, seq.events.num_events)
    assert ev.dtype == E.EVENT_DTYPE
    for k in "xytp":
        np.testing.assert_array_equal(ev[k], fx.events[k])
    assert set(np.unique(ev["p"])) == {-1, 1}
    assert seq.events.time_range_us == (fx.events["t"][0], fx.events["t"][-1])


def test_ms_to_idx_follows_the_official_rule(fx):
    t = fx.t_relative
    assert len(fx.ms_to_idx) == t[-1] // 1000 + 1
    for ms, idx in enumerate(fx.ms_to_idx):  # first index with t >= ms * 1000, by a linear scan
        after = t >= ms * 1000
        assert idx == (int(np.argmax(after)) if after.any() else len(t))
        assert idx == 0 or t[idx - 1] < ms * 1000


def _brute_window(ev, t0, t1):
    return ev[(ev["t"] >= t0) & (ev["t"] < t1)]


def test_time_windows_match_a_brute_force_selection(seq, fx):
    rng = np.random.default_rng(0)
    off, ev = fx.t_offset, fx.events
    t_first, t_last = int(ev["t"][0]), int(ev["t"][-1])
    windows = [(t_first, t_last + 1), (off + 5000, off + 9000),  # whole ms bounds
               (int(ev["t"][1000]), int(ev["t"][5000])),  # bounds exactly on events
               (off - 50_000, off + 3000),  # starts before the recording
               (t_last - 2000, t_last + 10_000_000),  # ends after it, beyond ms_to_idx
               (off + 7777, off + 7777), (t_last + 5, t_last + 50)]  # empty
    windows += [tuple(sorted(rng.integers(off - 1000, t_last + 1000, 2))) for _ in range(20)]
    for t0, t1 in windows:
        got = seq.events.window(t0, t1)
        np.testing.assert_array_equal(got, _brute_window(ev, t0, t1), err_msg=f"window {t0}..{t1}")


def test_last_events_before_a_timestamp(seq, fx):
    ev = fx.events
    for t_end in (fx.label_timestamps[0], fx.label_timestamps[-1], int(ev["t"][10]) + 0, fx.t_offset + 100):
        for n in (0, 1, 5000, 10**7):
            expected = ev[ev["t"] < t_end][-n:] if n else ev[:0]
            np.testing.assert_array_equal(seq.events.last_events(t_end, n), expected)


def test_reversed_window_is_an_error(seq):
    with pytest.raises(ValueError, match="reversed"):
        seq.events.window(10, 5)


def test_rectification_matches_a_pixel_loop(seq, fx):
    ev = fx.events[::97]
    got = dsec.rectify_events(ev, fx.rectify_map)
    kept = []
    for e in ev:  # slow, obvious version: round the mapped position, drop it if outside
        xr, yr = fx.rectify_map[e["y"], e["x"]]
        xi, yi = int(np.floor(xr + 0.5)), int(np.floor(yr + 0.5))
        if 0 <= xi < 640 and 0 <= yi < 480:
            kept.append((xi, yi, e["t"], e["p"]))
    assert 0 < len(kept) < len(ev)  # the map pushes the corners out
    np.testing.assert_array_equal(got["x"], [k[0] for k in kept])
    np.testing.assert_array_equal(got["y"], [k[1] for k in kept])
    np.testing.assert_array_equal(got["t"], [k[2] for k in kept])
    np.testing.assert_array_equal(got["p"], [k[3] for k in kept])


def test_events_before_a_label_are_rectified_and_cropped(seq, fx):
    got = seq.events_before(1, 20_000)
    raw = fx.events[fx.events["t"] < fx.label_timestamps[1]][-20_000:]
    np.testing.assert_array_equal(got, dsec.crop_rows(dsec.rectify_events(raw, fx.rectify_map)))
    assert got["y"].max() < dsec.LABEL_HEIGHT and len(got) < 20_000


# ----------------------------------------------------------------- labels ----

def test_labels_are_read_back_exactly(seq, fx):
    assert seq.labels.layout == "raw" and len(seq) == len(fx.labels11)
    np.testing.assert_array_equal(seq.labels.timestamps_us, fx.label_timestamps)
    for i in range(len(seq)):
        np.testing.assert_array_equal(seq.label(i), fx.labels11[i])
    s19 = dsec.DSECSequence(fx.root, NAME, num_classes=19)
    np.testing.assert_array_equal(s19.label(2), fx.labels19[2])
    assert seq.label(0).shape == (440, 640) and 255 in seq.label(0)


def _copy_sequence(fx, dest):
    seq_dir = dest / "test" / NAME
    shutil.copytree(fx.seq_dir, seq_dir)
    return seq_dir


def test_ess_layout_is_accepted(fx, tmp_path):
    seq_dir = _copy_sequence(fx, tmp_path)
    for c in (11, 19):  # move the raw download's folders to where the ESS code looks
        (seq_dir / "semantic" / f"{c}classes").mkdir(parents=True)
        shutil.move(seq_dir / f"{c}classes", seq_dir / "semantic" / f"{c}classes" / "data")
    shutil.move(seq_dir / f"{NAME}_semantic_timestamps.txt", seq_dir / "semantic" / "timestamps.txt")
    s = dsec.DSECSequence(tmp_path, NAME)
    assert s.labels.layout == "ess"
    np.testing.assert_array_equal(s.label(3), fx.labels11[3])


def test_no_labels_names_the_missing_files(fx, tmp_path):
    seq_dir = _copy_sequence(fx, tmp_path)
    shutil.rmtree(seq_dir / "11classes")
    with pytest.raises(FileNotFoundError, match=r"raw layout: missing PNGs in .*11classes") as err:
        dsec.find_labels(seq_dir)
    assert "semantic/timestamps.txt" in str(err.value) and "semantic/11classes/data" in str(err.value)


def test_labels_without_timestamps_is_an_error(fx, tmp_path):
    seq_dir = _copy_sequence(fx, tmp_path)
    (seq_dir / f"{NAME}_semantic_timestamps.txt").unlink()
    with pytest.raises(FileNotFoundError, match="labels without timestamps"):
        dsec.DSECSequence(tmp_path, NAME)


def test_label_and_timestamp_counts_must_agree(fx, tmp_path):
    seq_dir = _copy_sequence(fx, tmp_path)
    ts_file = seq_dir / f"{NAME}_semantic_timestamps.txt"
    ts_file.write_text("".join(ts_file.read_text().splitlines(keepends=True)[:-1]))
    with pytest.raises(ValueError, match="exactly one timestamp"):
        dsec.find_labels(seq_dir)


def test_unknown_sequence_name_is_an_error(fx):
    with pytest.raises(ValueError, match="not a DSEC-Semantic sequence"):
        dsec.DSECSequence(fx.root, "zurich_city_99_z")
    assert dsec.split_of("zurich_city_14_c") == "test" and dsec.split_of("zurich_city_00_a") == "train"
    assert len(dsec.sequences("all")) == 11


# ----------------------------------------------------------------- frames ----

def test_frames_are_read_back_exactly(seq, fx):
    paths, ts = seq.images
    np.testing.assert_array_equal(ts, fx.image_timestamps)
    for j in (0, len(paths) - 1):
        np.testing.assert_array_equal(seq.frame(j), fx.images[j])
    assert seq.frame_index(fx.label_timestamps[0] + 3) == int(np.argmin(np.abs(fx.image_timestamps - fx.label_timestamps[0])))


def test_aligned_frame_shows_the_scene_seen_by_the_event_camera(seq, fx):
    frame, dt = seq.aligned_frame(2, order=1)
    assert frame.shape == (440, 640, 3) and dt == 0
    ys, xs = np.mgrid[0:440, 0:640]
    t_s = (fx.label_timestamps[2] - fx.t_offset) * 1e-6
    direct = render_rgb(*street_scene(xs / 640, ys / 480, t_s)).astype(int)
    valid = frame.sum(-1) > 0
    assert valid.mean() > 0.85
    # resampling blurs edges; away from them the aligned frame matches the direct view
    close = np.abs(frame.astype(int) - direct).max(-1) <= 12
    assert close[valid].mean() > 0.85


# ------------------------------------------------------------------ errors ----

def test_truncated_events_file_is_an_error(fx, tmp_path):
    src = fx.seq_dir / "events" / "left" / "events.h5"
    bad = tmp_path / "events.h5"
    bad.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    with pytest.raises(ValueError, match="truncated"):
        dsec.EventsH5(bad)


def test_inconsistent_event_arrays_are_an_error(tmp_path):
    path = tmp_path / "events.h5"
    with h5py.File(path, "w") as f:
        for k, n in zip("xytp", (10, 10, 9, 10)):
            f[f"events/{k}"] = np.arange(n, dtype=np.uint32)
        f["ms_to_idx"] = np.zeros(1, np.uint64)
    with pytest.raises(ValueError, match="different lengths"):
        dsec.EventsH5(path)


def test_missing_hdf5plugin_gives_a_clear_error(fx):
    # A fresh interpreter in which `import hdf5plugin` fails, so HDF5 has no Blosc filter.
    code = textwrap.dedent(f"""
        import sys
        sys.modules["hdf5plugin"] = None
        from openess_lite.datasets import dsec
        try:
            dsec.EventsH5({str(fx.seq_dir / "events" / "left" / "events.h5")!r})
        except ValueError as err:
            print("CLEAR:", err)
    """)
    env = {"HDF5_PLUGIN_PATH": "/nonexistent", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert "CLEAR:" in out.stdout, out.stdout + out.stderr
    assert "Blosc" in out.stdout and "pip install hdf5plugin" in out.stdout


def test_ess_sample_is_a_voxel_grid_of_the_window(seq):
    pytest.importorskip("openess_lite.encodings")
    from openess_lite import encodings
    if not hasattr(encodings, "voxel_grid"):
        pytest.skip("openess_lite.encodings.voxel_grid not written yet")
    s = seq.sample(1, num_events=20_000, num_bins=5)
    assert tuple(s["voxel"].shape) == (5, 440, 640)
    # each event spreads its polarity over the time bins with weights summing to one
    assert float(s["voxel"].sum()) == pytest.approx(float(s["events"]["p"].sum()), abs=1e-2)
    np.testing.assert_array_equal(s["labels"], seq.label(1))


# -------------------------------------------------------------- alignment ----

def _k(f, cx, cy):
    return [f, f, cx, cy]


def test_known_rotation_moves_a_dot_where_the_algebra_says():
    f, cx, cy, theta = 500.0, 320.0, 240.0, np.degrees(np.arctan(40 / 500))
    # a pan by theta about the y axis: the event camera's optical axis (0, 0, 1) becomes
    # (sin theta, 0, cos theta) in the frame camera and projects to x = cx + f tan theta = cx + 40
    calib = align.make_calibration(_k(f, cx, cy), _k(f, cx, cy), R_10=align.rotation("y", theta),
                                   t_10=(-0.6, 0.1, 0.02), frame_resolution=(640, 480))
    H = align.event_to_frame_homography(calib)
    u, v = align.apply_homography(H, np.array([cx]), np.array([cy]))
    assert u[0] == pytest.approx(cx + 40) and v[0] == pytest.approx(cy)
    ys, xs = np.mgrid[0:480, 0:640]
    dot = 255 * np.exp(-((xs - 360.0) ** 2 + (ys - 240.0) ** 2) / (2 * 2.0 ** 2))  # a blob at (360, 240)
    frame = np.repeat(dot.astype(np.uint8)[..., None], 3, axis=2)
    aligned, valid = align.align_frame(frame, H, order=1)
    w = aligned[..., 0].astype(float)
    centroid = ((w * xs).sum() / w.sum(), (w * ys).sum() / w.sum())
    assert centroid == pytest.approx((320, 240), abs=0.1)  # the blob lands on the principal point
    assert not valid[:, -30:].all()  # the pan leaves the right edge without frame pixels


def test_rectifying_rotations_cancel_and_translation_is_ignored():
    Q = align.rotation("x", 3.0) @ align.rotation("z", -2.0)
    c = align.make_calibration(_k(400, 320, 240), _k(800, 640, 480), R_rect0=Q, R_rect1=Q @ Q.T @ Q,
                               R_10=np.eye(3), t_10=(5.0, 1.0, 2.0))
    # H = K1 Q I Q^T K0^-1 = K1 K0^-1: twice the focal length and principal point -> 2x the pixel
    # coordinate (both cameras share a ray when the rectifying rotations are equal)
    H = align.event_to_frame_homography(c)
    u, v = align.apply_homography(H, np.array([0.0, 100.0, 639.0]), np.array([0.0, 50.0, 479.0]))
    np.testing.assert_allclose(u, [0, 200, 1278], atol=1e-9)
    np.testing.assert_allclose(v, [0, 100, 958], atol=1e-9)


def test_a_pure_pixel_shift_samples_the_frame_exactly():
    rng = np.random.default_rng(3)
    frame = rng.integers(0, 256, (60, 90, 3), dtype=np.uint8)
    c = align.make_calibration(_k(100, 30, 20), _k(100, 37, 25), frame_resolution=(90, 60))
    for order in (0, 1, 3):
        aligned, valid = align.align_frame(frame, align.event_to_frame_homography(c), 40, 50, order=order)
        np.testing.assert_array_equal(aligned, frame[5:45, 7:57])  # H = shift by (7, 5)
        assert valid.all()


def test_calibration_file_round_trip_and_errors(fx, tmp_path):
    calib = align.load_calibration(fx.seq_dir / "calibration" / "cam_to_cam.yaml")
    np.testing.assert_allclose(align.event_to_frame_homography(calib), fx.homography)
    (tmp_path / "bad.yaml").write_text("intrinsics: {camRect0: {camera_matrix: [1, 1, 0, 0]}}\n")
    with pytest.raises(ValueError, match="camRect1"):
        align.load_calibration(tmp_path / "bad.yaml")
    with pytest.raises(ValueError, match="uint8"):
        align.align_frame(np.zeros((4, 4, 3)), np.eye(3), 4, 4)


def test_timestamp_files_tolerate_headers_and_reject_garbage(tmp_path):
    p = tmp_path / "ts.txt"
    p.write_text("# timestamp_us\ntimestamp_us\n100\n\n250\n")
    np.testing.assert_array_equal(dsec.read_timestamps(p), [100, 250])
    p.write_text("100, 5\n200, 6\n")
    with pytest.raises(ValueError, match="one integer timestamp"):
        dsec.read_timestamps(p)
    p.write_text("100\n100\n")
    with pytest.raises(ValueError, match="strictly increasing"):
        dsec.read_timestamps(p)
