"""Reconstructions as data transforms: events back into an intensity image (the paper's
frame2recon input), and how good a reconstruction is.

Three ways, from no learning to a trained network; the two networks are models
(:mod:`openess_lite.models.e2vid`, :mod:`openess_lite.models.recon_net`), this module holds the
weight-free parts:

(a) :func:`leaky_integration`: every event is a step of ``±C`` in log intensity; integrate the
    steps per pixel and let the sum leak away with rate ``alpha = 2π f_c`` (a first-order
    high-pass filter, Scheerlinck et al., ACCV 2018, without a frame input). Starting from zero,
    the filter's state at time ``t`` has a closed form, one weighted sum per pixel::

        L̂(x, y, t) = Σ_{events i at (x, y), t_i <= t}  C · p_i · exp(-alpha · (t - t_i))

    It recovers *edges that moved* (log-intensity changes), not absolute brightness: a
    uniform region that never produced an event reads 0.
(b) E2VID (:class:`openess_lite.models.e2vid.E2VIDRecurrent`, Rebecq et al., TPAMI 2019).
(c) ReconNet (:class:`openess_lite.models.recon_net.ReconNet`), fed by :func:`recon_input`.

Quality is measured against the true intensity with :func:`reconstruction_metrics` (MSE and
SSIM from scikit-image), after :func:`fit_gain_offset` for methods that only know intensity up
to an affine map.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from skimage.metrics import structural_similarity

from .. import events as E
from .voxel import check_sizes, ess_voxel_chunks

# ============================================================================ (a) leaky integration
def leaky_integration_reference(ev: np.ndarray, height: int, width: int, *, contrast: float = 0.2,
                                cutoff_hz: float = 5.0, t_end_us: int | None = None) -> np.ndarray:
    """The filter stepped event by event, in plain Python: decay since the pixel's last update, add ``C·p``.

    Float64 ``(height, width)``; the same state as :func:`leaky_integration`'s closed form (held to
    this by the tests). Slow, for reading; arguments as :func:`leaky_integration`.
    """
    alpha = 2 * math.pi * cutoff_hz * 1e-6                      # per microsecond
    t_end = int(ev["t"][-1]) if t_end_us is None else int(t_end_us)
    state, last = np.zeros((height, width)), np.zeros((height, width))
    seen = np.zeros((height, width), bool)          # a pixel's clock starts at its first event
    for x, y, t, p in zip(ev["x"], ev["y"], ev["t"], ev["p"]):
        decay = math.exp(-alpha * (t - last[y, x])) if seen[y, x] else 0.0
        state[y, x] = state[y, x] * decay + contrast * p
        last[y, x], seen[y, x] = t, True
    return state * np.exp(-alpha * np.where(seen, t_end - last, 0))


def leaky_integration(ev: np.ndarray, height: int, width: int, *, contrast: float = 0.2,
                      cutoff_hz: float = 5.0, t_end_us: int | None = None) -> np.ndarray:
    """High-pass-filtered log intensity at ``t_end_us`` from events alone (no weights). Taught in notebook 02.

    The closed form of the module docstring, one weighted ``np.bincount`` per window (the same
    state as stepping the filter, :func:`leaky_integration_reference`).

    Parameters
    ----------
    ev : event array, sorted by t (µs)
    height, width : int
        Sensor size.
    contrast : float
        The contrast threshold C: the log-intensity step one event stands for (0.2 in the
        kit's simulator).
    cutoff_hz : float
        Filter cut-off ``f_c``; the leak rate is ``alpha = 2π f_c`` per second. 0 gives pure
        integration (no leak), which drifts on real sensors; larger values forget faster.
    t_end_us : int, optional
        Time at which the state is read (defaults to the last event's timestamp).

    ``contrast`` and ``cutoff_hz`` must be finite (a NaN would turn every pixel into NaN): other
    values raise ``ValueError``, as do a ``t_end_us`` before the last event and ages
    ``t_end_us - t`` beyond int64.

    Returns
    -------
    numpy.ndarray float32, shape (height, width)
        Estimated log-intensity change (log units), 0 where no event happened.
    """
    if not (math.isfinite(contrast) and contrast > 0):   # NaN would make every pixel NaN
        raise ValueError(f"contrast must be positive and finite, got {contrast}")
    if not (math.isfinite(cutoff_hz) and cutoff_hz >= 0):
        raise ValueError(f"cutoff_hz must be >= 0 and finite, got {cutoff_hz}")
    E.validate(ev, height=height, width=width)
    if len(ev) == 0:
        return np.zeros((height, width), np.float32)
    t_end = int(ev["t"][-1]) if t_end_us is None else int(t_end_us)
    if t_end < ev["t"][-1]:
        raise ValueError(f"t_end_us={t_end} is before the last event (t={int(ev['t'][-1])})")
    E.time_span_us(ev["t"][0], t_end)                   # the ages t_end - t must fit int64
    alpha = 2.0 * math.pi * cutoff_hz * 1e-6                  # per microsecond
    age = (t_end - ev["t"]).astype(np.float64)
    weights = contrast * ev["p"].astype(np.float64) * np.exp(-alpha * age)
    pix = ev["y"].astype(np.int64) * width + ev["x"].astype(np.int64)
    state = np.bincount(pix, weights=weights, minlength=height * width)
    return state.reshape(height, width).astype(np.float32)


def log_to_display(log_change: np.ndarray, percentile: float = 1.0) -> np.ndarray:
    """Map a log-intensity estimate to a picture in [0, 1] (exp, then robust min-max).

    Taught in notebook 02.
    """
    img = np.exp(np.asarray(log_change, np.float64))
    lo, hi = np.percentile(img, [percentile, 100 - percentile])
    return np.clip((img - lo) / max(hi - lo, 1e-12), 0, 1).astype(np.float32)


# ============================================================================ quality


def fit_gain_offset(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The affine map ``a·pred + b`` closest to ``target`` in least squares, clipped to [0, 1].

    Taught in notebook 02.

    Methods that know intensity only up to gain and offset (the leaky integrator knows log
    *changes*) are scored after this fit; it can only help, so it is a generous comparison.
    """
    p = np.asarray(pred, np.float64).ravel()
    t = np.asarray(target, np.float64).ravel()
    var = p.var()
    a = ((p - p.mean()) * (t - t.mean())).mean() / var if var > 0 else 0.0
    b = t.mean() - a * p.mean()
    return np.clip(a * np.asarray(pred, np.float64) + b, 0, 1).astype(np.float32)


def reconstruction_metrics(pred: np.ndarray, target: np.ndarray) -> dict:
    """MSE and SSIM of an intensity image against the truth, both (H, W) in [0, 1].

    Taught in notebook 02.

    SSIM is ``skimage.metrics.structural_similarity`` with ``data_range=1``.
    """
    pred = np.asarray(pred, np.float64)
    target = np.asarray(target, np.float64)
    if pred.shape != target.shape or pred.ndim != 2:
        raise ValueError(f"pred and target must be two (H, W) images of one shape, got {pred.shape} "
                         f"and {target.shape}")
    return {"mse": float(np.mean((pred - target) ** 2)),
            "ssim": float(structural_similarity(pred, target, data_range=1.0))}


# ============================================================================ the ReconNet input


DEFAULT_STEPS = 3
"""Chunks per window that ReconNet is trained with (its recurrence runs over them)."""


def recon_input(ev: np.ndarray, height: int, width: int, num_steps: int = DEFAULT_STEPS,
                num_bins: int = 5) -> torch.Tensor:
    """The ReconNet input of one window: ``num_steps`` equal-count chunks, each a voxel grid.

    Returns (S, B, H, W) float32, scaled by 1/2 (a pixel rarely sees more than a few events
    per bin, so the values stay of order one); an empty window gives zeros. ``num_steps``,
    ``num_bins``, ``height`` and ``width`` must be positive integers (``ValueError`` naming the one
    that is not).
    """
    num_steps, num_bins, height, width = check_sizes(num_steps=num_steps, num_bins=num_bins,
                                                      height=height, width=width)
    if len(ev) == 0:
        return torch.zeros(num_steps, num_bins, height, width)
    per_chunk = -(-len(ev) // num_steps)                       # ceil
    return ess_voxel_chunks(ev, num_steps, per_chunk, num_bins, height, width, stack="chunks") * 0.5


__all__ = ["leaky_integration", "log_to_display", "fit_gain_offset", "reconstruction_metrics", "recon_input",
           "DEFAULT_STEPS"]
