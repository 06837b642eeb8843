"""``openess loss-balance``: the F2E / T2E balance study (:mod:`openess_lite.experiments.loss_balance`).

The weight alpha of L = F2E + alpha T2E is chosen on a hold-out of the train split, then measured
once on test beside alpha = 1. Every run is a cell file under ``--out``, so the same command resumes;
two processes share the cells with ``--shard 0/2`` and ``--shard 1/2``, and a last call without
``--shard`` writes the summary.
"""
from __future__ import annotations

import argparse

import torch

from ..experiments.annotation_free import DEFAULT_STEPS
from ..experiments.loss_balance import ALPHAS, run_study
from .guards import add_force_option, guard_outputs


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results/loss_balance")
    parser.add_argument("--alphas", type=float, nargs="+", default=list(ALPHAS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS)
    parser.add_argument("--shard", default="0/1", type=shard,
                        help="I/N: run every N-th cell from the I-th (two processes: 0/2, 1/2)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    add_force_option(parser)   # writing into the kit's data/ folder needs it


def shard(text: str) -> tuple[int, int]:
    """``'I/N'`` -> ``(I, N)`` with ``0 <= I < N``; anything else is an argparse error."""
    try:
        index, count = (int(x) for x in text.split("/"))
    except ValueError:
        index, count = -1, 0
    if not 0 <= index < count:
        raise argparse.ArgumentTypeError(f"takes I/N with 0 <= I < N, got {text!r}")
    return index, count


def main(args) -> int:
    guard_outputs("loss-balance", args)   # before any work: nothing bundled or foreign is overwritten
    torch.set_num_threads(args.threads)
    result = run_study(args.out, args.alphas, args.seeds, args.steps, args.shard, progress=not args.no_progress)
    if result is None:
        print("this shard's cells are done; the others are not yet (rerun without --shard when they are)")
    return 0
