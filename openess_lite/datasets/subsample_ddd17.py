"""A CPU-sized sample file from DDD17-Seg, ESS's processed format (what ``openess ddd17-subsample`` runs).

Same machinery as ``openess dsec-subsample`` (per-recording part files, resume, atomic merge;
see :mod:`.subsample`). Each sample lives on ESS's 352x200 grid: the last ``--events`` events
before the labelled frame (32 000 by default: one ESS chunk) with columns mapped 346 -> 352 and
the bottom 60 rows dropped, the grey frame resized the same way (stored as RGB), and the mask
resized with nearest neighbour. Frames and events come from one DAVIS346 sensor, so they are
aligned without a homography. ``--scale S`` shrinks further by an integer factor.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import ddd17
from .subsample import (Unit, _check_scale, build_subsample, downscale_events, downscale_frame,
                        downscale_labels, evenly_spaced)


def ddd17_units(dirs, *, per_sequence: int, num_events: int, scale: int) -> list[Unit]:
    """One :class:`Unit` per recording folder."""
    units = []
    for d in dirs:
        rec = ddd17.DDD17Directory(d)
        event_idx = rec.index[rec.mask_rows, 1]
        eligible = np.nonzero(event_idx >= num_events)[0]
        if len(eligible) == 0:
            raise ValueError(f"{rec.name}: no label has {num_events} events before it; lower --events")
        picks = evenly_spaced(eligible, per_sequence)
        units.append(Unit(rec.name, len(picks), _ddd17_samples(rec, picks, num_events, scale)))
    return units


def _ddd17_samples(rec, picks, num_events, scale):
    def generate():
        for k in picks:
            k = int(k)
            yield {"events": downscale_events(rec.ess_events(k, num_events), scale, ddd17.ESS_HEIGHT, ddd17.ESS_WIDTH),
                   "frame": downscale_frame(rec.ess_frame(k), scale),
                   "labels": downscale_labels(rec.ess_label(k), scale),
                   "timestamp_us": rec.label_timestamp_us(k)}
    return generate


def subsample_ddd17(root, out, *, per_sequence: int = 8, scale: int = 1, num_events: int = 32_000,
                    split: str = "all", work_dir=None, keep_parts: bool = False, progress: bool = True) -> Path:
    """Make a DDD17-Seg sample file from the ``dir*`` folders of ``root``. Returns the output path.

    Taught in notebook 06b.
    """
    _check_scale(scale)
    dirs = ddd17.split_dirs(root, split)
    units = ddd17_units(dirs, per_sequence=per_sequence, num_events=num_events, scale=scale)
    settings = {"per_sequence": per_sequence, "scale": scale, "events": num_events}
    return build_subsample(out, units, height=ddd17.ESS_HEIGHT // scale, width=ddd17.ESS_WIDTH // scale,
                           dataset="ddd17", class_set="ddd17", settings=settings, work_dir=work_dir,
                           keep_parts=keep_parts, progress=progress)


__all__ = ["subsample_ddd17", "ddd17_units"]
