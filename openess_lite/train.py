r"""Training: OpenESS distillation, its annotation-free baselines, and the hooks for label-budget runs.

Why one file of ~1,100 lines: it is the kit's nanoGPT-style ``train.py``, read top to bottom
(config, data, model, batches and losses, schedule and checkpoints, the loop, evaluation, then
the streaming data, devices and the ``torchrun`` / DDP entry point); every part is short, and
splitting them would scatter the one loop a reader follows. The streaming and distributed parts
(issue 15) are the next candidates to move out, into ``datasets/`` and a ``distributed`` module.

The model (:class:`openess_lite.models.EventSegModel`) is an event network
(:func:`openess_lite.models.build_event_network`) with three small heads
(:mod:`openess_lite.models.heads`): an F2E head and a frame-teacher head into a shared space, and a
text head into CLIP's text space. What is trained, and with which
loss, is the *method*:

===============  ===========================================================================
method           objective (all use the same network, data, optimiser and schedule)
===============  ===========================================================================
``openess``      :math:`L = L_{F2E} + \alpha L_{T2E}`: superpixel contrastive distillation of the
                 frame teacher's features, plus text-to-event consistency with the pseudo-labels
                 of ``pseudo_labels`` (default: the dense teacher, as the official code uses
                 FC-CLIP's).
``maskclip``     :math:`L_{T2E}` alone on the MaskCLIP (ViT teacher) pseudo-labels: the paper's
                 "distil MaskCLIP" baseline.
``dense_teacher``:math:`L_{T2E}` alone on the dense teacher's pseudo-labels: the kit's stand-in for
                 the paper's FC-CLIP baseline (a small dense-friendly CLIP tower, *not* FC-CLIP).
``f2e_only``     :math:`L_{F2E}` alone (the text head is never trained: for ablations / probing).
``random``       no training: the randomly initialised network (the floor).
``supervised``   cross-entropy on the ground-truth labels through a linear classifier head
                 (full supervision; with ``label_fraction`` < 1 a label budget, see below).
===============  ===========================================================================

Zero-shot inference (every method but ``supervised``): the text head's features against the
CLIP text embeddings of the class prompts (:func:`openess_lite.evaluate.predict_zero_shot`).

Reproducibility. Everything is seeded: the network's initialisation (``seed``), the batches and
the flips of step ``s`` (a function of ``(seed, s)`` only, so a resumed run sees exactly the batches
an uninterrupted one would), and each step has the same tensor shapes (fixed batch size), which
also keeps the CPU allocator from fragmenting in long runs. Checkpoints hold the model, optimiser,
scheduler, step and loss history, written atomically (temp file + rename); with ``checkpoint`` set,
:func:`train` resumes from it and gives bit-identical results to an uninterrupted run.

Extending (annotation-efficient protocols): ``init_from`` loads the weights of another run's
checkpoint (e.g. OpenESS pre-training); ``freeze_backbone`` trains the heads only (the study's
linear probe is :func:`openess_lite.experiments.probe.linear_probe`, fitted on sampled pixels);
``label_fraction`` keeps labels on the first samples of each sequence, counted exactly (the
paper's budget protocol; :func:`openess_lite.datasets.splits.budget_mask`).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import warnings
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import h5py
import numpy as np
import torch
import torch.distributed as dist
import torch.distributed.nn.functional as dist_nn
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from .cache import CacheParams, TeacherCache, build_cache, read_provenance, teacher_set
from .datasets.labels import IGNORE_INDEX
from .datasets.samples import SampleFile
from .datasets.splits import budget_mask, split_size
from .encodings import VoxelEncoder, leaky_integration, poisson_encode
from .encodings.recon import log_to_display
from .evaluate import ConfusionMatrix
from .losses import DENOMINATORS, f2e_loss, t2e_loss_from_logits, total_loss
from .models import EventSegModel, ModelConfig
from .models.e2vid import E2VIDReconstructor, load_e2vid
from .models.event_seg import channel_argmax
from .models.recon_net import RECON_NET_PATH, load_recon_net, reconstruct
from .safe_io import file_sha256, load_or_set_aside, load_torch_file
from .superpixels import PRESETS as SUPERPIXEL_PRESETS

METHODS = ("openess", "maskclip", "dense_teacher", "f2e_only", "random", "supervised")
PSEUDO_LABEL_SOURCE = {"maskclip": "maskclip", "dense_teacher": "dense_teacher"}


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainConfig:
    """One training run. Every field is recorded in the checkpoint and in ``results/``.

    Attributes
    ----------
    method : str
        One of :data:`METHODS`.
    setting : str
        ``frame2voxel`` | ``frame2recon`` | ``frame2spike``.
    steps, batch_size : int
        Optimiser steps; samples per step (fixed: the last batch of an epoch wraps around).
    lr, weight_decay : float
        AdamW.
    warmup_steps : int
        Linear warm-up, then cosine decay to ``lr * min_lr_ratio``.
    alpha : float
        Weight of T2E in OpenESS.
    tau_f2e, tau_t2e : float
        Temperatures of the two losses.
    t2e_variant : str
        ``'official'`` (per-pixel CE + Dice against the pseudo-labels, with the frozen text embeddings
        as the classifier: what the released code trains; the default) or ``'paper'`` (the
        class-grouped contrastive form of the paper's Eq. 6), see :func:`~openess_lite.losses.t2e_loss`.
        With ``t2e_denominator='all'`` (the default) ``'paper'`` is the *softmax reading* of Eq. 6 (its
        denominator over every pixel); Eq. 6 as printed sums over the negatives only
        (``t2e_denominator='negatives'``). Both are contrasts over *pixels* per class, blind to a
        per-class offset of the similarities, while zero-shot inference is an argmax over *classes*
        per pixel; on a held-out part of the synthetic train split the softmax reading distilled far
        worse (3.8 vs ~18 mIoU after 100-150 steps with interim teachers), so the kit follows the
        official code.
    f2e_denominator, t2e_denominator : str
        ``'all'`` (default: InfoNCE for F2E, as SLidR and the official code) or ``'negatives'`` (the
        paper's Eq. 4 / Eq. 6 as printed; T2E's only with ``t2e_variant='paper'``), see
        :mod:`openess_lite.losses`.
    pseudo_labels : str
        Pseudo-label source (cache role) of OpenESS's T2E; the baselines use their own.
    text_space : str or None
        Which teacher's text embeddings the text head targets and is evaluated against;
        None = the one whose pseudo-labels are used.
    feat_dim, f2e_dim : int
        Event-network output channels; shared F2E space.
    event_mask : bool
        Restrict both losses to pixels that carry events. Off by default, as in the official code
        (every superpixel takes part in F2E, every pixel in T2E).
    loss_stride : int
        Compute both losses on a grid subsampled by this factor (superpixel / label maps
        subsampled): the event networks predict at half resolution anyway, and on a CPU the
        per-pixel losses would otherwise cost more than the network. At the network's own stride
        (2) its half-resolution map is used directly; another factor average-pools the
        full-resolution features.
    flip : bool
        Random horizontal flips (seeded per step).
    seed : int
    checkpoint : str or None
        Path of the checkpoint to write (and to resume from if it exists).
    checkpoint_every : int
    init_from : str or None
        Initialise the network (and heads, where shapes match) from another run's checkpoint.
    freeze_backbone : bool
        Train only the heads; the backbone and its BatchNorm statistics stay as loaded.
    label_fraction : float
        ``supervised`` only: fraction of the samples that keep labels, the first of each sequence
        (:func:`~openess_lite.datasets.splits.budget_mask`).
    """

    method: str = "openess"
    setting: str = "frame2voxel"
    steps: int = 300
    batch_size: int = 8
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 10
    min_lr_ratio: float = 0.05
    alpha: float = 1.0
    tau_f2e: float = 0.07
    tau_t2e: float = 0.07
    t2e_variant: str = "official"
    f2e_denominator: str = "all"
    t2e_denominator: str = "all"
    pseudo_labels: str = "dense_teacher"
    text_space: str | None = None
    feat_dim: int = 64
    f2e_dim: int = 64
    event_mask: bool = False
    loss_stride: int = 2
    flip: bool = True
    seed: int = 0
    checkpoint: str | None = None
    checkpoint_every: int = 50
    init_from: str | None = None
    freeze_backbone: bool = False
    label_fraction: float = 1.0
    network_kwargs: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; expected one of {METHODS}")
        if self.steps < 0 or self.batch_size < 1:
            raise ValueError(f"steps must be >= 0 and batch_size >= 1, got {self.steps}, {self.batch_size}")
        if not 0.0 < self.label_fraction <= 1.0:
            raise ValueError(f"label_fraction must be in (0, 1], got {self.label_fraction}")
        if not (self.tau_f2e > 0 and self.tau_t2e > 0):
            raise ValueError(f"temperatures must be positive, got tau_f2e={self.tau_f2e}, tau_t2e={self.tau_t2e}")
        for name in ("f2e_denominator", "t2e_denominator"):
            if getattr(self, name) not in DENOMINATORS:
                raise ValueError(f"{name} must be one of {DENOMINATORS}, got {getattr(self, name)!r}")

    @property
    def label_source(self) -> str:
        """The cache role whose pseudo-labels this method distils."""
        return PSEUDO_LABEL_SOURCE.get(self.method, self.pseudo_labels)

    @property
    def text_role(self) -> str:
        return self.text_space or self.label_source

    def identity(self) -> dict:
        """The fields that make two runs the same run (what a resume must match)."""
        d = asdict(self)
        for k in ("checkpoint", "checkpoint_every"):
            d.pop(k)
        return d


# ---------------------------------------------------------------------------------------------
# The paper's preset (``--preset paper``)
# ---------------------------------------------------------------------------------------------

PAPER_PRESETS = {
    # dataset -> what the paper / official code use (../shared/REFERENCE.md: "Official OpenESS
    # training configs", ESS's event windows, E2VID's widths)
    "dsec": {"height": 440, "width": 640, "events_per_window": 100_000},
    "ddd17": {"height": 200, "width": 352, "events_per_window": 32_000},
}
PAPER_TRAINING = {"batch_size": 8, "epochs": 30, "lr": 5e-4}
"""Official pre-training: AdamW lr 5e-4, batch 8, 30 epochs (the kit decays it with its cosine schedule)."""
E2VID_WIDTHS = {"base": 32, "levels": 3, "num_residual": 2}
"""E2VID's encoder widths 32 -> 64 -> 128 -> 256 and its two residual blocks (:class:`VoxelUNet` kwargs)."""


def paper_dataset(class_set: str) -> str:
    """``'dsec'`` or ``'ddd17'`` from a sample file's class set (``dsec11``, ``dsec19``, ``ddd17``)."""
    for name in PAPER_PRESETS:
        if str(class_set).startswith(name):
            return name
    raise ValueError(f"the paper preset covers DSEC-Semantic and DDD17-Seg; class set {class_set!r} is neither")


def paper_config(split_path, **overrides) -> TrainConfig:
    """The paper's OpenESS pre-training for a split: a :class:`TrainConfig` (keywords override).

    From the split's class set it picks the dataset (:func:`paper_dataset`), and so the preset's
    resolution and event window (checked against the file, with a warning when they differ: the
    window is set when the sample file is made, e.g. ``openess dsec-subsample --events 100000``).
    Sets the E2VID-width frame2voxel network (:data:`E2VID_WIDTHS`), AdamW at lr 5e-4 with a cosine
    decay to 0 and no warm-up, batch 8, 30 epochs of the split (``steps``), F2E space 256-d, the
    losses on the full-resolution grid (``loss_stride=1``, as the official code). The superpixel
    count M (100 DSEC, 25 DDD17) belongs to the teacher cache: :func:`paper_superpixels`. With
    ``setting='frame2recon'`` or ``'frame2spike'`` the kit's own network of that setting keeps its
    widths (the E2VID widths are frame2voxel's); frame2recon's input comes from E2VID when the data
    is given an E2VID checkpoint (:class:`SampleEncoder`, ``--e2vid-checkpoint``), else from ReconNet.
    """
    with SampleFile(split_path) as sf:
        dataset = paper_dataset(sf.attrs.get("class_set", ""))
        n, size = len(sf), (sf.height, sf.width)
        recorded = json.loads(sf.attrs["settings"]).get("events") if "settings" in sf.attrs else None
    ref = PAPER_PRESETS[dataset]
    if size != (ref["height"], ref["width"]):
        warnings.warn(f"{split_path} is {size[1]}x{size[0]}; the paper trains {dataset} at "
                      f"{ref['width']}x{ref['height']}", stacklevel=2)
    if recorded is not None and recorded != ref["events_per_window"]:
        warnings.warn(f"{split_path} was made with {recorded} events per window; ESS / OpenESS use "
                      f"{ref['events_per_window']} for {dataset}", stacklevel=2)
    batch = overrides.get("batch_size", PAPER_TRAINING["batch_size"])
    setting = overrides.get("setting", "frame2voxel")
    base = dict(method="openess", setting=setting, batch_size=batch, lr=PAPER_TRAINING["lr"],
                steps=math.ceil(PAPER_TRAINING["epochs"] * n / batch), warmup_steps=0, min_lr_ratio=0.0,
                f2e_dim=256, loss_stride=1, network_kwargs=dict(E2VID_WIDTHS) if setting == "frame2voxel" else {})
    base.update(overrides)
    return TrainConfig(**base)


def paper_superpixels(split_path) -> int:
    """The superpixel count M of the paper for a split's dataset (``superpixels.PRESETS``: 100 / 25)."""
    with SampleFile(split_path) as sf:
        return SUPERPIXEL_PRESETS[paper_dataset(sf.attrs.get("class_set", ""))]


# ---------------------------------------------------------------------------------------------
# Data: everything in memory, as tensors
# ---------------------------------------------------------------------------------------------


@dataclass
class DistillData:
    """A split's inputs with its teacher outputs, all as tensors of one first axis N.

    Attributes
    ----------
    inputs : Tensor (N, C, H, W) float, or (N, T, C, H, W) int8 spikes
        The encoded events of each sample.
    labels : LongTensor (N, H, W)
        Ground truth (255 = ignore); used only for evaluation and the ``supervised`` method.
    superpixels : LongTensor (N, H, W)
    frame_features : Tensor (N, Df, h, w)
    pseudo_labels : dict role -> LongTensor (N, H, W)
    text_embeddings : dict role -> Tensor (C, D)
    sequence : LongTensor (N,)
        Sequence id of each sample (for label budgets).
    class_names : list of str
    """

    inputs: torch.Tensor
    labels: torch.Tensor
    superpixels: torch.Tensor
    frame_features: torch.Tensor
    pseudo_labels: dict
    text_embeddings: dict
    sequence: torch.Tensor
    class_names: list

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def in_channels(self) -> int:
        return self.inputs.shape[-3]

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def frame_dim(self) -> int:
        return self.frame_features.shape[1]

    def event_mask(self, idx) -> torch.Tensor:
        """(B, H, W) bool: pixels where the encoding is non-zero (some event fell there)."""
        return event_mask_of(self.inputs[idx].float())

    def batch(self, idx, label_role: str) -> dict:
        """The tensors of samples ``idx`` (unflipped): ``input`` float, ``superpixels``,
        ``frame_features``, ``labels``, ``pseudo_labels`` (of ``label_role``), ``event_mask``."""
        idx = torch.as_tensor(idx, dtype=torch.long)
        x = self.inputs[idx].float()
        return {"input": x, "superpixels": self.superpixels[idx], "frame_features": self.frame_features[idx],
                "labels": self.labels[idx], "pseudo_labels": self.pseudo_labels[label_role][idx],
                "event_mask": event_mask_of(x)}

    def subset(self, idx) -> "DistillData":
        idx = torch.as_tensor(idx, dtype=torch.long)
        return DistillData(self.inputs[idx], self.labels[idx], self.superpixels[idx], self.frame_features[idx],
                           {k: v[idx] for k, v in self.pseudo_labels.items()}, self.text_embeddings,
                           self.sequence[idx], self.class_names)


def event_mask_of(x: torch.Tensor) -> torch.Tensor:
    """``(B, H, W)`` bool from encoded inputs ``(B, [T,] C, H, W)``: pixels where the encoding is non-zero."""
    return x.abs().amax(dim=tuple(range(1, x.ndim - 2))) > 0


class SampleEncoder:
    """The encoding of one event window for a setting: ``encoder(events, i) -> Tensor``.

    ``frame2voxel``: 5-bin voxel grid normalised by the mean/std of its non-zero cells (5, H, W);
    ``frame2recon``: a reconstruction (1, H, W) in [0, 1]: E2VID's when ``e2vid_checkpoint`` is given
    (an official-format checkpoint, :func:`~openess_lite.models.e2vid.load_e2vid`; the window's voxel
    grids fed from a fresh state, :meth:`~openess_lite.models.e2vid.E2VIDReconstructor.reconstruct_window`,
    as the paper's frame2recon), else the bundled ReconNet's (leaky integration if the network is
    missing); ``frame2spike``: Poisson spikes of the voxel grid scaled to [-1, 1],
    (T, 5, H, W) int8, seeded by ``(seed, i)`` with ``i`` the sample's id in its split (so an
    encoding is the same whether a whole split is encoded up front or one sample at a time).
    :attr:`reconstruction` says which reconstruction it is (for the run records).
    """

    def __init__(self, setting: str, height: int, width: int, *, num_bins: int = 5, spike_steps: int = 4,
                 seed: int = 0, e2vid_checkpoint=None):
        if setting not in ("frame2voxel", "frame2recon", "frame2spike"):
            raise ValueError(f"unknown setting {setting!r}")
        if e2vid_checkpoint is not None and setting != "frame2recon":
            raise ValueError(f"an E2VID checkpoint makes frame2recon's reconstructions; setting {setting!r} "
                             "reads no reconstruction (use setting 'frame2recon')")
        self.setting, self.height, self.width = setting, height, width
        self.spike_steps, self.seed = spike_steps, seed
        self.voxel = VoxelEncoder(num_bins, normalize=setting == "frame2voxel", empty_ok=True)
        self.channels = 1 if setting == "frame2recon" else num_bins
        self._reconstruct = None  # ReconNet, loaded on first use (in the process that encodes)
        self.e2vid = None
        if e2vid_checkpoint is not None:  # loaded now, so a wrong file fails before any work
            self.e2vid = E2VIDReconstructor(load_e2vid(e2vid_checkpoint))
            self._e2vid_record = {"network": "E2VID", "file": Path(e2vid_checkpoint).name,
                                  "sha256": file_sha256(e2vid_checkpoint), "config": dict(self.e2vid.model.config)}

    @property
    def reconstruction(self) -> dict | None:
        """Which network makes the frame2recon input (None for the other settings): ``{'network':
        'E2VID', 'file', 'sha256', 'config'}``, or ReconNet (bundled file) / leaky integration."""
        if self.setting != "frame2recon":
            return None
        if self.e2vid is not None:
            return dict(self._e2vid_record)
        if RECON_NET_PATH.exists():
            return {"network": "ReconNet", "file": RECON_NET_PATH.name, "sha256": file_sha256(RECON_NET_PATH)}
        return {"network": "leaky integration (ReconNet weights missing)"}

    def __call__(self, ev: np.ndarray, i: int) -> torch.Tensor:
        H, W = self.height, self.width
        if self.setting == "frame2voxel":
            return self.voxel(ev, H, W)
        if self.setting == "frame2recon":
            if self.e2vid is not None:
                return self.e2vid.reconstruct_window(ev, H, W)[None]
            if self._reconstruct is None:
                self._reconstruct = _reconstructor(H, W)
            return self._reconstruct(ev)
        g = self.voxel(ev, H, W)
        g = g / g.abs().max().clamp(min=1e-6)
        gen = torch.Generator().manual_seed(self.seed * 100003 + int(i))
        return poisson_encode(g, self.spike_steps, generator=gen).to(torch.int8)


def encode_split(split_path, setting: str, *, indices=None, num_bins: int = 5, spike_steps: int = 4,
                 seed: int = 0, progress: bool = True, e2vid_checkpoint=None) -> torch.Tensor:
    """Encode every event window of a split for a setting (see :class:`SampleEncoder`), stacked:
    ``(N, 5, H, W)``, ``(N, 1, H, W)`` or ``(N, T, 5, H, W)`` int8. ``indices``: only these samples (in order);
    ``e2vid_checkpoint``: frame2recon's reconstructions from E2VID."""
    out = []
    with SampleFile(split_path) as samples:
        encode = SampleEncoder(setting, samples.height, samples.width, num_bins=num_bins,
                               spike_steps=spike_steps, seed=seed, e2vid_checkpoint=e2vid_checkpoint)
        ids = range(len(samples)) if indices is None else [int(i) for i in indices]
        for i in tqdm(ids, desc=f"encode ({setting})", disable=not progress):
            out.append(encode(samples.events(i), i))
    return torch.stack(out)


def _reconstructor(H, W):
    try:
        net = load_recon_net()
        return lambda ev: torch.from_numpy(reconstruct(net, ev, H, W))[None].float()
    except FileNotFoundError:
        warnings.warn("ReconNet weights missing: frame2recon falls back to leaky integration", stacklevel=3)
        return lambda ev: torch.from_numpy(log_to_display(leaky_integration(ev, H, W))).float()[None]


def load_distill_data(split_path, cache_path, setting: str = "frame2voxel", *, inputs: torch.Tensor | None = None,
                      progress: bool = True, **encode_kw) -> DistillData:
    """Put a split and its teacher cache together (see :class:`DistillData`)."""
    cache = TeacherCache(cache_path)
    idx = np.asarray(cache.indices)
    with SampleFile(split_path) as samples:
        if cache.provenance["split"]["name"] != Path(split_path).name or idx.max() >= len(samples):
            raise ValueError(f"cache {cache_path} was made for {cache.provenance['split']['name']} "
                             f"({len(cache)} samples), not for {split_path}")
        labels = torch.from_numpy(samples.labels()[idx].astype(np.int64))
        sequence = torch.from_numpy(samples.sequences()[idx])
    if inputs is None:
        inputs = encode_split(split_path, setting, indices=idx, progress=progress, **encode_kw)
    return DistillData(inputs, labels, cache.superpixels, cache.frame_features, cache.pseudo_labels,
                       cache.text_embeddings, sequence, cache.class_names)


def _check_cache_for_split(cache_path, split_path, n_split: int) -> dict:
    prov = read_provenance(cache_path)
    if prov is None:
        raise ValueError(f"{cache_path} is not a complete teacher cache (missing, partial or another format); "
                         "build it with openess_lite.cache.build_cache")
    idx = prov.get("indices")
    if prov["split"]["name"] != Path(split_path).name or (idx is not None and max(idx) >= n_split):
        raise ValueError(f"cache {cache_path} was made for {prov['split']['name']}, not for {split_path}")
    return prov


class StreamingDistillData(Dataset):
    """A split and its teacher cache read from their files sample by sample, never held whole.

    The same samples, in the same order, as :func:`load_distill_data` (the cache's rows), with the
    same :meth:`batch` interface as :class:`DistillData`: events are read from the sample file and
    encoded on the fly (:class:`SampleEncoder`), superpixels, frame features and pseudo-labels are
    read from the cache's HDF5 rows of the batch. Memory is then set by the batch, not the split.
    Only the small arrays stay in memory: text embeddings ``(C, D)``, sequence ids ``(N,)``.

    HDF5 files are opened lazily in the process that reads them, so the object can be handed to
    :class:`torch.utils.data.DataLoader` workers. ``dataset[i]`` is one sample's dict (all pseudo-label
    roles, under ``'pseudo_labels/<role>'``). ``e2vid_checkpoint``: frame2recon's inputs from E2VID
    (:class:`SampleEncoder`).
    """

    def __init__(self, split_path, cache_path, setting: str = "frame2voxel", *, num_bins: int = 5,
                 spike_steps: int = 4, seed: int = 0, e2vid_checkpoint=None):
        self.split_path, self.cache_path = Path(split_path), Path(cache_path)
        self.samples = SampleFile(split_path)
        n_split = len(self.samples)
        prov = _check_cache_for_split(cache_path, split_path, n_split)
        with h5py.File(self.cache_path, "r") as f:
            n = int(f["superpixels"].shape[0])
            self.text_embeddings = {r: torch.from_numpy(f[f"text_embeddings/{r}"][:]) for r in f["text_embeddings"]}
            self.class_names = [str(c) for c in f["text_embeddings"].attrs["class_names"]]
            self.roles = sorted(f["pseudo_labels"])
            self.frame_dim = int(f["frame_features"].shape[1])
        self.indices = np.asarray(prov.get("indices") or range(n), np.int64)
        self.sequence = torch.from_numpy(self.samples.sequences()[self.indices])
        self.encoder = SampleEncoder(setting, self.samples.height, self.samples.width, num_bins=num_bins,
                                     spike_steps=spike_steps, seed=seed, e2vid_checkpoint=e2vid_checkpoint)
        self.in_channels = self.encoder.channels
        self._cache = None

    def __len__(self) -> int:
        return len(self.indices)

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def cache(self) -> h5py.File:
        if self._cache is None:
            self._cache = h5py.File(self.cache_path, "r")
        return self._cache

    def __getstate__(self):  # DataLoader workers open their own handles
        state = self.__dict__.copy()
        state["_cache"] = None
        return state

    def __getitem__(self, i: int) -> dict:
        i = int(i)
        j = int(self.indices[i])  # the sample's id in the split file
        f, c = self.samples.file, self.cache
        item = {"input": self.encoder(self.samples.events(j), j),
                "labels": torch.from_numpy(f["labels"][j].astype(np.int64)),
                "superpixels": torch.from_numpy(c["superpixels"][i].astype(np.int64)),
                "frame_features": torch.from_numpy(c["frame_features"][i].astype(np.float32))}
        for r in self.roles:
            item[f"pseudo_labels/{r}"] = torch.from_numpy(c[f"pseudo_labels/{r}"][i].astype(np.int64))
        return item

    def batch(self, idx, label_role: str) -> dict:
        """As :meth:`DistillData.batch`: the samples ``idx`` read from the files and stacked."""
        items = [self[i] for i in np.asarray(idx).reshape(-1)]
        x = torch.stack([it["input"] for it in items]).float()
        out = {"input": x, "event_mask": event_mask_of(x),
               "pseudo_labels": torch.stack([it[f"pseudo_labels/{label_role}"] for it in items])}
        for k in ("superpixels", "frame_features", "labels"):
            out[k] = torch.stack([it[k] for it in items])
        return out

    def close(self) -> None:
        self.samples.close()
        if self._cache is not None:
            self._cache.close()
            self._cache = None


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


def model_config(cfg: TrainConfig, data: DistillData) -> ModelConfig:
    """The :class:`~openess_lite.models.ModelConfig` of a run: its config's sizes, the data's shapes."""
    return ModelConfig(cfg.setting, data.in_channels, data.frame_dim,
                       data.text_embeddings[cfg.text_role].shape[1], data.num_classes,
                       cfg.feat_dim, cfg.f2e_dim, dict(cfg.network_kwargs))


def build_model(cfg: TrainConfig, data: DistillData) -> EventSegModel:
    """The model for a config and a data set, initialised from ``cfg.seed``."""
    torch.manual_seed(cfg.seed)
    return EventSegModel(model_config(cfg, data))


# ---------------------------------------------------------------------------------------------
# Batches and losses
# ---------------------------------------------------------------------------------------------


def batch_indices(step: int, n: int, batch_size: int, seed: int) -> np.ndarray:
    """Sample ids of step ``step``: consecutive slices of one seeded permutation per epoch.

    A pure function of its arguments (so a resumed run draws the same batches); a batch that
    crosses an epoch's end continues into the next epoch's permutation (fixed batch size).
    """
    start = step * batch_size
    out = []
    while len(out) < batch_size:
        epoch, offset = divmod(start + len(out), n)
        perm = np.random.default_rng([seed, epoch]).permutation(n)
        out.extend(perm[offset: offset + batch_size - len(out)].tolist())
    return np.asarray(out)


def make_batch(data: DistillData, cfg: TrainConfig, step: int, supervised_mask: torch.Tensor | None = None,
               shard: tuple[int, int] | None = None) -> dict:
    """The tensors of one step (flipped left-right per sample with probability 1/2 if ``cfg.flip``).

    ``data``: a :class:`DistillData` or a :class:`StreamingDistillData` (same batches, same values).
    ``shard=(rank, world)``: only the ``rank``-th of ``world`` contiguous blocks of the step's global
    batch (and their flips), so ``world`` processes together see exactly the one-process batch.
    """
    pool = torch.nonzero(supervised_mask).squeeze(1).numpy() if supervised_mask is not None else None
    n = len(pool) if pool is not None else len(data)
    idx = batch_indices(step, n, cfg.batch_size, cfg.seed)
    idx = torch.as_tensor(pool[idx] if pool is not None else idx)
    part = slice(None)
    if shard is not None:  # this process's block of the global batch (multi-process training)
        rank, world = shard
        local = len(idx) // world
        part = slice(rank * local, (rank + 1) * local)
    idx = idx[part]
    batch = data.batch(idx, cfg.label_source)
    if cfg.flip:
        flips = torch.from_numpy(np.random.default_rng([cfg.seed, step, 7]).random(cfg.batch_size) < 0.5)[part]
        for k, v in batch.items():
            v = v.clone()
            v[flips] = v[flips].flip(-1)
            batch[k] = v
    return batch


def compute_losses(model: EventSegModel, batch: dict, data: DistillData, cfg: TrainConfig) -> dict:
    """The method's loss terms for one batch: ``{'loss', 'f2e', 't2e', 'ce'}`` (scalar tensors)."""
    s = cfg.loss_stride
    # At the network's own stride (2) its last map is used as is: upsampling it to full resolution
    # only to average-pool it back cost a fifth of a step (benchmarks/bench_train_step.py).
    native = s > 1 and s == getattr(model.backbone, "native_stride", 1)
    feats = model.features(batch["input"], full_resolution=not native)
    if s > 1:  # the losses on a coarser grid (see TrainConfig.loss_stride)
        if not native:
            feats = F.avg_pool2d(feats, s, ceil_mode=True)
        batch = {k: (v[..., ::s, ::s] if k in ("superpixels", "pseudo_labels", "labels", "event_mask") else v)
                 for k, v in batch.items()}
    mask = batch["event_mask"] if cfg.event_mask else None
    zero = feats.sum() * 0.0
    out = {"f2e": zero, "t2e": zero, "ce": zero}
    if cfg.method in ("openess", "f2e_only"):
        # F2E keeps its f2e_dim-wide maps: both heads L2-normalise every pixel before the superpixel
        # means, so projecting the pooled features instead would be another loss (unlike T2E's fold)
        event, frame, superpixels = model.f2e_head(feats), model.frame_head(batch["frame_features"]), batch["superpixels"]
        if torch.is_grad_enabled() and process_group()[1] > 1:
            # every superpixel of the global batch is a negative, as in one process
            event, frame, superpixels, mask = gather_global_batch(event, frame, superpixels, mask)
        out["f2e"] = f2e_loss(event, frame, superpixels, tau=cfg.tau_f2e, event_mask=mask,
                              denominator=cfg.f2e_denominator)
    if cfg.method in ("openess", "maskclip", "dense_teacher"):
        # T2E's logits through the folded text head: the same loss as losses.t2e_loss on
        # model.text_head(feats) up to float rounding, without its CLIP-wide (512-channel) map, which
        # was most of a step's memory (models.heads: ProjectionHead.cosine_scores; tests/test_folded_t2e.py)
        cosines = model.text_head.cosine_scores(feats, data.text_embeddings[cfg.text_role].to(feats.device))
        out["t2e"] = t2e_loss_from_logits(cosines / cfg.tau_t2e, batch["pseudo_labels"], variant=cfg.t2e_variant,
                                          event_mask=mask, denominator=cfg.t2e_denominator)
    if cfg.method == "supervised":
        out["ce"] = F.cross_entropy(model.classifier(feats), batch["labels"], ignore_index=IGNORE_INDEX)
    alpha = cfg.alpha if cfg.method == "openess" else 1.0
    out["loss"] = total_loss(out["f2e"], out["t2e"], alpha) + out["ce"]
    return out


# ---------------------------------------------------------------------------------------------
# Optimiser, schedule, checkpoints
# ---------------------------------------------------------------------------------------------


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up over ``warmup_steps``, then cosine decay to ``min_lr_ratio`` at ``steps``."""
    if step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    span = max(1, cfg.steps - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / span)
    return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def make_optimizer(model: EventSegModel, cfg: TrainConfig):
    params = [p for n, p in model.named_parameters()
              if p.requires_grad and not (cfg.freeze_backbone and n.startswith("backbone."))]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg))
    return opt, sched


def save_checkpoint(path, model, opt, sched, step: int, history: list, cfg: TrainConfig) -> Path:
    """Write a checkpoint atomically (``<path>.<pid>.partial`` then ``os.replace``; one temporary name
    per process, so two processes writing the same checkpoint never write into one file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.partial")
    torch.save({"format": "openess-lite-train/1", "config": cfg.identity(), "step": step, "history": history,
                "model_config": asdict(model.config), "model": model.state_dict(), "optimizer": opt.state_dict() if opt else None,
                "scheduler": sched.state_dict() if sched else None}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path) -> dict:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    ckpt = load_torch_file(path, "training checkpoint", "delete it (or move it away) and rerun: the run starts "
                           "again from step 0")   # truncated / garbage: CorruptFileError naming the file
    if not isinstance(ckpt, dict) or ckpt.get("format") != "openess-lite-train/1":
        raise ValueError(f"{path} is not an openess-lite training checkpoint")
    return ckpt


def _init_from(model: EventSegModel, path) -> None:
    """Copy every tensor of another run's model whose name and shape match (e.g. pre-training)."""
    state = load_checkpoint(path)["model"]
    own = model.state_dict()
    own.update({k: v for k, v in state.items() if k in own and own[k].shape == v.shape})
    model.load_state_dict(own)


# ---------------------------------------------------------------------------------------------
# Devices
# ---------------------------------------------------------------------------------------------

DEVICES = ("auto", "cpu", "cuda", "mps")


def resolve_device(name="auto") -> torch.device:
    """``'auto'``: CUDA when available (this process's GPU under torchrun: ``LOCAL_RANK``), else
    the CPU; ``'cpu'``, ``'cuda'``, ``'cuda:1'``, ``'mps'`` as named (ValueError if not available)."""
    if isinstance(name, torch.device):
        return name
    kind = str(name).split(":")[0]
    if kind not in DEVICES:
        raise ValueError(f"unknown device {name!r}; expected one of {DEVICES}")
    if kind == "auto":
        kind = "cuda" if torch.cuda.is_available() else "cpu"
        name = kind
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("device 'cuda' requested but torch sees no CUDA GPU")
        if str(name) == "cuda":
            return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    if kind == "mps" and not torch.backends.mps.is_available():
        raise ValueError("device 'mps' requested but torch's MPS backend is not available")
    return torch.device(name)


def add_device_args(parser: argparse.ArgumentParser) -> None:
    """``--device auto|cpu|cuda|mps``, ``--amp``, ``--workers N``: the options every training and
    evaluation command takes (read them back with :func:`device_kwargs`)."""
    parser.add_argument("--device", default="cpu", help="auto | cpu | cuda | mps (default cpu: deterministic; "
                        "auto = CUDA when available)")
    parser.add_argument("--amp", action="store_true", help="mixed precision (CUDA only)")
    parser.add_argument("--workers", type=int, default=0, help="DataLoader worker processes (default 0)")


def check_amp(device: torch.device, amp: bool) -> None:
    """ValueError unless mixed precision is off or the device is a CUDA GPU (the only one ``amp`` supports)."""
    if amp and device.type != "cuda":
        raise ValueError(f"amp (mixed precision) needs a CUDA device, got {device.type!r}")


def device_kwargs(args) -> dict:
    """``{'device', 'amp', 'workers'}`` from parsed :func:`add_device_args` options (for :func:`train`),
    checked now (ValueError for a device torch cannot see, or ``--amp`` off CUDA), before any work starts."""
    device = resolve_device(args.device)
    check_amp(device, bool(args.amp))
    if int(args.workers) < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    return {"device": device, "amp": bool(args.amp), "workers": int(args.workers)}


# ---------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainResult:
    model: EventSegModel
    history: list  # one dict per step: step, loss, f2e, t2e, ce, lr
    config: TrainConfig
    resumed_from: int = 0


class StepBatches(Dataset):
    """Item ``s`` is the whole (flipped) batch of step ``s``: what a :class:`DataLoader` prefetches.

    Batches stay a pure function of ``(seed, step)`` (:func:`batch_indices`), so a resumed run, a
    run with data-loading workers and a multi-process run (each process its ``shard``) all see
    the batches of an uninterrupted one-process run.
    """

    def __init__(self, data, cfg: TrainConfig, supervised_mask=None, shard=None):
        self.data, self.cfg, self.mask, self.shard = data, cfg, supervised_mask, shard

    def __len__(self) -> int:
        return self.cfg.steps

    def __getitem__(self, step: int) -> dict:
        return make_batch(self.data, self.cfg, int(step), self.mask, self.shard)


def batch_loader(data, cfg: TrainConfig, steps, *, supervised_mask=None, shard=None, workers: int = 0,
                 device: torch.device = torch.device("cpu")) -> DataLoader:
    """A :class:`DataLoader` yielding the batches of ``steps`` in order (``workers`` processes read
    and encode ahead; pinned memory when training on CUDA)."""
    return DataLoader(StepBatches(data, cfg, supervised_mask, shard), batch_size=None, sampler=list(steps),
                      num_workers=workers, pin_memory=device.type == "cuda", persistent_workers=False,
                      prefetch_factor=2 if workers else None)


class _Objective(torch.nn.Module):
    """The model and its loss as one module, so DistributedDataParallel sees the whole forward."""

    def __init__(self, model: EventSegModel, data, cfg: TrainConfig):
        super().__init__()
        self.model, self.data, self.cfg = model, data, cfg

    def forward(self, batch: dict) -> dict:
        return compute_losses(self.model, batch, self.data, self.cfg)


def gather_global_batch(*tensors):
    """Each tensor (or None) concatenated over the processes along the batch axis, rank order (the
    global batch, as :func:`make_batch`'s contiguous shards split it). Float tensors are gathered
    with :func:`torch.distributed.nn.functional.all_gather`, whose backward returns each process the
    gradient of its own part: every process computes the same global F2E loss, and DDP's averaging
    of the parameter gradients then gives exactly the one-process gradient of that term."""
    out = []
    for t in tensors:
        if t is None:
            out.append(None)
        elif t.is_floating_point():
            with warnings.catch_warnings():  # deprecated for a private successor; still the public autograd gather
                warnings.simplefilter("ignore", FutureWarning)
                out.append(torch.cat(dist_nn.all_gather(t)))
        else:
            parts = [torch.empty_like(t) for _ in range(dist.get_world_size())]
            dist.all_gather(parts, t.contiguous())
            out.append(torch.cat(parts))
    return out


def process_group() -> tuple[int, int]:
    """``(rank, world_size)`` of the running torch.distributed job, ``(0, 1)`` without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def train(cfg: TrainConfig, data: DistillData, *, stop_after: int | None = None, progress: bool = True,
          callback=None, device="cpu", amp: bool = False, workers: int = 0, monitor=None,
          monitor_every: int = 0) -> TrainResult:
    """Run (or resume) one training run.

    Parameters
    ----------
    cfg : TrainConfig
    data : DistillData or StreamingDistillData
        In memory, or read from the files batch by batch (same batches, same values).
    stop_after : int, optional
        Stop after this many steps *of this call* (simulates an interruption; a checkpoint is
        written before returning).
    progress : bool
        Show a tqdm bar.
    callback : callable, optional
        ``callback(step, losses_dict)`` after every step (e.g. live plotting).
    device : str or torch.device
        ``'cpu'`` (default: deterministic, as always), ``'cuda'``, ``'mps'`` or ``'auto'``
        (:func:`resolve_device`).
    amp : bool
        Mixed precision on CUDA (bfloat16 autocast where supported, else float16 with loss scaling).
    workers : int
        DataLoader worker processes reading and encoding batches ahead (0: in this process).
    monitor : callable, optional
        ``monitor(model, steps_done) -> bool`` every ``monitor_every`` steps and after the last
        step, with the model in eval mode (back in train mode afterwards); True stops the run there
        (a checkpoint is written as for ``stop_after``). E.g. early stopping on a hold-out
        (:func:`openess_lite.experiments.finetune.finetune`). It must not change the model: then
        the run is the one without it, step for step. In a torch.distributed job every process
        calls it and all must return the same answer.

    Inside a torch.distributed job (``torchrun``, see :func:`main`) the model is wrapped in
    DistributedDataParallel, each process trains on its block of every global batch of
    ``cfg.batch_size`` samples (which must divide by the world size), F2E contrasts the superpixels
    of the whole global batch (:func:`gather_global_batch`), the logged losses are the mean over
    processes, and only rank 0 writes checkpoints (every rank resumes from them). BatchNorm
    statistics stay per process (SyncBatchNorm needs a GPU; on GPUs it could be switched on).

    Returns
    -------
    TrainResult with the model (eval mode, on ``device``) and the loss history.
    """
    device = resolve_device(device)
    check_amp(device, amp)
    rank, world = process_group()
    if monitor is not None and monitor_every < 1:
        raise ValueError(f"monitor_every must be >= 1 with a monitor, got {monitor_every}")
    if cfg.batch_size % world:
        raise ValueError(f"batch_size {cfg.batch_size} must be a multiple of the {world} processes")
    model = build_model(cfg, data)
    if cfg.init_from:
        _init_from(model, cfg.init_from)
    if cfg.freeze_backbone:
        for p in model.backbone.parameters():
            p.requires_grad_(False)
    model.to(device)
    opt, sched = make_optimizer(model, cfg)
    start, history = 0, []
    ckpt_path = Path(cfg.checkpoint) if cfg.checkpoint else None
    # an unreadable checkpoint is set aside as .corrupt with a warning and the run starts afresh
    ckpt = load_or_set_aside(ckpt_path, load_checkpoint, "training run") if ckpt_path is not None else None
    if ckpt is not None:
        if ckpt["config"] != cfg.identity():
            diff = {k: (ckpt["config"].get(k), v) for k, v in cfg.identity().items() if ckpt["config"].get(k) != v}
            raise ValueError(f"checkpoint {ckpt_path} belongs to another run (differs in {diff}); "
                             "delete it or choose another checkpoint path")
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        start, history = ckpt["step"], ckpt["history"]
    resumed_from = start
    supervised_mask = budget_mask(data.sequence, cfg.label_fraction) if cfg.method == "supervised" else None
    steps = 0 if cfg.method == "random" else cfg.steps
    end = steps if stop_after is None else min(steps, start + stop_after)
    objective = _Objective(model, data, cfg)
    if world > 1:  # gradients averaged over processes; heads a method does not train get none
        objective = DistributedDataParallel(objective, device_ids=[device.index] if device.type == "cuda" else None,
                                            find_unused_parameters=True)
    amp_dtype = torch.bfloat16 if amp and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler(device.type, enabled=amp and amp_dtype == torch.float16)
    model.train()
    if cfg.freeze_backbone:
        model.backbone.eval()  # frozen BatchNorm statistics too
    loader = batch_loader(data, cfg, range(start, end), supervised_mask=supervised_mask,
                          shard=(rank, world) if world > 1 else None, workers=workers, device=device)
    bar = tqdm(loader, initial=start, total=steps, desc=cfg.method, disable=not progress or rank != 0)
    for step, batch in enumerate(bar, start):
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        with torch.autocast(device.type, dtype=amp_dtype) if amp else contextlib.nullcontext():
            losses = objective(batch)
        opt.zero_grad(set_to_none=True)
        scaler.scale(losses["loss"]).backward()
        scaler.step(opt)
        scaler.update()
        values = torch.stack([v.detach().float() for v in losses.values()])
        if world > 1:  # the loss curve of the global batch: mean over processes
            dist.all_reduce(values)
            values /= world
        record = {"step": step, "lr": sched.get_last_lr()[0],
                  **{k: float(v) for k, v in zip(losses, values.cpu())}}
        sched.step()
        history.append(record)
        bar.set_postfix(loss=f"{record['loss']:.3f}")
        if callback is not None:
            callback(step, record)
        done = step + 1
        stop = monitor is not None and (done % monitor_every == 0 or done == end) and _monitored(
            monitor, model, done, cfg)
        if ckpt_path is not None and (done % cfg.checkpoint_every == 0 or done == end or stop):
            _save_on_rank0(ckpt_path, model, opt, sched, done, history, cfg, rank, world)
        if stop:
            break
    if ckpt_path is not None and end == start and not ckpt_path.exists():
        _save_on_rank0(ckpt_path, model, opt, sched, start, history, cfg, rank, world)
    model.eval()
    return TrainResult(model, history, cfg, resumed_from)


def _monitored(monitor, model: EventSegModel, done: int, cfg: TrainConfig) -> bool:
    """``monitor(model, done)`` with the model in eval mode, then back in train mode (the
    backbone's BatchNorm statistics stay frozen with ``freeze_backbone``, as in :func:`train`)."""
    model.eval()
    stop = bool(monitor(model, done))
    model.train()
    if cfg.freeze_backbone:
        model.backbone.eval()
    return stop


def _save_on_rank0(path, model, opt, sched, step, history, cfg, rank: int, world: int) -> None:
    """Rank 0 writes the checkpoint; the others wait for it (so a resume finds it complete)."""
    if rank == 0:
        save_checkpoint(path, model, opt, sched, step, history, cfg)
    if world > 1:
        dist.barrier()


# ---------------------------------------------------------------------------------------------
# Inference and evaluation
# ---------------------------------------------------------------------------------------------


class _EvalBatches(Dataset):
    """Item ``j``: inputs and labels of samples ``j * batch_size ...`` in split order (for a DataLoader)."""

    def __init__(self, data, batch_size: int, label_role: str):
        self.data, self.batch_size, self.role = data, batch_size, label_role

    def __len__(self) -> int:
        return -(-len(self.data) // self.batch_size)

    def __getitem__(self, j: int) -> dict:
        idx = np.arange(j * self.batch_size, min(len(self.data), (j + 1) * self.batch_size))
        b = self.data.batch(idx, self.role)
        return {"input": b["input"], "labels": b["labels"]}


@torch.no_grad()
def iter_predictions(model: EventSegModel, data, text_embeddings: torch.Tensor | None = None, *,
                     batch_size: int = 16, classifier: bool = False, workers: int = 0):
    """Yield ``(pred (B, H, W), labels (B, H, W))`` batch by batch, in split order, on the CPU.

    Zero-shot through :meth:`EventSegModel.predict_zero_shot` (class scores at the network's half
    resolution, upsampled last; the same argmax as the full-resolution cosines up to float
    rounding), or through the linear classifier if ``classifier`` (:meth:`EventSegModel.classifier_scores`:
    the same fold, so the argmax of ``classifier(features(x))`` up to float rounding, without the
    ``feat_dim``-wide full-resolution map; ``tests/test_fast_finetune.py``). Runs on the model's device.
    """
    model.eval()
    device = next(model.parameters()).device
    role = next(iter(data.text_embeddings))  # any role: only inputs and labels are used
    loader = DataLoader(_EvalBatches(data, batch_size, role), batch_size=None, num_workers=workers,
                        pin_memory=device.type == "cuda")
    for b in loader:
        x = b["input"].to(device, non_blocking=True)
        if classifier:
            pred = channel_argmax(model.classifier_scores(x))
        else:
            pred = model.predict_zero_shot(x, text_embeddings)
        yield pred.cpu(), b["labels"]


def predict(model: EventSegModel, data, text_embeddings: torch.Tensor | None = None,
            batch_size: int = 16, classifier: bool = False) -> torch.Tensor:
    """Zero-shot predictions ``(N, H, W)`` (or through the linear classifier if ``classifier``);
    for a large split use :func:`iter_predictions` (this holds all N maps)."""
    return torch.cat([p for p, _ in iter_predictions(model, data, text_embeddings, batch_size=batch_size,
                                                     classifier=classifier)])


def official_miou(iou) -> float:
    """mIoU the way ESS / OpenESS's ``evaluation/metrics.py`` reports it: the mean over *all* classes,
    a class absent from both labels and predictions (IoU ``NaN`` here) counting as 0."""
    return float(np.nan_to_num(np.asarray(iou, np.float64), nan=0.0).mean())


def evaluate_model(model: EventSegModel, data, cfg: TrainConfig, *, workers: int = 0) -> dict:
    """mIoU / acc / per-class IoU of a trained model on a split (zero-shot unless ``supervised``),
    accumulated batch by batch; ``miou_official``: :func:`official_miou` beside the kit's ``miou``
    (which leaves absent classes out)."""
    cm = ConfusionMatrix(data.num_classes)
    for pred, labels in iter_predictions(model, data, data.text_embeddings[cfg.text_role],
                                         classifier=cfg.method == "supervised", workers=workers):
        cm.update(pred, labels)
    metrics = cm.metrics()
    metrics["miou_official"] = official_miou(metrics["iou"])
    return metrics


def evaluate_pseudo_labels(data: DistillData) -> dict:
    """The teachers' own frame pseudo-labels against the ground truth: ``{role: metrics}``."""
    out = {}
    for role, pl in data.pseudo_labels.items():
        cm = ConfusionMatrix(data.num_classes)
        cm.update(pl, data.labels)
        out[role] = cm.metrics()
    return out


def config_from_dict(d: dict) -> TrainConfig:
    """Rebuild a TrainConfig from a dict (unknown keys rejected)."""
    names = {f.name for f in fields(TrainConfig)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"unknown TrainConfig field(s) {sorted(unknown)}")
    return TrainConfig(**d)


__all__ = ["METHODS", "TrainConfig", "DistillData", "encode_split", "load_distill_data", "model_config",
           "build_model", "batch_indices", "make_batch", "compute_losses", "lr_factor",
           "train", "TrainResult", "predict", "evaluate_model", "evaluate_pseudo_labels", "save_checkpoint",
           "load_checkpoint", "config_from_dict", "StreamingDistillData", "SampleEncoder", "StepBatches",
           "batch_loader", "iter_predictions", "official_miou", "resolve_device", "check_amp", "add_device_args",
           "device_kwargs", "process_group", "PAPER_PRESETS", "PAPER_TRAINING", "E2VID_WIDTHS", "paper_config",
           "paper_superpixels", "configure_parser", "main"]


# ---------------------------------------------------------------------------------------------
# The command: python -m openess_lite.train (one process, or torchrun --nproc-per-node N)
# ---------------------------------------------------------------------------------------------


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Options of ``python -m openess_lite.train`` (and of ``torchrun ... -m openess_lite.train``)."""
    parser.add_argument("--data", required=True, help="train sample file")
    parser.add_argument("--cache", default=None, help="its teacher cache (default: openess_lite.cache's default "
                        "path, built there by rank 0 if missing)")
    parser.add_argument("--test", default=None, help="test sample file, evaluated once at the end (rank 0)")
    parser.add_argument("--test-cache", default=None, help="the test file's teacher cache (default path)")
    parser.add_argument("--preset", default=None, choices=("paper",),
                        help="'paper': the paper's DSEC / DDD17 pre-training (paper_config); options below override it")
    parser.add_argument("--method", default=None, choices=METHODS)
    parser.add_argument("--setting", default=None, choices=("frame2voxel", "frame2recon", "frame2spike"))
    parser.add_argument("--e2vid-checkpoint", default=None, metavar="PATH",
                        help="frame2recon only: reconstructions from this E2VID checkpoint (rpg_e2vid's format, e.g. "
                             "E2VID_lightweight.pth.tar) instead of the kit's ReconNet")
    parser.add_argument("--teacher-dir", default=None, metavar="DIR",
                        help="build missing default caches with this folder's CLIP teachers (the paper's real "
                             "backbones by file name, e.g. ViT-B-16.openai.safetensors, or <bundled name>.pt; "
                             "see README) instead of the bundled ones")
    for name, kind in (("steps", int), ("batch-size", int), ("lr", float), ("seed", int)):
        parser.add_argument(f"--{name}", type=kind, default=None)
    parser.add_argument("--checkpoint", default=None, help="checkpoint to write every --checkpoint-every steps "
                        "and to resume from")
    parser.add_argument("--checkpoint-every", type=int, default=50)
    parser.add_argument("--stop-after", type=int, default=None, help="stop after this many steps of this call "
                        "(checkpoint written; rerun the command to resume)")
    parser.add_argument("--out", default=None, help="write config, loss history and metrics here (JSON, rank 0)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads per process")
    parser.add_argument("--no-progress", action="store_true")
    add_device_args(parser)


def config_from_args(args) -> TrainConfig:
    """The run's :class:`TrainConfig`: the preset (if any), then every option given."""
    given = {k: v for k, v in (("method", args.method), ("setting", args.setting), ("steps", args.steps),
                               ("batch_size", args.batch_size), ("lr", args.lr), ("seed", args.seed),
                               ("checkpoint", args.checkpoint)) if v is not None}
    given["checkpoint_every"] = args.checkpoint_every
    if args.preset == "paper":
        return paper_config(args.data, **given)
    return TrainConfig(**given)


def _cache_for(split, cache, n_superpixels: int, rank: int, world: int, teacher_dir=None) -> Path:
    """The split's teacher cache: the given file, or the default one (of ``teacher_dir``'s teachers
    when given: :func:`openess_lite.cache.teacher_set`), built by rank 0 if missing."""
    if cache is not None:
        if teacher_dir is not None:
            raise ValueError("--teacher-dir builds the default cache; it cannot apply to a given --cache file")
        return Path(cache)
    params = CacheParams(n_superpixels=n_superpixels)
    teachers = None if teacher_dir is None else teacher_set(split_size(split), params, teacher_dir)
    if rank == 0:
        build_cache(split, None, params, teachers=teachers)
    if world > 1:
        dist.barrier()
    return build_cache(split, None, params, teachers=teachers, progress=False)   # built: every rank gets its path


def main(args) -> int:
    """Train (and evaluate once) from the command line; under ``torchrun`` one process per GPU / CPU
    worker, joined in a process group (NCCL on CUDA, gloo on the CPU)."""
    if args.threads:
        torch.set_num_threads(args.threads)
    world_env = int(os.environ.get("WORLD_SIZE", 1))
    device = resolve_device(args.device)
    if world_env > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            torch.cuda.set_device(device)
    rank, world = process_group()
    try:
        cfg = config_from_args(args)
        m = paper_superpixels(args.data) if args.preset == "paper" else 100
        data = StreamingDistillData(args.data, _cache_for(args.data, args.cache, m, rank, world, args.teacher_dir),
                                    cfg.setting,
                                    seed=cfg.seed, e2vid_checkpoint=args.e2vid_checkpoint)
        result = train(cfg, data, progress=not args.no_progress, amp=args.amp, workers=args.workers, device=device,
                       stop_after=args.stop_after)
        if rank == 0:
            record = {"config": asdict(cfg), "world_size": world, "device": str(device), "amp": bool(args.amp),
                      "reconstruction": data.encoder.reconstruction,
                      "resumed_from": result.resumed_from, "history": result.history}
            if args.test:
                test = StreamingDistillData(args.test, _cache_for(args.test, args.test_cache, m, 0, 1, args.teacher_dir),
                                            cfg.setting,
                                            seed=cfg.seed, e2vid_checkpoint=args.e2vid_checkpoint)
                record["metrics"] = evaluate_model(result.model, test, cfg, workers=args.workers)
                print(f"test mIoU {record['metrics']['miou']:.2f} (official: all classes, absent = 0: "
                      f"{record['metrics']['miou_official']:.2f}), acc {record['metrics']['acc']:.2f}")
            if args.out:
                Path(args.out).parent.mkdir(parents=True, exist_ok=True)
                tmp = Path(str(args.out) + ".partial")
                tmp.write_text(json.dumps(record, indent=1))
                os.replace(tmp, args.out)
        if world > 1:
            dist.barrier()
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m openess_lite.train", description=__doc__.splitlines()[0])
    configure_parser(_parser)
    raise SystemExit(main(_parser.parse_args()))
