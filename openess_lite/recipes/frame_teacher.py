"""Training the self-supervised frame teacher (``openess train-frame-teacher``): MoCo v2 on frames.

Why one file of ~790 lines: one recipe read top to bottom (frame bank, augmentations, the MoCo v2
objective, the loop with checkpoints, export, the linear probe and the card, the command line).

The paper's F2E distils a frozen frame network pre-trained by a self-supervised pretext task
(DINO, MoCo v2 or SwAV). This recipe trains the kit's small stand-in,
:class:`~openess_lite.models.frame_encoder.FrameEncoder`, on synthetic frames only: **RGB, no
labels, no captions.**

Why MoCo v2 (He et al. 2020; Chen et al. 2020, "Improved baselines"): its negatives come from a
queue of keys encoded by a slowly moving (momentum) copy of the encoder, so the number of
negatives does not depend on the batch. On one CPU core the batch is small (64 crops); SimCLR
would see only 126 negatives per query and DINO / SwAV need large batches or multi-crop to avoid
collapse, while MoCo v2 sees 4,096 at no extra cost and is known to train stably at small batch.
It is also one of the three objectives the paper names.

What MoCo v2 prescribes and what this recipe does:

* two views of one frame (the query and the key), each a random resized crop (scale 0.2-1,
  aspect 3/4-4/3) resized to ``crop`` px, colour jitter (brightness, contrast, saturation 0.4,
  hue 0.1; p = 0.8), grayscale (p = 0.2), Gaussian blur (p = 0.5) and a horizontal flip. As in
  MoCo v2 except: jitter is applied in a fixed order (torchvision permutes it), hue is rotated
  in YIQ space, and the blur's sigma range is scaled to the small crops (0.1-1.0 px instead of
  0.1-2.0 px at 224 px).
* the encoder's *dense* output map, globally averaged, then a 2-layer MLP projector; the loss is
  InfoNCE over one positive (the key of the same frame) and the queue's negatives, temperature
  0.2 (:func:`moco_infonce`). Pooling the dense map itself means training shapes the very
  features F2E will pool inside superpixels.
* the key encoder is an exponential moving average of the query encoder (momentum 0.99: the run
  is ~1,000 steps, not MoCo's 500k, so 0.999 would barely move); "shuffle BN" is emulated on one
  device by normalising the batch in ``bn_chunks`` chunks, the keys shuffled before chunking.
* AdamW with warm-up and cosine decay instead of MoCo v2's SGD (200 ImageNet epochs): in a
  25-CPU-minute budget Adam-type updates converge much faster (MoCo v3 also uses AdamW).

The frame bank is rendered from the synthetic world's ``TEACHER_SEEDS`` (scenes disjoint from
both bundled splits) with ``maps=False``, so no label map is ever produced, or read from the
*train* split's frames; the training function takes only an RGB array, and
:func:`frames_from_sample_file` refuses a file that holds test scenes.

The budget is CPU time of the training loop (``--cpu-minutes``; the cosine schedule follows it,
so a run on a busy machine still ends annealed and does the same amount of work), or a fixed
number of steps (``--steps``, exactly reproducible). Checkpoints every few minutes (atomic) and
resumes from the last one; batches are seeded by ``(seed, step)``, so a resumed steps-budget run
equals an uninterrupted one.

Quality figure (``--card``): a linear probe of the frozen features, trained per pixel on the
train split and scored on the test split with the kit's metrics, next to the same probe on a
randomly initialised encoder of the same architecture.
"""
from __future__ import annotations

import copy
import json
import math
import os
import re
import shlex
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from tqdm import tqdm

from .. import CACHE_DIR, DATA_DIR
from ..datasets.labels import DSEC11_NAMES
from ..datasets.samples import SampleFile
from ..datasets.synthetic import split_path
from ..evaluate import fit_linear_head, segmentation_metrics
from ..models.frame_encoder import (FRAME_TEACHER_FILE, FrameEncoder, FrameEncoderConfig, build_frame_encoder,
                                    load_frame_teacher, save_frame_teacher)
from ..safe_io import load_or_set_aside, load_torch_file
from ..synthetic import world as synthetic_world

CARD_FILE = "FRAME_TEACHER_CARD.md"
CARD_RESULTS_FILE = "frame_teacher_card.json"
NUM_CLASSES = len(DSEC11_NAMES)


# --------------------------------------------------------------------------- the frame bank (RGB only)

def render_rgb_bank(seeds, fractions, height: int = 112, width: int = 160, world=None) -> np.ndarray:
    """Render RGB frames of synthetic scenes: scene ``seed`` at ``t = fraction * duration_s``.

    Only RGB is rendered (``maps=False``): no label map exists at any point. Seeds of the test
    split (``world.TEST_SEEDS``) are refused.

    Returns
    -------
    np.ndarray, uint8, shape ``(len(seeds) * len(fractions), height, width, 3)``
    """
    world = world or synthetic_world
    seeds = [int(s) for s in seeds]
    bad = [s for s in seeds if s in world.TEST_SEEDS]
    if bad:
        raise ValueError(f"seeds {bad[:5]} belong to the test split (TEST_SEEDS); the frame teacher "
                         "never trains on test scenes")
    rgb = []
    for seed in tqdm(seeds, desc="rendering frames (RGB only)"):
        scene = world.make_scene(seed, height=height, width=width)
        for fr in fractions:
            rgb.append(scene.render(float(fr) * scene.duration_s, maps=False)["rgb"])
    return np.stack(rgb)


