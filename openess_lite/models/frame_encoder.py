"""The self-supervised frame teacher: a small ResNet that gives dense features of RGB frames.

In the paper the frame branch that F2E distils is a frozen ResNet-50 pre-trained by a
self-supervised pretext task (DINO, MoCo v2 or SwAV; the official configs use DINO weights,
followed by a trainable 1x1 conv, x4 upsampling and L2 normalisation). No such weights can be
downloaded offline, so the kit trains its own, much smaller one on synthetic frames only, with no
labels and no captions (:mod:`openess_lite.recipes.frame_teacher`, ``openess train-frame-teacher``).

Architecture (:class:`FrameEncoder`): a ResNet of BasicBlocks with four stages at 1/2, 1/4, 1/8
and 1/16 of the input, and an FPN-style head that projects every stage from 1/4 down to
``head_width`` channels, upsamples them to 1/4, sums them, fuses them with a 3x3 layer and
projects them to ``feat_dim`` channels. The output is a *dense* map at stride
4, ``(B, feat_dim, ceil(H/4), ceil(W/4))``: F2E pools it inside superpixels. The self-supervised
loss is computed on the global average of this same map, so the map itself is what training
shapes (not a deeper layer the cache would never read).

The bundled weights, ``data/synthetic/frame_teacher_ssl.pt``, are an fp16 state dict with the
architecture config stored beside it, so :func:`load_frame_teacher` rebuilds the network without
outside knowledge.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from .. import DATA_DIR
from ..safe_io import atomic_save, load_torch_file
from .resnet_seg import BasicBlock
from .voxel_unet import conv_bn_relu, pad_to_multiple

FRAME_TEACHER_FILE = "frame_teacher_ssl.pt"
FORMAT = "openess-lite-frame-teacher/1"


@dataclass
class FrameEncoderConfig:
    """Everything needed to rebuild a :class:`FrameEncoder` (stored inside every saved file).

    ``widths``: channels of the four stages (strides 2, 4, 8, 16); ``blocks``: BasicBlocks per
    stage; ``feat_dim``: output channels D; ``head_width``: channels of the FPN-style head
    (its 3x3 fuse layer is the costliest layer at stride 4, so it is kept narrow); ``mean`` /
    ``std``: per-channel input normalisation applied inside ``forward`` to images in [0, 1].
    """
    widths: tuple = (24, 48, 96, 192)
    blocks: tuple = (1, 2, 2, 2)
    feat_dim: int = 128
    head_width: int = 64
    mean: tuple = (0.5, 0.5, 0.5)
    std: tuple = (0.25, 0.25, 0.25)

    def __post_init__(self):
        self.widths, self.blocks = tuple(int(w) for w in self.widths), tuple(int(b) for b in self.blocks)
        self.mean, self.std = tuple(float(m) for m in self.mean), tuple(float(s) for s in self.std)
        if len(self.widths) != 4 or len(self.blocks) != 4:
            raise ValueError(f"widths and blocks must have 4 entries (one per stage), got "
                             f"{self.widths} and {self.blocks}")
        if min(self.widths) < 1 or min(self.blocks) < 1 or min(self.feat_dim, self.head_width) < 1:
            raise ValueError(f"widths, blocks and feat_dim must be >= 1, got {self.widths}, "
                             f"{self.blocks}, {self.feat_dim}")


class FrameEncoder(nn.Module):
    """Small ResNet + FPN-style head: RGB frames ``(B, 3, H, W)`` in [0, 1] -> dense features.

    Returns ``(B, feat_dim, ceil(H / 4), ceil(W / 4))`` (stride :attr:`stride` = 4). Inputs of
    any size work: they are zero-padded to a multiple of 16 and the output is cropped back.
    """

    stride = 4

    def __init__(self, config: FrameEncoderConfig | None = None):
        super().__init__()
        self.config = cfg = config or FrameEncoderConfig()
        w, b = cfg.widths, cfg.blocks
        self.stem = conv_bn_relu(3, w[0], 3, stride=2)                                  # 1/2
        stages, c_in = [], w[0]
        for i, (c, n) in enumerate(zip(w, b)):
            first = BasicBlock(c_in, c, stride=1 if i == 0 else 2)
            stages.append(nn.Sequential(first, *[BasicBlock(c, c) for _ in range(n - 1)]))
            c_in = c
        self.stages = nn.ModuleList(stages)                                             # 1/2 .. 1/16
        # Stages 2-4 (strides 4, 8, 16) feed the head; stage 1 only feeds stage 2.
        self.lateral = nn.ModuleList(nn.Conv2d(c, cfg.head_width, 1) for c in w[1:])
        self.fuse = conv_bn_relu(cfg.head_width, cfg.head_width)
        self.pred = nn.Conv2d(cfg.head_width, cfg.feat_dim, 1)
        self.register_buffer("mean", torch.tensor(cfg.mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(cfg.std).view(1, 3, 1, 1), persistent=False)

    @property
    def feat_dim(self) -> int:
        return self.config.feat_dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"expected RGB images (B, 3, H, W) in [0, 1], got {tuple(images.shape)}")
        h, w = images.shape[-2:]
        x, _ = pad_to_multiple((images - self.mean) / self.std, 16)
        x = self.stem(x)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        size = feats[1].shape[-2:]
        fused = sum(F.interpolate(lat(f), size=size, mode="bilinear", align_corners=False)
                    for lat, f in zip(self.lateral, feats[1:]))
        out = self.pred(self.fuse(fused))
        return out[..., :-(-h // self.stride), :-(-w // self.stride)]


def build_frame_encoder(config: FrameEncoderConfig | dict | None = None, seed: int = 0) -> FrameEncoder:
    """A randomly initialised encoder (seeded); ``config`` may be a dict as stored in a file."""
    if isinstance(config, dict):
        config = FrameEncoderConfig(**config)
    torch.manual_seed(seed)
    return FrameEncoder(config)


def save_frame_teacher(encoder: FrameEncoder, path=None, meta: dict | None = None) -> Path:
    """Write ``encoder`` as an fp16 state dict with its config (and ``meta``, e.g. training facts).

    The write is atomic (:func:`openess_lite.safe_io.atomic_save`). Default path:
    ``data/synthetic/frame_teacher_ssl.pt``.
    """
    path = Path(path) if path else DATA_DIR / FRAME_TEACHER_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: v.half() if v.is_floating_point() else v for k, v in encoder.state_dict().items()}
    with atomic_save(path) as tmp, open(tmp, "wb") as f:  # through a handle: the bytes never name the temporary file
        torch.save({"format": FORMAT, "config": asdict(encoder.config), "state_dict": sd,
                    "meta": json.dumps(meta or {})}, f)
    return path


def load_frame_teacher(path=None) -> FrameEncoder:
    """The frozen frame teacher: an fp32 :class:`FrameEncoder` in eval mode, gradients off.

    Parameters
    ----------
    path : str or Path, optional
        A file written by :func:`save_frame_teacher`; default the bundled
        ``data/synthetic/frame_teacher_ssl.pt``.

    Use ``teacher(images)`` with ``images (B, 3, H, W)`` float in [0, 1]; training facts are in
    ``teacher.meta``.
    """
    path = Path(path) if path else DATA_DIR / FRAME_TEACHER_FILE
    # missing: FileNotFoundError; truncated or garbage: CorruptFileError; both name the file and the remedy
    ck = load_torch_file(path, "frame teacher", "train and export it with `openess train-frame-teacher --export`")
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise ValueError(f"{path} is not an openess-lite frame teacher (expected format {FORMAT!r})")
    encoder = build_frame_encoder(ck["config"])
    encoder.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["state_dict"].items()})
    encoder.meta = json.loads(ck.get("meta") or "{}")
    encoder.eval()
    encoder.requires_grad_(False)
    return encoder


__all__ = ["FRAME_TEACHER_FILE", "FrameEncoderConfig", "FrameEncoder", "build_frame_encoder",
           "save_frame_teacher", "load_frame_teacher"]
