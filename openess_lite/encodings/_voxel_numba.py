"""Optional numba kernel for :func:`openess_lite.encodings.voxel.voxel_grid` (used when numba is installed).

It computes exactly the arithmetic of the numpy path ``voxel._scatter_numpy`` (same operations,
float64 time, float32 weights), so both backends give the same grid up to the order of the
float32 additions; ``tests/encodings/test_voxel.py`` checks both against a slow pure-Python loop over the
paper's equation. Read ``voxel.py`` to learn the method; this file only makes it fast.

Why two passes per chunk of events instead of one loop: the work per event is (1) arithmetic
(bin, fraction, flat index, the two weights, the validity checks) and (2) two read-modify-writes
at random places of the grid. Done in one loop, (1) and (2) compete for the same out-of-order
window and the compiler cannot vectorise (1). Split, pass 1 runs as SIMD over a chunk whose
indices and weights (64 kB) stay in cache, and pass 2 is a short loop that keeps many scattered
updates in flight. Pass 2 also asks the CPU to start loading the grid cells of the update
``PREFETCH_AHEAD`` events ahead (:func:`prefetch`), so more of those slow loads overlap.
``benchmarks/bench_voxel.py`` times this kernel against the fused loop.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

CHUNK = 4096
"""Events per pass: 4096 x (8 + 4 + 4) bytes of indices and weights, small enough for the L2 cache."""

PREFETCH_AHEAD = 32
"""Pass 2 prefetches the grid cells of the update this many events ahead."""


@intrinsic
def prefetch(typingctx, array, index):
    """``prefetch(array, i)``: ask the CPU to start loading the cache line of ``array[i]``.

    LLVM's ``llvm.prefetch`` (for writing, keep in every cache level): a hint that changes no
    value, so the grid is the same with or without it; it only lets the load start early.
    """
    def codegen(context, builder, signature, args):
        array_type = signature.args[0]
        data = context.make_array(array_type)(context, builder, args[0])
        address = cgutils.get_item_pointer(context, builder, array_type, data, [args[1]],
                                           wraparound=False, boundscheck=False)
        byte_ptr, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
        fn = builder.module.declare_intrinsic(
            "llvm.prefetch", [byte_ptr], ir.FunctionType(ir.VoidType(), [byte_ptr, i32, i32, i32]))
        builder.call(fn, [builder.bitcast(address, byte_ptr), i32(1), i32(3), i32(1)])  # write, keep, data
        return context.get_dummy_value()
    return types.void(array, index), codegen


@njit(cache=True, nogil=True, inline="always")
def weigh_chunk(ev, t0, previous_t, scale, fraction_floor, plane, height, width, index, w_low, w_high):
    """Pass 1: flat index of the lower bin and the two weights of every event of ``ev``.

    ``t* = (t - t0) * scale`` with ``scale = (B-1)/ΔT``; ``b = floor(t*)``; the fraction is rounded
    to float32 and ``w_high = p * frac``, ``w_low = p - w_high`` (so the two always sum to p).
    The rounded ``scale`` can put an event that sits exactly on a bin centre one rounding step
    *above* it: its fraction (~1e-16) would leave a crumb in the next bin, a non-zero cell where no
    event is. Fractions below ``fraction_floor`` (float32's resolution, ``voxel.FRACTION_FLOOR``)
    are therefore 0. One step *below* a centre
    needs nothing: the fraction rounds to 1.0 in float32 and ``w_low = p - p = 0`` exactly.

    Returns the number of events that are unsorted (t below its predecessor ``previous_t``),
    outside the ``height x width`` sensor, or have a polarity other than ±1 (0 when all are valid).
    """
    bad = 0
    for j in range(ev.size):
        e = ev[j]
        t, x, y, p = e.t, np.int64(e.x), np.int64(e.y), np.int64(e.p)
        bad += (t < previous_t) | (x >= width) | (y >= height) | (p * p != 1)
        previous_t = t
        tstar = (t - t0) * scale
        b = np.int64(tstar)                           # floor, as tstar >= 0
        frac = np.float32(tstar - b)
        if frac < fraction_floor:
            frac = np.float32(0.0)
        pol = np.float32(p)
        high = pol * frac
        index[j] = b * plane + y * width + x
        w_high[j] = high
        w_low[j] = pol - high
    return bad


@njit(cache=True, nogil=True)
def scatter(ev, num_bins, height, width, fraction_floor, out):
    """Accumulate the sorted event array ``ev`` into ``out``, a flat float32 array of zeros.

    ``fraction_floor`` is passed in (not read as a global) so that numba's on-disk cache never
    keeps a stale value of ``voxel.FRACTION_FLOOR``.

    ``out`` has ``num_bins * height * width`` cells, indexed ``b * H * W + y * W + x``. Returns 0,
    or 1 as soon as a chunk holds an invalid event (the caller then validates the array to say
    which; ``out`` is then partly filled and must be thrown away).
    """
    plane = height * width
    size = num_bins * plane
    t0 = ev[0].t
    span = ev[ev.size - 1].t - t0
    scale = (num_bins - 1) / span if span > 0 else 0.0   # ΔT = 0: every t* is 0, bin 0
    index = np.empty(CHUNK, np.int64)
    w_low = np.empty(CHUNK, np.float32)
    w_high = np.empty(CHUNK, np.float32)
    for start in range(0, ev.size, CHUNK):
        part = ev[start:start + CHUNK]
        previous_t = ev[start - 1].t if start > 0 else t0
        if weigh_chunk(part, t0, previous_t, scale, fraction_floor, plane, height, width,
                       index, w_low, w_high):
            return 1
        for j in range(part.size):                   # pass 2: the scattered updates
            if j + PREFETCH_AHEAD < part.size:
                ahead = index[j + PREFETCH_AHEAD]
                prefetch(out, ahead)
                if ahead + plane < size:
                    prefetch(out, ahead + plane)
            k = index[j]
            out[k] += w_low[j]
            if k + plane < size:                     # an event on the last bin has no upper neighbour
                out[k + plane] += w_high[j]
    return 0



@njit(cache=True, nogil=True)
def gather_nonzero(flat):
    """The non-zero cells of a float32 ``flat`` grid, in order (``grid[grid != 0]`` in one pass)."""
    n = 0
    for v in flat:
        if v != 0:
            n += 1
    values = np.empty(n, np.float32)
    k = 0
    for v in flat:
        if v != 0:
            values[k] = v
            k += 1
    return values


@njit(cache=True, nogil=True)
def standardize_nonzero(flat, mean, std):
    """In place: every non-zero cell ``v`` of a float32 ``flat`` grid becomes ``(v - mean) / std``
    (``std <= 0``: ``v - mean``), one float32 subtraction and one float32 division per cell, the
    same per-element arithmetic as ``voxel.normalize_nonzero``'s torch path, so the grids agree bit
    for bit when ``mean`` and ``std`` come from torch's own reductions (they do: see its caller)."""
    m, s = np.float32(mean), np.float32(std)
    for i in range(flat.size):
        v = flat[i]
        if v != 0:
            c = np.float32(v - m)
            flat[i] = np.float32(c / s) if s > 0 else c