def frames_from_sample_file(path) -> np.ndarray:
    """The RGB frames ``(N, H, W, 3)`` uint8 of a sample file; only ``/frames`` is read.

    Refuses (``ValueError``) a file whose scene seeds overlap the test split's, or that is named
    like a test split, so the frame teacher cannot be trained on test frames by accident.
    """
    with SampleFile(path) as sf:
        seeds = np.asarray(sf.attrs.get("scene_seeds", []), dtype=np.int64).ravel()
        test = synthetic_world.TEST_SEEDS
        if Path(path).stem.lower().startswith("test") or ((seeds >= test.start) & (seeds < test.stop)).any():
            raise ValueError(f"{path} holds test-split frames; train the frame teacher on teacher seeds or "
                             "the train split only")
        return sf.file["frames"][:]


def load_or_render_bank(cache, scenes: int, frames_per_scene: int, world=None) -> np.ndarray:
    """RGB bank from ``world.TEACHER_SEEDS[:scenes]`` (``.npz`` cache, rendered if missing)."""
    cache = Path(cache)
    if cache.exists():
        z = np.load(cache, allow_pickle=False)
        if z["rgb"].shape[0] == scenes * frames_per_scene:
            return z["rgb"]
    world = world or synthetic_world
    fractions = (np.arange(frames_per_scene) + 0.5) / frames_per_scene  # evenly inside each scene
    rgb = render_rgb_bank(world.TEACHER_SEEDS[:scenes], fractions, world=world)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(cache.name + ".partial.npz")
    np.savez(tmp, rgb=rgb)
    os.replace(tmp, cache)
    return rgb


# --------------------------------------------------------------------------- augmentations

@dataclass
class AugmentConfig:
    """MoCo v2's augmentation ("aug_plus"), sized for small frames (see the module docstring)."""
    crop: int = 64                    # output side of every view, px
    scale: tuple = (0.2, 1.0)         # crop area as a fraction of the frame
    ratio: tuple = (3 / 4, 4 / 3)     # crop aspect ratio w / h
    jitter: tuple = (0.4, 0.4, 0.4, 0.1)  # brightness, contrast, saturation, hue
    p_jitter: float = 0.8
    p_gray: float = 0.2
    p_blur: float = 0.5
    blur_sigma: tuple = (0.1, 1.0)    # px at the output size
    p_flip: float = 0.5


def sample_view_params(rng: np.random.Generator, n: int, height: int, width: int, aug: AugmentConfig) -> dict:
    """Random parameters of ``n`` views (numpy arrays of length ``n``), as torchvision draws them.

    Crop boxes follow RandomResizedCrop: area ~ U(scale) * H * W, log-aspect ~ U(log ratio);
    up to 10 tries per view, the whole frame if none fits.
    """
    tries = 10
    area = height * width * rng.uniform(*aug.scale, size=(n, tries))
    logr = rng.uniform(math.log(aug.ratio[0]), math.log(aug.ratio[1]), size=(n, tries))
    w = np.round(np.sqrt(area * np.exp(logr)))
    h = np.round(np.sqrt(area / np.exp(logr)))
    fits = (w <= width) & (h <= height) & (w > 0) & (h > 0)
    first = np.argmax(fits, axis=1)
    ok = fits[np.arange(n), first]
    w = np.where(ok, w[np.arange(n), first], width)
    h = np.where(ok, h[np.arange(n), first], height)
    x0 = np.floor(rng.uniform(size=n) * (width - w + 1))
    y0 = np.floor(rng.uniform(size=n) * (height - h + 1))
    b, c, s, hue = aug.jitter
    return {"box": np.stack([x0, y0, w, h], 1).astype(np.float32),
            "flip": rng.uniform(size=n) < aug.p_flip,
            "jitter": rng.uniform(size=n) < aug.p_jitter,
            "brightness": rng.uniform(1 - b, 1 + b, size=n).astype(np.float32),
            "contrast": rng.uniform(1 - c, 1 + c, size=n).astype(np.float32),
            "saturation": rng.uniform(1 - s, 1 + s, size=n).astype(np.float32),
            "hue": rng.uniform(-hue, hue, size=n).astype(np.float32),
            "gray": rng.uniform(size=n) < aug.p_gray,
            "blur": rng.uniform(size=n) < aug.p_blur,
            "sigma": rng.uniform(*aug.blur_sigma, size=n).astype(np.float32)}


_LUMA = torch.tensor([0.299, 0.587, 0.114])
_RGB2YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])


def _gray(x: torch.Tensor) -> torch.Tensor:
    """Luma ``(B, 1, H, W)`` of RGB ``(B, 3, H, W)``."""
    return torch.einsum("c,bchw->bhw", _LUMA, x)[:, None]


def _per(v, x: torch.Tensor) -> torch.Tensor:
    """A per-sample numpy vector as a ``(B, 1, 1, 1)`` tensor broadcastable against ``x``."""
    return torch.as_tensor(v, dtype=x.dtype).view(-1, 1, 1, 1)


def crop_resize_flip(images: torch.Tensor, box: np.ndarray, flip: np.ndarray, size: int) -> torch.Tensor:
    """Cut boxes ``(x0, y0, w, h)`` (px) out of ``(B, 3, H, W)`` and resize them to ``size`` (bilinear).

    One ``grid_sample``: output pixel centres are mapped linearly onto the box (box edges onto
    the output's edges, ``align_corners=False`` convention); a flip negates the x scale.
    """
    B, _, H, W = images.shape
    x0, y0, w, h = (torch.as_tensor(box[:, i]) for i in range(4))
    sx, sy = w / W, h / H
    tx, ty = (2 * x0 + w) / W - 1, (2 * y0 + h) / H - 1
    sx = torch.where(torch.as_tensor(flip), -sx, sx)
    theta = torch.zeros(B, 2, 3)
    theta[:, 0, 0], theta[:, 0, 2], theta[:, 1, 1], theta[:, 1, 2] = sx, tx, sy, ty
    grid = F.affine_grid(theta, (B, 3, size, size), align_corners=False)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)


