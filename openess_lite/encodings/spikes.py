"""Spikes: the paper's frame2spike input (the neuron its spiking network is built from, the LIF
layer, is a model part: :mod:`openess_lite.models.lif`).

* **Poisson rate coding** (the paper's appendix; Intelligent-Computing-Lab-Yale/SNN-Segmentation):
  a value ``x`` in ``[-1, 1]`` becomes ``T`` binary frames, at each step
  ``s_t = sign(x) · [u_t <= |x|]`` with ``u_t ~ U(0, 1)``, so a pixel fires with probability
  ``|x|`` per step and the mean over steps converges to ``x`` (the error shrinks as 1/sqrt(T)).
"""
from __future__ import annotations

import numpy as np
import torch


def poisson_encode(x: torch.Tensor, num_steps: int, *, generator: torch.Generator | None = None,
                   clamp: bool = True) -> torch.Tensor:
    """Rate-code ``x`` into ``num_steps`` spike frames: ``sign(x) · [rand <= |x|]`` per step.

    Taught in notebook 02.

    Parameters
    ----------
    x : torch.Tensor, any shape, float
        Intensities; ``|x|`` is the firing probability per step, so values should lie in
        [-1, 1] (scale a voxel grid first, e.g. ``x / x.abs().max()``).
    num_steps : int
        Number of time steps T (the SNN-Segmentation code uses 20).
    generator : torch.Generator, optional
        For reproducible spikes.
    clamp : bool
        If True, ``|x| > 1`` simply fires at every step (rate 1); if False such values raise.

    Returns
    -------
    torch.Tensor float32, shape (T, *x.shape), values in {-1, 0, +1}
    """
    if isinstance(num_steps, bool) or not isinstance(num_steps, (int, np.integer)) or num_steps < 1:
        raise ValueError(f"num_steps must be a positive integer, got {num_steps!r}")
    num_steps = int(num_steps)                         # numpy integers too
    x = torch.as_tensor(x, dtype=torch.float32)
    if not torch.isfinite(x).all():
        raise ValueError("poisson_encode got NaN or infinite intensities")
    if not clamp and x.abs().max() > 1:
        raise ValueError(f"poisson_encode expects |x| <= 1 (a firing probability), got max |x| = "
                         f"{float(x.abs().max()):.3g}; scale the input or pass clamp=True")
    u = torch.rand((num_steps,) + tuple(x.shape), generator=generator, device=x.device)
    return torch.sign(x) * (u <= x.abs()).float()


def spike_rates(spikes: torch.Tensor) -> torch.Tensor:
    """Mean over the time axis (axis 0): the rate a spike train encodes, in spikes per step.

    Taught in notebook 02.
    """
    return spikes.float().mean(0)


__all__ = ["poisson_encode", "spike_rates"]
