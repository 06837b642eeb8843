"""Align a DSEC RGB frame with the event camera: the infinite-depth homography.

OpenESS distils CLIP features of the *frame* into the *event* network pixel by pixel, so each
event pixel needs the frame pixel that saw the same point. DSEC's frame camera (cam1) sits a few
centimetres beside the left event camera (cam0). For a point infinitely far away the
translation between them does not matter, only the rotation, and the map from a rectified event
pixel ``p0`` to the rectified frame pixel ``p1`` is a homography::

    p1 ~ H p0,    H = K_rect1 · R_rect1 · R_10 · R_rect0ᵀ · K_rect0⁻¹

read right to left: back-project the rectified event pixel to a ray (K_rect0⁻¹), undo the event
camera's rectifying rotation (R_rect0ᵀ: rectified cam0 -> cam0), rotate into the frame camera
(R_10, the rotation part of T_10, which maps cam0 coordinates to cam1), apply the frame's
rectifying rotation (R_rect1) and project with the rectified frame intrinsics (K_rect1).
ESS evaluates this per event pixel and resamples the frame (bicubic), producing the
``images/left/ev_inf`` frames.

**It is an approximation.** A point at depth Z is displaced by about ``f · b / Z`` pixels
(baseline b): with the DSEC rig, near objects (a car a few metres away) misalign by several
pixels, while the road far ahead and the sky line up. The frame camera also sees less of the
scene below the bonnet, so the bottom rows of the aligned frame can be empty (black); DSEC's
maintainers point out both in the public discussions of the ESS and DSEC repositories.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from scipy.ndimage import map_coordinates


def load_calibration(path) -> dict:
    """Read ``calibration/cam_to_cam.yaml`` into a dict (needs pyyaml)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file {path} does not exist (DSEC ships it as "
                                "<seq>/calibration/cam_to_cam.yaml)")
    with open(path) as fh:
        calib = yaml.safe_load(fh)
    _check_calibration(calib, path)
    return calib


def _check_calibration(calib: dict, where="calibration") -> None:
    need = {"intrinsics": ("camRect0", "camRect1"), "extrinsics": ("R_rect0", "R_rect1", "T_10")}
    missing = [f"{sec}/{k}" for sec, keys in need.items() for k in keys
               if not isinstance(calib, dict) or k not in (calib.get(sec) or {})]
    if missing:
        raise ValueError(f"{where} lacks {missing}: expected DSEC's cam_to_cam.yaml layout")


