"""DDD17-Seg in the processed format of ESS: memory-mapped events, index files, masks, frames.

DDD17 (Binas et al., 2017) was recorded with a DAVIS346: one 346x260 sensor giving both events
and grey frames, so the two are pixel-aligned and need no homography. Ev-SegNet (Alonso &
Murillo, 2019) labelled it with 6 classes (0 flat, 1 background, 2 object, 3 vegetation,
4 human, 5 vehicle; 255 ignore). ESS distributes it as one folder per recording::

    dir*/events.dat.t             int64 memmap (N,): event time, nanoseconds
    dir*/events.dat.xyp           int16 memmap (N, 3): x, y, p with p in {0, 1}
    dir*/index/index_{10,50,250}ms.npy   (M, 3) rows (t_ns, event_idx, event_idx_before):
                                  frame j (1-based file number j+1) at t_ns; event_idx is the first
                                  event at or after it; event_idx_before the first event of the
                                  10 / 50 / 250 ms before it
    dir*/segmentation_masks/segmentation_XXXXXXXX.png   346x200 class ids (top 200 rows)
    dir*/video.mp4                grey frames; ESS unpacks them with
                                  ``ffmpeg -i video.mp4 imgs/img_%08d.png``
    dir*/imgs/img_XXXXXXXX.png    what this loader reads (the ffmpeg output above)

Label file ``segmentation_XXXXXXXX.png`` belongs to index row ``XXXXXXXX - 1``. An ESS sample is
the last 20 x 32 000 events before that row's event index, made into a voxel grid on the
260x346 sensor, resized bilinearly (``align_corners=True``) to 260x352 and cropped to its top
200 rows: 352x200. The label is resized (nearest, cv2's rule) to 352x200.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import torch

from .. import events as E
from ..encodings import voxel_grid
from .dsec import read_png

HEIGHT, WIDTH = 260, 346
"""DAVIS346 sensor (rows, columns)."""
LABEL_HEIGHT = 200
"""Ev-SegNet's labels cover the top 200 rows."""
ESS_HEIGHT, ESS_WIDTH = 200, 352
"""Grid ESS trains on: width resized 346 -> 352, bottom 60 of the 260 rows dropped."""
EVENTS_PER_CHUNK = 32_000
"""ESS builds one voxel chunk from this many events (it stacks 20)."""
INDEX_INTERVALS_MS = (10, 50, 250)
NUM_CLASSES = 6
ESS_SPLIT_POSITIONS = {"train": (0, 2, 3, 5, 6), "valid": (1,), "test": (4,)}
"""ESS splits the *sorted* ``dir*`` folders by position (its ddd17 loader's get_split)."""

_MASK_RE = re.compile(r"(\d+)\.png$")


def split_dirs(root, split: str = "all") -> list[Path]:
    """The ``dir*`` folders of ``root`` for ESS's split (``'train'``, ``'valid'``, ``'test'``, ``'all'``).

    Taught in notebook 06b.
    """
    root = Path(root)
    dirs = sorted(d for d in root.glob("dir*") if d.is_dir())
    if not dirs:
        raise FileNotFoundError(f"no DDD17 recordings (folders named dir*) in {root}")
    if split == "all":
        return dirs
    if split not in ESS_SPLIT_POSITIONS:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(ESS_SPLIT_POSITIONS)} or 'all'")
    need = max(ESS_SPLIT_POSITIONS[split]) + 1
    if len(dirs) < need:
        raise ValueError(f"ESS's {split!r} split takes sorted positions {ESS_SPLIT_POSITIONS[split]} "
                         f"of the dir* folders, but {root} has only {len(dirs)}: {[d.name for d in dirs]}")
    return [dirs[i] for i in ESS_SPLIT_POSITIONS[split]]


def load_events_memmap(directory) -> tuple[np.ndarray, np.ndarray]:
    """Memory-map ``events.dat.t`` (N,) int64 ns and ``events.dat.xyp`` (N, 3) int16."""
    d = Path(directory)
    t_file, xyp_file = d / "events.dat.t", d / "events.dat.xyp"
    for f in (t_file, xyp_file):
        if not f.is_file():
            raise FileNotFoundError(f"DDD17 events file {f} does not exist")
    t_size, xyp_size = t_file.stat().st_size, xyp_file.stat().st_size
    if t_size % 8:
        raise ValueError(f"{t_file} has {t_size} bytes, not a multiple of 8 (int64): truncated file")
    n = t_size // 8
    if xyp_size != n * 6:
        raise ValueError(f"{xyp_file} has {xyp_size} bytes but {t_file} holds {n} events, which need "
                         f"{n * 6} bytes (3 x int16 each): one of them is truncated")
    if n == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int16)
    t = np.memmap(t_file, dtype=np.int64, mode="r", shape=(n,))
    xyp = np.memmap(xyp_file, dtype=np.int16, mode="r", shape=(n, 3))
    return t, xyp


