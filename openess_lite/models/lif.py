"""The leaky integrate-and-fire neuron the paper's spiking network (frame2spike) is built from.

Leaky integrate-and-fire (LIF): ``mem_t = beta · mem_{t-1} + input_t``; a spike
  ``s_t = H(mem_t - threshold)``; soft reset ``mem_t -= s_t · threshold``. The step ``H`` has a
  zero derivative almost everywhere, so training uses a *surrogate* in the backward pass:
  ``dS/du = gamma · max(0, 1 - |u - threshold|)`` (a triangle, gamma = 0.3 as in that code).
Plain torch, after Intelligent-Computing-Lab-Yale/SNN-Segmentation.
"""
from __future__ import annotations

import torch
from torch import nn


class SurrogateSpike(torch.autograd.Function):
    """Heaviside step forward; triangular surrogate ``gamma · max(0, 1 - |u|)`` backward.

    ``u`` is the membrane potential minus the threshold.
    """

    @staticmethod
    def forward(ctx, u: torch.Tensor, gamma: float = 0.3) -> torch.Tensor:
        ctx.save_for_backward(u)
        ctx.gamma = gamma
        return (u >= 0).to(u.dtype)

    @staticmethod
    def backward(ctx, grad_output: torch.Tensor):
        (u,) = ctx.saved_tensors
        surrogate = ctx.gamma * torch.clamp(1.0 - u.abs(), min=0.0)
        return grad_output * surrogate, None


def spike_fn(u: torch.Tensor, gamma: float = 0.3) -> torch.Tensor:
    """``H(u)`` with the triangular surrogate gradient (see :class:`SurrogateSpike`).

    Taught in notebook 02.
    """
    return SurrogateSpike.apply(u, gamma)


class LIF(nn.Module):
    """A layer of leaky integrate-and-fire neurons (stateless module; the state is passed in).

    Taught in notebook 02.

    Parameters
    ----------
    beta : float
        Membrane leak per step, 0 < beta <= 1 (0.99 in SNN-Segmentation).
    threshold : float
        Firing threshold (1.0).
    gamma : float
        Height of the triangular surrogate gradient (0.3).
    detach_reset : bool
        Do not back-propagate through the reset term (snntorch's default; keeps gradients tame).

    Use one step at a time, ``spikes, mem = lif(input_t, mem)`` (``mem=None`` starts at 0), or a
    whole sequence with :meth:`run`.
    """

    def __init__(self, beta: float = 0.99, threshold: float = 1.0, gamma: float = 0.3,
                 detach_reset: bool = True):
        super().__init__()
        if not 0.0 < beta <= 1.0:
            raise ValueError(f"beta must lie in (0, 1], got {beta}")
        if threshold <= 0:
            raise ValueError(f"threshold must be positive, got {threshold}")
        self.beta, self.threshold, self.gamma, self.detach_reset = beta, threshold, gamma, detach_reset

    def forward(self, input_t: torch.Tensor, mem: torch.Tensor | None = None):
        """One time step. Returns ``(spikes, new_mem)``, both shaped like ``input_t``."""
        if mem is None:
            mem = torch.zeros_like(input_t)
        mem = self.beta * mem + input_t
        spikes = spike_fn(mem - self.threshold, self.gamma)
        reset = spikes.detach() if self.detach_reset else spikes
        return spikes, mem - reset * self.threshold

    def run(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Run over the first (time) axis: ``inputs`` (T, ...) -> (spikes (T, ...), final mem)."""
        mem, out = None, []
        for input_t in inputs:
            s, mem = self(input_t, mem)
            out.append(s)
        return torch.stack(out), mem

    def extra_repr(self) -> str:
        return f"beta={self.beta}, threshold={self.threshold}, gamma={self.gamma}"


__all__ = ["SurrogateSpike", "spike_fn", "LIF"]
