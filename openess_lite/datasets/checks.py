"""The content of a sample file, checked before a run spends minutes on it.

:func:`~openess_lite.datasets.samples.check_sample_file` checks a file's *layout* (format, datasets,
lengths). :func:`check_split_content` checks what the samples *hold*, the way a training run or an
evaluation would read them, so that a bad sample is refused before the teacher cache is built,
naming the file, the sample and what to do:

* each window's events sorted by ``t``, polarity ``p`` in {-1, +1}, ``x < width`` and ``y < height``;
* every label an id of the file's class set or 255 (ignore);
* the file's class set one the kit knows.

:func:`check_train_test_pair` adds what a train / test pair must share (class set and resolution,
:func:`~openess_lite.datasets.samples.check_same_layout`). Every array is read once, in blocks of
samples, so memory stays bounded and the bundled train split (240 samples, 5 M events) takes well
under a second.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .labels import DATASETS, IGNORE_INDEX
from .samples import SAMPLE_FILE_REMEDY, check_same_layout, check_sample_file

BLOCK = 64
"""Samples read per block (their events, labels): memory is set by the block, not the file."""


def check_split_content(path) -> int:
    """Refuse a sample file whose samples a run could not use correctly; returns the sample count.

    Raises ``ValueError`` naming the file, the first bad sample (its index in the file), the
    problem and the remedy (:data:`~openess_lite.datasets.samples.SAMPLE_FILE_REMEDY`); the file's
    layout is checked first (:func:`~openess_lite.datasets.samples.check_sample_file`).
    """
    path = Path(path)
    check_sample_file(path)
    with h5py.File(path, "r") as f:
        class_set = str(f.attrs.get("class_set", "dsec11"))
        if class_set not in DATASETS:
            raise ValueError(f"sample file {path}: unknown class set {class_set!r} (expected one of "
                             f"{sorted(DATASETS)}); {SAMPLE_FILE_REMEDY}")
        num_classes = len(DATASETS[class_set][0])
        height, width = int(f.attrs["height"]), int(f.attrs["width"])
        offsets = f["events_offsets"][:]
        if (np.diff(offsets) < 0).any():
            i = int(np.argmax(np.diff(offsets) < 0))
            raise ValueError(f"sample file {path}: sample {i}: events_offsets decrease ({offsets[i]} then "
                             f"{offsets[i + 1]}); {SAMPLE_FILE_REMEDY}")
        n = len(offsets) - 1
        for s0 in range(0, n, BLOCK):
            s1 = min(n, s0 + BLOCK)
            _check_events(path, f, offsets, s0, s1, height, width)
            _check_labels(path, f["labels"][s0:s1], s0, num_classes, class_set)
    return n


def _problem(path, sample: int, what: str) -> ValueError:
    return ValueError(f"sample file {path}: sample {sample}: {what}; {SAMPLE_FILE_REMEDY}")


def _check_events(path, f: h5py.File, offsets: np.ndarray, s0: int, s1: int, height: int, width: int) -> None:
    """The events of samples ``s0 .. s1 - 1``: sorted within each window, p = ±1, inside the sensor."""
    e0, e1 = int(offsets[s0]), int(offsets[s1])
    if e1 == e0:
        return
    sample_of = lambda e: int(np.searchsorted(offsets, e0 + e, side="right")) - 1  # noqa: E731  event -> sample
    t = f["events/t"][e0:e1]
    starts = offsets[s0:s1] - e0                     # a window may start below the previous one's end
    decreasing = t[1:] < t[:-1]
    decreasing[starts[(starts > 0) & (starts < len(t))] - 1] = False
    if decreasing.any():
        e = int(np.argmax(decreasing))
        i = sample_of(e)
        raise _problem(path, i, f"its events are not sorted by t (event index {e0 + e - int(offsets[i]) + 1} "
                                f"of the window has t={int(t[e + 1])} after t={int(t[e])})")
    p = f["events/p"][e0:e1]
    bad = (p != 1) & (p != -1)
    if bad.any():
        e = int(np.argmax(bad))
        raise _problem(path, sample_of(e), f"polarity p={int(p[e])}, expected -1 or +1")
    for name, limit, side in (("x", width, "width"), ("y", height, "height")):
        v = f[f"events/{name}"][e0:e1]
        if v.max() >= limit:
            e = int(np.argmax(v >= limit))
            raise _problem(path, sample_of(e), f"{name} = {int(v[e])} is outside the sensor ({side} {limit})")


def _check_labels(path, labels: np.ndarray, s0: int, num_classes: int, class_set: str) -> None:
    """Every label of the block an id below ``num_classes`` or :data:`IGNORE_INDEX`."""
    bad = (labels >= num_classes) & (labels != IGNORE_INDEX)
    if bad.any():
        i = int(np.argmax(bad.reshape(len(labels), -1).any(axis=1)))
        value = int(labels[i][bad[i]][0])
        raise _problem(path, s0 + i, f"label {value} is not a class of {class_set!r} "
                                     f"(ids 0..{num_classes - 1}, {IGNORE_INDEX} = ignore)")


def check_train_test_pair(train_path, test_path=None) -> None:
    """The class sets and resolutions of a train / test pair compared
    (:func:`~openess_lite.datasets.samples.check_same_layout`, naming both files), then
    :func:`check_split_content` of each."""
    if test_path is not None:
        check_same_layout(train_path, test_path)
    check_split_content(train_path)
    if test_path is not None:
        check_split_content(test_path)


__all__ = ["check_split_content", "check_train_test_pair", "BLOCK"]
