"""frame2voxel: an E2VID-like encoder-decoder over voxel grids.

E2VID (Rebecq et al.; uzh-rpg/rpg_e2vid) is a UNet: a k5 head, encoders that halve the resolution
(stride-2 k5 convolutions, each followed by a ConvLSTM), residual blocks at the bottom, decoders
that upsample and *add* the skip connection, and a 1x1 prediction layer. Our version keeps that
shape but is sized for a laptop CPU and is **not recurrent**: every training sample of the kit is
one event window, so there is no state to carry (the ConvLSTMs become plain conv blocks). The
head has stride 2 (the whole UNet runs at half resolution, 3x3 convolutions after the head) and
the prediction layer outputs ``feat_dim`` features per pixel instead of one intensity, upsampled
bilinearly to the input size: at 640x440 this keeps inference near the paper's real-time claim
on a laptop CPU.

Input ``(B, num_bins, H, W)`` voxel grids; output ``(B, feat_dim, H, W)`` at input resolution.
H and W need not be multiples of 2**levels: the input is padded and the output cropped back.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


def conv_bn_relu(c_in: int, c_out: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (no bias: BatchNorm has one) -> BatchNorm -> ReLU, 'same' padding."""
    return nn.Sequential(nn.Conv2d(c_in, c_out, k, stride, k // 2, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    """Two 3x3 conv-BN layers with an identity shortcut (He et al.)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = conv_bn_relu(channels, channels)
        self.conv2 = nn.Sequential(nn.Conv2d(channels, channels, 3, 1, 1, bias=False),
                                   nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.conv2(self.conv1(x)))


def pad_to_multiple(x: torch.Tensor, multiple: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """Zero-pad ``(B, C, H, W)`` at the bottom/right so H and W divide ``multiple``."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph))
    return x, (h, w)


def half_map_to_input(half: torch.Tensor, size, full_resolution: bool = True) -> torch.Tensor:
    """A network's map at half the padded input's resolution, back to the input's ``size = (H, W)``:
    upsampled x2 (bilinear) and cropped to ``(B, C, H, W)``, or with ``full_resolution=False`` only
    cropped to ``(B, C, ceil(H / 2), ceil(W / 2))`` (the padding's share removed)."""
    h, w = size
    if not full_resolution:
        return half[..., :-(-h // 2), :-(-w // 2)]
    up = F.interpolate(half, size=(2 * half.shape[-2], 2 * half.shape[-1]), mode="bilinear", align_corners=False)
    return up[..., :h, :w]


class VoxelUNet(nn.Module):
    """E2VID-shaped UNet: head, ``levels`` stride-2 encoders, residual bottleneck, additive skips.

    Parameters
    ----------
    in_channels : int
        Voxel-grid bins (5 in ESS / OpenESS).
    feat_dim : int
        Output feature channels D.
    base : int
        Channels after the head; each encoder doubles them.
    levels : int
        Number of stride-2 encoders (the input is padded to a multiple of ``2**levels``).
    """

    def __init__(self, in_channels: int = 5, feat_dim: int = 64, base: int = 16, levels: int = 3,
                 num_residual: int = 2):
        super().__init__()
        if in_channels < 1 or feat_dim < 1:
            raise ValueError(f"in_channels and feat_dim must be >= 1, got {in_channels}, {feat_dim}")
        self.in_channels, self.feat_dim, self.levels = in_channels, feat_dim, levels
        # The head works at half resolution (stride 2): on a CPU the full-resolution layers would
        # cost most of the time; features are upsampled back to the input size at the end.
        self.head = conv_bn_relu(in_channels, base, k=5, stride=2)
        chans = [base * 2 ** i for i in range(levels + 1)]
        self.encoders = nn.ModuleList(
            nn.Sequential(conv_bn_relu(chans[i], chans[i + 1], k=3, stride=2),
                          conv_bn_relu(chans[i + 1], chans[i + 1]))
            for i in range(levels))
        self.bottleneck = nn.Sequential(*[ResidualBlock(chans[-1]) for _ in range(num_residual)])
        # decoder i maps chans[i+1] -> chans[i] after a x2 upsampling, then adds skip i
        self.decoders = nn.ModuleList(conv_bn_relu(chans[i + 1], chans[i], k=3) for i in range(levels))
        self.pred = nn.Conv2d(base, feat_dim, 1)

    native_stride = 2
    """The decoder's last map is at half the input resolution (the head has stride 2)."""

    @property
    def pad_multiple(self) -> int:
        """The input is zero-padded (bottom/right) so H and W divide this (``2 ** (levels + 1)``)."""
        return 2 ** (self.levels + 1)

    def forward(self, x: torch.Tensor, full_resolution: bool = True) -> torch.Tensor:
        """``(B, feat_dim, H, W)``; with ``full_resolution=False`` the decoder's own half-resolution
        map ``(B, feat_dim, ceil(H / 2), ceil(W / 2))``, without the final bilinear upsampling (what
        training's losses at ``loss_stride=2`` use: upsampling only to pool back down costs a
        fifth of a training step)."""
        return half_map_to_input(self.pred(self.trunk(x)), x.shape[-2:], full_resolution)

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """Everything before the 1x1 prediction layer ``pred``: ``(B, base, Hp / 2, Wp / 2)`` for the
        input zero-padded to ``(Hp, Wp)`` (multiples of :attr:`pad_multiple`). Zero-shot inference
        folds ``pred`` into the text head (:meth:`EventSegModel.class_scores`), so it starts here."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected voxel grids (B, {self.in_channels}, H, W), got {tuple(x.shape)}")
        x, _ = pad_to_multiple(x, self.pad_multiple)
        x = self.head(x)
        skips = [x]
        for enc in self.encoders:
            x = enc(x)
            skips.append(x)
        x = self.bottleneck(x)
        for i in reversed(range(self.levels)):
            x = F.interpolate(x, size=(2 * x.shape[-2], 2 * x.shape[-1]), mode="bilinear", align_corners=False)
            x = self.decoders[i](x) + skips[i]
        return x
