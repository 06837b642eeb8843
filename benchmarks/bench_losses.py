"""Speed of the F2E / T2E losses (forward + backward) and of the superpixel mean-pool.

Baselines, run in the same process: the mean-pool as a Python loop over superpixels (boolean
mask per superpixel; forward only, as is the vectorised pool it is compared with: the loop's
backward costs a full-size gradient per superpixel), and the T2E paper loss as a loop over classes. Sizes: the kit's training
batch (8 x 112 x 160, 64-d features) and one DSEC-sized sample (1 x 440 x 640, 256-d).

Run:  python benchmarks/bench_losses.py [--repeats 3] [--threads 1]
Prints milliseconds (median) and loop / vectorised ratios. Numbers depend on the machine and
its load; compare within one run.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from openess_lite import losses as L


def timed(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in milliseconds (one warm-up call first)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def loop_mean_pool(feats, superpixels):
    out = []
    for b in range(feats.shape[0]):
        for k in range(int(superpixels[b].max()) + 1):
            m = superpixels[b] == k
            if m.any():
                out.append(feats[b][:, m].mean(dim=1))
    return torch.stack(out)


def loop_t2e(feats, text, labels, tau=0.07):
    e = torch.nn.functional.normalize(feats, dim=1).permute(0, 2, 3, 1)
    t = torch.nn.functional.normalize(text, dim=1)
    valid = labels != 255
    e, y = e[valid], labels[valid]
    terms = []
    for q in y.unique():
        s = e @ t[q] / tau
        terms.append(torch.logsumexp(s[y == q], 0) - torch.logsumexp(s, 0))
    return -torch.stack(terms).mean()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    for B, D, H, W, M in ((8, 64, 112, 160, 100), (1, 256, 440, 640, 100)):
        ev = torch.randn(B, D, H, W, generator=g, requires_grad=True)
        fr = torch.randn(B, D, H // 4, W // 4, generator=g)
        sp = torch.randint(0, M, (B, H, W), generator=g)
        text = torch.randn(11, D, generator=g)
        labels = torch.randint(0, 11, (B, H, W), generator=g)
        with torch.no_grad():
            pool = timed(lambda: L.superpixel_mean_pool(ev, sp), args.repeats)
            pool_loop = timed(lambda: loop_mean_pool(ev, sp), max(1, args.repeats // 2))
        f2e = timed(lambda: L.f2e_loss(ev, fr, sp).backward(), args.repeats)
        t2e = timed(lambda: L.t2e_loss(ev, text, labels, variant="paper").backward(), args.repeats)
        t2e_loop = timed(lambda: loop_t2e(ev, text, labels).backward(), max(1, args.repeats // 2))
        t2e_off = timed(lambda: L.t2e_loss(ev, text, labels).backward(), args.repeats)
        print(f"B={B} D={D} {H}x{W} M={M} (ms; losses forward + backward, mean-pool forward):")
        print(f"  mean-pool   {pool:8.1f}   loop {pool_loop:8.1f}   loop/vectorised {pool_loop / pool:5.1f}x")
        print(f"  T2E paper   {t2e:8.1f}   loop {t2e_loop:8.1f}   loop/vectorised {t2e_loop / t2e:5.1f}x")
        print(f"  F2E         {f2e:8.1f}   T2E official {t2e_off:8.1f}")


if __name__ == "__main__":
    main()