def colour_jitter(x: torch.Tensor, p: dict) -> torch.Tensor:
    """Brightness, contrast, saturation, then hue (YIQ rotation), each clamped to [0, 1]; only where ``p['jitter']``."""
    y = (x * _per(p["brightness"], x)).clamp(0, 1)
    m = _gray(y).mean((2, 3), keepdim=True)
    y = ((y - m) * _per(p["contrast"], x) + m).clamp(0, 1)
    g = _gray(y)
    y = ((y - g) * _per(p["saturation"], x) + g).clamp(0, 1)
    yiq = torch.einsum("ij,bjhw->bihw", _RGB2YIQ, y)
    ang = torch.as_tensor(p["hue"], dtype=x.dtype) * 2 * math.pi
    cos, sin = torch.cos(ang).view(-1, 1, 1), torch.sin(ang).view(-1, 1, 1)
    i, q = yiq[:, 1] * cos - yiq[:, 2] * sin, yiq[:, 1] * sin + yiq[:, 2] * cos
    y = torch.einsum("ij,bjhw->bihw", torch.linalg.inv(_RGB2YIQ), torch.stack([yiq[:, 0], i, q], 1)).clamp(0, 1)
    return torch.where(_per(p["jitter"], x).bool(), y, x)


def gaussian_blur(x: torch.Tensor, sigma: np.ndarray, apply: np.ndarray, k: int = 7) -> torch.Tensor:
    """Separable Gaussian blur with a per-sample ``sigma`` (px), only where ``apply``; reflect padding."""
    B, C, H, W = x.shape
    r = torch.arange(k, dtype=x.dtype) - k // 2
    ker = torch.exp(-0.5 * (r[None] / torch.as_tensor(sigma, dtype=x.dtype)[:, None]) ** 2)
    ker = (ker / ker.sum(1, keepdim=True)).repeat_interleave(C, 0)       # (B*C, k)
    y = F.pad(x.reshape(1, B * C, H, W), (k // 2,) * 4, mode="reflect")
    y = F.conv2d(y, ker.view(B * C, 1, k, 1), groups=B * C)
    y = F.conv2d(y, ker.view(B * C, 1, 1, k), groups=B * C).view(B, C, H, W)
    return torch.where(torch.as_tensor(apply).view(-1, 1, 1, 1), y, x)


def make_views(frames_u8: torch.Tensor, p: dict, aug: AugmentConfig) -> torch.Tensor:
    """One augmented view per frame: ``(B, H, W, 3)`` uint8 -> ``(B, 3, crop, crop)`` float in [0, 1]."""
    x = frames_u8.permute(0, 3, 1, 2).float() / 255.0
    x = crop_resize_flip(x, p["box"], p["flip"], aug.crop)
    x = colour_jitter(x, p)
    x = torch.where(_per(p["gray"], x).bool(), _gray(x).expand_as(x), x)
    return gaussian_blur(x, p["sigma"], p["blur"])


# --------------------------------------------------------------------------- the objective

def moco_infonce(q: torch.Tensor, k: torch.Tensor, queue: torch.Tensor, tau: float) -> torch.Tensor:
    """MoCo's InfoNCE: each query's positive is its own key, its negatives the queue.

    Parameters
    ----------
    q, k : (B, D) L2-normalised query and key embeddings (``k`` carries no gradient).
    queue : (K, D) L2-normalised keys of earlier batches.
    tau : temperature.

    Returns
    -------
    Scalar: mean over the batch of ``-log(exp(q.k/tau) / (exp(q.k/tau) + sum_n exp(q.n/tau)))``.
    """
    pos = (q * k).sum(1, keepdim=True)
    neg = q @ queue.t()
    logits = torch.cat([pos, neg], 1) / tau
    return F.cross_entropy(logits, torch.zeros(len(q), dtype=torch.long))


def batch_infonce(q: torch.Tensor, k: torch.Tensor, tau: float) -> torch.Tensor:
    """InfoNCE within a batch: query ``i``'s positive is key ``i``, its negatives the other keys.

    ``q, k (B, D)`` L2-normalised; returns the mean of ``-log softmax_j(q_i.k_j / tau)[i]``.
    """
    return F.cross_entropy(q @ k.t() / tau, torch.arange(len(q)))


@torch.no_grad()
def heldout_infonce(moco: "MoCo", views_q: torch.Tensor, views_k: torch.Tensor, tau: float) -> float:
    """A label-free progress measure: :func:`batch_infonce` of fixed views of held-out frames.

    MoCo's training loss is a poor progress signal: its negatives are queued keys of *older* key
    encoders, so while the encoder moves fast the fresh positive is easy to tell from stale
    negatives, and the loss rises as the learning rate anneals and the queue becomes consistent.
    Here both views go through the current query encoder and projector (eval mode), the
    negatives are the other held-out frames, and views and frames never change during a run;
    chance level is ``log(len(views_q))``.
    """
    was_training = moco.training
    moco.eval()
    q = moco.embed(moco.encoder_q, moco.head_q, views_q)
    k = moco.embed(moco.encoder_q, moco.head_q, views_k)
    moco.train(was_training)
    return float(batch_infonce(q, k, tau))


def heldout_views(frames: np.ndarray, aug: "AugmentConfig", seed: int) -> tuple:
    """Two fixed augmented views ``(V, 3, crop, crop)`` of each held-out frame (seeded)."""
    rng = np.random.default_rng([seed, 999_999])
    batch = torch.from_numpy(frames)
    H, W = frames.shape[1:3]
    return tuple(make_views(batch, sample_view_params(rng, len(frames), H, W, aug), aug) for _ in range(2))


class Projector(nn.Sequential):
    """MoCo v2's 2-layer MLP head on the globally pooled dense map: D -> hidden -> out."""

    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__(nn.Linear(d_in, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, d_out))


def chunked(net: nn.Module, x: torch.Tensor, chunks: int) -> torch.Tensor:
    """``net`` applied to ``chunks`` slices of the batch: BatchNorm statistics per slice, as on ``chunks`` GPUs."""
    return torch.cat([net(c) for c in x.chunk(chunks)]) if chunks > 1 else net(x)


class MoCo(nn.Module):
    """Query encoder + projector, their momentum copies, and the queue of keys."""

    def __init__(self, encoder: FrameEncoder, hidden: int, dim: int, queue_size: int, seed: int = 0):
        super().__init__()
        torch.manual_seed(seed)
        self.encoder_q = encoder
        self.head_q = Projector(encoder.feat_dim, hidden, dim)
        self.encoder_k = copy.deepcopy(self.encoder_q).requires_grad_(False)
        self.head_k = copy.deepcopy(self.head_q).requires_grad_(False)
        self.register_buffer("queue", F.normalize(torch.randn(queue_size, dim), dim=1))
        self.register_buffer("ptr", torch.zeros((), dtype=torch.long))

    def embed(self, encoder, head, x):
        return F.normalize(head(encoder(x).mean((2, 3))), dim=1)

    @torch.no_grad()
    def momentum_update(self, m: float) -> None:
        for pk, pq in zip(list(self.encoder_k.parameters()) + list(self.head_k.parameters()),
                          list(self.encoder_q.parameters()) + list(self.head_q.parameters())):
            pk.mul_(m).add_(pq.detach(), alpha=1 - m)

    @torch.no_grad()
    def enqueue(self, k: torch.Tensor) -> None:
        K, i = len(self.queue), int(self.ptr)
        idx = (torch.arange(len(k)) + i) % K
        self.queue[idx] = k
        self.ptr.fill_((i + len(k)) % K)

    def step_loss(self, xq, xk, perm: np.ndarray, tau: float, m: float, bn_chunks: int) -> torch.Tensor:
        """Loss of one batch; updates the key encoder (before encoding keys, as MoCo) and the queue."""
        q = chunked(lambda x: self.embed(self.encoder_q, self.head_q, x), xq, bn_chunks)
        with torch.no_grad():
            self.momentum_update(m)
            perm_t = torch.as_tensor(perm)
            k = chunked(lambda x: self.embed(self.encoder_k, self.head_k, x), xk[perm_t], bn_chunks)
            k = k[torch.argsort(perm_t)]                  # un-shuffle
        queue = self.queue.clone()                        # the queue is updated in place below
        loss = moco_infonce(q, k, queue, tau)
        with torch.no_grad():                             # label-free progress: is the key found?
            self.last_accuracy = float(((q * k).sum(1) > (q @ queue.t()).max(1).values).float().mean())
        self.enqueue(k)
        return loss


# --------------------------------------------------------------------------- training

@dataclass
class FrameTeacherConfig:
    out_dir: str = str(CACHE_DIR / "frame_teacher")   # checkpoints (resumed if present)
    bank: str = "teacher-seeds"       # or "train-split" (the bundled train.h5 frames)
    scenes: int = 1500                # teacher-seeds bank: the first scenes of world.TEACHER_SEEDS
    frames_per_scene: int = 2
    steps: int = 0                    # > 0: a fixed number of steps (schedule over steps)
    cpu_minutes: float = 25.0         # steps == 0: CPU time of the training loop (schedule over it)
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 50
    tau: float = 0.2
    momentum: float = 0.99
    queue_size: int = 4096
    proj_hidden: int = 512
    proj_dim: int = 128
    bn_chunks: int = 4
    seed: int = 0
    threads: int = 1
    ckpt_every_s: float = 180.0
    log_every: int = 25
    val_frames: int = 128             # frames held out of training for the held-out InfoNCE
    val_every: int = 100              # steps between held-out InfoNCE measurements (not budgeted)
    meanwhile: str = ""               # what else ran on the machine (for the card)
    encoder: dict = None              # FrameEncoderConfig fields; None = defaults
    augment: dict = None              # AugmentConfig fields; None = defaults

    def __post_init__(self):
        if self.bank not in ("teacher-seeds", "train-split"):
            raise ValueError(f"bank must be 'teacher-seeds' or 'train-split', got {self.bank!r}")
        if self.steps <= 0 and self.cpu_minutes <= 0:
            raise ValueError("give a budget: steps > 0 or cpu_minutes > 0")
        if self.batch_size < 2 or self.batch_size % self.bn_chunks:
            raise ValueError(f"batch_size ({self.batch_size}) must be >= 2 and divisible by bn_chunks "
                             f"({self.bn_chunks})")
        self.encoder = asdict(FrameEncoderConfig(**(self.encoder or {})))
        self.augment = asdict(AugmentConfig(**(self.augment or {})))


def lr_factor(cfg: FrameTeacherConfig, step: int, progress: float) -> float:
    """Linear warm-up over ``warmup_steps``, then cosine decay to 0 at ``progress`` = 1."""
    warm = min(1.0, (step + 1) / cfg.warmup_steps)
    return warm * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def _save_atomic(obj, path: Path) -> None:
    tmp = path.with_name(path.name + ".partial")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def build_bank(cfg: FrameTeacherConfig) -> np.ndarray:
    """The RGB frames the recipe trains on (see :class:`FrameTeacherConfig`'s ``bank``)."""
    if cfg.bank == "train-split":
        return frames_from_sample_file(split_path("train"))
    return load_or_render_bank(Path(cfg.out_dir) / f"bank_{cfg.scenes}x{cfg.frames_per_scene}.npz",
                               cfg.scenes, cfg.frames_per_scene)


def train_frame_teacher(cfg: FrameTeacherConfig, frames: np.ndarray, log=print,
                        stop_after_steps: int | None = None) -> Path:
    """Train (or resume) the frame teacher on RGB ``frames``; returns the last checkpoint's path.

    Parameters
    ----------
    cfg : FrameTeacherConfig
    frames : np.ndarray, uint8, ``(N, H, W, 3)``
        RGB frames only: the recipe has no access to labels by construction.
    log : callable
        Receives one progress line every ``cfg.log_every`` steps.
    stop_after_steps : int, optional
        Stop (and checkpoint) after this many steps of *this call*, as an interruption would.
    """
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 RGB (N, H, W, 3), got {frames.dtype} {frames.shape}")
    if len(frames) < cfg.batch_size + 2:
        raise ValueError(f"the bank has {len(frames)} frames; it needs at least one batch ({cfg.batch_size}) "
                         "and 2 held-out frames")
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    aug = AugmentConfig(**cfg.augment)
    moco = MoCo(build_frame_encoder(cfg.encoder, seed=cfg.seed), cfg.proj_hidden, cfg.proj_dim,
                cfg.queue_size, seed=cfg.seed)
    moco = moco.to(memory_format=torch.channels_last)  # faster convolutions on CPU, same numbers
    params = [p for p in moco.parameters() if p.requires_grad]
    decay = [p for p in params if p.ndim >= 2]
    no_decay = [p for p in params if p.ndim < 2]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr)
    step, cpu_s, wall_s, history = 0, 0.0, 0.0, []
    load = [list(os.getloadavg())]
    # an unreadable checkpoint (truncated, garbage) is set aside as .corrupt with a warning naming
    # it, and the run starts afresh, as train.train does; a missing one gives None
    ck = load_or_set_aside(ckpt_path, lambda p: load_torch_file(p, "frame teacher checkpoint", "it cannot be resumed"),
                           "frame teacher training")
    if ck is not None:
        moco.load_state_dict(ck["moco"])
        opt.load_state_dict(ck["opt"])
        step, cpu_s, wall_s, history, load = ck["step"], ck["cpu_s"], ck["wall_s"], ck["history"], ck["load"]
        log(f"resumed at step {step} ({cpu_s / 60:.1f} CPU min done)")

    def save():
        _save_atomic({"moco": moco.state_dict(), "opt": opt.state_dict(), "step": step, "cpu_s": cpu_s,
                      "wall_s": wall_s, "history": history, "load": load, "config": asdict(cfg),
                      "frames": len(frames), "heldout_frames": n_val, "frame_shape": list(frames.shape[1:3])},
                     ckpt_path)

    def progress():
        return step / cfg.steps if cfg.steps > 0 else cpu_s / (cfg.cpu_minutes * 60)

    # hold out a fixed set of frames: the label-free progress measure (heldout_infonce)
    perm = np.random.default_rng(12345).permutation(len(frames))
    n_val = min(cfg.val_frames, len(frames) - cfg.batch_size)
    val_q, val_k = heldout_views(frames[np.sort(perm[:n_val])], aug, cfg.seed) if n_val >= 2 else (None, None)
    bank = torch.from_numpy(frames[np.sort(perm[n_val:])] if n_val >= 2 else frames)
    N, H, W = bank.shape[:3]

    def measure():
        if val_q is not None and not any(h.get("step") == step and "heldout_infonce" in h for h in history):
            v = heldout_infonce(moco, val_q, val_k, cfg.tau)
            history.append({"step": step, "heldout_infonce": round(v, 4)})
            log(f"step {step} held-out InfoNCE {v:.3f} (chance {math.log(n_val):.3f}, {n_val} frames)")

    if step == 0:
        measure()
    t_ckpt, loss_sum, acc_sum, n_sum, done_here = time.time(), 0.0, 0.0, 0, 0
    moco.train()
    while progress() < 1.0 and (stop_after_steps is None or done_here < stop_after_steps):
        c0, w0 = time.process_time(), time.time()
        rng = np.random.default_rng([cfg.seed, step])
        idx = np.sort(rng.choice(N, cfg.batch_size, replace=False))
        batch = bank[torch.as_tensor(idx)]
        xq = make_views(batch, sample_view_params(rng, len(idx), H, W, aug), aug)
        xk = make_views(batch, sample_view_params(rng, len(idx), H, W, aug), aug)
        perm = rng.permutation(len(idx))
        for g in opt.param_groups:
            g["lr"] = cfg.lr * lr_factor(cfg, step, progress())
        loss = moco.step_loss(xq.contiguous(memory_format=torch.channels_last),
                              xk.contiguous(memory_format=torch.channels_last),
                              perm, cfg.tau, cfg.momentum, cfg.bn_chunks)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        done_here += 1
        cpu_s += time.process_time() - c0
        wall_s += time.time() - w0
        loss_sum += loss.item()
        acc_sum += moco.last_accuracy
        n_sum += 1
        if step % cfg.log_every == 0:
            history.append({"step": step, "loss": round(loss_sum / n_sum, 4),
                            "instance_acc": round(100 * acc_sum / n_sum, 1), "cpu_min": round(cpu_s / 60, 2)})
            log(f"step {step} loss {loss_sum / n_sum:.3f} key found {100 * acc_sum / n_sum:.0f}% "
                f"lr {opt.param_groups[0]['lr']:.2e} "
                f"{step * cfg.batch_size / max(cpu_s, 1e-9):.0f} img/CPU-s ({cpu_s / 60:.1f} CPU min, "
                f"{wall_s / 60:.1f} wall min, progress {progress():.2f})")
            loss_sum, acc_sum, n_sum = 0.0, 0.0, 0
        if step % cfg.val_every == 0:
            measure()
        if time.time() - t_ckpt > cfg.ckpt_every_s:
            save()
            t_ckpt = time.time()
    if progress() >= 1.0:
        measure()
    load.append(list(os.getloadavg()))
    save()
    log(f"stopped at step {step}: {cpu_s / 60:.1f} CPU min, {wall_s / 60:.1f} wall min")
    return ckpt_path


def export_frame_teacher(ckpt_path, dest=None, command: str = "") -> Path:
    """Write the checkpoint's query encoder as the bundled fp16 frame teacher, training facts inside."""
    ck = load_torch_file(ckpt_path, "frame teacher checkpoint", "rerun `openess train-frame-teacher` (it resumes "
                         "from the last readable checkpoint) with --export")
    cfg = ck["config"]
    encoder = build_frame_encoder(cfg["encoder"])
    prefix = "encoder_q."
    encoder.load_state_dict({k[len(prefix):]: v for k, v in ck["moco"].items() if k.startswith(prefix)})
    meta = {"objective": "MoCo v2 (InfoNCE against a momentum-encoder queue)", "steps": ck["step"],
            "cpu_minutes": round(ck["cpu_s"] / 60, 2), "wall_minutes": round(ck["wall_s"] / 60, 2),
            "loadavg_start_end": [[round(x, 2) for x in la] for la in ck["load"]], "frames": ck["frames"],
            "heldout_frames": ck.get("heldout_frames"),
            "frame_shape": ck["frame_shape"],
            "config": cfg, "history": ck["history"], "command": command}
    return save_frame_teacher(encoder, dest, meta)


# --------------------------------------------------------------------------- the linear probe

@torch.no_grad()
def dense_features(encoder: FrameEncoder, frames_u8: np.ndarray, batch: int = 16) -> torch.Tensor:
    """Frozen features ``(N, D, ceil(H/4), ceil(W/4))`` of uint8 frames ``(N, H, W, 3)`` (eval mode)."""
    encoder.eval()
    out = []
    for i in range(0, len(frames_u8), batch):
        x = torch.from_numpy(np.ascontiguousarray(frames_u8[i:i + batch])).permute(0, 3, 1, 2).float() / 255
        out.append(encoder(x))
    return torch.cat(out)


def sample_at_pixels(feats: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor, stride: int) -> torch.Tensor:
    """Bilinearly upsampled features at pixel centres: ``(N, D, h, w)`` and ``(N, P)`` -> ``(N, P, D)``.

    Equal to upsampling the map by ``stride`` (bilinear, ``align_corners=False``) and reading the
    pixels, without building the full-resolution map.
    """
    h, w = feats.shape[-2:]
    gx = (2 * cols.float() + 1) / (w * stride) - 1
    gy = (2 * rows.float() + 1) / (h * stride) - 1
    grid = torch.stack([gx, gy], -1)[:, None]                       # (N, 1, P, 2)
    return F.grid_sample(feats, grid, mode="bilinear", padding_mode="border",
                         align_corners=False)[:, :, 0].transpose(1, 2)


def upsample_to_pixels(maps: torch.Tensor, height: int, width: int, stride: int) -> torch.Tensor:
    """``(N, C, h, w)`` at ``stride`` -> ``(N, C, height, width)``: the same upsampling as :func:`sample_at_pixels`."""
    h, w = maps.shape[-2:]
    up = F.interpolate(maps, size=(h * stride, w * stride), mode="bilinear", align_corners=False)
    return up[..., :height, :width]


def linear_probe(encoder: FrameEncoder, train_frames, train_labels, test_frames, test_labels,
                 pixels_per_frame: int = 1024, epochs: int = 30, lr: float = 5e-3, seed: int = 0) -> dict:
    """Per-pixel linear probe of frozen dense features: train on ``train_*``, score on ``test_*``.

    Features are upsampled bilinearly to pixels. Training uses ``pixels_per_frame`` random
    labelled pixels per train frame and the kit's one probe head,
    :func:`~openess_lite.evaluate.fit_linear_head` (features standardised with their train mean
    and std, a linear layer and cross-entropy; Adam, ``epochs`` passes in shuffled mini-batches of
    4,096 pixels drawn by the pixel sampler's generator, no weight decay). The layer is initialised
    from torch's global RNG as the caller left it, which is how the bundled card was measured.
    Because the probe is linear, test logits are computed on the feature grid and *then* upsampled,
    which equals classifying the upsampled features. Returns
    :func:`~openess_lite.evaluate.segmentation_metrics` (percent) of the argmax over all test pixels.
    """
    g = torch.Generator().manual_seed(seed)
    stride = encoder.stride
    feats = dense_features(encoder, train_frames)
    labels = torch.from_numpy(np.asarray(train_labels).astype(np.int64))
    N, H, W = labels.shape
    rows = torch.randint(0, H, (N, pixels_per_frame), generator=g)
    cols = torch.randint(0, W, (N, pixels_per_frame), generator=g)
    x = sample_at_pixels(feats, rows, cols, stride).reshape(-1, feats.shape[1])
    y = labels[torch.arange(N)[:, None], rows, cols].reshape(-1)
    keep = y < NUM_CLASSES                                          # drop ignore (255)
    # seed=None: not re-seeded, so the bundled card's figures still follow (seeding moves them by ~0.01)
    weight, bias = fit_linear_head(x[keep], y[keep], NUM_CLASSES, epochs=epochs, lr=lr, weight_decay=0.0,
                                   seed=None, batch_size=4096, generator=g)
    with torch.no_grad():
        tf = dense_features(encoder, test_frames)
        logits = torch.einsum("kd,ndhw->nkhw", weight, tf) + bias.view(1, -1, 1, 1)
        test_labels = np.asarray(test_labels)
        pred = upsample_to_pixels(logits, test_labels.shape[1], test_labels.shape[2], stride).argmax(1)
    return segmentation_metrics(pred.numpy(), test_labels, NUM_CLASSES)


@torch.no_grad()
def random_init_encoder(config: dict | None, frames_u8: np.ndarray, seed: int = 0, n: int = 256) -> FrameEncoder:
    """The baseline: a randomly initialised encoder of the same architecture, frozen.

    Its BatchNorm statistics are re-estimated on ``n`` unlabelled frames (a cumulative average in
    train mode, no gradient), so the baseline's features are not mis-scaled by the untrained
    running statistics; nothing else is fitted.
    """
    enc = build_frame_encoder(config, seed=seed)
    for m in enc.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None                      # cumulative average over the batches seen
    enc.train()
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(frames_u8), min(n, len(frames_u8)), replace=False))
    for i in range(0, len(idx), 32):
        enc(torch.from_numpy(frames_u8[idx[i:i + 32]]).permute(0, 3, 1, 2).float() / 255)
    enc.eval()
    return enc.requires_grad_(False)


