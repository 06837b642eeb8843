"""``openess dsec-subsample``: a CPU-sized sample file from a DSEC-Semantic download.

The work is :func:`openess_lite.datasets.subsample.subsample_dsec` (which labels, the windows,
the alignment, ``--scale``, resuming from part files); the options are shared with
``openess ddd17-subsample`` (:mod:`.subsample`).
"""
from __future__ import annotations

import argparse

from ..datasets.dsec import ESS_EVENTS_PER_SAMPLE
from ..datasets.subsample import subsample_dsec
from .guards import add_force_option, guard_outputs
from .subsample import add_input_options, add_parts_options, print_written


def configure_parser(parser: argparse.ArgumentParser) -> None:
    add_input_options(parser, root_help="DSEC-Semantic root: <root>/<seq> or <root>/{train,test}/<seq>",
                      labelled="timestamps", unit="sequence", full_size="640x440",
                      default_events=ESS_EVENTS_PER_SAMPLE, events_note="as ESS", splits=("train", "test", "all"))
    parser.add_argument("--sequences", nargs="+", help="only these official sequence names")
    parser.add_argument("--classes", type=int, choices=(11, 19), default=11)
    add_parts_options(parser, unit="sequence", keep_parts_help="keep the per-sequence parts after merging")
    add_force_option(parser)   # writing into the kit's data/ folder needs it


def main(args) -> int:
    guard_outputs("dsec-subsample", args)   # before any work: nothing bundled or foreign is overwritten
    out = subsample_dsec(args.root, args.out, per_sequence=args.per_sequence, scale=args.scale,
                         num_events=args.events, split=args.split, sequences=args.sequences,
                         num_classes=args.classes, work_dir=args.work_dir, keep_parts=args.keep_parts)
    print_written(out, "sequence")
    return 0
