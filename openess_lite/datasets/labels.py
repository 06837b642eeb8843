"""Class ids, names and colours of DSEC-Semantic (11 and 19 classes) and DDD17-Seg (6 classes).

Label maps are uint8 ``(H, W)`` arrays; :data:`IGNORE_INDEX` (255) marks pixels that no
metric and no loss looks at. Counting one label map against another (:func:`confusion_matrix`,
:func:`metrics_from_confusion`) lives here too, below every user: the location prior of the
data layer, :mod:`openess_lite.evaluate` (which documents the convention) and the recipes.
"""
from __future__ import annotations

import math

import numpy as np
import torch

IGNORE_INDEX = 255

DSEC11_NAMES = ("background", "building", "fence", "person", "pole", "road", "sidewalk",
                "vegetation", "car", "wall", "traffic-sign")
DSEC11_COLORS = np.array([
    [0, 0, 0], [70, 70, 70], [190, 153, 153], [220, 20, 60], [153, 153, 153], [128, 64, 128],
    [244, 35, 232], [107, 142, 35], [0, 0, 142], [102, 102, 156], [220, 220, 0]], np.uint8)

# DSEC-Semantic's 19-class labels follow Cityscapes' trainId order.
DSEC19_NAMES = ("road", "sidewalk", "building", "wall", "fence", "pole", "traffic light",
                "traffic sign", "vegetation", "terrain", "sky", "person", "rider", "car", "truck",
                "bus", "train", "motorcycle", "bicycle")
DSEC19_COLORS = np.array([
    [128, 64, 128], [244, 35, 232], [70, 70, 70], [102, 102, 156], [190, 153, 153],
    [153, 153, 153], [250, 170, 30], [220, 220, 0], [107, 142, 35], [152, 251, 152],
    [70, 130, 180], [220, 20, 60], [255, 0, 0], [0, 0, 142], [0, 0, 70], [0, 60, 100],
    [0, 80, 100], [0, 0, 230], [119, 11, 32]], np.uint8)

DDD17_NAMES = ("flat", "background", "object", "vegetation", "human", "vehicle")
DDD17_COLORS = np.array([
    [128, 64, 128], [70, 70, 70], [220, 220, 0], [107, 142, 35], [220, 20, 60], [0, 0, 142]], np.uint8)

# DSEC-11 id -> DDD17-6 id: flat = road + sidewalk; background = construction + sky;
# object = pole + sign; vegetation; human; vehicle.
DSEC11_TO_DDD17 = np.array([1, 1, 1, 4, 2, 0, 0, 3, 5, 1, 2], np.uint8)

DATASETS = {
    "dsec11": (DSEC11_NAMES, DSEC11_COLORS),
    "dsec19": (DSEC19_NAMES, DSEC19_COLORS),
    "ddd17": (DDD17_NAMES, DDD17_COLORS),
    "synthetic": (DSEC11_NAMES, DSEC11_COLORS),  # the synthetic world uses DSEC's 11 classes
}


def class_names(dataset: str) -> tuple[str, ...]:
    """Class names in id order for ``'dsec11'``, ``'dsec19'``, ``'ddd17'`` or ``'synthetic'``.

    Taught in notebook 07.
    """
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {sorted(DATASETS)}")
    return DATASETS[dataset][0]


def class_colors(dataset: str) -> np.ndarray:
    """Colour table ``(num_classes, 3)`` uint8 for a dataset name (see :func:`class_names`)."""
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; expected one of {sorted(DATASETS)}")
    return DATASETS[dataset][1]


