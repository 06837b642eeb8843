"""An ESIM-style event simulator: intensity frames in, events out.

An event camera pixel remembers a *reference* log intensity. Whenever the current log
intensity ``L = log(eps + I)`` has moved one contrast threshold ``C`` away from that
reference, the pixel fires an event (``p = +1`` brighter, ``-1`` darker) and moves its
reference by ``C``. There is no frame clock: each pixel fires on its own, at the moment its
crossing happens. This module follows ESIM (Rebecq et al., CoRL 2018; uzh-rpg/rpg_esim):

* between two samples ``(t0, L0)`` and ``(t1, L1)`` the log intensity of a pixel is taken to
  change linearly, so the ``k``-th crossing of ``ref ± k·C`` gets the timestamp where that
  line meets the level, ``t = t0 + (level - L0) / (L1 - L0) · (t1 - t0)``, rounded to the
  nearest microsecond and kept in ``(t0, t1]`` (an event never shares its pixel's previous
  sample time);
* a pixel fires ``k = max{k : ref + k·C+ <= L1}`` ON events when its intensity rose
  (``max{k : ref - k·C- >= L1}`` OFF events when it fell), then ``ref += ±k·C``; a level
  counts as reached within :data:`LEVEL_TOL` (1e-6), so a step of exactly ``k·C`` gives k;
* thresholds ``C+`` and ``C-`` may differ and may vary from pixel to pixel, drawn once from
  ``N(C, sigma)`` and clamped to ``>= 0.01`` (fixed for the life of a simulator);
* a refractory period drops events of a pixel that come less than ``refractory_us`` after
  that pixel's previous *emitted* event. As in ESIM, the reference still moves for a dropped
  event: the pixel's memory keeps following the light, only the report is lost;
* optional noise events, uniform in pixels and time at ``noise_rate_hz`` per pixel with
  random polarity. They are independent of the signal: they neither move the reference nor
  start a refractory period (a simplification; v2e's shot-noise model does both).

ESIM also samples the renderer *adaptively*, so that ``|L1 - L0|`` per step stays small and
the linear interpolation is good. Here the caller chooses the frame times; render densely
enough (a few hundred Hz for the synthetic driving world) and the approximation holds.

Colour frames are turned into luma with the Rec. 601 weights ``Y = 0.299 R + 0.587 G +
0.114 B`` (OpenCV's ``cvtColor(..., COLOR_RGB2GRAY)``, which ESIM uses).

Two ways in (and :func:`frames_to_events_reference`, the model as loops, first below):

* :func:`frames_to_events` takes a whole clip ``(T, H, W)`` or ``(T, H, W, 3)`` at once;
* :class:`EventSimulator` is fed frame after frame (``reset`` then ``step``), so a long drive
  can be simulated without holding it in memory while each pixel keeps its reference.
  :func:`frames_to_events` is a thin loop over it, so both give the same events.

Numerics: the log is taken in float64 for float64 frames and in float32 otherwise (uint8,
float32: a rendered frame holds no more than that); references and levels are float64. Two
backends give identical events: ``"numpy"`` (the vectorised code below, meant to be read)
and ``"numba"`` (the same arithmetic as compiled loops in ``_simulate_numba.py``, used by
default when numba is installed; about twice as fast).

Guards: a simulation that would make more than ``max_events`` events (default
:data:`DEFAULT_MAX_EVENTS`) is refused before they are allocated, and timestamps must fit int64.

Why one file of 557 lines: the model as loops, the streaming simulator and the whole-clip entry
point are one story, read top to bottom; the compiled loops already live in ``_simulate_numba.py``.
"""
from __future__ import annotations

import numpy as np

from . import events as E

LUMA_WEIGHTS = np.array([0.299, 0.587, 0.114])
"""Rec. 601 luma weights for R, G, B."""

MIN_THRESHOLD = 0.01
"""Per-pixel thresholds drawn with a spread are clamped to at least this (as in ESIM)."""

LEVEL_TOL = 1e-6
"""A level counts as crossed when ``L1`` is within this (log units) of it.

Without it, a step of exactly ``k·C`` built in floating point could land a hair below the
k-th level and fire ``k - 1`` events. 1e-6 is far below any threshold (>= 0.01)."""


