"""Time the kit's voxel grid against baselines of the same formula and against tonic, in one process.

    taskset -c 1 python benchmarks/bench_voxel.py [--repeats 15] [--sizes 100000 1000000]
        [--out benchmarks/voxel_results.json --conditions "idle 2-core machine"]

Pin it to one core and say in ``--conditions`` whether the machine was otherwise idle. ``--out``
writes the times to a JSON file; ``docs/build.py`` writes :func:`docs_sentence` of the bundled
``benchmarks/voxel_results.json`` into the documents.

Contenders, all on the same uniform random events at 480x640, 5 bins, single thread:

* the kit, ``voxel_grid`` (auto: the chunked two-pass numba kernel) and its numpy fallback;
* ``np.add.at``: the usual numpy scatter, two calls (lower and upper bin), float32 weights;
* ``torch.index_add_``: the same on torch tensors;
* a fused scalar numba loop (one loop: arithmetic and both updates per event, no checks), the
  plain way to write the kernel; needs numba;
* tonic's ``to_voxel_grid_numpy`` (``pip install openess-lite[bench]``; skipped with a message when
  tonic is absent). Tonic normalises time as ``B (t - t0)/ΔT`` and drops what falls past the last
  bin, where the kit (the paper's equation) uses ``(B-1)(t - t0)/ΔT``: its grid is a different
  one, so that ratio compares speed only. The first four are checked to give the kit's grid.

The contenders take turns for ``--repeats`` rounds after a warm-up (which also compiles numba),
so a change in the machine's load hits all of them alike. In each round a contender is called
twice and the second call is timed: it starts from the caches and allocator its own work left, as
when one builds the grids of consecutive windows, not from the previous contender's. Reported:
the best wall-clock time per contender and the best CPU time of the thread (``time.thread_time``,
which leaves out time the thread waited for the core on a shared machine); ratios are the
baseline's time over the contender's. The kit's targets: 100k events <= 2 ms, 1M <= 20 ms,
>= 5x faster than np.add.at at 1M; the verdicts use CPU time (on a time-shared core a longer call
is preempted more often, so best-of wall-clock ratios flatter the faster contender).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from openess_lite import events as E
from openess_lite.encodings import voxel as V

H, W, B = 480, 640, 5


def baseline_add_at(ev, num_bins, height, width):
    t = ev["t"]
    tstar = (t - t[0]) * (num_bins - 1) / max(float(t[-1] - t[0]), 1e-30)
    b = np.floor(tstar).astype(np.int64)
    frac = (tstar - b).astype(np.float32)        # float32 values: np.add.at's fast path
    pix = ev["y"].astype(np.int64) * width + ev["x"].astype(np.int64)
    pol = ev["p"].astype(np.float32)
    out = np.zeros(num_bins * height * width, np.float32)
    np.add.at(out, b * height * width + pix, pol * (1 - frac))
    up = b + 1 < num_bins
    np.add.at(out, (b[up] + 1) * height * width + pix[up], (pol * frac)[up])
    return torch.from_numpy(out.reshape(num_bins, height, width))


def baseline_index_add(ev, num_bins, height, width):
    t = torch.from_numpy(ev["t"].copy())
    tstar = (t - t[0]).double() * (num_bins - 1) / max(float(t[-1] - t[0]), 1e-30)
    b = tstar.floor().long()
    frac = (tstar - b).float()
    pix = torch.from_numpy(ev["y"].astype(np.int64)) * width + torch.from_numpy(ev["x"].astype(np.int64))
    pol = torch.from_numpy(ev["p"].astype(np.float32))
    out = torch.zeros(num_bins * height * width)
    out.index_add_(0, b * height * width + pix, pol * (1 - frac))
    up = b + 1 < num_bins
    out.index_add_(0, (b[up] + 1) * height * width + pix[up], (pol * frac)[up])
    return out.view(num_bins, height, width)


def _fused_loop(ev, num_bins, height, width, out):
    """One scalar loop over the events: arithmetic and both updates per event (no checks)."""
    plane = height * width
    t0 = ev[0].t
    scale = (num_bins - 1) / (ev[ev.size - 1].t - t0)
    for i in range(ev.size):
        e = ev[i]
        tstar = (e.t - t0) * scale
        b = int(tstar)
        frac = tstar - b
        pix = np.int64(e.y) * width + np.int64(e.x)
        pol = np.float32(e.p)
        out[b * plane + pix] += pol * np.float32(1.0 - frac)
        if b + 1 < num_bins:
            out[(b + 1) * plane + pix] += pol * np.float32(frac)


def make_fused_baseline():
    """The fused loop compiled with numba, or None without numba."""
    try:
        import numba  # optional, as in the kit
    except ImportError:
        return None
    kernel = numba.njit(nogil=True)(_fused_loop)

    def fused(ev, num_bins, height, width):
        out = np.zeros(num_bins * height * width, np.float32)
        kernel(ev, num_bins, height, width, out)
        return torch.from_numpy(out.reshape(num_bins, height, width))
    return fused


def make_tonic_baseline():
    """tonic's ``to_voxel_grid_numpy`` on the kit's event array, or None without tonic."""
    try:
        from tonic.functional import to_voxel_grid_numpy  # benchmark-only extra: [bench]
    except ImportError:
        return None

    def tonic(ev, num_bins, height, width):
        # tonic rewrites p == 0 as -1 in the array it gets; the kit's polarities are already ±1,
        # so that leaves the array unchanged and no copy is needed
        return to_voxel_grid_numpy(ev, (width, height, 2), num_bins)
    return tonic


def best_times(contenders: dict, repeats: int) -> dict:
    """Best wall-clock and CPU ms per contender, the contenders taking turns each round (an untimed
    call of the same contender right before each timed one)."""
    for fn in contenders.values():
        fn()                                          # warm-up (and numba compilation)
    wall = {k: [] for k in contenders}
    cpu = {k: [] for k in contenders}
    for _ in range(repeats):
        for k, fn in contenders.items():
            fn()
            w0, c0 = time.perf_counter(), time.thread_time()
            fn()
            cpu[k].append(time.thread_time() - c0)
            wall[k].append(time.perf_counter() - w0)
    return {k: (1e3 * min(wall[k]), 1e3 * min(cpu[k])) for k in contenders}


def docs_sentence(results: dict) -> str:
    """The sentence the documents quote, built from a results file written by ``--out``."""
    at = results["sizes"]
    big, small = at["1000000"], at["100000"]
    kit_w, kit_c = big["kit (auto)"]["wall_ms"], big["kit (auto)"]["cpu_ms"]
    add_w, add_c = big["np.add.at baseline"]["wall_ms"], big["np.add.at baseline"]["cpu_ms"]
    text = (f"1M events {kit_w:.1f} ms wall / {kit_c:.1f} ms CPU (100k: {small['kit (auto)']['wall_ms']:.1f} / "
            f"{small['kit (auto)']['cpu_ms']:.1f}); np.add.at {add_w:.1f} / {add_c:.1f} ms, so "
            f"{add_w / kit_w:.1f}x (wall) / {add_c / kit_c:.1f}x (CPU) faster than np.add.at")
    if "fused numba loop" in big:
        f = big["fused numba loop"]
        text += f"; a fused scalar numba loop {f['wall_ms']:.1f} / {f['cpu_ms']:.1f} ms"
    if "tonic to_voxel_grid_numpy" in big:
        t = big["tonic to_voxel_grid_numpy"]
        text += (f"; tonic {results['tonic']}'s to_voxel_grid_numpy {t['wall_ms']:.1f} / {t['cpu_ms']:.1f} ms, "
                 f"{t['wall_ms'] / kit_w:.1f}x / {t['cpu_ms'] / kit_c:.1f}x slower than the kit")
    return text + f" ({results['conditions']})"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--out", type=Path, help="write the times to this JSON file")
    ap.add_argument("--conditions", default="conditions not stated",
                    help="how the machine was loaded, e.g. 'idle 2-core machine' (stored with --out)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    fused, tonic = make_fused_baseline(), make_tonic_baseline()
    print(f"voxel grid {B}x{H}x{W}, single thread, best of {args.repeats} interleaved rounds "
          f"(each timed call right after an untimed one of the same contender); "
          f"numba: {V.numba_available()}")
    if fused is None:
        print("fused numba loop baseline skipped: numba is not installed")
    if tonic is None:
        print("tonic baseline skipped: tonic is not installed (pip install 'openess-lite[bench]' or "
              "pip install tonic)")
    else:
        print("tonic's to_voxel_grid_numpy normalises time as B(t-t0)/dT and drops the last bin's "
              "overflow, the kit uses (B-1)(t-t0)/dT: a different grid, so its ratio compares speed only")
    results = {"conditions": args.conditions, "repeats": args.repeats, "cpu": platform.processor() or platform.machine(),
               "cores_allowed": sorted(os.sched_getaffinity(0)), "numba": V.numba_available(),
               "tonic": _tonic_version(), "numpy": np.__version__, "sizes": {}}
    for n in args.sizes:
        ev = E.make_events(rng.integers(0, W, n), rng.integers(0, H, n), np.sort(rng.integers(0, 50_000, n)),
                           rng.choice([-1, 1], n))
        kit = V.voxel_grid(ev, B, H, W)
        baselines = {"np.add.at baseline": baseline_add_at, "index_add baseline": baseline_index_add}
        if fused is not None:
            baselines["fused numba loop"] = fused
        for name, fn in baselines.items():
            assert torch.allclose(fn(ev, B, H, W), kit, atol=1e-4), f"{name} disagrees with the kit"
        contenders = {"kit (auto)": lambda: V.voxel_grid(ev, B, H, W),
                      "kit numpy fallback": lambda: V.voxel_grid(ev, B, H, W, backend="numpy")}
        contenders.update({name: (lambda fn=fn: fn(ev, B, H, W)) for name, fn in baselines.items()})
        if tonic is not None:
            contenders["tonic to_voxel_grid_numpy"] = lambda: tonic(ev, B, H, W)
        ms = best_times(contenders, args.repeats)
        results["sizes"][str(n)] = {k: {"wall_ms": round(w, 3), "cpu_ms": round(c, 3)} for k, (w, c) in ms.items()}
        ref_wall, ref_cpu = ms["np.add.at baseline"]
        print(f"\n{n:>9,d} events       best wall ms   best CPU ms   np.add.at / this (wall, CPU)")
        for k, (w, c) in ms.items():
            print(f"  {k:<26} {w:8.2f}      {c:8.2f}       {ref_wall / w:5.1f}x  {ref_cpu / c:5.1f}x")
        kit_wall, kit_cpu = ms["kit (auto)"]
        for k in ("fused numba loop", "tonic to_voxel_grid_numpy"):
            if k in ms:
                print(f"  kit (auto) vs {k}: {ms[k][0] / kit_wall:.1f}x faster (wall), "
                      f"{ms[k][1] / kit_cpu:.1f}x (CPU)")
        # Verdicts on CPU time: on a time-shared core a longer call is preempted more often, so
        # best-of wall-clock ratios favour the faster contender; on an idle machine the two agree.
        target = 2.0 if n <= 100_000 else 20.0 * n / 1_000_000
        verdict = "meets" if kit_cpu <= target else "MISSES"
        print(f"  target <= {target:.0f} ms (CPU time; wall {kit_wall:.1f} ms): {verdict}")
        if n == 1_000_000:
            ratio = ref_cpu / kit_cpu
            print(f"  target >= 5x np.add.at at 1M events (CPU time): {'meets' if ratio >= 5 else 'MISSES'} "
                  f"({ratio:.1f}x CPU, {ref_wall / kit_wall:.1f}x wall)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
        print(f"\nwrote {args.out}")
        if {"100000", "1000000"} <= set(results["sizes"]):
            print("The documents' sentence:\n" + docs_sentence(results))


def _tonic_version():
    try:
        import tonic  # benchmark-only extra
    except ImportError:
        return None
    return tonic.__version__


if __name__ == "__main__":
    main()