def map_labels(labels: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Relabel with a lookup table (e.g. :data:`DSEC11_TO_DDD17`), keeping 255 as ignore."""
    labels = np.asarray(labels)
    lut = np.full(256, IGNORE_INDEX, np.uint8)
    lut[: len(table)] = table
    return lut[labels.astype(np.uint8)]


def colorize(labels: np.ndarray, dataset: str = "dsec11") -> np.ndarray:
    """RGB picture ``(H, W, 3)`` uint8 of a label map; ignored pixels are drawn white.

    Taught in notebooks 03, 04 and 06.
    """
    colors = class_colors(dataset)
    lut = np.full((256, 3), 255, np.uint8)
    lut[: len(colors)] = colors
    return lut[np.asarray(labels).astype(np.uint8)]


def _as_numpy_int(name: str, a) -> np.ndarray:
    if isinstance(a, torch.Tensor):
        a = a.detach().cpu().numpy()
    a = np.asarray(a)
    if a.dtype.kind not in "iu":
        raise ValueError(f"{name} must hold integer class ids, got dtype {a.dtype}")
    return a.astype(np.int64)


def confusion_matrix(pred, target, num_classes: int, ignore_index: int = IGNORE_INDEX) -> np.ndarray:
    """Count pixels by (true class, predicted class). Taught in notebook 07.

    Parameters
    ----------
    pred, target : array-like of int, same shape (any, e.g. ``(H, W)`` or ``(B, H, W)``)
        Predicted and ground-truth class ids (numpy arrays or torch tensors).
        ``pred`` must lie in ``[0, num_classes)``; ``target`` in ``[0, num_classes)`` or equal
        ``ignore_index``.
    num_classes : int
    ignore_index : int, default 255
        Target value of pixels that are not counted.

    Returns
    -------
    np.ndarray, int64, shape ``(num_classes, num_classes)``
        ``cm[i, j]`` = number of pixels of true class ``i`` predicted as ``j``.
    """
    if int(num_classes) < 1:
        raise ValueError(f"num_classes must be >= 1, got {num_classes}")
    num_classes = int(num_classes)
    pred = _as_numpy_int("pred", pred)
    target = _as_numpy_int("target", target)
    if pred.shape != target.shape:
        raise ValueError(f"pred and target must have the same shape, got {pred.shape} and {target.shape}")
    keep = target != ignore_index
    p, t = pred[keep], target[keep]
    if t.size and (t.min() < 0 or t.max() >= num_classes):
        raise ValueError(f"target ids must be in [0, {num_classes}) or {ignore_index} (ignore); "
                         f"found values in [{t.min()}, {t.max()}]")
    if p.size and (p.min() < 0 or p.max() >= num_classes):
        raise ValueError(f"pred ids must be in [0, {num_classes}); found values in [{p.min()}, {p.max()}]")
    # One bincount over the combined index t * C + p is the classic vectorised confusion matrix.
    return np.bincount(t * num_classes + p, minlength=num_classes ** 2).reshape(num_classes, num_classes)


def metrics_from_confusion(cm) -> dict:
    """mIoU, pixel accuracy and per-class IoU (all in percent) from a confusion matrix. Taught in notebook 07.

    Parameters
    ----------
    cm : array-like, shape ``(C, C)``
        ``cm[true, pred]`` pixel counts, as made by :func:`confusion_matrix`.

    Returns
    -------
    dict
        ``miou`` (float), ``acc`` (float), ``iou`` (list of C floats; ``NaN`` for a class absent
        from both target and prediction, which is excluded from ``miou``). ``miou`` and ``acc`` are
        ``NaN`` when the matrix is empty (no counted pixel).
    """
    cm = np.asarray(cm, dtype=np.float64)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1]:
        raise ValueError(f"confusion matrix must be square (C, C), got shape {cm.shape}")
    tp = np.diag(cm)
    union = cm.sum(axis=0) + cm.sum(axis=1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / np.where(union > 0, union, 1), np.nan) * 100.0
    present = ~np.isnan(iou)
    total = cm.sum()
    miou = float(iou[present].mean()) if present.any() else math.nan
    acc = float(tp.sum() / total * 100.0) if total > 0 else math.nan
    return {"miou": miou, "acc": acc, "iou": [float(v) for v in iou]}
