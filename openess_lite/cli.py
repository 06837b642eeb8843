"""The ``openess`` command: wires sub-commands to library functions, nothing more.

Each sub-command lives in the module that does the work, as two functions:
``configure_parser(parser)`` adds its options and ``main(args)`` runs it. Only the module of
the command you type is imported, so ``openess --help`` is instant.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# command -> (module, one-line help)
COMMANDS = {
    "reproduce": ("openess_lite.reproduce", "the main job: build the split and cache, train, evaluate, write results/"),
    "synth": ("openess_lite.synthetic.writer", "generate a synthetic split (the bundled one, or larger)"),
    "train-teacher": ("openess_lite.recipes.teacher", "train a bundled synthetic CLIP teacher"),
    "train-frame-teacher": ("openess_lite.recipes.frame_teacher", "train the self-supervised (MoCo v2) frame teacher of F2E"),
    "train-recon": ("openess_lite.recipes.recon", "train the small event-to-intensity reconstruction network"),
    "dsec-subsample": ("openess_lite.datasets.subsample", "make a CPU-sized sample file from DSEC-Semantic"),
    "ddd17-subsample": ("openess_lite.datasets.subsample_ddd17", "make a CPU-sized sample file from DDD17-Seg"),
    "assignments": ("openess_lite.assignments", "write student and solution versions of the notebooks"),
    "grade": ("openess_lite.grade", "grade a submitted assignment notebook"),
}


def _top_parser() -> argparse.ArgumentParser:
    lines = "\n".join(f"  {name:<16} {helptext}" for name, (_, helptext) in COMMANDS.items())
    p = argparse.ArgumentParser(
        prog="openess", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="openess-lite: OpenESS on a laptop CPU.",
        epilog=f"commands:\n{lines}\n\nrun 'openess COMMAND --help' for a command's options")
    p.add_argument("command", choices=sorted(COMMANDS), metavar="COMMAND")
    p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    top = _top_parser().parse_args(argv)
    module_name, helptext = COMMANDS[top.command]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"openess {top.command}", description=helptext)
    module.configure_parser(parser)
    args = parser.parse_args(top.rest)
    result = module.main(args)
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
