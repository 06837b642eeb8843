"""The options and the closing line shared by ``openess dsec-subsample`` and ``openess ddd17-subsample``.

Both commands cut a CPU-sized sample file from a real dataset with the same machinery
(:mod:`openess_lite.datasets.subsample`), so they share their options: where the data is and where
the file goes, how many labels per recording, the downscale factor, the events per sample, the
split, and where the per-recording part files live. Only the help wording and the defaults that
follow each dataset's grid and ESS's event counts differ.
"""
from __future__ import annotations

import argparse

from ..datasets.samples import SampleFile


def add_input_options(parser: argparse.ArgumentParser, *, root_help: str, labelled: str, unit: str,
                      full_size: str, default_events: int, events_note: str, splits: tuple,
                      split_help: str | None = None) -> None:
    """``--root --out --per-sequence --scale --events --split``.

    Parameters
    ----------
    root_help : str
        What ``--root`` must hold.
    labelled, unit : str
        What a labelled sample is and what holds it (``"timestamps"``, ``"sequence"``), for the help.
    full_size : str
        The output grid at ``--scale 1`` (``"640x440"``).
    default_events : int
        ``--events`` default: events per sample.
    events_note : str
        Where that default comes from (``"as ESS"``).
    splits : tuple of str
        ``--split`` choices (``"all"`` is the default).
    """
    parser.add_argument("--root", required=True, help=root_help)
    parser.add_argument("--out", required=True, help="output sample file (.h5)")
    parser.add_argument("--per-sequence", type=int, default=8, help=f"labelled {labelled} per {unit} (default 8)")
    parser.add_argument("--scale", type=int, default=1, help=f"integer downscale factor (default 1: {full_size})")
    parser.add_argument("--events", type=int, default=default_events,
                        help=f"events per sample (default {default_events}, {events_note})")
    parser.add_argument("--split", choices=splits, default="all", help=split_help)


def add_parts_options(parser: argparse.ArgumentParser, *, unit: str, keep_parts_help: str | None = None) -> None:
    """``--work-dir --keep-parts``: the per-``unit`` part files that make a rerun resume."""
    parser.add_argument("--work-dir", help=f"where per-{unit} parts go (default <out>.parts)")
    parser.add_argument("--keep-parts", action="store_true", help=keep_parts_help)


def print_written(out, unit: str) -> None:
    """One line: the file written, its samples, their size and how many ``unit``\\ s they came from."""
    sf = SampleFile(out)
    print(f"wrote {out}: {len(sf)} samples of {sf.width}x{sf.height} from {len(sf.attrs['sequence_names'])} {unit}s")