# --------------------------------------------------------------------------- model card

def measure_card(teacher_path=None, seed: int = 0, log=print) -> dict:
    """The card's figures: probe metrics of the bundled teacher and of a random-init encoder.

    The probe trains on ``train.h5`` (frames and labels) and scores on ``test.h5``; the random
    encoder's BatchNorm statistics come from the train frames (no labels).
    """
    teacher = load_frame_teacher(teacher_path)
    with SampleFile(split_path("train")) as train, SampleFile(split_path("test")) as test:
        tr_f, tr_l, te_f, te_l = train.frames(), train.labels(), test.frames(), test.labels()
    results = {}
    for name, enc in (("ssl", teacher), ("random-init", random_init_encoder(asdict(teacher.config), tr_f, seed))):
        t0 = time.time()
        m = linear_probe(enc, tr_f, tr_l, te_f, te_l, seed=seed)
        results[name] = {"miou": round(m["miou"], 2), "acc": round(m["acc"], 2),
                         "iou": [None if math.isnan(v) else round(v, 2) for v in m["iou"]]}
        log(f"probe {name}: mIoU {m['miou']:.2f} acc {m['acc']:.2f} ({time.time() - t0:.0f} s)")
    path = Path(teacher_path) if teacher_path else DATA_DIR / FRAME_TEACHER_FILE
    return {"teacher_file": path.name, "bytes": path.stat().st_size, "meta": teacher.meta,
            "params": sum(p.numel() for p in teacher.parameters()), "config": asdict(teacher.config),
            "probe": {"protocol": "per-pixel linear probe, features bilinearly upsampled to pixels; "
                                  "1024 random labelled pixels per train frame (240 frames of train.h5), "
                                  "standardised, Adam lr 5e-3, 30 epochs; test logits upsampled; all "
                                  "80 frames of test.h5; openess_lite.evaluate.segmentation_metrics",
                      "seed": seed, **results}}


