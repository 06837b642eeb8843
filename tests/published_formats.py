"""Small DSEC-Semantic and DDD17-Seg recordings written straight from the published formats.

These writers share nothing with the kit (not ``openess_lite.datasets.fixtures``, not the
loaders' constants): every path, dtype and table below is spelled out from the datasets'
documentation (see shared/REFERENCE.md), with h5py, hdf5plugin, numpy and PIL only, so a test
that reads them back with the kit's loaders checks the loaders against the formats, not against
the kit's own assumptions. Tables the loaders look up (``ms_to_idx``, DDD17's ``index/``) are
built here with plain Python loops that follow their definitions word for word.

DSEC (one sequence)::

    <seq>/events/left/events.h5          events/x u2, events/y u2, events/t u4 (µs), events/p u1 (0/1),
                                         ms_to_idx u8, t_offset i8; Blosc (ZSTD) compressed
    <seq>/events/left/rectify_map.h5     rectify_map f4 (480, 640, 2): distorted (x, y) -> rectified (x, y)
    <seq>/images/left/rectified/NNNNNN.png   RGB 1440x1080
    <seq>/images/timestamps.txt          µs, the image clock (= events/t + t_offset)
    <seq>/calibration/cam_to_cam.yaml    intrinsics cam0..3, camRect0..3; extrinsics T_10, T_21, T_32,
                                         R_rect0..3; disparity_to_depth cams_03, cams_12
    labels, raw download:  <seq>/11classes/NNNNNN.png, <seq>/19classes/..., <seq>/<seq>_semantic_timestamps.txt
    labels, ESS code:      <seq>/semantic/11classes/data/NNNNNN.png, .../19classes/data/, <seq>/semantic/timestamps.txt

DDD17-Seg, ESS's processed format (one ``dir*`` folder)::

    events.dat.t      raw int64 (N,), ns            events.dat.xyp   raw int16 (N, 3): x, y, p (0/1)
    index/index_{10,50,250}ms.npy   rows (t_ns of frame j, first event with t >= t_ns,
                                    first event with t >= t_ns - interval)
    segmentation_masks/segmentation_{j+1:08d}.png   346x200 class ids (0..5, 255)
    imgs/img_{j+1:08d}.png          what ``ffmpeg -i video.mp4 imgs/img_%08d.png`` writes: 346x260 RGB
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import hdf5plugin
import numpy as np
import yaml
from PIL import Image

# ------------------------------------------------------------------------------------ DSEC ----
EVENT_W, EVENT_H = 640, 480
FRAME_W, FRAME_H = 1440, 1080
LABEL_H = 440


@dataclass
class DSECWritten:
    seq_dir: Path
    x: np.ndarray              # (N,) as stored
    y: np.ndarray
    t: np.ndarray              # (N,) µs, as stored (recording clock)
    p: np.ndarray              # (N,) 0/1
    t_offset: int
    ms_to_idx: np.ndarray
    rectify_map: np.ndarray    # (480, 640, 2) float32, as stored
    calib: dict                # the yaml's content
    image_timestamps: np.ndarray
    images: list               # uint8 (1080, 1440, 3)
    label_timestamps: np.ndarray
    labels11: list             # uint8 (440, 640)
    labels19: list


def ms_to_idx_by_definition(t: np.ndarray) -> np.ndarray:
    """``ms_to_idx[ms]`` = the first index with ``t >= ms * 1000``, ms = 0 .. t_last // 1000: one walk."""
    table, i = [], 0
    for ms in range(int(t[-1]) // 1000 + 1):
        while i < len(t) and int(t[i]) < ms * 1000:
            i += 1
        table.append(i)
    return np.array(table, np.uint64)


def _rotation(rx_deg: float, ry_deg: float, rz_deg: float) -> np.ndarray:
    a, b, c = np.radians([rx_deg, ry_deg, rz_deg])
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _transform(rotation: np.ndarray, translation) -> list:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation, translation
    return T.tolist()


def dsec_calibration() -> dict:
    """A cam_to_cam.yaml with every key of DSEC's: four cameras, four rectified ones, extrinsics."""
    def cam(fx, fy, cx, cy, w, h, dist):
        return {"camera_location": None, "camera_matrix": [fx, fy, cx, cy], "cam_model": "pinhole",
                "distortion_coeffs": dist, "distortion_model": "radtan", "resolution": [w, h]}
    intr = {
        "cam0": cam(555.1, 554.3, 321.7, 236.2, EVENT_W, EVENT_H, [-0.081, 0.152, 0.0011, -0.0007]),
        "cam1": cam(1164.6, 1164.1, 713.6, 571.2, FRAME_W, FRAME_H, [-0.064, 0.117, 0.0004, 0.0002]),
        "cam2": cam(1161.8, 1161.5, 716.4, 552.9, FRAME_W, FRAME_H, [-0.062, 0.112, 0.0002, -0.0003]),
        "cam3": cam(553.9, 553.5, 318.8, 240.9, EVENT_W, EVENT_H, [-0.079, 0.149, 0.0009, 0.0004]),
    }
    for name, loc in zip(("cam0", "cam1", "cam2", "cam3"), ("left", "left", "right", "right")):
        intr[name]["camera_location"] = loc
    rect = {"camRect0": [569.8, 569.8, 335.1, 221.9, EVENT_W, EVENT_H],
            "camRect1": [1150.8, 1150.8, 724.4, 569.1, FRAME_W, FRAME_H],
            "camRect2": [1150.8, 1150.8, 724.4, 569.1, FRAME_W, FRAME_H],
            "camRect3": [569.8, 569.8, 335.1, 221.9, EVENT_W, EVENT_H]}
    for name, (fx, fy, cx, cy, w, h) in rect.items():
        intr[name] = {"camera_matrix": [fx, fy, cx, cy], "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
                      "resolution": [w, h]}
    extr = {
        "T_10": _transform(_rotation(0.9, -1.4, 0.35), [-0.0459, 0.0021, -0.0089]),   # cam0 -> cam1
        "T_21": _transform(_rotation(-0.2, 0.6, -0.1), [-0.5102, 0.0009, 0.0037]),    # cam1 -> cam2
        "T_32": _transform(_rotation(0.4, 1.1, 0.2), [-0.0444, -0.0013, 0.0051]),     # cam2 -> cam3
        "R_rect0": _rotation(0.7, 1.9, -0.3).tolist(),
        "R_rect1": _rotation(0.2, -0.8, 0.4).tolist(),
        "R_rect2": _rotation(0.1, 0.5, -0.2).tolist(),
        "R_rect3": _rotation(-0.6, -1.2, 0.3).tolist(),
    }
    b03, b12 = 0.6, 0.51
    disp = {"cams_03": [[1, 0, 0, -335.1], [0, 1, 0, -221.9], [0, 0, 0, 569.8], [0, 0, 1 / b03, 0]],
            "cams_12": [[1, 0, 0, -724.4], [0, 1, 0, -569.1], [0, 0, 0, 1150.8], [0, 0, 1 / b12, 0]]}
    return {"disparity_to_depth": disp, "extrinsics": extr, "intrinsics": intr}


def rectify_map_from(calib: dict) -> np.ndarray:
    """DSEC's forward rectify map of cam0: undistort (radtan, fixed-point), rotate by R_rect0, project
    with camRect0. float32 (480, 640, 2) = (x_rect, y_rect) for each distorted pixel (x, y)."""
    fx, fy, cx, cy = calib["intrinsics"]["cam0"]["camera_matrix"]
    k1, k2, p1, p2 = calib["intrinsics"]["cam0"]["distortion_coeffs"]
    rfx, rfy, rcx, rcy = calib["intrinsics"]["camRect0"]["camera_matrix"]
    R = np.asarray(calib["extrinsics"]["R_rect0"])
    ys, xs = np.mgrid[0:EVENT_H, 0:EVENT_W].astype(np.float64)
    xd, yd = (xs - cx) / fx, (ys - cy) / fy
    xu, yu = xd.copy(), yd.copy()
    for _ in range(20):  # invert x_d = x_u (1 + k1 r^2 + k2 r^4) + tangential terms
        r2 = xu ** 2 + yu ** 2
        radial = 1 + k1 * r2 + k2 * r2 ** 2
        dx = 2 * p1 * xu * yu + p2 * (r2 + 2 * xu ** 2)
        dy = p1 * (r2 + 2 * yu ** 2) + 2 * p2 * xu * yu
        xu, yu = (xd - dx) / radial, (yd - dy) / radial
    ray = np.stack([xu, yu, np.ones_like(xu)], -1) @ R.T
    return np.stack([rfx * ray[..., 0] / ray[..., 2] + rcx, rfy * ray[..., 1] / ray[..., 2] + rcy],
                    -1).astype(np.float32)


def _events(rng, t_start_us: int, duration_us: int, rate_per_ms: int, gap_us: tuple[int, int]):
    """Sorted random events with repeated timestamps, a burst and a gap without any events."""
    n = rate_per_ms * duration_us // 1000
    t = np.sort(rng.integers(t_start_us, t_start_us + duration_us, n))
    t = t[(t < gap_us[0]) | (t >= gap_us[1])]
    burst = np.full(3000, t[len(t) // 3])  # 3000 events in one microsecond
    t = np.sort(np.concatenate([t, burst]))
    x = rng.integers(0, EVENT_W, len(t)).astype(np.uint16)
    y = rng.integers(0, EVENT_H, len(t)).astype(np.uint16)
    p = rng.integers(0, 2, len(t)).astype(np.uint8)
    return x, y, t.astype(np.uint32), p


def _png(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)


def _frame(k: int) -> np.ndarray:
    """A smooth RGB pattern that differs per frame (compresses well, full 1440x1080)."""
    ys, xs = np.mgrid[0:FRAME_H, 0:FRAME_W]
    r = (xs * 255 // (FRAME_W - 1)).astype(np.uint8)
    g = (ys * 255 // (FRAME_H - 1)).astype(np.uint8)
    b = (((xs // 40 + ys // 40 + k) % 2) * 200 + 20).astype(np.uint8)
    return np.stack([r, g, b], -1)


def _label(rng, num_classes: int) -> np.ndarray:
    lab = np.repeat(rng.integers(0, num_classes, (LABEL_H // 8, EVENT_W // 8)).astype(np.uint8), 8, 0)
    lab = np.repeat(lab, 8, 1)
    lab[rng.random(lab.shape) < 0.02] = 255   # ignore
    return lab


def write_dsec(root: Path, name: str, split: str, layout: str, *, seed: int = 0) -> DSECWritten:
    """Write sequence ``root/<split>/<name>`` with labels in the ``'raw'`` or ``'ess'`` layout."""
    rng = np.random.default_rng(seed)
    seq = root / split / name
    t_offset = 49_599_300_523 + seed          # µs; events/t + t_offset is on the image clock
    t_start, duration = 12_345, 400_000       # the recording does not start at t = 0
    x, y, t, p = _events(rng, t_start, duration, 600, (150_000, 157_500))
    ms_to_idx = ms_to_idx_by_definition(t)
    blosc = hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.SHUFFLE)
    (seq / "events" / "left").mkdir(parents=True)
    with h5py.File(seq / "events" / "left" / "events.h5", "w") as f:
        for key, arr in (("x", x), ("y", y), ("t", t), ("p", p)):
            f.create_dataset(f"events/{key}", data=arr, chunks=(40_000,), **blosc)
        f.create_dataset("ms_to_idx", data=ms_to_idx, **blosc)
        f.create_dataset("t_offset", data=np.int64(t_offset), dtype="i8")
    calib = dsec_calibration()
    rmap = rectify_map_from(calib)
    with h5py.File(seq / "events" / "left" / "rectify_map.h5", "w") as f:
        f.create_dataset("rectify_map", data=rmap, **blosc)
    (seq / "calibration").mkdir(parents=True)
    (seq / "calibration" / "cam_to_cam.yaml").write_text(yaml.safe_dump(calib, default_flow_style=None))

    # frames at 20 Hz on the image clock; labels at every second frame after 100 ms
    image_ts = t_offset + np.arange(t_start + 5_000, t_start + duration, 50_000, dtype=np.int64)
    images = [_frame(k) for k in range(len(image_ts))]
    for k, img in enumerate(images):
        _png(seq / "images" / "left" / "rectified" / f"{k:06d}.png", img)
    (seq / "images" / "timestamps.txt").write_text("".join(f"{v}\n" for v in image_ts))
    label_ts = image_ts[2::2]
    labels11 = [_label(rng, 11) for _ in label_ts]
    labels19 = [_label(rng, 19) for _ in label_ts]
    if layout == "raw":
        folders = {11: seq / "11classes", 19: seq / "19classes"}
        ts_file = seq / f"{name}_semantic_timestamps.txt"
    elif layout == "ess":
        folders = {11: seq / "semantic" / "11classes" / "data", 19: seq / "semantic" / "19classes" / "data"}
        ts_file = seq / "semantic" / "timestamps.txt"
    else:
        raise ValueError(layout)
    for c, labs in ((11, labels11), (19, labels19)):
        for k, lab in enumerate(labs):
            _png(folders[c] / f"{k:06d}.png", lab)
    ts_file.write_text("".join(f"{v}\n" for v in label_ts))
    return DSECWritten(seq, x, y, t, p, t_offset, ms_to_idx, rmap, calib, image_ts, images, label_ts,
                       labels11, labels19)


# ----------------------------------------------------------------------------------- DDD17 ----
DAVIS_W, DAVIS_H = 346, 260
MASK_H = 200
INTERVALS_MS = (10, 50, 250)


@dataclass
class DDD17Written:
    dir: Path
    t_ns: np.ndarray      # (N,) int64
    xyp: np.ndarray       # (N, 3) int16
    frame_t_ns: np.ndarray
    index: dict           # interval -> (M, 3) int64
    mask_numbers: list    # 1-based file numbers
    masks: list           # uint8 (200, 346)
    frames: list          # uint8 (260, 346) grey


def first_at_or_after(t_ns: np.ndarray, when: int) -> int:
    """The first index with ``t_ns[i] >= when`` (len(t_ns) if none), by a linear scan."""
    for i, v in enumerate(t_ns.tolist()):
        if v >= when:
            return i
    return len(t_ns)


def write_ddd17(root: Path, name: str, *, seed: int = 0) -> DDD17Written:
    """Write one ``dir*`` recording: 0.6 s of events, a frame every 50 ms, masks on some frames."""
    rng = np.random.default_rng(seed)
    d = root / name
    (d / "index").mkdir(parents=True)
    base = 1_487_339_175_123_456_789                 # Unix time, ns
    n = 120_000
    t_ns = np.sort(base + rng.integers(0, 600_000_000, n)).astype(np.int64)
    t_ns[5000:5100] = t_ns[5000]                      # equal timestamps
    xyp = np.stack([rng.integers(0, DAVIS_W, n), rng.integers(0, DAVIS_H, n), rng.integers(0, 2, n)], 1).astype(np.int16)
    t_ns.astype("<i8").tofile(d / "events.dat.t")
    xyp.astype("<i2").tofile(d / "events.dat.xyp")

    frame_t_ns = base + 3_000_017 + 50_000_000 * np.arange(12, dtype=np.int64)
    index = {}
    for interval in INTERVALS_MS:
        rows = [(int(ft), first_at_or_after(t_ns, int(ft)), first_at_or_after(t_ns, int(ft) - interval * 1_000_000))
                for ft in frame_t_ns]
        index[interval] = np.array(rows, np.int64)
        np.save(d / "index" / f"index_{interval}ms.npy", index[interval])

    frames = []
    for j in range(len(frame_t_ns)):
        grey = ((np.add.outer(np.arange(DAVIS_H), np.arange(DAVIS_W)) * 3 + 17 * j) % 256).astype(np.uint8)
        frames.append(grey)
        _png(d / "imgs" / f"img_{j + 1:08d}.png", np.repeat(grey[..., None], 3, -1))   # ffmpeg writes RGB
    mask_numbers, masks = [3, 4, 7, 12], []
    for k, number in enumerate(mask_numbers):
        lab = rng.integers(0, 6, (MASK_H, DAVIS_W)).astype(np.uint8)
        lab[:, :5] = 255
        masks.append(lab)
        stored = np.repeat(lab[..., None], 3, -1) if k == 1 else lab   # some copies store ids in RGB
        _png(d / "segmentation_masks" / f"segmentation_{number:08d}.png", stored)
    return DDD17Written(d, t_ns, xyp, frame_t_ns, index, mask_numbers, masks, frames)
