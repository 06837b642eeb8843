"""Write a small DSEC-Semantic sequence and a small DDD17-Seg recording in the official formats.

No real data can be downloaded in CI, so the loaders are tested on files written here, byte for
byte in the layouts the real datasets use (Blosc-compressed ``events.h5`` with a non-zero
``t_offset`` and ``ms_to_idx`` built by the official rule, a rectify map that is not the
identity, 11- and 19-class label folders, rectified frames, a cam_to_cam.yaml; DDD17's memmaps,
index files, masks and frames). The writers return everything they wrote, so a test can check
that a loader gives back *exactly* the events, labels and frames that went in. The notebook on
real data uses the same writers when no real dataset is on disk.

The scene is procedural: a street (road, sidewalk, buildings with windows, trees, poles with
signs, a fence, a car and a person) seen by a camera panning sideways; the kit's simulator
(:func:`openess_lite.simulate.frames_to_events`) turns its log intensity into events. It is a
stand-in for the data formats, not for the statistics of real driving.

DDD17's frames ship as ``video.mp4``; writing MP4 needs an encoder (PyAV / ffmpeg) the kit does
not depend on, so the fixture stores the frames the way ESS's instructions unpack them:
``imgs/img_XXXXXXXX.png`` (``ffmpeg -i video.mp4 imgs/img_%08d.png``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import h5py
import hdf5plugin
import numpy as np
from PIL import Image

from .. import events as E
from ..simulate import frames_to_events
from . import align, ddd17, dsec
from .labels import DSEC11_TO_DDD17, map_labels

# Cityscapes trainIds used by the scene, and the fixture's own 19 -> 11 table (only these
# classes occur, each with an unambiguous DSEC-11 counterpart).
ROAD, SIDEWALK, BUILDING, WALL, FENCE, POLE, SIGN, VEGETATION, SKY, PERSON, CAR = 0, 1, 2, 3, 4, 5, 7, 8, 10, 11, 13
FIXTURE_19_TO_11 = np.full(19, 255, np.uint8)
for _c19, _c11 in ((ROAD, 5), (SIDEWALK, 6), (BUILDING, 1), (WALL, 9), (FENCE, 2), (POLE, 4), (SIGN, 10),
                   (VEGETATION, 7), (SKY, 0), (PERSON, 3), (CAR, 8)):
    FIXTURE_19_TO_11[_c19] = _c11

_BRIGHTNESS = np.full(19, 0.5, np.float32)
_BRIGHTNESS[[ROAD, SIDEWALK, BUILDING, WALL, FENCE, POLE, SIGN, VEGETATION, SKY, PERSON, CAR]] = (
    0.25, 0.55, 0.45, 0.35, 0.6, 0.7, 0.9, 0.3, 0.95, 0.75, 0.12)
_PALETTE19 = np.array([[128, 64, 128], [244, 35, 232], [70, 70, 70], [102, 102, 156], [190, 153, 153],
                       [153, 153, 153], [250, 170, 30], [220, 220, 0], [107, 142, 35], [152, 251, 152],
                       [70, 130, 180], [220, 20, 60], [255, 0, 0], [0, 0, 142], [0, 0, 70], [0, 60, 100],
                       [0, 80, 100], [0, 0, 230], [119, 11, 32]], np.float32)


def _frac(a):
    return a - np.floor(a)


def street_scene(u: np.ndarray, v: np.ndarray, t_s: float, *, pan_speed: float = 0.6):
    """The procedural street at normalised image coordinates (u right, v down, both 0..1 in view).

    Returns ``(labels19 uint8, intensity float32 in (0, 1])`` of the same shape as ``u``.
    ``pan_speed`` is the sideways camera motion in image widths per second.
    """
    w = u + pan_speed * t_s  # the static world scrolls left as the camera pans right
    horizon = 0.45
    lab = np.full(u.shape, SKY, np.uint8)
    block, block_id = _frac(w / 0.23), np.floor(w / 0.23)
    roof = 0.1 + 0.15 * _frac(block_id * 0.618)
    above = v < horizon
    building = above & (v > roof) & (block < 0.62)
    trees = above & (v > 0.22 + 0.05 * np.sin(40 * w)) & ~building
    lab[trees] = VEGETATION
    lab[building] = BUILDING
    lab[building & (v > horizon - 0.07)] = WALL
    lab[trees & (v > horizon - 0.04)] = FENCE
    below = ~above
    road = below & (np.abs(u - 0.5) < 0.04 + (v - horizon) * 1.3)
    lab[below] = SIDEWALK
    lab[road] = ROAD
    pole_phase = _frac((u + 1.4 * pan_speed * t_s) / 0.37)  # poles are nearer: they move faster
    pole_v = (v > 0.15) & (v < horizon + 0.12)
    lab[pole_v & (pole_phase < 0.022)] = POLE
    lab[(v > 0.15) & (v < 0.23) & (pole_phase < 0.07)] = SIGN
    car_u0 = 0.28 - 0.5 * t_s
    lab[(u > car_u0) & (u < car_u0 + 0.2) & (v > 0.5) & (v < 0.7)] = CAR
    lab[(u > 0.74 + 0.3 * t_s) & (u < 0.775 + 0.3 * t_s) & (v > 0.42) & (v < 0.62)] = PERSON
    intensity = _BRIGHTNESS[lab].copy()
    windows = building & (_frac(w * 25) < 0.45) & (_frac(v * 18) < 0.5)  # dark windows: edges -> events
    intensity[windows] *= 0.6
    leaves = lab == VEGETATION
    intensity[leaves] *= 0.75 + 0.25 * (np.sin(2 * np.pi * 25 * w[leaves]) > 0)
    stripes = road & (np.abs(u - 0.5) < 0.006) & (_frac(v * 12) < 0.5)
    intensity[stripes] = 0.9
    return lab, intensity.astype(np.float32)


def render_rgb(labels19: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    """Colour picture of the scene: class colour shaded by intensity, uint8 (..., 3)."""
    shade = 0.35 + 0.9 * intensity[..., None] / np.maximum(_BRIGHTNESS[labels19][..., None], 1e-3) * 0.7
    return np.clip(_PALETTE19[labels19] * np.clip(shade, 0, 1.4), 0, 255).astype(np.uint8)


def simulate_events(coords_u: np.ndarray, coords_v: np.ndarray, times_us: np.ndarray, *,
                    contrast: float = 0.3, seed: int = 0, pan_speed: float = 0.6):
    """The scene's events, made by the kit's simulator (:func:`openess_lite.simulate.frames_to_events`).

    ``coords_u, coords_v`` (H, W) are where each sensor pixel looks in the scene; the scene's
    intensity is rendered at every time of ``times_us`` and each pixel fires an event whenever its
    log intensity crosses another ``contrast`` level. Returns the flat pixel index ``y * W + x``,
    the time (µs) and the polarity ±1, sorted by time.
    """
    frames = np.stack([street_scene(coords_u, coords_v, t * 1e-6, pan_speed=pan_speed)[1] for t in times_us])
    ev = frames_to_events(frames.astype(np.float32), np.asarray(times_us, np.int64), contrast_threshold=contrast,
                          seed=seed)
    width = coords_u.shape[1]
    return ev["y"].astype(np.int64) * width + ev["x"], ev["t"].astype(np.int64), ev["p"].astype(np.int8)


def _write_png(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)


def _write_timestamps(path: Path, ts) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{int(t)}\n" for t in ts))


# ------------------------------------------------------------------- DSEC ----

def fixture_rectify_map(height: int = dsec.HEIGHT, width: int = dsec.WIDTH, k1: float = 0.06,
                        shift=(1.3, -0.7)) -> np.ndarray:
    """A non-identity forward rectify map: mild barrel undistortion plus a sub-pixel shift.

    The corners land outside the image, so rectification drops some events, as on real data.
    """
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    r2 = ((xs - cx) ** 2 + (ys - cy) ** 2) / (width / 2) ** 2
    scale = 1 + k1 * r2
    return np.stack([cx + (xs - cx) * scale + shift[0], cy + (ys - cy) * scale + shift[1]], -1).astype(np.float32)


def fixture_calibration(frame_size=(720, 540)) -> dict:
    """A DSEC-like cam_to_cam: small rotations between the cameras, a wider event lens."""
    wf, hf = frame_size
    K0 = [560.0, 560.0, 319.5, 239.5]
    f1 = 560.0 * wf / 640 * 0.97  # frame camera: a slightly wider field of view
    K1 = [f1, f1, (wf - 1) / 2 + 4.0, (hf - 1) / 2 + 25.0]  # the bottom rows fall off the frame
    R_10 = align.rotation("y", 1.2) @ align.rotation("x", -0.6) @ align.rotation("z", 0.3)
    return align.make_calibration(K0, K1, R_10=R_10, R_rect0=align.rotation("y", 0.4),
                                  R_rect1=align.rotation("x", 0.5) @ align.rotation("y", -0.5),
                                  frame_resolution=frame_size)


@dataclass
class DSECFixture:
    """What :func:`write_dsec_sequence` wrote (all on the frame/label clock)."""
    root: Path
    seq_dir: Path
    name: str
    layout: str
    t_offset: int
    events: np.ndarray            # EVENT_DTYPE, raw sensor pixels, t + t_offset, p ±1
    t_relative: np.ndarray        # events/t as stored (µs since the recording start)
    ms_to_idx: np.ndarray
    rectify_map: np.ndarray       # (480, 640, 2)
    label_timestamps: np.ndarray  # (L,) µs
    labels11: np.ndarray          # (L, 440, 640) uint8
    labels19: np.ndarray          # (L, 440, 640) uint8
    image_timestamps: np.ndarray  # (M,) µs
    images: np.ndarray            # (M, Hf, Wf, 3) uint8
    calibration: dict
    homography: np.ndarray = field(repr=False, default=None)


def write_dsec_sequence(root, name: str = "zurich_city_13_a", *, layout: str = "raw",
                        split_folder: bool = True, duration_ms: int = 150, frame_period_ms: int = 25,
                        first_label_ms: int = 50, frame_size=(720, 540), t_offset: int = 1_000_123_456,
                        step_ms: int = 2, compression: str | None = "blosc", seed: int = 0) -> DSECFixture:
    """Write one DSEC-Semantic sequence under ``root`` in the official formats.

    Taught in notebook 06b.

    Parameters
    ----------
    root : path
        Dataset root; the sequence goes to ``root/<split>/<name>`` (``split_folder``) or
        ``root/<name>``.
    name : str
        An official sequence name (its split decides the folder).
    layout : 'raw' or 'ess'
        Label layout: the raw download's or the ESS code's (see :func:`dsec.find_labels`).
    duration_ms, frame_period_ms, first_label_ms : int
        Recording length; frames every ``frame_period_ms`` from 0; labels at every frame from
        ``first_label_ms`` on (so the first labels have events before them).
    frame_size : (width, height)
        Rectified frame resolution (1440x1080 in DSEC; smaller here to keep tests fast).
    t_offset : int
        Added to the stored event times to reach the frame clock (µs).
    compression : 'blosc' (Blosc + ZSTD, as DSEC) or None.
    """
    if layout not in ("raw", "ess"):
        raise ValueError(f"layout must be 'raw' or 'ess', got {layout!r}")
    root = Path(root)
    split = dsec.split_of(name)
    seq_dir = root / split / name if split_folder else root / name
    H, W = dsec.HEIGHT, dsec.WIDTH

    # events: each raw (distorted) pixel looks at the scene point of its rectified position
    rmap = fixture_rectify_map()
    times = np.arange(0, duration_ms * 1000 + 1, step_ms * 1000, dtype=np.int64)
    pix, t_rel, p = simulate_events(rmap[..., 0] / W, rmap[..., 1] / H, times, seed=seed)
    t_rel = t_rel + 7  # the recording does not start on a millisecond boundary
    x, y = (pix % W).astype(np.uint16), (pix // W).astype(np.uint16)
    ms_to_idx = dsec.ms_to_idx_rule(t_rel)
    events_h5 = seq_dir / "events" / "left" / "events.h5"
    events_h5.parent.mkdir(parents=True, exist_ok=True)
    comp = _blosc() if compression == "blosc" else {}
    chunk = (max(1, min(len(t_rel), 1 << 15)),)
    with h5py.File(events_h5, "w") as f:
        f.create_dataset("events/x", data=x, chunks=chunk, **comp)
        f.create_dataset("events/y", data=y, chunks=chunk, **comp)
        f.create_dataset("events/t", data=t_rel.astype(np.uint32), chunks=chunk, **comp)
        f.create_dataset("events/p", data=((p + 1) // 2).astype(np.uint8), chunks=chunk, **comp)
        f.create_dataset("ms_to_idx", data=ms_to_idx, **comp)
        f.create_dataset("t_offset", data=np.int64(t_offset))
    with h5py.File(seq_dir / "events" / "left" / "rectify_map.h5", "w") as f:
        f.create_dataset("rectify_map", data=rmap, **comp)
    events = E.make_events(x, y, t_rel + t_offset, p, height=H, width=W)

    # frames (frame camera, through the inverse homography) and labels (rectified event camera)
    calib = fixture_calibration(frame_size)
    align.write_calibration(seq_dir / "calibration" / "cam_to_cam.yaml", calib)
    Hmat = align.event_to_frame_homography(calib)
    wf, hf = frame_size
    fy, fx = np.mgrid[0:hf, 0:wf]
    ex, ey = align.apply_homography(np.linalg.inv(Hmat), fx, fy)  # frame pixel -> event pixel
    frame_ms = np.arange(0, duration_ms + 1, frame_period_ms)
    image_ts = frame_ms.astype(np.int64) * 1000 + t_offset
    images = np.stack([render_rgb(*street_scene(ex / W, ey / H, ms * 1e-3)) for ms in frame_ms])
    for j, img in enumerate(images):
        _write_png(seq_dir / "images" / "left" / "rectified" / f"{j:06d}.png", img)
    _write_timestamps(seq_dir / "images" / "timestamps.txt", image_ts)

    ly, lx = np.mgrid[0:dsec.LABEL_HEIGHT, 0:W]
    label_ms = frame_ms[frame_ms >= first_label_ms]
    labels19 = np.stack([street_scene(lx / W, ly / H, ms * 1e-3)[0] for ms in label_ms])
    labels19[:, -6:, :] = 255  # a strip of ignore, as real labels have where nothing was annotated
    labels11 = map_labels(labels19, FIXTURE_19_TO_11)
    label_ts = label_ms.astype(np.int64) * 1000 + t_offset
    for classes, stack in ((11, labels11), (19, labels19)):
        folder, ts_file = dsec._label_layouts(seq_dir, name, classes)[layout]
        for i, lab in enumerate(stack):
            _write_png(folder / f"{i:06d}.png", lab)
        _write_timestamps(ts_file, label_ts)
    return DSECFixture(root, seq_dir, name, layout, t_offset, events, t_rel, ms_to_idx, rmap, label_ts,
                       labels11, labels19, image_ts, images, calib, Hmat)


def _blosc() -> dict:
    return dict(hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))


# ------------------------------------------------------------------ DDD17 ----

@dataclass
class DDD17Fixture:
    """What :func:`write_ddd17_directory` wrote."""
    dir: Path
    t_ns: np.ndarray           # (N,) int64
    xyp: np.ndarray            # (N, 3) int16, p 0/1
    index: dict                # interval_ms -> (M, 3) int64
    frame_numbers: np.ndarray  # 1-based numbers of the labelled frames
    labels: np.ndarray         # (L, 200, 346) uint8, 6 classes
    frames: np.ndarray         # (M, 260, 346) uint8, every frame (imgs/img_{j+1:08d}.png)


def write_ddd17_directory(root, name: str = "dir0", *, duration_ms: int = 300, frame_period_ms: int = 50,
                          first_label_ms: int = 100, step_ms: int = 2, seed: int = 1) -> DDD17Fixture:
    """Write one DDD17-Seg recording ``root/<name>`` in ESS's processed format.

    Taught in notebook 06b.

    Frames every ``frame_period_ms`` (index rows), masks for the frames from ``first_label_ms`` on.
    """
    d = Path(root) / name
    d.mkdir(parents=True, exist_ok=True)
    H, W = ddd17.HEIGHT, ddd17.WIDTH
    ys, xs = np.mgrid[0:H, 0:W]
    u, v = xs / W, ys / H * 0.9  # DAVIS's wider vertical view: a little more road
    times = np.arange(0, duration_ms * 1000 + 1, step_ms * 1000, dtype=np.int64)
    pix, t_us, p = simulate_events(u, v, times, seed=seed)
    base_ns = 1_487_000_000_000_000_000  # DDD17 keeps Unix time in ns
    sub_us = np.random.default_rng(seed + 1).integers(0, 1000, len(t_us))  # nanosecond digits
    t_ns = base_ns + t_us * 1000 + sub_us
    order = np.argsort(t_ns, kind="stable")
    t_ns = t_ns[order]
    xyp = np.stack([pix % W, pix // W, (p + 1) // 2], 1).astype(np.int16)[order]
    np.memmap(d / "events.dat.t", dtype=np.int64, mode="w+", shape=t_ns.shape)[:] = t_ns
    np.memmap(d / "events.dat.xyp", dtype=np.int16, mode="w+", shape=xyp.shape)[:] = xyp

    frame_ms = np.arange(0, duration_ms + 1, frame_period_ms)
    frame_t_ns = base_ns + frame_ms.astype(np.int64) * 1_000_000
    index = {}
    (d / "index").mkdir(exist_ok=True)
    for interval in ddd17.INDEX_INTERVALS_MS:
        rows = np.stack([frame_t_ns, np.searchsorted(t_ns, frame_t_ns, side="left"),
                         np.searchsorted(t_ns, frame_t_ns - interval * 1_000_000, side="left")], 1)
        index[interval] = rows.astype(np.int64)
        np.save(d / "index" / f"index_{interval}ms.npy", index[interval])

    frames = []
    for j, ms in enumerate(frame_ms):
        lab19, inten = street_scene(u, v, ms * 1e-3)
        grey = np.clip(inten * 255, 0, 255).astype(np.uint8)
        frames.append(grey)
        _write_png(d / "imgs" / f"img_{j + 1:08d}.png", grey)
    numbers = np.nonzero(frame_ms >= first_label_ms)[0] + 1
    labels = []
    for number in numbers:
        lab19, _ = street_scene(u, v, frame_ms[number - 1] * 1e-3)
        lab6 = map_labels(map_labels(lab19, FIXTURE_19_TO_11), DSEC11_TO_DDD17)[:ddd17.LABEL_HEIGHT]
        labels.append(lab6)
        _write_png(d / "segmentation_masks" / f"segmentation_{number:08d}.png", lab6)
    return DDD17Fixture(d, t_ns, xyp, index, numbers, np.stack(labels), np.stack(frames))


__all__ = ["street_scene", "render_rgb", "simulate_events", "fixture_rectify_map", "fixture_calibration",
           "write_dsec_sequence", "write_ddd17_directory", "DSECFixture", "DDD17Fixture", "FIXTURE_19_TO_11"]
