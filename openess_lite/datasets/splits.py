"""Which samples a run trains and tests on: split files, hold-outs by sequence, label budgets.

Every function here works on sequence ids and sample files only (no teacher, no model), so the
annotation-free job (:mod:`openess_lite.reproduce`) and the annotation-efficient study
(:mod:`openess_lite.experiments`) choose their samples the same way.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .samples import SampleFile, check_same_layout
from .synthetic_split import split_path


def resolve_splits(data: str, test: str | None) -> tuple[Path, Path | None, str]:
    """(train file, test file or None = split the train file by sequence, class set for prompts).

    ``data`` is ``'synthetic'`` (the bundled split) or a sample FILE; ``test`` a sample file or None,
    refused (``ValueError`` naming both) if its class set or resolution differs from ``data``'s.
    """
    if data == "synthetic":
        return split_path("train"), split_path("test"), "synthetic"
    path = Path(data)
    with SampleFile(path) as sf:  # raises FileNotFoundError / ValueError with a clear message
        class_set = str(sf.attrs.get("class_set", "dsec11"))
    if test:
        check_same_layout(path, test)   # another class set or resolution: refused, both named
    return path, (Path(test) if test else None), class_set


def split_size(path) -> tuple[int, int]:
    """``(height, width)`` of the samples of a split file."""
    with SampleFile(path) as sf:
        return sf.height, sf.width


def holdout_by_sequence(sequence: torch.Tensor, fraction: float = 0.2) -> torch.Tensor:
    """(N,) bool test mask: the last sequences (about ``fraction`` of the samples), or with a single
    Taught in notebook 08.
    sequence its last ``fraction`` of samples."""
    seqs = torch.unique(sequence)
    test = torch.zeros(len(sequence), dtype=torch.bool)
    if len(seqs) > 1:
        for s in reversed(seqs.tolist()):
            if test.float().mean() >= fraction:
                break
            test |= sequence == s
    else:
        test[int(round(len(sequence) * (1 - fraction))):] = True
    if test.all() or not test.any():
        raise ValueError(f"cannot hold out a test part from {len(sequence)} samples")
    return test


def sequence_indices(split_path, n_sequences: int | None) -> list | None:
    """Sample ids of the first ``n_sequences`` sequences of a split (None = all samples). Taught in notebook 08."""
    if n_sequences is None:
        return None
    with SampleFile(split_path) as sf:
        seq = sf.sequences()
    first = list(dict.fromkeys(seq.tolist()))[: int(n_sequences)]
    return np.nonzero(np.isin(seq, first))[0].tolist()


def budget_mask(sequence, fraction: float) -> torch.Tensor:
    """(N,) bool: exactly ``max(1, round(fraction * N))`` labelled samples, the first of each sequence.
    Taught in notebook 08.

    The paper labels the first part of every sequence. A sample's *rank* is its position inside
    its sequence (file order); samples are labelled in order of rank (all first samples, then all
    second samples, ...), and when a rank does not fit entirely, its samples are taken evenly
    spread over the sequences. When every sequence has ``L`` samples and ``fraction * L`` is an
    integer, this is exactly "the first ``fraction * L`` samples of each sequence".

    Why count exactly: rounding up *per sequence* (at least one sample each) would turn 1 %, 5 %,
    10 % and 20 % of the bundled split (4 samples per sequence) all into 25 %.

    Parameters
    ----------
    sequence : array-like of int, shape (N,)
        Sequence id of every sample, in file order.
    fraction : float in (0, 1]
    """
    seq = torch.as_tensor(sequence).long().reshape(-1)
    if not 0.0 < float(fraction) <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    n = len(seq)
    if n == 0:
        raise ValueError("sequence is empty: no samples to label")
    k = max(1, int(round(float(fraction) * n)))
    rank = torch.zeros(n, dtype=torch.long)
    for s in torch.unique(seq):
        idx = torch.nonzero(seq == s).squeeze(1)
        rank[idx] = torch.arange(len(idx))
    keep = torch.zeros(n, dtype=torch.bool)
    remaining = k
    for r in range(int(rank.max()) + 1):
        group = torch.nonzero(rank == r).squeeze(1)
        if remaining >= len(group):
            keep[group] = True
            remaining -= len(group)
        else:
            pick = np.round(np.linspace(0, len(group) - 1, remaining)).astype(int)
            keep[group[pick]] = True
            remaining = 0
        if remaining == 0:
            break
    return keep


__all__ = ["resolve_splits", "split_size", "holdout_by_sequence", "sequence_indices", "budget_mask"]