def _row(label: str, m: dict) -> str:
    iou = " | ".join("-" if v is None else f"{v:.1f}" for v in m["iou"])
    return f"| {label} | {m['miou']:.1f} | {m['acc']:.1f} | {iou} |"


def card_command(command: str) -> str:
    """A recorded training command with this machine's paths replaced by placeholders, for the card.

    ``--out-dir``'s value becomes ``<dir>``, an absolute path inside it ``<dir>/<the rest>``, any
    other absolute path ``<path>/<its name>``; every other word is kept, quoted for a POSIX shell
    (placeholders are left bare, so the command reads as a template). Applied twice, nothing changes.

    Examples
    --------
    >>> card_command("openess train-frame-teacher --out-dir /work/ft_out --dest /work/ft_out/t.pt --meanwhile 'a b'")
    "openess train-frame-teacher --out-dir <dir> --dest <dir>/t.pt --meanwhile 'a b'"
    """
    words = shlex.split(command)
    out_dir = None
    for i, word in enumerate(words):
        if word == "--out-dir" and i + 1 < len(words):
            out_dir = words[i + 1]
        elif word.startswith("--out-dir="):
            out_dir = word.split("=", 1)[1]

    def placeholder(value: str) -> str | None:
        path = Path(value)
        if out_dir is not None and value == out_dir:
            return "<dir>"
        if out_dir is not None and os.path.isabs(out_dir) and path.is_relative_to(out_dir):
            return f"<dir>/{path.relative_to(out_dir).as_posix()}"
        return f"<path>/{path.name}" if path.is_absolute() else None

    parts = []
    for word in words:
        opt, eq, value = word.partition("=") if word.startswith("--") else ("", "", word)
        if re.fullmatch(r"<(dir|path)>(/.*)?", value):    # already a placeholder
            new = value
        else:
            new = placeholder(value) if (eq or not opt) else None
        parts.append(shlex.quote(word) if new is None else f"{opt}{eq}{new}")
    return " ".join(parts)


