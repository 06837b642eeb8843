"""frame2spike: a spiking fully-convolutional network built from the LIF neuron of
:mod:`openess_lite.encodings.spikes`.

The paper's frame2spike setting feeds spike trains to a spiking network (after
Intelligent-Computing-Lab-Yale/SNN-Segmentation): at every time step each layer is
``conv -> BatchNorm -> LIF``, the LIF neurons keep their membrane potential from step to step
and emit binary spikes, and gradients pass the spike's step function through a surrogate.

Ours, sized for a CPU: three spiking stages at 1/2, 1/4 and 1/8 resolution (16, 32, 64
channels); a **non-spiking readout** sums the three stages' spike trains (projected by 1x1
convolutions and upsampled to 1/2 resolution), averages over time and upsamples to the input
size. Because the readout is linear, averaging the spikes over time first and reading out once
gives the same result as reading out every step and averaging: we do the cheaper one.

Input: spike trains ``(B, T, C, H, W)`` (e.g. :func:`~openess_lite.encodings.spikes.poisson_encode`
of a voxel grid, time axis moved after the batch axis), or an analog ``(B, C, H, W)`` map, which
is fed as the same input current at each of ``time_steps`` steps ("direct coding").
Output: ``(B, feat_dim, H, W)``.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .lif import LIF
from .voxel_unet import pad_to_multiple


class SpikingFCN(nn.Module):
    """Spiking FCN: three ``conv -> BN -> LIF`` stages (stride 2 each), linear readout.

    Parameters
    ----------
    in_channels : int
        Channels per time step of the spike input.
    feat_dim : int
        Output features per pixel.
    widths : tuple of int
        Channels of the three spiking stages.
    time_steps : int
        Steps used for an analog ``(B, C, H, W)`` input (ignored for ``(B, T, C, H, W)``).
    beta, threshold : float
        LIF leak and threshold (0.99 and 1.0 as in SNN-Segmentation).
    """

    def __init__(self, in_channels: int = 5, feat_dim: int = 64, widths=(16, 32, 64), time_steps: int = 4,
                 beta: float = 0.99, threshold: float = 1.0):
        super().__init__()
        if in_channels < 1 or feat_dim < 1:
            raise ValueError(f"in_channels and feat_dim must be >= 1, got {in_channels}, {feat_dim}")
        if time_steps < 1:
            raise ValueError(f"time_steps must be >= 1, got {time_steps}")
        self.in_channels, self.feat_dim, self.time_steps = in_channels, feat_dim, time_steps
        chans = (in_channels,) + tuple(widths)
        self.convs = nn.ModuleList(
            nn.Sequential(nn.Conv2d(chans[i], chans[i + 1], 3, 2, 1, bias=False), nn.BatchNorm2d(chans[i + 1]))
            for i in range(3))
        self.lif = LIF(beta=beta, threshold=threshold)
        self.readout = nn.ModuleList(nn.Conv2d(c, feat_dim, 1) for c in widths)

    def _as_sequence(self, x: torch.Tensor) -> torch.Tensor:
        """``(T, B, C, H, W)`` from either input form."""
        if x.ndim == 5 and x.shape[2] == self.in_channels:
            return x.transpose(0, 1)
        if x.ndim == 4 and x.shape[1] == self.in_channels:
            return x.unsqueeze(0).expand(self.time_steps, *x.shape)
        raise ValueError(f"expected spikes (B, T, {self.in_channels}, H, W) or an analog map "
                         f"(B, {self.in_channels}, H, W), got {tuple(x.shape)}")

    native_stride = 2
    """The first stage has stride 2; its rate map is where the readouts are summed."""
    pad_multiple = 8
    """The input is zero-padded (bottom/right) so H and W divide this (three stride-2 stages)."""

    def forward(self, x: torch.Tensor, full_resolution: bool = True) -> torch.Tensor:
        """``(B, feat_dim, H, W)``, or the summed readouts at the first stage's resolution before
        the final upsampling (``full_resolution=False``, see :meth:`VoxelUNet.forward`)."""
        seq = self._as_sequence(x.float())
        T, B, C, H, W = seq.shape
        padded, (h, w) = pad_to_multiple(seq.reshape(T * B, C, H, W), self.pad_multiple)
        seq = padded.reshape(T, B, C, *padded.shape[-2:])
        mems = [None, None, None]
        rates = [0.0, 0.0, 0.0]
        for t in range(T):
            s = seq[t]
            for i, conv in enumerate(self.convs):
                s, mems[i] = self.lif(conv(s), mems[i])
                rates[i] = rates[i] + s
        size = rates[0].shape[-2:]
        feats = sum(F.interpolate(read(r / T), size=size, mode="bilinear", align_corners=False)
                    if r.shape[-2:] != size else read(r / T)
                    for read, r in zip(self.readout, rates))
        if not full_resolution:
            return feats[..., :-(-h // 2), :-(-w // 2)]
        feats = F.interpolate(feats, size=padded.shape[-2:], mode="bilinear", align_corners=False)
        return feats[..., :h, :w]
