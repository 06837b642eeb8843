"""What the sortedness check of ``events.slice_time`` / ``slice_count`` costs.

Contenders, interleaved in one process on the same sorted array of uniform random events:

* ``checked``: ``slice_time(ev, t0, t1)`` (the default: every timestamp checked for order, then a
  bisection that reads about log2(N) of them);
* ``unchecked``: ``slice_time(ev, t0, t1, check_sorted=False)`` (the bisection alone);
* ``searchsorted`` (the baseline, what ``slice_time`` did before it checked): ``np.searchsorted`` on
  the strided ``ev["t"]`` field, which copies the whole field before searching.

Run:  taskset -c 1 python benchmarks/bench_slice_check.py [--events 1000000] [--rounds 40]

Prints the best time per call of each (wall clock, one thread), what the check adds over the former
slice (checked / searchsorted) and what skipping it saves (checked / unchecked).
Compare within one run only; on a shared machine the absolute times move from run to run.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from openess_lite import events as E


def random_events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10_000_000, n))
    return E.make_events(rng.integers(0, 640, n), rng.integers(0, 480, n), t, rng.choice([-1, 1], n))


def best_time(fn, rounds: int, calls: int = 10) -> float:
    """Best over ``rounds`` of the mean time of ``calls`` consecutive calls, seconds."""
    best = float("inf")
    for _ in range(rounds):
        tic = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - tic) / calls)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--events", type=int, default=1_000_000)
    p.add_argument("--rounds", type=int, default=40)
    args = p.parse_args()
    ev = random_events(args.events)
    t0, t1 = 2_000_000, 2_500_000           # a 0.5 s window, about 5 % of the events
    contenders = {"checked": lambda: E.slice_time(ev, t0, t1),
                  "unchecked": lambda: E.slice_time(ev, t0, t1, check_sorted=False),
                  "searchsorted": lambda: ev[slice(*np.searchsorted(ev["t"], [t0, t1], side="left"))]}
    assert all(np.array_equal(f(), contenders["checked"]()) for f in contenders.values())
    times = {name: float("inf") for name in contenders}
    for _ in range(args.rounds):            # interleaved: each round times every contender once
        for name, fn in contenders.items():
            times[name] = min(times[name], best_time(fn, 1))
    for name, s in times.items():
        print(f"{name:>12}: {s * 1e6:9.1f} us per call ({args.events:,} events)")
    print(f"checked / searchsorted (the check's cost against the former slice): "
          f"{times['checked'] / times['searchsorted']:.2f}x")
    print(f"checked / unchecked (what check_sorted=False saves): {times['checked'] / times['unchecked']:.0f}x")


if __name__ == "__main__":
    main()
