"""Label budgets: the supervised protocols' data (no teacher needed) and the budgets themselves.

As in the paper, the labelled samples of a budget are the *first* samples of each sequence,
counted exactly (:func:`openess_lite.datasets.splits.budget_mask`).
"""
from __future__ import annotations

import numpy as np
import torch

from ..datasets.labels import class_names
from ..datasets.samples import SampleFile
from ..datasets.splits import budget_mask
from ..distill_data import DistillData, encode_split

BUDGETS = (0.01, 0.05, 0.10, 0.20)


def labelled_data(split_path, setting: str = "frame2voxel", *, indices=None, progress: bool = False,
                  e2vid_checkpoint=None):
    """A :class:`~openess_lite.distill_data.DistillData` with only what supervised training needs.

    Linear probing and fine-tuning read the encoded events and the labels; the teacher fields
    (superpixels, frame features, pseudo-labels, text embeddings) are tiny placeholders, so no
    teacher cache is built. ``indices``: only these samples (default: all); ``e2vid_checkpoint``:
    frame2recon's inputs are E2VID's reconstructions (:class:`~openess_lite.distill_data.SampleEncoder`).
    """
    with SampleFile(split_path) as sf:
        ids = np.arange(len(sf)) if indices is None else np.asarray([int(i) for i in indices])
        if len(ids) == 0 or ids.min() < 0 or ids.max() >= len(sf):
            raise ValueError(f"indices must be sample ids in [0, {len(sf)}) of {split_path}, got {len(ids)} ids")
        labels = torch.from_numpy(sf.labels()[ids].astype(np.int64))
        sequence = torch.from_numpy(sf.sequences()[ids])
        class_set = str(sf.attrs.get("class_set", "dsec11"))
    inputs = encode_split(split_path, setting, indices=ids, progress=progress, e2vid_checkpoint=e2vid_checkpoint)
    names = list(class_names("synthetic" if class_set in ("synthetic", "dsec11") else class_set))
    N = len(ids)
    return DistillData(inputs, labels, torch.zeros_like(labels), torch.zeros(N, 1, 1, 1),
                       {"dense_teacher": labels, "maskclip": labels},
                       {"dense_teacher": torch.zeros(len(names), 1), "maskclip": torch.zeros(len(names), 1)},
                       sequence, names)


__all__ = ["BUDGETS", "budget_mask", "labelled_data"]