def card_markdown(res: dict) -> str:
    """The card's text, every number taken from ``res`` (as written to ``frame_teacher_card.json``)."""
    meta, cfg, p = res["meta"], res["meta"].get("config", {}), res["probe"]
    enc = res["config"]
    val_hist = [h for h in meta.get("history", []) if "heldout_infonce" in h]
    n_val = meta.get("heldout_frames")
    loss_hist = [h for h in meta.get("history", []) if "loss" in h]
    head = "| encoder | mIoU | Acc | " + " | ".join(DSEC11_NAMES) + " |\n|" + "---|" * (3 + NUM_CLASSES)
    lines = [
        "# Model card: the self-supervised frame teacher (F2E's frame branch)", "",
        "A small ResNet trained by `openess train-frame-teacher` on synthetic RGB frames only: no labels,",
        "no captions. It stands in for the paper's frozen self-supervised ResNet-50 (DINO / MoCo v2 /",
        "SwAV) whose dense features F2E pools inside superpixels. Load it with",
        "`openess_lite.models.frame_encoder.load_frame_teacher()`.", "",
        "## Objective and why", "",
        f"* {meta.get('objective', 'MoCo v2')}: two augmented views of a frame; the query's positive is the",
        "  key of the other view (momentum encoder), its negatives the queue of earlier keys; InfoNCE",
        f"  at temperature {cfg.get('tau')}, queue {cfg.get('queue_size')}, momentum {cfg.get('momentum')}, "
        "loss on the global average of the dense map.",
        "* Why MoCo v2: the queue gives thousands of negatives whatever the batch, and a single CPU core",
        f"  affords batch {cfg.get('batch_size')}; SimCLR would then see {2 * cfg.get('batch_size', 0) - 2} "
        "negatives, DINO and SwAV need",
        "  large batches or multi-crop to avoid collapse. It is one of the three objectives the paper names.", "",
        "## Architecture and file", "",
        f"* `FrameEncoder`: BasicBlock ResNet, stages {list(enc['widths'])} x {list(enc['blocks'])} blocks at "
        f"strides 2-16, FPN-style head ({enc['head_width']} ch) -> {enc['feat_dim']}-d dense features at "
        f"stride 4; {res['params']:,} parameters",
        f"* file `data/synthetic/{res['teacher_file']}`: {res['bytes'] / 1e6:.2f} MB (fp16 state dict, "
        "config inside)", "",
        "## Training", "",
        f"* command: `{card_command(meta.get('command', ''))}`",
        f"* {meta.get('steps')} steps of batch {cfg.get('batch_size')}, {meta.get('cpu_minutes')} CPU minutes "
        f"of the training loop ({cfg.get('threads')} thread), {meta.get('wall_minutes')} wall minutes of it "
        "(rendering the frame bank, once, is not counted)",
        f"* data: {meta.get('frames')} frames, {meta.get('heldout_frames')} of them held out ({cfg.get('bank')}"
        + (f": {cfg.get('scenes')} scenes of `world.TEACHER_SEEDS` x {cfg.get('frames_per_scene')} frames"
           if cfg.get("bank") == "teacher-seeds" else ": the train split's frames") + "), RGB only",
        f"* what else ran meanwhile: {cfg.get('meanwhile') or 'not recorded'}; load average (1, 5, 15 min) "
        f"at start and end: {meta.get('loadavg_start_end')}",
        "* held-out InfoNCE (label-free progress: fixed views of held-out bank frames, the other held-out",
        f"  frames as negatives; chance log({n_val}) = {math.log(n_val or 1):.2f}): "
        + ", ".join(f"step {h['step']} {h['heldout_infonce']}" for h in val_hist),
        "* training loss, and how often the positive key beats every queued key (mean over each logging",
        "  window; MoCo's loss rises as the queue becomes consistent, see `heldout_infonce`): "
        + ", ".join(f"step {h['step']} {h['loss']}" + (f" ({h['instance_acc']} %)" if "instance_acc" in h else "")
                    for h in loss_hist[:: max(1, len(loss_hist) // 8)]),
        "",
        "## Quality: linear probe of the frozen features", "",
        f"Protocol: {p['protocol']} (seed {p['seed']}). The random-init row is the same architecture,",
        "randomly initialised, BatchNorm statistics re-estimated on train frames: what SSL adds is the",
        "difference. mIoU / Acc / IoU in percent; '-' = class absent from target and prediction.", "",
        head, _row("MoCo v2 (this teacher)", p["ssl"]), _row("random init", p["random-init"]), "",
        "Reproduce: the command above, then `openess train-frame-teacher --card`.", ""]
    return "\n".join(lines)


def write_card(res: dict, card_path=None, json_path=None) -> Path:
    """Write the card's figures to ``frame_teacher_card.json`` and the card rendered from them."""
    card_path = Path(card_path) if card_path else DATA_DIR / CARD_FILE
    json_path = Path(json_path) if json_path else card_path.with_name(CARD_RESULTS_FILE)
    json_path.write_text(json.dumps(res, indent=1) + "\n")
    card_path.write_text(card_markdown(res))
    return card_path