def camera_matrix(intrinsics) -> np.ndarray:
    """``[fx, fy, cx, cy]`` (DSEC's ``camera_matrix`` entry) -> the 3x3 matrix K."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def event_to_frame_homography(calib: dict) -> np.ndarray:
    """H (3, 3) mapping rectified event pixels (x, y, 1) to rectified frame pixels (up to scale)."""
    _check_calibration(calib)
    intr, extr = calib["intrinsics"], calib["extrinsics"]
    K0 = camera_matrix(intr["camRect0"]["camera_matrix"])
    K1 = camera_matrix(intr["camRect1"]["camera_matrix"])
    R_rect0 = np.asarray(extr["R_rect0"], float)
    R_rect1 = np.asarray(extr["R_rect1"], float)
    R_10 = np.asarray(extr["T_10"], float)[:3, :3]  # translation dropped: depth -> infinity
    return K1 @ R_rect1 @ R_10 @ R_rect0.T @ np.linalg.inv(K0)


def apply_homography(H: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map pixel coordinates through H (with the perspective divide); float arrays like x."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    u = H[0, 0] * x + H[0, 1] * y + H[0, 2]
    v = H[1, 0] * x + H[1, 1] * y + H[1, 2]
    w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    return u / w, v / w


def align_frame(frame: np.ndarray, H: np.ndarray, height: int = 480, width: int = 640, *,
                order: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Warp a rectified frame into the rectified event camera, one sample per event pixel.

    Parameters
    ----------
    frame : ndarray (Hf, Wf, 3) or (Hf, Wf), uint8
        Rectified frame-camera image.
    H : ndarray (3, 3)
        :func:`event_to_frame_homography`.
    height, width : int
        Event-camera resolution of the output.
    order : int
        Interpolation: 1 bilinear, 3 bicubic (ESS's choice).

    Returns
    -------
    aligned : uint8 (height, width, 3) (or (height, width) for a grey frame)
        Black where the event pixel's ray falls outside the frame.
    valid : bool (height, width)
        True where the ray lands inside the frame.
    """
    frame = np.asarray(frame)
    if frame.ndim not in (2, 3) or frame.dtype != np.uint8:
        raise ValueError(f"frame must be uint8 (H, W[, C]), got {frame.dtype} {frame.shape}")
    if order not in (0, 1, 3):
        raise ValueError(f"order must be 0 (nearest), 1 (bilinear) or 3 (bicubic), got {order}")
    ys, xs = np.mgrid[0:height, 0:width]
    u, v = apply_homography(H, xs, ys)
    hf, wf = frame.shape[:2]
    valid = (u >= -0.5) & (u <= wf - 0.5) & (v >= -0.5) & (v <= hf - 0.5)
    coords = np.stack([v, u])  # map_coordinates wants (row, column)
    channels = frame[..., None] if frame.ndim == 2 else frame
    out = np.empty((height, width, channels.shape[2]), np.uint8)
    for c in range(channels.shape[2]):
        plane = map_coordinates(channels[..., c].astype(np.float32), coords, order=order,
                                mode="nearest", prefilter=order > 1)
        out[..., c] = np.clip(np.rint(plane), 0, 255).astype(np.uint8)
    out[~valid] = 0
    return (out[..., 0] if frame.ndim == 2 else out), valid


# ------------------------------------------------- synthetic calibrations ----

def rotation(axis: str, degrees: float) -> np.ndarray:
    """Right-handed rotation matrix (3, 3) about camera axis ``'x'``, ``'y'`` or ``'z'``."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")


def make_calibration(K_rect0, K_rect1, *, R_10=None, R_rect0=None, R_rect1=None,
                     t_10=(-0.05, 0.0, 0.0), event_resolution=(640, 480),
                     frame_resolution=(1440, 1080)) -> dict:
    """A cam_to_cam dict in DSEC's layout (only the entries the alignment reads, plus resolutions).

    ``K_*`` are ``[fx, fy, cx, cy]``; rotations default to identity; ``t_10`` (metres) is
    stored but, at infinite depth, does not enter the homography.
    """
    eye = np.eye(3)
    T_10 = np.eye(4)
    T_10[:3, :3] = eye if R_10 is None else np.asarray(R_10, float)
    T_10[:3, 3] = t_10
    as_list = lambda m: np.asarray(m, float).tolist()  # noqa: E731  (plain lists: yaml-friendly)
    return {
        "intrinsics": {
            "camRect0": {"camera_matrix": [float(v) for v in K_rect0], "resolution": list(event_resolution)},
            "camRect1": {"camera_matrix": [float(v) for v in K_rect1], "resolution": list(frame_resolution)},
        },
        "extrinsics": {"R_rect0": as_list(eye if R_rect0 is None else R_rect0),
                       "R_rect1": as_list(eye if R_rect1 is None else R_rect1),
                       "T_10": as_list(T_10)},
    }


def write_calibration(path, calib: dict) -> Path:
    """Write a calibration dict as YAML (the layout of DSEC's cam_to_cam.yaml)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        yaml.safe_dump(calib, fh, default_flow_style=None, sort_keys=False)
    return path


__all__ = ["load_calibration", "camera_matrix", "event_to_frame_homography", "apply_homography",
           "align_frame", "rotation", "make_calibration", "write_calibration"]
