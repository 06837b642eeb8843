"""``openess ddd17-subsample``: a CPU-sized sample file from DDD17-Seg (ESS's processed format).

The work is :func:`openess_lite.datasets.subsample_ddd17.subsample_ddd17` (ESS's 352x200 grid,
``--scale``, resuming from part files); the options are shared with ``openess dsec-subsample``
(:mod:`.subsample`).
"""
from __future__ import annotations

import argparse

from ..datasets.ddd17 import EVENTS_PER_CHUNK
from ..datasets.subsample_ddd17 import subsample_ddd17
from .guards import add_force_option, guard_outputs
from .subsample import add_input_options, add_parts_options, print_written


def configure_parser(parser: argparse.ArgumentParser) -> None:
    add_input_options(parser, root_help="folder holding the DDD17-Seg dir* recordings",
                      labelled="frames", unit="recording", full_size="352x200",
                      default_events=EVENTS_PER_CHUNK, events_note="one ESS chunk",
                      splits=("train", "valid", "test", "all"),
                      split_help="ESS's split of the sorted dir* folders (default: all)")
    add_parts_options(parser, unit="recording")
    add_force_option(parser)   # writing into the kit's data/ folder needs it


def main(args) -> int:
    guard_outputs("ddd17-subsample", args)   # before any work: nothing bundled or foreign is overwritten
    out = subsample_ddd17(args.root, args.out, per_sequence=args.per_sequence, scale=args.scale,
                          num_events=args.events, split=args.split, work_dir=args.work_dir,
                          keep_parts=args.keep_parts)
    print_written(out, "recording")
    return 0
