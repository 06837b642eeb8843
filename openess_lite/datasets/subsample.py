"""A CPU-sized sample file from a DSEC-Semantic download (what ``openess dsec-subsample`` runs).

For each sequence, ``--per-sequence N`` labelled timestamps are picked, evenly spread over the
labels that have at least ``--events`` events before them (ESS drops the first labels of every
sequence for the same reason). Each becomes one sample of the kit's shared sample layout
(:mod:`openess_lite.datasets.samples`): the last ``--events`` events before the label time,
rectified and cropped to the 640x440 label frame; the nearest RGB frame warped into the event
camera (:mod:`.align`); the label map. ``--scale S`` shrinks all three by an integer factor
(events: ``x // S``; frames: mean over S x S blocks; labels: the block's centre pixel), so
``--scale 4`` gives 160x110 samples that train in minutes on a laptop.

Resuming: each sequence is written to its own part file in ``<out>.parts/`` (atomically, via
:class:`SampleWriter`), and a rerun skips sequences whose part is complete and was made with the
same settings. The parts are merged into ``--out`` at the end (again through a temporary file
renamed when complete), so an interrupted run never leaves a half-written output behind.

The machinery (parts, resume, merge, downscaling) is shared with DDD17-Seg (:mod:`.subsample_ddd17`).
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
from tqdm.auto import tqdm

from . import dsec
from .samples import SampleFile, SampleWriter, check_sample_file


# ---------------------------------------------------------------- downscale ----

def evenly_spaced(candidates, n: int) -> np.ndarray:
    """``n`` entries of ``candidates`` spread evenly from first to last (all of them if fewer)."""
    candidates = np.asarray(candidates)
    if n <= 0:
        raise ValueError(f"the number of samples per sequence must be positive, got {n}")
    if len(candidates) <= n:
        return candidates
    picks = np.unique(np.round(np.linspace(0, len(candidates) - 1, n)).astype(np.int64))
    return candidates[picks]


def downscale_events(ev: np.ndarray, scale: int, height: int, width: int) -> np.ndarray:
    """Events on a grid ``scale`` times coarser: ``x // scale``, ``y // scale`` (partial edge blocks dropped)."""
    _check_scale(scale)
    if scale == 1:
        return ev
    h, w = height // scale, width // scale
    out = ev.copy()
    out["x"] //= scale
    out["y"] //= scale
    return out[(out["x"] < w) & (out["y"] < h)]


def downscale_frame(frame: np.ndarray, scale: int) -> np.ndarray:
    """Mean over ``scale x scale`` blocks (an anti-aliased shrink), uint8 (H // s, W // s[, C])."""
    _check_scale(scale)
    if scale == 1:
        return frame
    h, w = frame.shape[0] // scale, frame.shape[1] // scale
    blocks = frame[: h * scale, : w * scale].astype(np.float32)
    blocks = blocks.reshape((h, scale, w, scale) + frame.shape[2:])
    return np.clip(np.rint(blocks.mean(axis=(1, 3))), 0, 255).astype(np.uint8)


