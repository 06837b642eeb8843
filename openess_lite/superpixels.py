"""Superpixels on the aligned frames, and *superevents*: the events that fall inside each one.

OpenESS's frame-to-event loss (F2E, :func:`openess_lite.losses.f2e_loss`) does not compare
frame and event features pixel by pixel: calibrated frames are first cut into ``M``
superpixels (SLIC, or SAM masks), and each superpixel's mean frame feature is the positive of
the mean event feature over the same pixels. The events inside a superpixel are a
*superevent*. The paper uses M = 100 on DSEC-Semantic and M = 25 on DDD17-Seg
(:data:`SUPERPIXEL_PRESETS`).

What lives here (numpy in, numpy out; no torch needed except to accept a tensor image):

- :func:`slic` - scikit-image SLIC with the paper's counts, relabelled to ids ``0 .. M'-1``.
- :func:`masks_to_ids` - a pure function turning (SAM-style) binary masks into a full-coverage
  id map; :func:`sam_superpixels` - the optional adapter around the ``segment_anything`` package.
- :func:`event_superpixel_ids`, :func:`superevents`, :func:`superevent_counts`,
  :func:`pixel_superevents` - grouping events, or encoded event pixels, by superpixel.
- :func:`superpixel_sizes`, :func:`size_statistics`, :func:`size_histogram` - statistics as in
  the paper's appendix.
- :func:`majority_labels`, :func:`self_conflict` - how often F2E pushes apart two superpixels
  of the same class (the motivation for the T2E loss).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from scipy import ndimage
from skimage.segmentation import slic as _skimage_slic

from . import events as E
from .datasets.labels import IGNORE_INDEX

SUPERPIXEL_PRESETS = {"dsec": 100, "ddd17": 25}
"""Superpixel counts the paper uses per dataset (SLIC ``n_segments``)."""

DEFAULT_COMPACTNESS = 10.0
"""SLIC's colour-vs-space trade-off on Lab images: 10 gives compact, edge-following regions
on the 160 x 112 synthetic frames and on DSEC-sized frames alike."""


# --------------------------------------------------------------------------------------------
# input handling
# --------------------------------------------------------------------------------------------
def _as_image(image) -> np.ndarray:
    """Return ``image`` as a float64 numpy array (H, W, 3) or (H, W) in [0, 1].

    Accepts uint8 or float (H, W, 3) / (H, W) arrays and torch tensors (3, H, W) or (H, W).
    """
    if hasattr(image, "detach") and hasattr(image, "cpu"):  # a torch tensor, without importing torch
        image = image.detach().cpu().numpy()
        if image.ndim == 3 and image.shape[0] in (1, 3):
            image = np.moveaxis(image, 0, -1)  # torch images are channel-first by convention
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[-1] == 1:
        image = image[..., 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[-1] == 3)):
        raise ValueError("image must be (H, W, 3) or (H, W) as numpy, or (3, H, W) as a torch tensor; "
                         f"got shape {image.shape}")
    if image.shape[0] < 2 or image.shape[1] < 2:
        raise ValueError(f"image is too small for superpixels: shape {image.shape}")
    if image.dtype == np.uint8:
        return image.astype(np.float64) / 255.0
    if not np.issubdtype(image.dtype, np.floating):
        raise ValueError(f"image must be uint8 or float in [0, 1], got dtype {image.dtype}")
    if not np.isfinite(image).all():
        raise ValueError("image contains NaN or infinite values")
    if image.min() < -1e-6 or image.max() > 1 + 1e-6:
        raise ValueError(f"float image must lie in [0, 1], got range [{image.min():.3g}, {image.max():.3g}]")
    return np.clip(image.astype(np.float64), 0.0, 1.0)


def _as_label_map(superpixels, name: str = "superpixels") -> np.ndarray:
    sp = superpixels.detach().cpu().numpy() if hasattr(superpixels, "detach") else np.asarray(superpixels)
    if sp.ndim != 2:
        raise ValueError(f"{name} must be an (H, W) id map, got shape {sp.shape}")
    if not np.issubdtype(sp.dtype, np.integer):
        raise ValueError(f"{name} must hold integer ids, got dtype {sp.dtype}")
    if sp.size and sp.min() < 0:
        raise ValueError(f"{name} ids must be >= 0, got min {sp.min()}")
    return sp.astype(np.int64, copy=False)


def relabel_contiguous(label_map: np.ndarray) -> np.ndarray:
    """Renumber an integer map so its ids are exactly ``0 .. M'-1``, keeping their order.

    Returns int64 (H, W). The smallest old id becomes 0, the next 1, and so on.
    """
    label_map = np.asarray(label_map)
    _, inverse = np.unique(label_map, return_inverse=True)
    return inverse.reshape(label_map.shape).astype(np.int64)


# --------------------------------------------------------------------------------------------
# SLIC
# --------------------------------------------------------------------------------------------
def slic(image, n_segments: int | str = "dsec", *, compactness: float = DEFAULT_COMPACTNESS,
         sigma: float = 1.0, max_num_iter: int = 10, enforce_connectivity: bool = True) -> np.ndarray:
    """SLIC superpixels of one frame, as a full-coverage id map with contiguous ids.

    Taught in notebook 04.

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8 or float in [0, 1], ndarray (H, W) (grayscale, e.g. DDD17),
        or torch.Tensor (3, H, W) / (H, W) float in [0, 1]
        The frame aligned with the event camera.
    n_segments : int or str
        Target number of superpixels M, or a key of :data:`SUPERPIXEL_PRESETS` (``'dsec'`` = 100,
        ``'ddd17'`` = 25). SLIC returns *about* M regions (often somewhat fewer).
    compactness : float
        Colour-vs-space weight; higher gives squarer regions.
    sigma : float
        Gaussian pre-smoothing (pixels), which keeps noise from fraying region borders.
    max_num_iter, enforce_connectivity
        Passed to :func:`skimage.segmentation.slic`.

    Returns
    -------
    ndarray (H, W) int64
        Superpixel id of every pixel, ids ``0 .. M'-1`` all used (M' = number of regions).
    """
    if isinstance(n_segments, str):
        if n_segments not in SUPERPIXEL_PRESETS:
            raise ValueError(f"unknown superpixel preset {n_segments!r}; expected one of {sorted(SUPERPIXEL_PRESETS)} "
                             "or an integer count")
        n_segments = SUPERPIXEL_PRESETS[n_segments]
    if int(n_segments) != n_segments or n_segments < 1:
        raise ValueError(f"n_segments must be a positive integer, got {n_segments!r}")
    if compactness <= 0:
        raise ValueError(f"compactness must be positive, got {compactness}")
    img = _as_image(image)
    channel_axis = -1 if img.ndim == 3 else None
    labels = _skimage_slic(img, n_segments=int(n_segments), compactness=float(compactness),
                           sigma=float(sigma), max_num_iter=int(max_num_iter),
                           enforce_connectivity=enforce_connectivity, start_label=0,
                           channel_axis=channel_axis)
    return relabel_contiguous(labels)


def slic_batch(images, n_segments: int | str = "dsec", **kwargs):
    """SLIC on a batch ``(B, 3, H, W)`` float tensor in [0, 1]; returns a ``(B, H, W)`` long tensor.

    Taught in notebook 04.

    Each sample's ids start at 0 (the F2E loss adds per-sample offsets itself).
    """
    if not (hasattr(images, "ndim") and images.ndim == 4):
        raise ValueError(f"images must be a (B, 3, H, W) tensor, got shape {tuple(getattr(images, 'shape', ()))}")
    maps = [slic(img, n_segments, **kwargs) for img in images]
    return torch.from_numpy(np.stack(maps)).long()


# --------------------------------------------------------------------------------------------
# SAM (optional)
# --------------------------------------------------------------------------------------------
def _mask_array(mask) -> np.ndarray:
    """A boolean (H, W) array from a mask or from a SAM record ``{'segmentation': ...}``."""
    if isinstance(mask, dict):
        if "segmentation" not in mask:
            raise ValueError(f"a mask record needs a 'segmentation' key, got keys {sorted(mask)}")
        mask = mask["segmentation"]
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"each mask must be (H, W), got shape {m.shape}")
    return m.astype(bool)


def masks_to_ids(masks, shape: tuple[int, int] | None = None, *, min_area: int = 1) -> np.ndarray:
    """Turn a set of possibly overlapping binary masks into one full-coverage id map.

    Taught in notebook 04.

    The rule (a pure function, so it is easy to test on hand-made masks):

    1. masks are sorted by area, **largest first**, and painted in that order, so a smaller mask
       drawn later wins where it overlaps a larger one (small objects survive);
    2. pixels that no mask covers are *not* merged into some existing region (the official
       OpenESS code puts them all into id 0): each 4-connected component of the uncovered area
       becomes a region of its own;
    3. masks wholly painted over disappear, and ids are renumbered ``0 .. M'-1`` in painting
       order (mask regions first, then the uncovered components).

    Parameters
    ----------
    masks : sequence of (H, W) bool arrays, or of SAM records ``{'segmentation': (H, W) bool, ...}``
    shape : (H, W), optional
        Needed only when ``masks`` is empty (then the whole image is one uncovered region).
    min_area : int
        Masks with fewer pixels are dropped before painting.

    Returns
    -------
    ndarray (H, W) int64 with ids ``0 .. M'-1``.
    """
    arrays = [_mask_array(m) for m in masks]
    if not arrays and shape is None:
        raise ValueError("masks is empty: pass shape=(H, W) so the map has a size")
    shape = tuple(shape) if shape is not None else arrays[0].shape
    for i, m in enumerate(arrays):
        if m.shape != shape:
            raise ValueError(f"mask {i} has shape {m.shape}, expected {shape}")
    arrays = [m for m in arrays if m.sum() >= min_area]
    order = sorted(range(len(arrays)), key=lambda i: -int(arrays[i].sum()))  # stable: ties keep input order
    ids = np.full(shape, -1, np.int64)
    for rank, i in enumerate(order):
        ids[arrays[i]] = rank
    uncovered = ids < 0
    if uncovered.any():
        components, n = ndimage.label(uncovered)  # 4-connectivity
        ids[uncovered] = len(order) + components[uncovered] - 1
    return relabel_contiguous(ids)


def sam_superpixels(image, checkpoint, *, model_type: str = "vit_h", device: str = "cpu",
                    **generator_kwargs) -> np.ndarray:
    """Superpixels from Segment Anything's automatic masks, via :func:`masks_to_ids`.

    Taught in notebook 04.

    Optional: needs the ``segment_anything`` package (``pip install segment_anything``) and a
    checkpoint you downloaded yourself (e.g. ``sam_vit_h_4b8939.pth``); nothing is fetched.

    Parameters
    ----------
    image : ndarray (H, W, 3) uint8, or anything :func:`slic` accepts
    checkpoint : str or Path
        Local path of the SAM weights.
    model_type : str
        ``'vit_h'``, ``'vit_l'`` or ``'vit_b'``, matching the checkpoint.
    **generator_kwargs
        Passed to ``SamAutomaticMaskGenerator`` (e.g. ``points_per_side=16``).

    Raises
    ------
    FileNotFoundError
        The checkpoint does not exist.
    ImportError
        ``segment_anything`` is not installed.
    """
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise FileNotFoundError(
            f"SAM checkpoint {checkpoint} not found; download one (e.g. sam_vit_h_4b8939.pth from the "
            "segment-anything repository) and pass its local path")
    try:
        from segment_anything import SamAutomaticMaskGenerator, sam_model_registry
    except ImportError as err:
        raise ImportError("SAM superpixels need the optional 'segment_anything' package: "
                          "pip install segment_anything (or pip install openess-lite[sam])") from err
    if model_type not in sam_model_registry:
        raise ValueError(f"unknown SAM model_type {model_type!r}; expected one of {sorted(sam_model_registry)}")
    rgb = (_as_image(image) * 255).round().astype(np.uint8)
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=-1)
    sam = sam_model_registry[model_type](checkpoint=str(checkpoint)).to(device)
    records = SamAutomaticMaskGenerator(sam, **generator_kwargs).generate(rgb)
    return masks_to_ids(records, shape=rgb.shape[:2])


# --------------------------------------------------------------------------------------------
# superevents
# --------------------------------------------------------------------------------------------
def event_superpixel_ids(events: np.ndarray, superpixels) -> np.ndarray:
    """Superpixel id at each event's pixel: ``superpixels[y, x]``, int64 (N,).

    The frame and the event camera must already be aligned (same H x W grid).
    """
    sp = _as_label_map(superpixels)
    E.validate(events, height=sp.shape[0], width=sp.shape[1])
    return sp[events["y"].astype(np.int64), events["x"].astype(np.int64)]


def superevent_counts(events: np.ndarray, superpixels) -> np.ndarray:
    """Number of events in each superpixel, int64 (M,) with ``M = superpixels.max() + 1``.

    Taught in notebook 04.
    """
    sp = _as_label_map(superpixels)
    ids = event_superpixel_ids(events, sp)
    return np.bincount(ids, minlength=int(sp.max()) + 1)


def superevents(events: np.ndarray, superpixels) -> list[np.ndarray]:
    """Split an event window into superevents: entry ``k`` holds the events inside superpixel ``k``.

    Taught in notebook 04.

    Returns a list of ``M = superpixels.max() + 1`` event arrays (each still sorted by ``t``;
    empty where a superpixel saw no event).
    """
    sp = _as_label_map(superpixels)
    ids = event_superpixel_ids(events, sp)
    order = np.argsort(ids, kind="stable")  # stable keeps each group's time order
    bounds = np.searchsorted(ids[order], np.arange(int(sp.max()) + 2))
    return [events[order[bounds[k]:bounds[k + 1]]] for k in range(int(sp.max()) + 1)]


def event_pixel_mask(encoded) -> np.ndarray:
    """Pixels that carry event information in an encoding (C, H, W) or (H, W): any non-zero bin."""
    a = encoded.detach().cpu().numpy() if hasattr(encoded, "detach") else np.asarray(encoded)
    if a.ndim == 3:
        return (a != 0).any(axis=0)
    if a.ndim == 2:
        return a != 0
    raise ValueError(f"encoded events must be (C, H, W) or (H, W), got shape {a.shape}")


def pixel_superevents(encoded, superpixels) -> np.ndarray:
    """Event *pixels* per superpixel for an encoding (e.g. a voxel grid): int64 (M,) counts.

    Taught in notebook 04.

    The counterpart of :func:`superevent_counts` once events are encoded: a superpixel whose
    count is 0 has no event support (the F2E loss masks it).
    """
    sp = _as_label_map(superpixels)
    mask = event_pixel_mask(encoded)
    if mask.shape != sp.shape:
        raise ValueError(f"encoding is {mask.shape} but superpixels are {sp.shape}; they must be aligned")
    return np.bincount(sp[mask], minlength=int(sp.max()) + 1)


# --------------------------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------------------------
def superpixel_sizes(superpixels) -> np.ndarray:
    """Pixels per superpixel, int64 (M,) with ``M = superpixels.max() + 1``.

    Taught in notebook 04.
    """
    sp = _as_label_map(superpixels)
    return np.bincount(sp.ravel(), minlength=int(sp.max()) + 1)


def _stack_sizes(label_maps, events=None) -> np.ndarray:
    maps = [label_maps] if (hasattr(label_maps, "ndim") and label_maps.ndim == 2) else list(label_maps)
    if events is None:
        return np.concatenate([superpixel_sizes(m) for m in maps])
    evs = [events] if isinstance(events, np.ndarray) else list(events)
    if len(evs) != len(maps):
        raise ValueError(f"got {len(maps)} superpixel maps but {len(evs)} event windows")
    return np.concatenate([superevent_counts(e, m) for e, m in zip(evs, maps)])


def size_statistics(label_maps, events=None) -> dict:
    """Summary of superpixel sizes (pixels) or, with ``events``, superevent sizes (events).

    Taught in notebook 04.

    ``label_maps`` is one (H, W) map or a sequence of them; ``events`` one window per map.
    Returns ``{'count', 'mean', 'median', 'min', 'max', 'empty'}`` where ``count`` is the
    number of regions and ``empty`` how many hold zero pixels / events.
    """
    s = _stack_sizes(label_maps, events)
    return {"count": int(s.size), "mean": float(s.mean()), "median": float(np.median(s)),
            "min": int(s.min()), "max": int(s.max()), "empty": int((s == 0).sum())}


def size_histogram(label_maps, bins=20, events=None) -> tuple[np.ndarray, np.ndarray]:
    """Histogram of superpixel sizes (or superevent sizes with ``events``): ``(counts, edges)``.

    Taught in notebook 04.
    """
    return np.histogram(_stack_sizes(label_maps, events), bins=bins)


# --------------------------------------------------------------------------------------------
# the self-conflict problem
# --------------------------------------------------------------------------------------------
def majority_labels(superpixels, labels, ignore_index: int = IGNORE_INDEX) -> np.ndarray:
    """Most frequent (non-ignored) class of each superpixel, int64 (M,); ``-1`` if all ignored.

    Taught in notebook 04.
    """
    sp = _as_label_map(superpixels)
    lab = np.asarray(labels).astype(np.int64)
    if lab.shape != sp.shape:
        raise ValueError(f"labels {lab.shape} and superpixels {sp.shape} must have the same shape")
    valid = lab != ignore_index
    m = int(sp.max()) + 1
    c = int(lab[valid].max()) + 1 if valid.any() else 1
    votes = np.zeros((m, c), np.int64)
    np.add.at(votes, (sp[valid], lab[valid]), 1)
    out = votes.argmax(axis=1)
    out[votes.sum(axis=1) == 0] = -1
    return out


def self_conflict(superpixel_maps, label_maps, ignore_index: int = IGNORE_INDEX) -> dict:
    """How often F2E's InfoNCE treats two superpixels *of the same class* as negatives.

    Taught in notebook 04.

    Every superpixel in a batch is the negative of every other one. When both carry the same
    (majority) class, the loss pushes apart features that should agree: the paper's
    "self-conflict", which its T2E loss is meant to counter.

    Parameters
    ----------
    superpixel_maps, label_maps : sequences of (H, W) maps (one batch), or single (H, W) maps
        ``label_maps`` are the frame pseudo-labels (or ground truth as a proxy), 255 = ignore.

    Returns
    -------
    dict with
        ``negative_pairs`` - ordered negative pairs (i, j), i != j, both with a class;
        ``same_class_pairs`` - those whose two superpixels share their majority class;
        ``conflict_rate`` - their ratio;
        ``anchors_with_conflict`` - fraction of superpixels with at least one same-class negative;
        ``conflicts_per_anchor`` - mean number of same-class negatives per superpixel.
    """
    if hasattr(superpixel_maps, "ndim") and superpixel_maps.ndim == 2:
        superpixel_maps, label_maps = [superpixel_maps], [label_maps]
    sp_list, lab_list = list(superpixel_maps), list(label_maps)
    if len(sp_list) != len(lab_list):
        raise ValueError(f"got {len(sp_list)} superpixel maps but {len(lab_list)} label maps")
    cls = np.concatenate([majority_labels(s, l, ignore_index) for s, l in zip(sp_list, lab_list)])
    cls = cls[cls >= 0]
    n = cls.size
    per_class = np.bincount(cls) if n else np.zeros(0, np.int64)
    same = int((per_class * (per_class - 1)).sum())
    pairs = n * (n - 1)
    return {"negative_pairs": int(pairs), "same_class_pairs": same,
            "conflict_rate": same / pairs if pairs else 0.0,
            "anchors_with_conflict": float((per_class[cls] > 1).mean()) if n else 0.0,
            "conflicts_per_anchor": same / n if n else 0.0}


__all__ = ["SUPERPIXEL_PRESETS", "DEFAULT_COMPACTNESS", "slic", "slic_batch", "relabel_contiguous", "masks_to_ids",
           "sam_superpixels", "event_superpixel_ids", "superevent_counts", "superevents", "event_pixel_mask",
           "pixel_superevents", "superpixel_sizes", "size_statistics", "size_histogram", "majority_labels",
           "self_conflict"]