DEFAULT_MAX_EVENTS = 50_000_000
"""Most events one simulation may make (about 650 MB as an event array, several GB while they are
placed) before it is refused: a tiny contrast threshold or a huge noise rate would otherwise fill
the memory. Counted before anything is allocated; pass ``max_events=`` to allow more."""


def frames_to_events_reference(frames, timestamps_us, threshold_pos, threshold_neg, refractory_us: int = 0,
                               eps: float = 1e-3) -> np.ndarray:
    """The model of the module docstring, pixel by pixel and crossing by crossing, in plain Python.

    ``threshold_pos``, ``threshold_neg``: per-pixel thresholds (H, W), e.g. a simulator's
    ``threshold_pos.reshape(H, W)``; no noise. Slow; the tests hold both backends to it event for event.
    """
    frames = np.asarray(frames)
    L = log_intensity(frames, eps, rgb=frames.ndim == 4)   # (T, H, 3) is gray frames 3 pixels wide
    _, h, w = L.shape
    ref = L[0].astype(np.float64)
    last, out = {}, []
    for i in range(1, len(L)):
        t0, t1 = int(timestamps_us[i - 1]), int(timestamps_us[i])
        step = []
        for y in range(h):
            for x in range(w):
                l0, l1 = float(L[i - 1, y, x]), float(L[i, y, x])
                if l1 == l0:
                    continue
                s = 1.0 if l1 > l0 else -1.0
                c = float(threshold_pos[y, x] if s > 0 else threshold_neg[y, x])
                r = float(ref[y, x])
                k = 0
                while s * (l1 - (r + s * ((k + 1) * c))) >= -LEVEL_TOL:     # level k + 1 reached
                    k += 1
                    frac = min(max((r + s * (k * c) - l0) / (l1 - l0), 0.0), 1.0)  # where the line meets it
                    t = min(max(t0 + round(frac * (t1 - t0)), t0 + 1), t1)
                    if (y, x) not in last or t - last[(y, x)] >= refractory_us:
                        step.append((x, y, t, int(s)))
                        last[(y, x)] = t
                ref[y, x] = r + s * (k * c)                # the reference moves even for dropped events
        step.sort(key=lambda e: e[2])                      # by time; Python's sort is stable
        out.extend(step)
    return E.make_events(*(np.array(col, np.int64) for col in zip(*out))) if out else E.empty()


# --------------------------------------------------------------------------- input checks
def to_intensity(frame: np.ndarray) -> np.ndarray:
    """Linear intensity in [0, 1], same shape: uint8 is divided by 255.

    The result keeps the input's float precision: float64 stays float64; float32, float16 and
    uint8 give float32 (a rendered frame has no more precision than that, and float32 makes
    the logarithm several times faster). Float input must already lie in [0, 1]; NaN,
    infinities, values outside [0, 1] and other dtypes raise ``ValueError``.
    """
    a = np.asarray(frame)
    if a.dtype == np.uint8:
        return a.astype(np.float32) / np.float32(255.0)
    if not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"frames must be uint8 (0..255) or float (0..1), got dtype {a.dtype}")
    if a.dtype != np.float64:
        a = a.astype(np.float32, copy=False)
    if a.size == 0:
        return a
    lo, hi = float(a.min()), float(a.max())   # NaN and inf show up in min or max
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError("frames contain NaN or infinite values; expected intensities in [0, 1]")
    if lo < 0.0 or hi > 1.0:
        raise ValueError(f"float frames must hold intensities in [0, 1]; found values in [{lo:g}, {hi:g}] "
                         "(uint8 frames are divided by 255)")
    return a


def _luma(a: np.ndarray) -> np.ndarray:
    """Rec. 601 luma of float RGB ``(..., 3)`` -> ``(...)``, in the input's precision."""
    return a @ LUMA_WEIGHTS.astype(a.dtype)


