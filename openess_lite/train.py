r"""Training: OpenESS distillation, its annotation-free baselines, and the hooks for label-budget runs.

Why one file of ~560 lines: it is the kit's nanoGPT-style ``train.py``, read top to bottom
(config, data, model, batches and losses, schedule and checkpoints, the loop, evaluation); every
part is short, and splitting them would scatter the one loop a reader follows.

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

import math
import os
import warnings
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from .cache import TeacherCache
from .datasets.labels import IGNORE_INDEX
from .datasets.samples import SampleFile
from .datasets.splits import budget_mask
from .encodings import VoxelEncoder, leaky_integration, poisson_encode
from .encodings.recon import log_to_display
from .evaluate import ConfusionMatrix, predict_zero_shot
from .losses import DENOMINATORS, f2e_loss, t2e_loss, total_loss
from .models import EventSegModel, ModelConfig
from .models.recon_net import load_recon_net, reconstruct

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
        class-grouped contrastive form the paper writes), see :func:`~openess_lite.losses.t2e_loss`.
        The paper form is a softmax over *pixels* per class, blind to a per-class offset of the
        similarities, while zero-shot inference is an argmax over *classes* per pixel; on a held-out
        part of the synthetic train split it distilled far worse (3.8 vs ~18 mIoU after 100-150 steps
        with interim teachers), so the kit follows the official code.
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

    def event_mask(self, idx) -> torch.Tensor:
        """(B, H, W) bool: pixels where the encoding is non-zero (some event fell there)."""
        x = self.inputs[idx].float()
        dims = tuple(range(1, x.ndim - 2))
        return x.abs().amax(dim=dims) > 0

    def subset(self, idx) -> "DistillData":
        idx = torch.as_tensor(idx, dtype=torch.long)
        return DistillData(self.inputs[idx], self.labels[idx], self.superpixels[idx], self.frame_features[idx],
                           {k: v[idx] for k, v in self.pseudo_labels.items()}, self.text_embeddings,
                           self.sequence[idx], self.class_names)


def encode_split(split_path, setting: str, *, indices=None, num_bins: int = 5, spike_steps: int = 4,
                 seed: int = 0, progress: bool = True) -> torch.Tensor:
    """Encode every event window of a split for a setting.

    ``frame2voxel``: 5-bin voxel grids normalised by the mean/std of their non-zero cells (N, 5, H, W);
    ``frame2recon``: the bundled ReconNet's reconstruction (N, 1, H, W) (leaky integration if the
    network is missing); ``frame2spike``: Poisson spikes of the voxel grid scaled to [-1, 1],
    (N, T, 5, H, W) int8, seeded per sample. ``indices``: encode only these samples (in order).
    """
    out = []
    with SampleFile(split_path) as samples:
        H, W = samples.height, samples.width
        if setting == "frame2recon":
            reconstruct_fn = _reconstructor(H, W)
        voxel = VoxelEncoder(num_bins, normalize=setting == "frame2voxel", empty_ok=True)
        ids = range(len(samples)) if indices is None else [int(i) for i in indices]
        for i in tqdm(ids, desc=f"encode ({setting})", disable=not progress):
            ev = samples.events(i)
            if setting == "frame2voxel":
                out.append(voxel(ev, H, W))
            elif setting == "frame2recon":
                out.append(reconstruct_fn(ev))
            elif setting == "frame2spike":
                g = voxel(ev, H, W)
                g = g / g.abs().max().clamp(min=1e-6)
                gen = torch.Generator().manual_seed(seed * 100003 + i)
                out.append(poisson_encode(g, spike_steps, generator=gen).to(torch.int8))
            else:
                raise ValueError(f"unknown setting {setting!r}")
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


# ---------------------------------------------------------------------------------------------
# Model
# ---------------------------------------------------------------------------------------------


def model_config(cfg: TrainConfig, data: DistillData) -> ModelConfig:
    """The :class:`~openess_lite.models.ModelConfig` of a run: its config's sizes, the data's shapes."""
    return ModelConfig(cfg.setting, data.in_channels, data.frame_features.shape[1],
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


def make_batch(data: DistillData, cfg: TrainConfig, step: int, supervised_mask: torch.Tensor | None = None) -> dict:
    """The tensors of one step (flipped left-right per sample with probability 1/2 if ``cfg.flip``)."""
    pool = torch.nonzero(supervised_mask).squeeze(1).numpy() if supervised_mask is not None else None
    n = len(pool) if pool is not None else len(data)
    idx = batch_indices(step, n, cfg.batch_size, cfg.seed)
    idx = torch.as_tensor(pool[idx] if pool is not None else idx)
    batch = {"input": data.inputs[idx].float(), "superpixels": data.superpixels[idx],
             "frame_features": data.frame_features[idx], "labels": data.labels[idx],
             "pseudo_labels": data.pseudo_labels[cfg.label_source][idx],
             "event_mask": data.event_mask(idx)}
    if cfg.flip:
        flips = torch.from_numpy(np.random.default_rng([cfg.seed, step, 7]).random(len(idx)) < 0.5)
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
        out["f2e"] = f2e_loss(model.f2e_head(feats), model.frame_head(batch["frame_features"]),
                              batch["superpixels"], tau=cfg.tau_f2e, event_mask=mask,
                              denominator=cfg.f2e_denominator)
    if cfg.method in ("openess", "maskclip", "dense_teacher"):
        out["t2e"] = t2e_loss(model.text_head(feats), data.text_embeddings[cfg.text_role],
                              batch["pseudo_labels"], tau=cfg.tau_t2e, variant=cfg.t2e_variant, event_mask=mask,
                              denominator=cfg.t2e_denominator)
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
    """Write a checkpoint atomically (``<path>.partial`` then ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    torch.save({"format": "openess-lite-train/1", "config": cfg.identity(), "step": step, "history": history,
                "model_config": asdict(model.config), "model": model.state_dict(), "optimizer": opt.state_dict() if opt else None,
                "scheduler": sched.state_dict() if sched else None}, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path) -> dict:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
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
# The loop
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainResult:
    model: EventSegModel
    history: list  # one dict per step: step, loss, f2e, t2e, ce, lr
    config: TrainConfig
    resumed_from: int = 0


def train(cfg: TrainConfig, data: DistillData, *, stop_after: int | None = None, progress: bool = True,
          callback=None) -> TrainResult:
    """Run (or resume) one training run.

    Parameters
    ----------
    cfg : TrainConfig
    data : DistillData
    stop_after : int, optional
        Stop after this many steps *of this call* (simulates an interruption; a checkpoint is
        written before returning).
    progress : bool
        Show a tqdm bar.
    callback : callable, optional
        ``callback(step, losses_dict)`` after every step (e.g. live plotting).

    Returns
    -------
    TrainResult with the model (eval mode) and the loss history.
    """
    model = build_model(cfg, data)
    if cfg.init_from:
        _init_from(model, cfg.init_from)
    if cfg.freeze_backbone:
        for p in model.backbone.parameters():
            p.requires_grad_(False)
    opt, sched = make_optimizer(model, cfg)
    start, history = 0, []
    ckpt_path = Path(cfg.checkpoint) if cfg.checkpoint else None
    if ckpt_path is not None and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path)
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
    model.train()
    if cfg.freeze_backbone:
        model.backbone.eval()  # frozen BatchNorm statistics too
    bar = tqdm(range(start, end), initial=start, total=steps, desc=cfg.method, disable=not progress)
    step = start
    for step in bar:
        batch = make_batch(data, cfg, step, supervised_mask)
        losses = compute_losses(model, batch, data, cfg)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        opt.step()
        record = {"step": step, "lr": sched.get_last_lr()[0], **{k: float(v.detach()) for k, v in losses.items()}}
        sched.step()
        history.append(record)
        bar.set_postfix(loss=f"{record['loss']:.3f}")
        if callback is not None:
            callback(step, record)
        done = step + 1
        if ckpt_path is not None and (done % cfg.checkpoint_every == 0 or done == end):
            save_checkpoint(ckpt_path, model, opt, sched, done, history, cfg)
    if ckpt_path is not None and end == start and not ckpt_path.exists():
        save_checkpoint(ckpt_path, model, opt, sched, start, history, cfg)
    model.eval()
    return TrainResult(model, history, cfg, resumed_from)


# ---------------------------------------------------------------------------------------------
# Inference and evaluation
# ---------------------------------------------------------------------------------------------


@torch.no_grad()
def predict(model: EventSegModel, data: DistillData, text_embeddings: torch.Tensor | None = None,
            batch_size: int = 16, classifier: bool = False) -> torch.Tensor:
    """Zero-shot predictions ``(N, H, W)`` (or through the linear classifier if ``classifier``)."""
    model.eval()
    out = []
    for i in range(0, len(data), batch_size):
        x = data.inputs[i:i + batch_size].float()
        if classifier:
            out.append(model.classifier(model.features(x)).argmax(1))
        else:
            out.append(predict_zero_shot(model(x), text_embeddings))
    return torch.cat(out)


def evaluate_model(model: EventSegModel, data: DistillData, cfg: TrainConfig) -> dict:
    """mIoU / acc / per-class IoU of a trained model on a split (zero-shot unless ``supervised``)."""
    pred = predict(model, data, data.text_embeddings[cfg.text_role], classifier=cfg.method == "supervised")
    cm = ConfusionMatrix(data.num_classes)
    cm.update(pred, data.labels)
    return cm.metrics()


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
           "load_checkpoint", "config_from_dict"]
