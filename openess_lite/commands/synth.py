"""``openess synth``: write a synthetic split (the bundled one by default, or a larger one).

The options are the knobs of :data:`openess_lite.synthetic.writer.BUNDLED_SPLIT`; with none, the
command rebuilds ``data/synthetic/`` exactly (:func:`openess_lite.synthetic.writer.build`). The
manifest records the command with only the options that differ from the bundled split.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..synthetic.world import MIN_IMAGE_SIZE
from ..synthetic.writer import BUNDLED_SPLIT, DEFAULT_OUT, build
from .guards import add_force_option, guard_outputs

# option -> BUNDLED_SPLIT key, in the order the manifest's command lists them
RECORDED_OPTIONS = (("--out", "out"), ("--train-sequences", "train_sequences"), ("--test-sequences", "test_sequences"),
                    ("--samples-per-sequence", "samples_per_sequence"), ("--height", "height"), ("--width", "width"),
                    ("--window-ms", "window_ms"), ("--step-ms", "step_ms"),
                    ("--contrast-threshold", "contrast_threshold"), ("--seed", "seed"))


def image_size(text: str) -> int:
    """An ``--height`` / ``--width`` value: a whole number of pixels, at least the world's minimum."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of pixels, got {text!r}") from None
    if value < MIN_IMAGE_SIZE:
        raise argparse.ArgumentTypeError(f"the synthetic world needs at least {MIN_IMAGE_SIZE} pixels, got {value}")
    return value


def configure_parser(parser: argparse.ArgumentParser) -> None:
    b = BUNDLED_SPLIT
    parser.add_argument("--out", type=Path, default=None,
                        help=f"output folder (default: the bundled {DEFAULT_OUT})")
    parser.add_argument("--train-sequences", type=int, default=b["train_sequences"],
                        help="scenes in train.h5 (seeds from TRAIN_SEEDS)")
    parser.add_argument("--test-sequences", type=int, default=b["test_sequences"],
                        help="scenes in test.h5 (seeds from TEST_SEEDS)")
    parser.add_argument("--samples-per-sequence", type=int, default=b["samples_per_sequence"],
                        help="labelled frames per scene")
    parser.add_argument("--height", type=image_size, default=b["height"],
                        help=f"image height in pixels (at least {MIN_IMAGE_SIZE})")
    parser.add_argument("--width", type=image_size, default=b["width"],
                        help=f"image width in pixels (at least {MIN_IMAGE_SIZE})")
    parser.add_argument("--window-ms", type=float, default=b["window_ms"], help="event window before each label")
    parser.add_argument("--step-ms", type=float, default=b["step_ms"], help="rendering step for the simulator")
    parser.add_argument("--contrast-threshold", type=float, default=b["contrast_threshold"],
                        help="event simulator threshold C (log intensity)")
    parser.add_argument("--seed", type=int, default=b["seed"], help="seeds sample times and the simulator")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    add_force_option(parser)   # writing into the kit's data/ folder needs it


def recorded_command(args: argparse.Namespace) -> str:
    """``openess synth`` plus the options that differ from the bundled split (``--out`` when given)."""
    parts = ["openess synth"]
    for opt, key in RECORDED_OPTIONS:
        value = getattr(args, key)
        if value is not None and (key == "out" or value != BUNDLED_SPLIT.get(key)):
            parts.append(f"{opt} {value}")
    return " ".join(parts)


def main(args: argparse.Namespace) -> int:
    guard_outputs("synth", args)   # before any work: nothing bundled or foreign is overwritten
    b = BUNDLED_SPLIT
    # the simulator settings without an option are the bundled split's
    sim = dict(window_ms=args.window_ms, step_ms=args.step_ms, warmup_ms=b["warmup_ms"],
               contrast_threshold=args.contrast_threshold, threshold_sigma=b["threshold_sigma"],
               refractory_us=b["refractory_us"], noise_rate_hz=b["noise_rate_hz"])
    m = build(args.out, train_sequences=args.train_sequences, test_sequences=args.test_sequences,
              samples_per_sequence=args.samples_per_sequence, height=args.height, width=args.width,
              seed=args.seed, progress=not args.quiet, command=recorded_command(args), **sim)
    out = Path(args.out or DEFAULT_OUT)
    for name, s in m["splits"].items():
        print(f"{out / s['file']}: {s['samples']} samples, {s['events_per_sample_mean']:.0f} events/sample, "
              f"{s['bytes'] / 1e6:.1f} MB")
    lp = m["location_prior"]
    print(f"location prior (majority training class per pixel) on test: mIoU {lp['miou']:.1f}%, "
          f"accuracy {lp['acc']:.1f}%")
    print(f"manifest: {out / 'manifest.json'} ({m['generation_seconds']:.0f} s)")
    return 0