def log_intensity(frame: np.ndarray, eps: float = 1e-3, *, rgb: bool | None = None) -> np.ndarray:
    """``L = log(eps + I)`` of a gray ``(..., H, W)`` or RGB ``(..., H, W, 3)`` frame.

    float64 for float64 input, float32 otherwise (see :func:`to_intensity`). ``rgb=None``
    treats a trailing axis of length 3 as colour; pass ``rgb=False`` for a gray image that
    happens to be 3 pixels wide.
    """
    a = np.asarray(frame)
    if rgb is None:
        rgb = a.ndim >= 3 and a.shape[-1] == 3
    intensity = to_intensity(a)
    if rgb:
        intensity = _luma(intensity)
    return np.log(intensity.dtype.type(eps) + intensity)


def _time_us(t_us) -> int:
    """A frame time as a Python int, refused (naming ``t_us``) when it does not fit int64 µs."""
    t = int(t_us)
    if not E.INT64_MIN <= t <= E.INT64_MAX:
        raise ValueError(f"t_us={t_us} does not fit int64 µs (|t| < 9.2e18)")
    return t


def _check_threshold(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number (a log-intensity step), got {value}")
    return value


# --------------------------------------------------------------------------- the simulator
class EventSimulator:
    """A streaming ESIM-style simulator for one ``height x width`` sensor.

    Taught in notebook 01.

    Parameters
    ----------
    height, width : int
        Sensor size in pixels.
    contrast_threshold : float
        ``C+``, the log-intensity step that fires an ON event (0.2 ~ a 22 % brightness change).
    contrast_threshold_neg : float, optional
        ``C-`` for OFF events; defaults to ``C+``.
    threshold_sigma : float
        Standard deviation of the per-pixel threshold spread (0 = every pixel identical).
        Thresholds are drawn once, ``N(C, sigma)`` clamped to >= :data:`MIN_THRESHOLD`.
    refractory_us : int
        Events of a pixel less than this many µs after its previous emitted event are dropped
        (the reference still moves).
    noise_rate_hz : float
        Rate of signal-independent noise events per pixel (events per second).
    eps : float
        Offset in ``log(eps + I)``, keeps the log finite in black pixels.
    seed : int
        Seeds the threshold spread and the noise; the same seed and frames give the same events.
    backend : {"auto", "numpy", "numba"}
        ``"numpy"`` is the readable, vectorised implementation; ``"numba"`` runs the same
        arithmetic as compiled loops (identical events, several times faster); ``"auto"``
        picks numba when it is installed.
    max_events : int
        A :meth:`step` that would make more events raises ``ValueError`` (saying how many) before
        it allocates them (default :data:`DEFAULT_MAX_EVENTS`).

    Examples
    --------
    >>> sim = EventSimulator(112, 160, contrast_threshold=0.2)      # doctest: +SKIP
    >>> sim.reset(frame0, t_us=0)                                   # doctest: +SKIP
    >>> ev = sim.step(frame1, t_us=2000)   # events in (0, 2000] µs # doctest: +SKIP
    """

    def __init__(self, height: int, width: int, contrast_threshold: float = 0.2, *,
                 contrast_threshold_neg: float | None = None, threshold_sigma: float = 0.0,
                 refractory_us: int = 0, noise_rate_hz: float = 0.0, eps: float = 1e-3, seed: int = 0,
                 backend: str = "auto", max_events: int = DEFAULT_MAX_EVENTS):
        if int(height) <= 0 or int(width) <= 0:
            raise ValueError(f"sensor size must be positive, got height={height}, width={width}")
        self.height, self.width = int(height), int(width)
        c_pos = _check_threshold("contrast_threshold", contrast_threshold)
        c_neg = c_pos if contrast_threshold_neg is None else _check_threshold(
            "contrast_threshold_neg", contrast_threshold_neg)
        if not np.isfinite(threshold_sigma) or threshold_sigma < 0:
            raise ValueError(f"threshold_sigma must be >= 0, got {threshold_sigma}")
        if refractory_us < 0:
            raise ValueError(f"refractory_us must be >= 0, got {refractory_us}")
        if not np.isfinite(noise_rate_hz) or noise_rate_hz < 0:
            raise ValueError(f"noise_rate_hz must be >= 0, got {noise_rate_hz}")
        if not eps > 0:
            raise ValueError(f"eps must be positive, got {eps}")
        self.max_events = _check_max_events(max_events)
        # events made before this step that count against max_events (frames_to_events holds a
        # whole clip in memory, so it sets this to what it holds; a streaming user keeps 0)
        self._events_before_step = self._counted_events = 0
        self.backend = resolve_backend(backend)
        self.refractory_us = int(refractory_us)
        self.noise_rate_hz = float(noise_rate_hz)
        self.eps = float(eps)
        self.rng = np.random.default_rng(seed)
        n = self.height * self.width
        self.threshold_pos = self._draw_thresholds(c_pos, threshold_sigma, n)
        self.threshold_neg = self._draw_thresholds(c_neg, threshold_sigma, n)
        # Prefilter: a pixel can only fire if it moved at least the smallest threshold away
        # from its reference. Slightly loose (a superset); the exact count is taken on the
        # candidates only, so this is just a cheap scalar test over the whole frame.
        self._min_step = min(self.threshold_pos.min(), self.threshold_neg.min()) - 2 * LEVEL_TOL
        self.reference = None   # (H*W,) float64 log level of each pixel's last crossing
        self.last_log = None    # (H*W,) log intensity at the previous sample (float32 or float64)
        self.last_event_us = None
        self.t_us = None

    def _draw_thresholds(self, c: float, sigma: float, n: int) -> np.ndarray:
        if sigma == 0:
            return np.full(n, c)
        return np.maximum(self.rng.normal(c, sigma, size=n), MIN_THRESHOLD)

    # ---------------------------------------------------------------- public API
    def reset(self, first_frame: np.ndarray, t_us: int) -> None:
        """Start a sequence: every pixel's reference becomes its log intensity in ``first_frame``.

        Thresholds and the noise generator carry on (they belong to the sensor, not the
        sequence); the refractory memory is cleared.
        """
        L = self._frame_to_log(first_frame)
        self.reference = L.astype(np.float64)  # float64 state: sums of many ±C stay exact enough
        self.last_log = L
        self.t_us = _time_us(t_us)
        # a pixel that has not fired yet "fired refractory_us before the start": its first event
        # always passes the refractory test (at any timestamp, with no int64 overflow)
        never = max(self.t_us - self.refractory_us, E.INT64_MIN)
        self.last_event_us = np.full(L.size, never, dtype=np.int64)

    def step(self, frame: np.ndarray, t_us: int) -> np.ndarray:
        """Feed the next frame; return the events in ``(previous t_us, t_us]``, sorted by t.

        Parameters
        ----------
        frame : numpy.ndarray, (H, W) or (H, W, 3)
            Gray float in [0, 1], or RGB uint8 / float (reduced to Rec. 601 luma).
        t_us : int
            Its timestamp in µs, strictly after the previous one.

        Returns
        -------
        numpy.ndarray of :data:`~openess_lite.events.EVENT_DTYPE`
        """
        return self._step_log(self._frame_to_log(frame), t_us)

    # ---------------------------------------------------------------- internals
    def _frame_to_log(self, frame) -> np.ndarray:
        a = np.asarray(frame)
        rgb = a.ndim == 3 and a.shape[-1] == 3
        if a.ndim not in (2, 3) or (a.ndim == 3 and not rgb):
            raise ValueError(f"a frame must be gray (H, W) or RGB (H, W, 3); got shape {a.shape}")
        if a.shape[:2] != (self.height, self.width):
            raise ValueError(f"frame is {a.shape[0]}x{a.shape[1]} but the simulator's sensor is "
                             f"{self.height}x{self.width} (height x width)")
        return log_intensity(a, self.eps, rgb=rgb).ravel()

    def _step_log(self, L1: np.ndarray, t_us: int) -> np.ndarray:
        """One step with the log frame already computed, flat (H*W,) float32 or float64."""
        if self.reference is None:
            raise ValueError("call reset(first_frame, t_us) before step()")
        t0, t1 = self.t_us, _time_us(t_us)
        if t1 <= t0:
            raise ValueError(f"timestamps must increase: got t_us={t1} after {t0}")
        E.time_span_us(t0, t1)                           # the step's event times are t0 + offsets in int64
        self._counted_events = self._events_before_step    # max_events holds for one step
        L0 = self.last_log
        if self.backend == "numba":
            signal = self._signal_events_numba(L0, L1, t0, t1)
        else:
            signal = self._signal_events(L0, L1, t0, t1)
        noise = self._noise_events(t0, t1)
        self.last_log, self.t_us = L1, t1
        if noise is None:
            return signal
        ev = np.concatenate([signal, noise])
        return ev[_stable_time_order(ev["t"], t0, t1)]

    def _signal_events(self, L0, L1, t0, t1) -> np.ndarray:
        """Threshold crossings between two samples, sorted by t (stable in pixel, rank order)."""
        ref = self.reference
        d = L1 - ref
        np.abs(d, out=d)
        candidates = np.flatnonzero(d >= self._min_step)
        if candidates.size == 0:
            return E.empty()
        l0, l1 = L0[candidates].astype(np.float64), L1[candidates].astype(np.float64)
        up, down = l1 > l0, l1 < l0
        sign = np.where(up, 1.0, -1.0)
        c = np.where(up, self.threshold_pos[candidates], self.threshold_neg[candidates])
        r = ref[candidates]
        k = crossing_counts(r, l1, c, sign)
        k[~(up | down)] = 0     # crossings only in the direction the intensity moved
        self._check_count(int(k.sum()), "signal")
        fired = np.flatnonzero(k)
        if fired.size == 0:
            return E.empty()
        pix, k, sign, c, r, l0, l1 = (a[fired] for a in (candidates, k, sign, c, r, l0, l1))
        # The reference moves to the last level crossed (even if refractory drops the event).
        ref[pix] = r + sign * (k * c)
        # One row per event: each pixel repeated k times, rank = 1..k within the pixel.
        total = int(k.sum())
        starts = np.cumsum(k) - k
        rank = np.arange(1, total + 1, dtype=np.float64) - np.repeat(starts, k)
        sign_e, c_e = np.repeat(sign, k), np.repeat(c, k)
        l0_e = np.repeat(l0, k)
        level = np.repeat(r, k) + sign_e * (rank * c_e)
        # Linear interpolation of L between the samples: where does it meet the level?
        frac = np.clip((level - l0_e) / (np.repeat(l1, k) - l0_e), 0.0, 1.0)
        t = np.clip(t0 + np.rint(frac * (t1 - t0)).astype(np.int64), t0 + 1, t1)
        flat = np.repeat(pix, k)
        if self.refractory_us > 0:
            keep = self._refractory_keep(pix, k, starts, t)
            flat, t, sign_e = flat[keep], t[keep], sign_e[keep]
        order = _stable_time_order(t, t0, t1)
        return _pack(flat[order], t[order], sign_e[order], self.width)

    def _signal_events_numba(self, L0, L1, t0, t1) -> np.ndarray:
        """Same events as :meth:`_signal_events`, from the compiled loops of ``_simulate_numba``."""
        from . import _simulate_numba as nb
        counts = np.empty(L1.size, dtype=np.int64)
        total = nb.crossing_counts(L0, L1, self.reference, self.threshold_pos, self.threshold_neg,
                                   self._min_step, LEVEL_TOL, counts)
        self._check_count(total, "signal")
        if total == 0:
            return E.empty()
        x, y = np.empty(total, np.uint16), np.empty(total, np.uint16)
        t, p = np.empty(total, np.int64), np.empty(total, np.int8)
        m = nb.fill_events(L0, L1, self.reference, self.threshold_pos, self.threshold_neg, counts,
                           t0, t1, self.refractory_us, self.last_event_us, self.width, x, y, t, p)
        order = _stable_time_order(t[:m], t0, t1)
        ev = E.empty(m)
        ev["x"], ev["y"], ev["t"], ev["p"] = x[order], y[order], t[order], p[order]
        return ev

    def _check_count(self, n: int, kind: str) -> None:
        """Count ``n`` new events of this step; refuse, before they are allocated, more than ``max_events``."""
        total = self._counted_events + n
        if total > self.max_events:
            raise ValueError(f"the simulation would make up to {total:,} events ({n:,} {kind} events in the "
                             f"step after t={self.t_us} µs), more than max_events={self.max_events:,} (13 bytes each, "
                             "several times that while they are placed): raise the contrast threshold, lower "
                             "noise_rate_hz, or pass a larger max_events")
        self._counted_events = total

    def _refractory_keep(self, pix, k, starts, t) -> np.ndarray:
        """Which events survive the refractory period; updates each pixel's last emitted time.

        Within a pixel the decision is sequential (a dropped event does not restart the
        clock), so walk the crossing ranks 1, 2, ...; each pass is vectorised over pixels.
        """
        keep = np.zeros(t.size, dtype=bool)
        last = self.last_event_us
        for j in range(int(k.max())):
            have = k > j
            rows_j = starts[have] + j
            pix_j = pix[have]
            ok = t[rows_j] - last[pix_j] >= self.refractory_us
            keep[rows_j[ok]] = True
            last[pix_j[ok]] = t[rows_j[ok]]
        return keep

    def _noise_events(self, t0: int, t1: int):
        if self.noise_rate_hz == 0:
            return None
        n_pix = self.height * self.width
        n = int(self.rng.poisson(self.noise_rate_hz * n_pix * (t1 - t0) * 1e-6))
        self._check_count(n, "noise")
        ev = E.empty(n)
        flat = self.rng.integers(0, n_pix, size=n)
        ev["x"] = flat % self.width
        ev["y"] = flat // self.width
        ev["t"] = t0 + 1 + self.rng.integers(0, t1 - t0, size=n)
        ev["p"] = np.where(self.rng.random(n) < 0.5, -1, 1)
        return ev


def _check_max_events(max_events) -> int:
    if isinstance(max_events, bool) or not isinstance(max_events, (int, np.integer)) or max_events < 1:
        raise ValueError(f"max_events must be a positive integer, got {max_events!r}")
    return int(max_events)


def resolve_backend(backend: str = "auto") -> str:
    """``"numpy"`` or ``"numba"`` for a requested backend; ``"auto"`` = numba if installed."""
    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
    if backend == "numpy":
        return "numpy"
    try:
        from . import _simulate_numba  # noqa: F401  (compiles lazily, cached on disk)
    except ImportError:
        if backend == "numba":
            raise ValueError("backend='numba' needs numba installed (pip install numba)") from None
        return "numpy"
    return "numba"


def _stable_time_order(t: np.ndarray, t0: int, t1: int) -> np.ndarray:
    """``argsort(t, kind="stable")`` for timestamps in ``(t0, t1]``.

    When the interval is shorter than 65536 µs the offsets fit in uint16, and numpy's stable
    sort of 16-bit integers is a radix sort: linear time instead of n log n.
    """
    if t1 - t0 < 65536:
        return np.argsort((t - t0).astype(np.uint16), kind="stable")
    return np.argsort(t, kind="stable")


def _pack(flat: np.ndarray, t: np.ndarray, p: np.ndarray, width: int) -> np.ndarray:
    """Event array from flat pixel indices (row-major), timestamps and polarities."""
    ev = E.empty(flat.size)
    ev["x"] = flat % width
    ev["y"] = flat // width
    ev["t"] = t
    ev["p"] = p
    return ev


def crossing_counts(ref: np.ndarray, target: np.ndarray, c: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Number of levels ``ref + sign·k·c`` (k = 1, 2, ...) reached by ``target``.

    ``k = floor(|target - ref| / c)`` is nearly right; in floating point the division can be
    off by one from the rule actually used to place events, "``ref + sign·(k·c)`` is at or
    before ``target`` (within :data:`LEVEL_TOL`)", so the estimate is corrected until it
    satisfies exactly that rule. Returns int64 counts, >= 0.
    """
    k = np.maximum(np.floor(sign * (target - ref) / c), 0.0)

    def reached(kk):
        return sign * (target - (ref + sign * (kk * c))) >= -LEVEL_TOL

    for _ in range(4):  # one pass is enough in practice; a few more make it certain
        grow = reached(k + 1)
        shrink = (k > 0) & ~reached(k)
        if not (grow.any() or shrink.any()):
            break
        k = k + grow - shrink
    return k.astype(np.int64)


# --------------------------------------------------------------------------- whole clips
def _check_timestamps(timestamps_us, n_frames: int) -> np.ndarray:
    ts = np.asarray(timestamps_us)
    if ts.ndim != 1:
        raise ValueError(f"timestamps_us must be 1-D, got shape {ts.shape}")
    if len(ts) != n_frames:
        raise ValueError(f"got {n_frames} frames but {len(ts)} timestamps; expected one timestamp per frame")
    if np.issubdtype(ts.dtype, np.floating):
        if not np.isfinite(ts).all():
            raise ValueError("timestamps_us contain NaN or infinite values")
        if not np.all(ts == np.round(ts)):
            raise ValueError("timestamps_us must be whole microseconds")
    elif not np.issubdtype(ts.dtype, np.integer):
        raise ValueError(f"timestamps_us must be integers (µs), got dtype {ts.dtype}")
    E.check_int64_range(ts, "timestamps_us")
    ts = ts.astype(np.int64)
    if len(ts) > 1 and not (np.diff(ts) > 0).all():
        i = int(np.argmax(np.diff(ts) <= 0))
        raise ValueError(f"timestamps_us must be strictly increasing: t[{i}]={ts[i]} then t[{i + 1}]={ts[i + 1]}")
    return ts


def frames_to_events(frames, timestamps_us, contrast_threshold: float = 0.2, *,
                     contrast_threshold_neg: float | None = None, threshold_sigma: float = 0.0,
                     refractory_us: int = 0, noise_rate_hz: float = 0.0, eps: float = 1e-3,
                     seed: int = 0, height: int | None = None, width: int | None = None,
                     backend: str = "auto", max_events: int = DEFAULT_MAX_EVENTS) -> np.ndarray:
    """Simulate the events of a whole clip (see the module docstring for the model). Taught in notebook 01.

    Parameters
    ----------
    frames : numpy.ndarray
        ``(T, H, W)`` gray float in [0, 1] (or uint8), or ``(T, H, W, 3)`` RGB uint8 / float,
        reduced to Rec. 601 luma.
    timestamps_us : array_like of int, shape (T,)
        Frame times in µs, strictly increasing.
    contrast_threshold, contrast_threshold_neg, threshold_sigma, refractory_us, noise_rate_hz, eps, seed, backend
        As in :class:`EventSimulator`.
    max_events : int
        Most events of the whole clip (default :data:`DEFAULT_MAX_EVENTS`): a clip that would make
        more raises ``ValueError``, saying how many, before they are allocated.
    height, width : int, optional
        Expected sensor size; a mismatch with the frames raises ``ValueError``.

    Returns
    -------
    numpy.ndarray of :data:`~openess_lite.events.EVENT_DTYPE`, sorted by ``t``; all events lie
    in ``(timestamps_us[0], timestamps_us[-1]]``. The first frame only sets the references.
    """
    frames = np.asarray(frames)
    if frames.ndim not in (3, 4) or (frames.ndim == 4 and frames.shape[-1] != 3):
        raise ValueError(f"frames must be (T, H, W) gray or (T, H, W, 3) RGB; got shape {frames.shape}")
    n, h, w = frames.shape[:3]
    if n == 0:
        raise ValueError("frames is empty: need at least one frame")
    for name, want, got in (("height", height, h), ("width", width, w)):
        if want is not None and int(want) != got:
            raise ValueError(f"{name}={want} was asked for but the frames have {name} {got}")
    ts = _check_timestamps(timestamps_us, n)
    sim = EventSimulator(h, w, contrast_threshold, contrast_threshold_neg=contrast_threshold_neg,
                         threshold_sigma=threshold_sigma, refractory_us=refractory_us,
                         noise_rate_hz=noise_rate_hz, eps=eps, seed=seed, backend=backend, max_events=max_events)
    sim.reset(frames[0], ts[0])
    chunks, held = [], 0
    for i in range(1, n):
        sim._events_before_step = held         # max_events bounds the clip: all of it is held in memory
        chunks.append(sim.step(frames[i], ts[i]))
        held += len(chunks[-1])
    return np.concatenate(chunks) if chunks else E.empty()
