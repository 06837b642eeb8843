"""Options several commands share: ``--device``, ``--amp``, ``--workers`` (every training and evaluation)."""
from __future__ import annotations

import argparse

from ..distributed import check_amp, resolve_device


def add_device_args(parser: argparse.ArgumentParser) -> None:
    """``--device auto|cpu|cuda|mps``, ``--amp``, ``--workers N``: the options every training and
    evaluation command takes (read them back with :func:`device_kwargs`)."""
    parser.add_argument("--device", default="cpu", help="auto | cpu | cuda | mps (default cpu: deterministic; "
                        "auto = CUDA when available)")
    parser.add_argument("--amp", action="store_true", help="mixed precision (CUDA only)")
    parser.add_argument("--workers", type=int, default=0, help="DataLoader worker processes (default 0)")


def device_kwargs(args) -> dict:
    """``{'device', 'amp', 'workers'}`` from parsed :func:`add_device_args` options (for
    :func:`openess_lite.train.train`), checked now (ValueError for a device torch cannot see, or
    ``--amp`` off CUDA), before any work starts."""
    device = resolve_device(args.device)
    check_amp(device, bool(args.amp))
    if int(args.workers) < 0:
        raise ValueError(f"--workers must be >= 0, got {args.workers}")
    return {"device": device, "amp": bool(args.amp), "workers": int(args.workers)}


__all__ = ["add_device_args", "device_kwargs"]