def downscale_labels(labels: np.ndarray, scale: int) -> np.ndarray:
    """Nearest neighbour: each output pixel takes its block's centre label (no class mixing)."""
    _check_scale(scale)
    if scale == 1:
        return labels
    h, w = labels.shape[0] // scale, labels.shape[1] // scale
    return labels[scale // 2::scale, scale // 2::scale][:h, :w].copy()


def _check_scale(scale) -> None:
    if int(scale) != scale or scale < 1:
        raise ValueError(f"scale must be a whole number >= 1, got {scale}")


# ---------------------------------------------------- parts, resume, merge ----

@dataclass
class Unit:
    """One sequence to subsample: its name and a generator of samples.

    ``samples()`` yields dicts ``events, frame, labels, timestamp_us`` at the output resolution;
    it is called only when the sequence's part file has to be (re)built.
    """
    name: str
    count: int
    samples: Callable[[], Iterator[dict]]
    close: Callable[[], None] = lambda: None  # release the sequence's open files


def _part_is_done(part: Path, settings: dict) -> bool:
    try:
        check_sample_file(part)
    except (FileNotFoundError, ValueError):
        return False
    return SampleFile(part).attrs.get("settings") == json.dumps(settings, sort_keys=True)


def build_subsample(out, units: list[Unit], *, height: int, width: int, dataset: str, class_set: str,
                    settings: dict, work_dir=None, keep_parts: bool = False, progress: bool = True) -> Path:
    """Write one part file per unit (skipping finished ones), then merge them into ``out``.

    Returns the path of the finished sample file.
    """
    out = Path(out)
    work = Path(work_dir) if work_dir else out.with_name(out.name + ".parts")
    work.mkdir(parents=True, exist_ok=True)
    tag = json.dumps(settings, sort_keys=True)
    parts = []
    bar = tqdm(units, desc=f"{dataset} subsample", unit="seq", disable=not progress)
    for unit in bar:
        part = work / f"{unit.name}.h5"
        parts.append(part)
        if _part_is_done(part, settings):
            bar.write(f"{unit.name}: finished in an earlier run, kept ({part})")
            unit.close()
            continue
        try:
            with SampleWriter(part, height=height, width=width, dataset=dataset, class_set=class_set,
                              sequence_names=[unit.name], settings=tag) as w:
                for s in tqdm(unit.samples(), total=unit.count, desc=unit.name, unit="sample", leave=False,
                              disable=not progress):
                    w.add(s["events"], s["frame"], s["labels"], int(s["timestamp_us"]), sequence=0)
        finally:
            unit.close()
    names = [u.name for u in units]
    with SampleWriter(out, height=height, width=width, dataset=dataset, class_set=class_set,
                      sequence_names=names, settings=tag, source=f"openess {dataset}-subsample") as w:
        for k, part in enumerate(parts):
            with SampleFile(part) as pf:
                for i in range(len(pf)):
                    s = pf[i]
                    w.add(s["events"], s["frame"], s["labels"], s["timestamp_us"], sequence=k)
    if not keep_parts:
        shutil.rmtree(work, ignore_errors=True)
    return out


# ------------------------------------------------------------------- DSEC ----

def dsec_units(root, names, *, per_sequence: int, num_events: int, scale: int, num_classes: int = 11,
               frame_order: int = 3) -> list[Unit]:
    """One :class:`Unit` per DSEC sequence (opened to count eligible labels, read lazily)."""
    units = []
    for name in names:
        seq = dsec.DSECSequence(root, name, num_classes)
        counts = np.array([seq.events.index_at(t) for t in seq.labels.timestamps_us])
        eligible = np.nonzero(counts >= num_events)[0]
        if len(eligible) == 0:
            raise ValueError(f"{name}: no label has {num_events} events before it (the recording has "
                             f"{seq.events.num_events}); lower --events")
        picks = evenly_spaced(eligible, per_sequence)
        units.append(Unit(name, len(picks), _dsec_samples(seq, picks, num_events, scale, frame_order), seq.close))
    return units


def _dsec_samples(seq, picks, num_events, scale, frame_order):
    def generate():
        for i in picks:
            ev = seq.events_before(int(i), num_events)
            frame, _ = seq.aligned_frame(int(i), order=frame_order)
            yield {"events": downscale_events(ev, scale, dsec.LABEL_HEIGHT, dsec.WIDTH),
                   "frame": downscale_frame(frame, scale),
                   "labels": downscale_labels(seq.label(int(i)), scale),
                   "timestamp_us": seq.label_timestamp(int(i))}
    return generate


def _resolve_dsec_names(root, split: str, names) -> list[str]:
    if names:
        for n in names:
            dsec.split_of(n)  # unknown name -> ValueError listing the official ones
        return list(names)
    found, missing = [], []
    for n in dsec.sequences(split):
        try:
            dsec.find_sequence_dir(root, n)
            found.append(n)
        except FileNotFoundError:
            missing.append(n)
    if not found:
        raise FileNotFoundError(f"no DSEC-Semantic sequence of split {split!r} under {root} (looked for "
                                f"{', '.join(dsec.sequences(split))} in <root>/<name> and <root>/<split>/<name>)")
    if missing:
        print(f"note: {len(missing)} sequence(s) not downloaded, skipped: {', '.join(missing)}")
    return found


def subsample_dsec(root, out, *, per_sequence: int = 8, scale: int = 1, num_events: int = 100_000,
                   split: str = "all", sequences=None, num_classes: int = 11, work_dir=None,
                   keep_parts: bool = False, progress: bool = True) -> Path:
    """Make a DSEC-Semantic sample file; see the module docstring. Returns the output path. Taught in notebook 06b."""
    _check_scale(scale)
    names = _resolve_dsec_names(root, split, sequences)
    units = dsec_units(root, names, per_sequence=per_sequence, num_events=num_events, scale=scale,
                       num_classes=num_classes)
    settings = {"per_sequence": per_sequence, "scale": scale, "events": num_events, "classes": num_classes}
    return build_subsample(out, units, height=dsec.LABEL_HEIGHT // scale, width=dsec.WIDTH // scale,
                           dataset="dsec", class_set=f"dsec{num_classes}", settings=settings,
                           work_dir=work_dir, keep_parts=keep_parts, progress=progress)


__all__ = ["evenly_spaced", "downscale_events", "downscale_frame", "downscale_labels", "Unit",
           "build_subsample", "subsample_dsec"]
