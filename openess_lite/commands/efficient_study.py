"""``openess efficient-study``: the annotation-efficient study with every option (Tables 3 and 4 and
the superpixel study; ``openess reproduce --protocol efficient`` runs it at its defaults).

The study is :func:`openess_lite.experiments.study.run_efficient`: a grid of cells (initialisation
x protocol x setting x seed), each stored under ``OUT/cells/`` as soon as it is measured, so the
same command resumes an interrupted study and two processes with ``--from-end`` split one. The
options below set the fields of :class:`~openess_lite.experiments.study.EfficientConfig`; an option
left out keeps the config's default (``--quick``: :meth:`~openess_lite.experiments.study.EfficientConfig.quick`'s).
Two options do not run the study: ``--merge`` combines finished runs' tables and
``--pack-cells`` writes the cells stored so far into one file (``python docs/build.py`` words a
results file for the documents).
"""
from __future__ import annotations

import argparse
import shlex
import sys

import torch

from ..experiments.report import INITS, merge_studies
from ..experiments.study import PARTS, pack_cells, run_efficient
from ..models import SETTINGS
from .guards import add_force_option, guard_outputs
from .options import add_device_args, device_kwargs
from .validate import register_parser, validate_efficient_study


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", default="synthetic", help="'synthetic' or a sample FILE")
    parser.add_argument("--test", default=None, help="test sample file for --data FILE")
    parser.add_argument("--out", default="results", help="output folder (default results/); reruns resume")
    parser.add_argument("--quick", action="store_true", help="minutes: one setting, two seeds, tiny runs")
    parser.add_argument("--settings", nargs="+", default=None, choices=SETTINGS,
                        help="Table 4's event representations (the first: schedules and superpixels)")
    parser.add_argument("--table3-settings", nargs="+", default=None, choices=SETTINGS)
    parser.add_argument("--seeds", type=int, nargs="+", default=None)
    parser.add_argument("--pretrain-steps", type=int, default=None)
    parser.add_argument("--epoch-scale", type=float, default=None,
                        help="fine-tuning length as a fraction of the official epochs")
    parser.add_argument("--lr-grid", type=float, nargs="+", default=None)
    parser.add_argument("--patience", type=int, default=None,
                        help="fine-tuning stops after this many hold-out evaluations without improvement "
                             "(default 3; more than a schedule's evaluations: no early stopping, the best "
                             "hold-out weights are still kept)")
    parser.add_argument("--probe-steps", type=int, default=None)
    parser.add_argument("--superpixels", type=int, nargs="*", default=None, help="SLIC counts M of the study")
    parser.add_argument("--train-sequences", type=int, default=None, help="use only the first sequences")
    parser.add_argument("--test-sequences", type=int, default=None)
    parser.add_argument("--sam-checkpoint", default=None, help="local SAM weights: adds a SAM row")
    parser.add_argument("--budgets", type=float, nargs="*", default=None,
                        help="label budgets (fractions); the flag alone: none (LP and Full only)")
    parser.add_argument("--inits", nargs="+", default=None, choices=INITS, help="Table 3's initialisations")
    parser.add_argument("--no-full", action="store_true", help="skip full supervision")
    parser.add_argument("--parts", nargs="+", default=None, choices=PARTS)
    parser.add_argument("--checkpoints", default=None, help="pre-training checkpoint folder (default OUT/checkpoints)")
    parser.add_argument("--caches", default=None, help="teacher cache folder (default: the kit's cache/, shared with openess reproduce)")
    parser.add_argument("--teacher-dir", default=None, metavar="DIR",
                        help="teachers from DIR instead of the bundled ones, as openess reproduce --teacher-dir: the "
                             "paper's real backbones by file name (ViT-B-16.openai.<suffix>, "
                             "convnext_large_d_320.laion2b_s29b_b131k_ft_soup.<suffix>) or <bundled-name>.pt")
    parser.add_argument("--e2vid-checkpoint", default=None, metavar="PATH",
                        help="the frame2recon cells' inputs from this E2VID checkpoint (rpg_e2vid's format) instead "
                             "of the kit's ReconNet; the study must have frame2recon among its settings")
    parser.add_argument("--merge", nargs="+", default=None, metavar="EFFICIENT_JSON",
                        help="only merge these runs' efficient.json into --out (tables and figures)")
    parser.add_argument("--resume-from", nargs="+", default=None, metavar="EFFICIENT_JSON",
                        help="first take the cells of these results files (e.g. a committed efficient.json of "
                             "an interrupted study) whose identity matches; only the missing cells run")
    parser.add_argument("--pack-cells", default=None, metavar="FILE",
                        help="only write every cell stored under --out (selection runs included) into FILE, to "
                             "commit a study that must stop midway; --resume-from FILE continues it elsewhere")
    parser.add_argument("--from-end", action="store_true",
                        help="work through the cells (the schedule selection's runs too) from the last one: a second "
                             "process with the same options and --out splits the study with the first (each skips "
                             "what the other has stored); whichever ends last writes the full tables")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--no-progress", action="store_true")
    add_device_args(parser)   # --device, --amp, --workers: every pre-training, probe and fine-tuning
    add_force_option(parser)   # writing into the kit's data/ folder needs it
    register_parser(parser)   # bad or conflicting options: one argparse-style line


def config_overrides(args: argparse.Namespace) -> dict:
    """The :class:`~openess_lite.experiments.study.EfficientConfig` fields the options set (lists as
    tuples); an option left out is left out here, so the config keeps its default."""
    tup = lambda v: tuple(v) if v is not None else None  # noqa: E731
    over = dict(settings=tup(args.settings), table3_settings=tup(args.table3_settings),
                seeds=tup(args.seeds), pretrain_steps=args.pretrain_steps,
                epoch_scale=args.epoch_scale, lr_grid=tup(args.lr_grid), patience=args.patience,
                probe_steps=args.probe_steps,
                superpixel_counts=tup(args.superpixels), train_sequences=args.train_sequences,
                test_sequences=args.test_sequences, sam_checkpoint=args.sam_checkpoint,
                parts=tup(args.parts), budgets=tup(args.budgets), inits=tup(args.inits),
                full=False if args.no_full else None)
    return {k: v for k, v in over.items() if v is not None}


def main(args) -> int:
    validate_efficient_study(args)   # every option, output folder and input file checked before any work
    guard_outputs("efficient-study", args)   # before any work: nothing bundled or foreign is overwritten
    if args.threads:
        torch.set_num_threads(args.threads)
    over = config_overrides(args)
    if args.pack_cells:
        print(f"packed {pack_cells(args.out, args.pack_cells)} cells of {args.out} into {args.pack_cells}")
        return 0
    if args.merge:
        merge_studies(args.merge, args.out)
        return 0
    command = shlex.join(["openess", "efficient-study", *sys.argv[2:]])   # recorded in efficient.json
    run_efficient(args.out, args.data, quick=args.quick, test=args.test, progress=not args.no_progress,
                  checkpoint_dir=args.checkpoints, cache_dir=args.caches, command=command, from_end=args.from_end,
                  resume_from=args.resume_from,
                  teacher_dir=args.teacher_dir, e2vid_checkpoint=args.e2vid_checkpoint, **device_kwargs(args), **over)
    return 0
