"""The bundled synthetic split: where it lives, how to load it, and its location-prior baseline.

``data/synthetic/train.h5`` and ``test.h5`` are sample files (layout in
:mod:`openess_lite.datasets.samples`) made by ``openess synth`` from disjoint scene seeds;
``manifest.json`` says how. Set the environment variable ``OPENESS_DATA_DIR`` to read splits
from another folder (e.g. a larger split made with ``openess synth --out DIR``).

The **location prior** is the baseline every zero-shot number is compared with: predict, at
each pixel, the class most often seen at that pixel in the training labels. In driving scenes
it is not a bad guess (road at the bottom, sky at the top), so a method that does not beat it
has learned nothing about what the pixels *show*.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from .labels import (DDD17_NAMES, DSEC11_NAMES, DSEC11_TO_DDD17, IGNORE_INDEX, confusion_matrix, map_labels,
                     metrics_from_confusion)
from .samples import EventSegDataset

SPLITS = ("train", "test")
_BUNDLED_DIR = Path(__file__).resolve().parents[2] / "data" / "synthetic"


def data_dir() -> Path:
    """Folder of the synthetic split: ``$OPENESS_DATA_DIR`` if set, else the bundled ``data/synthetic``."""
    env = os.environ.get("OPENESS_DATA_DIR")
    return Path(env) if env else _BUNDLED_DIR


def split_path(name: str = "train") -> Path:
    """Path of the ``'train'`` or ``'test'`` sample file; ``FileNotFoundError`` if it is missing.

    Taught in notebook 02.
    """
    if name not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {name!r}")
    path = data_dir() / f"{name}.h5"
    if not path.exists():
        where = "OPENESS_DATA_DIR" if os.environ.get("OPENESS_DATA_DIR") else "the bundled data folder"
        raise FileNotFoundError(
            f"synthetic split {path} not found (looked in {where}); generate it with "
            + (f"`openess synth --out {path.parent}`" if os.environ.get("OPENESS_DATA_DIR") else
               "`openess synth --force` (--force: it writes into the kit's data/ folder)"))
    return path


class SyntheticDataset(EventSegDataset):
    """:class:`EventSegDataset` over a synthetic split, optionally in DDD17-Seg's 6 classes.

    Items are those of :class:`EventSegDataset` (``input`` or ``events``, ``image``,
    ``labels``, ``index``) plus ``colour`` and ``subtype`` int64 ``(H, W)`` attribute maps
    (255 = none). With ``to_ddd17=True`` labels are mapped by ``labels.DSEC11_TO_DDD17``.
    """

    def __init__(self, path, encode=None, *, to_ddd17: bool = False):
        super().__init__(path, encode)
        self.to_ddd17 = bool(to_ddd17)
        self.class_names = DDD17_NAMES if to_ddd17 else DSEC11_NAMES
        attrs = self.samples.attrs
        self.colour_names = tuple(attrs.get("colour_names", ()))
        self.subtype_names = tuple(attrs.get("subtype_names", ()))

    def __getitem__(self, i: int) -> dict:
        item = super().__getitem__(i)
        s = self.samples.file
        if self.to_ddd17:
            item["labels"] = torch.from_numpy(to_ddd17(item["labels"].numpy()).astype(np.int64))
        for key in ("colour", "subtype"):
            if key in s:
                item[key] = torch.from_numpy(s[key][item["index"]].astype(np.int64))
        return item


def load_split(name: str = "train", encode=None, *, to_ddd17: bool = False) -> SyntheticDataset:
    """The synthetic ``'train'`` or ``'test'`` split as a dataset (see :class:`SyntheticDataset`)."""
    return SyntheticDataset(split_path(name), encode, to_ddd17=to_ddd17)


def to_ddd17(labels: np.ndarray) -> np.ndarray:
    """Map DSEC-11 label ids to DDD17-Seg's 6 classes (flat, background, object, vegetation, human, vehicle)."""
    return map_labels(labels, DSEC11_TO_DDD17)


# ------------------------------------------------------------------------ location prior
def location_prior(train_labels: np.ndarray, num_classes: int = 11,
                   ignore_index: int = IGNORE_INDEX) -> np.ndarray:
    """The majority training class at every pixel.

    Parameters
    ----------
    train_labels : numpy.ndarray, (N, H, W) integer
        Training label maps; ``ignore_index`` pixels are not counted.
    num_classes : int
        Ids run ``0 .. num_classes - 1``; any other id (but ``ignore_index``) is an error.

    Returns
    -------
    numpy.ndarray, (H, W) uint8
        Ties go to the smallest class id; a pixel never labelled gets ``ignore_index``.
    """
    y = np.asarray(train_labels)
    if y.ndim != 3 or y.shape[0] == 0:
        raise ValueError(f"train_labels must be (N, H, W) with N >= 1, got shape {y.shape}")
    y = y.astype(np.int64)
    valid = y != ignore_index
    if ((y[valid] < 0) | (y[valid] >= num_classes)).any():
        raise ValueError(f"train_labels hold ids outside 0..{num_classes - 1} (besides {ignore_index})")
    N, H, W = y.shape
    flat = np.where(valid, y, num_classes).reshape(N, H * W)  # ignored pixels vote for a dummy class
    votes = np.zeros((num_classes + 1, H * W), np.int64)
    np.add.at(votes, (flat, np.broadcast_to(np.arange(H * W), flat.shape)), 1)
    votes = votes[:num_classes]
    prior = votes.argmax(axis=0).astype(np.uint8)
    prior[votes.sum(axis=0) == 0] = ignore_index
    return prior.reshape(H, W)


def location_prior_report(train_labels: np.ndarray, test_labels: np.ndarray,
                          class_names=DSEC11_NAMES) -> dict:
    """The location prior fitted on ``train_labels`` and scored on ``test_labels``, both (N, H, W).

    Returns ``{"miou", "acc", "iou": {class name: IoU or None}, "ddd17": {...the same in 6 classes}}``,
    in percent like :mod:`openess_lite.evaluate` and the paper's tables.
    """
    out = {}
    for key, tr, te, names in (("dsec11", train_labels, test_labels, class_names),
                               ("ddd17", to_ddd17(train_labels), to_ddd17(test_labels),
                               DDD17_NAMES)):
        prior = np.broadcast_to(location_prior(tr, len(names)), np.shape(te))
        te = np.where(prior == IGNORE_INDEX, IGNORE_INDEX, te)   # a pixel no training label covered: not scored
        m = metrics_from_confusion(confusion_matrix(prior, te, len(names)))
        out[key] = {"miou": m["miou"], "acc": m["acc"],
                    "iou": {n: (None if np.isnan(v) else round(v, 2)) for n, v in zip(names, m["iou"])}}
    report = dict(out["dsec11"])
    report["ddd17"] = out["ddd17"]
    return report


__all__ = ["SPLITS", "data_dir", "split_path", "load_split", "SyntheticDataset", "to_ddd17",
           "location_prior", "confusion_matrix", "metrics_from_confusion", "location_prior_report"]
