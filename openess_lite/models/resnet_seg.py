"""A ResNet segmentation backbone: frame2recon's event network, over event reconstructions.

In the paper's frame2recon setting the events are first turned into intensity images (by E2VID,
or the kit's :class:`~openess_lite.models.recon_net.ReconNet`) and an image-style backbone
segments them: this module is that backbone (not a reconstruction network). A small ResNet
(BasicBlocks, stages at 1/2, 1/4 and 1/8 resolution) with an FPN-like head: every stage is
projected to ``width`` channels, upsampled to 1/2 resolution and summed, then a 1x1 layer gives
``feat_dim`` features that are bilinearly upsampled to the input resolution.

Input ``(B, in_channels, H, W)`` (1 channel for a grey reconstruction); output
``(B, feat_dim, H, W)``.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .voxel_unet import conv_bn_relu, half_map_to_input, pad_to_multiple


class BasicBlock(nn.Module):
    """ResNet basic block; a strided 1x1 projection on the shortcut when the shape changes."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = conv_bn_relu(c_in, c_out, 3, stride)
        self.conv2 = nn.Sequential(nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False), nn.BatchNorm2d(c_out))
        self.short = (nn.Identity() if stride == 1 and c_in == c_out else
                      nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.short(x) + self.conv2(self.conv1(x)))


class ResNetSeg(nn.Module):
    """Small ResNet + FPN-style head, dense features at input resolution.

    Parameters
    ----------
    in_channels : int
        Channels of the reconstruction (1 = grey).
    feat_dim : int
        Output feature channels D.
    widths : tuple of int
        Channels of the three stages (at 1/2, 1/4, 1/8 of the input).
    """

    def __init__(self, in_channels: int = 1, feat_dim: int = 64, widths=(24, 48, 96)):
        super().__init__()
        if in_channels < 1 or feat_dim < 1:
            raise ValueError(f"in_channels and feat_dim must be >= 1, got {in_channels}, {feat_dim}")
        self.in_channels, self.feat_dim = in_channels, feat_dim
        w1, w2, w3 = widths
        self.stem = conv_bn_relu(in_channels, w1, 3, stride=2)           # 1/2
        self.stage1 = BasicBlock(w1, w1)                                   # 1/2
        self.stage2 = nn.Sequential(BasicBlock(w1, w2, 2), BasicBlock(w2, w2))  # 1/4
        self.stage3 = nn.Sequential(BasicBlock(w2, w3, 2), BasicBlock(w3, w3))  # 1/8
        self.lateral = nn.ModuleList(nn.Conv2d(c, w1, 1) for c in widths)
        self.fuse = conv_bn_relu(w1, w1)
        self.pred = nn.Conv2d(w1, feat_dim, 1)

    native_stride = 2
    """The head's fused map is at half the input resolution (stage 1)."""
    pad_multiple = 8
    """The input is zero-padded (bottom/right) so H and W divide this (three stride-2 stages)."""

    def forward(self, x: torch.Tensor, full_resolution: bool = True) -> torch.Tensor:
        """``(B, feat_dim, H, W)``, or the half-resolution map before the final upsampling
        (``full_resolution=False``, see :meth:`VoxelUNet.forward`)."""
        return half_map_to_input(self.pred(self.trunk(x)), x.shape[-2:], full_resolution)

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """Everything before the 1x1 prediction layer ``pred``: the fused map ``(B, w1, Hp / 2, Wp / 2)``
        of the input zero-padded to ``(Hp, Wp)`` (see :meth:`VoxelUNet.trunk`)."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected reconstructions (B, {self.in_channels}, H, W), got {tuple(x.shape)}")
        x, _ = pad_to_multiple(x, self.pad_multiple)
        s1 = self.stage1(self.stem(x))
        s2 = self.stage2(s1)
        s3 = self.stage3(s2)
        size = s1.shape[-2:]
        fused = sum(F.interpolate(lat(s), size=size, mode="bilinear", align_corners=False)
                    for lat, s in zip(self.lateral, (s1, s2, s3)))
        return self.fuse(fused)