def resize_nearest_cv2(labels: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-neighbour resize with OpenCV's INTER_NEAREST rule, ``src = floor(dst * src_n / dst_n)``.

    ESS resizes DDD17 masks with cv2; this reproduces it without needing OpenCV.
    """
    h, w = labels.shape[:2]
    rows = np.minimum((np.arange(height) * (h / height)).astype(np.intp), h - 1)
    cols = np.minimum((np.arange(width) * (w / width)).astype(np.intp), w - 1)
    return labels[rows[:, None], cols[None, :]]


def resize_bilinear_align_corners(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """Bilinear resize with ``align_corners=True`` (corner pixels map to corner pixels), float32."""
    img = np.asarray(img, np.float32)
    h, w = img.shape[:2]
    ry = np.linspace(0, h - 1, height) if height > 1 else np.zeros(1)
    rx = np.linspace(0, w - 1, width) if width > 1 else np.zeros(1)
    y0 = np.floor(ry).astype(np.intp)
    x0 = np.floor(rx).astype(np.intp)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    wy = (ry - y0).reshape((-1, 1) + (1,) * (img.ndim - 2))
    wx = (rx - x0).reshape((1, -1) + (1,) * (img.ndim - 2))
    top = img[y0][:, x0] * (1 - wx) + img[y0][:, x1] * wx
    bottom = img[y1][:, x0] * (1 - wx) + img[y1][:, x1] * wx
    return (top * (1 - wy) + bottom * wy).astype(np.float32)


def ess_x(x: np.ndarray) -> np.ndarray:
    """Sensor column 0..345 -> nearest column 0..351 of ESS's 352-wide grid (align_corners)."""
    return np.floor(np.asarray(x, float) * (ESS_WIDTH - 1) / (WIDTH - 1) + 0.5).astype(np.uint16)


class DDD17Directory:
    """One processed DDD17-Seg recording (a ``dir*`` folder). Taught in notebook 06b.

    Parameters
    ----------
    path : str or Path
        The recording folder.
    index_interval_ms : 10, 50 or 250
        Which index file to read (ESS reads ``index_50ms.npy`` for fixed-count windows: the
        first two columns are the same in all three).
    """

    def __init__(self, path, index_interval_ms: int = 50):
        self.dir = Path(path)
        if not self.dir.is_dir():
            raise FileNotFoundError(f"DDD17 recording folder {self.dir} does not exist")
        if index_interval_ms not in INDEX_INTERVALS_MS:
            raise ValueError(f"index_interval_ms must be one of {INDEX_INTERVALS_MS}, got {index_interval_ms}")
        self.name = self.dir.name
        self.t_ns, self.xyp = load_events_memmap(self.dir)
        self.num_events = len(self.t_ns)
        index_file = self.dir / "index" / f"index_{index_interval_ms}ms.npy"
        if not index_file.is_file():
            raise FileNotFoundError(f"DDD17 index file {index_file} does not exist")
        self.index = np.load(index_file)
        if self.index.ndim != 2 or self.index.shape[1] != 3:
            raise ValueError(f"{index_file} must have rows (t_ns, event_idx, event_idx_before), "
                             f"shape (M, 3); got {self.index.shape}")
        if self.index[:, 1].max(initial=0) > self.num_events:
            raise ValueError(f"{index_file} points at event {int(self.index[:, 1].max())} but the "
                             f"events files hold {self.num_events}: truncated events?")
        self.mask_paths, self.mask_rows = self._find_masks()

    def _find_masks(self):
        folder = self.dir / "segmentation_masks"
        pngs = sorted(folder.glob("*.png")) if folder.is_dir() else []
        if not pngs:
            zipped = self.dir / "segmentation_masks.zip"
            hint = f" (unzip {zipped} first)" if zipped.exists() else ""
            raise FileNotFoundError(f"no segmentation masks in {folder}{hint}")
        rows = []
        for p in pngs:
            m = _MASK_RE.search(p.name)
            if m is None:
                raise ValueError(f"mask {p.name} has no frame number (expected segmentation_XXXXXXXX.png)")
            rows.append(int(m.group(1)) - 1)  # file numbers are 1-based, index rows 0-based
        rows = np.asarray(rows, np.int64)
        bad = rows[(rows < 0) | (rows >= len(self.index))]
        if len(bad):
            raise ValueError(f"{len(bad)} masks have frame numbers outside the index's {len(self.index)} "
                             f"rows (first: {int(bad[0]) + 1}): labels without timestamps")
        return [str(p) for p in pngs], rows

    def __len__(self) -> int:
        """Number of labelled frames."""
        return len(self.mask_paths)

    def __repr__(self) -> str:
        return f"DDD17Directory({self.name!r}, {len(self)} labels, {self.num_events} events)"

    # -- per label -----------------------------------------------------------------
    def label(self, k: int) -> np.ndarray:
        """Mask ``k`` as stored: uint8 (200, 346)."""
        lab = read_png(self.mask_paths[k])
        if lab.ndim == 3:  # some copies store the id in all three channels
            lab = lab[..., 0]
        if lab.shape != (LABEL_HEIGHT, WIDTH):
            raise ValueError(f"{self.mask_paths[k]}: DDD17-Seg masks are {WIDTH}x{LABEL_HEIGHT}, got "
                             f"{lab.shape[1]}x{lab.shape[0]}")
        return lab.astype(np.uint8)

    def label_timestamp_ns(self, k: int) -> int:
        return int(self.index[self.mask_rows[k], 0])

    def label_timestamp_us(self, k: int) -> int:
        """The label time in µs, rounded up so every window event is strictly earlier."""
        return -(-self.label_timestamp_ns(k) // 1000)

    def events_before(self, k: int, num_events: int = EVENTS_PER_CHUNK) -> np.ndarray:
        """The ``num_events`` events before label ``k`` (full 346x260 sensor, t in µs, p ±1)."""
        if num_events < 0:
            raise ValueError(f"num_events must be >= 0, got {num_events}")
        i1 = int(self.index[self.mask_rows[k], 1])
        i0 = max(0, i1 - num_events)
        t_us = np.asarray(self.t_ns[i0:i1]) // 1000  # ns -> µs, floor keeps the order
        xyp = np.asarray(self.xyp[i0:i1])
        p = xyp[:, 2]
        if p.size and not np.isin(np.unique(p), (0, 1)).all():
            raise ValueError(f"{self.dir}/events.dat.xyp: p must be 0/1, found {np.unique(p)[:6].tolist()}")
        return E.make_events(xyp[:, 0], xyp[:, 1], t_us, 2 * p.astype(np.int8) - 1,
                             height=HEIGHT, width=WIDTH)

    def frame_path(self, k: int) -> Path:
        """``imgs/img_XXXXXXXX.png`` with the mask's number (ffmpeg numbers frames from 1)."""
        number = self.mask_rows[k] + 1
        p = self.dir / "imgs" / f"img_{number:08d}.png"
        if not p.is_file():
            video = self.dir / "video.mp4"
            hint = (f"; unpack {video} with `mkdir -p {self.dir}/imgs && ffmpeg -i {video} "
                    f"{self.dir}/imgs/img_%08d.png`") if video.exists() else ""
            raise FileNotFoundError(f"frame {p} does not exist{hint}")
        return p

    def frame(self, k: int) -> np.ndarray:
        """Grey frame of label ``k``: uint8 (260, 346)."""
        img = read_png(self.frame_path(k), "L")
        if img.shape != (HEIGHT, WIDTH):
            raise ValueError(f"{self.frame_path(k)}: DDD17 frames are {WIDTH}x{HEIGHT}, got {img.shape[::-1]}")
        return img

    # -- ESS representation ----------------------------------------------------------
    def sample(self, k: int, num_events: int = EVENTS_PER_CHUNK, num_bins: int = 5) -> dict:
        """ESS's DDD17 input: a voxel grid (num_bins, 200, 352) and the label (200, 352).

        The voxel grid is built on the 260x346 sensor, resized bilinearly with corners aligned
        to 260x352 and cropped to the top 200 rows, as ESS does.
        """
        ev = self.events_before(k, num_events)
        vox = voxel_grid(ev, num_bins, HEIGHT, WIDTH)
        vox = torch.nn.functional.interpolate(vox[None].float(), size=(HEIGHT, ESS_WIDTH),
                                              mode="bilinear", align_corners=True)[0]
        return {"voxel": vox[:, :ESS_HEIGHT], "events": ev,
                "labels": resize_nearest_cv2(self.label(k), ESS_HEIGHT, ESS_WIDTH),
                "timestamp_us": self.label_timestamp_us(k)}

    def ess_events(self, k: int, num_events: int = EVENTS_PER_CHUNK) -> np.ndarray:
        """The window on ESS's 352x200 grid: top 200 rows kept, columns mapped 346 -> 352."""
        ev = self.events_before(k, num_events)
        ev = ev[ev["y"] < ESS_HEIGHT].copy()
        ev["x"] = ess_x(ev["x"])
        return ev

    def ess_frame(self, k: int) -> np.ndarray:
        """Grey frame on ESS's grid as RGB: uint8 (200, 352, 3)."""
        grey = resize_bilinear_align_corners(self.frame(k), HEIGHT, ESS_WIDTH)[:ESS_HEIGHT]
        grey = np.clip(np.rint(grey), 0, 255).astype(np.uint8)
        return np.repeat(grey[..., None], 3, axis=2)

    def ess_label(self, k: int) -> np.ndarray:
        return resize_nearest_cv2(self.label(k), ESS_HEIGHT, ESS_WIDTH)


__all__ = ["HEIGHT", "WIDTH", "LABEL_HEIGHT", "ESS_HEIGHT", "ESS_WIDTH", "EVENTS_PER_CHUNK", "NUM_CLASSES",
           "ESS_SPLIT_POSITIONS", "split_dirs", "load_events_memmap", "resize_nearest_cv2",
           "resize_bilinear_align_corners", "ess_x", "DDD17Directory"]
