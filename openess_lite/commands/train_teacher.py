"""``openess train-teacher``: train (or resume) one bundled CLIP teacher, or rewrite the teachers' card.

The recipe is :mod:`openess_lite.recipes.teacher`: :func:`~openess_lite.recipes.teacher.train_teacher`
trains, :func:`~openess_lite.recipes.teacher.export_teacher` writes the fp16 weights, and
``--card`` re-measures both bundled teachers (:func:`~openess_lite.recipes.teacher.card_results`)
and rewrites ``TEACHER_CARD.md`` and ``teacher_card.json``.
"""
from __future__ import annotations

import argparse

import torch

from .. import DATA_DIR
from ..clip.teacher import BUNDLED_TEACHERS
from ..recipes.teacher import CARD_FILE, TeacherTrainConfig, card_results, export_teacher, train_teacher, write_card
from .guards import add_force_option, guard_outputs


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--teacher", choices=sorted(BUNDLED_TEACHERS), default="openess-synthetic-dense")
    p.add_argument("--minutes", type=float, default=TeacherTrainConfig.minutes,
                   help="wall-clock training time (the schedule follows it); ignored with --steps")
    p.add_argument("--steps", type=int, default=0, help="train a fixed number of steps instead")
    p.add_argument("--batch-size", type=int, default=TeacherTrainConfig.batch_size)
    p.add_argument("--lr", type=float, default=TeacherTrainConfig.lr)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out-dir", default=TeacherTrainConfig.out_dir, help="checkpoints (resumed if present)")
    p.add_argument("--bank-cache", default=TeacherTrainConfig.bank_cache, help="rendered frames cache (.npz)")
    p.add_argument("--export", action="store_true", help="write fp16 weights to data/synthetic/ at the end")
    p.add_argument("--meanwhile", default="", help="what else ran on the machine (recorded in the model card)")
    p.add_argument("--card", action="store_true",
                   help="do not train: choose each bundled teacher's readout on its held-out frames, measure it "
                        "on test.h5 and write teacher_card.json and TEACHER_CARD.md")
    add_force_option(p)   # writing into the kit's data/ folder needs it


def main(args) -> int:
    guard_outputs("train-teacher", args)   # before any work: nothing bundled or foreign is overwritten
    if args.card:
        torch.set_num_threads(args.threads)
        card = DATA_DIR / CARD_FILE
        old = card.read_text() if card.exists() else ""
        notes = old.split("## Notes\n", 1)[1] if "## Notes\n" in old else ""  # hand-written notes are kept
        print("wrote", write_card(card_results(), card, notes=notes))
        return 0
    cfg = TeacherTrainConfig(name=args.teacher, minutes=args.minutes, steps=args.steps, batch_size=args.batch_size,
                             lr=args.lr, threads=args.threads, seed=args.seed, out_dir=args.out_dir,
                             bank_cache=args.bank_cache)
    ckpt = train_teacher(cfg, log=lambda s: print(s, flush=True))
    if args.export:
        facts = {"meanwhile": args.meanwhile} if args.meanwhile else {}
        print("wrote", export_teacher(ckpt, args.teacher, run_facts=facts))
    return 0
