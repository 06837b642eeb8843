"""GPU check: 200 steps of the paper preset on fixture files, at most 5 minutes on one GPU.

Writes (once) a small DSEC-sized fixture split and its teacher cache (``benchmarks/paper_fixture.py``:
640x440 samples from the fixtures' procedural street, cache with the real layout and synthetic
contents), trains ``--steps`` steps of :func:`openess_lite.train_config.paper_config` (E2VID-width
frame2voxel network, batch 8, AdamW + cosine, F2E + T2E at full resolution) through the streaming
DataLoader, and prints steps/s and samples/s (after ``--warmup`` untimed steps), the peak GPU memory,
the last loss, and the hours the full preset would take at that speed on DSEC-Semantic (30 epochs of
its 8,082 train samples). Exits with status 1 if any loss is not finite.

Run:  python benchmarks/gpu_check.py [--device cuda] [--amp] [--steps 200] [--workers 4]
Smoke test without a GPU:  python benchmarks/gpu_check.py --device cpu --steps 2 --samples 4 --batch-size 2
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import paper_fixture  # noqa: E402  (the benchmarks' shared fixture writer, beside this file)

from openess_lite import distill_data as DD  # noqa: E402
from openess_lite import distributed as DIST  # noqa: E402
from openess_lite import train as T  # noqa: E402
from openess_lite import train_config as TC  # noqa: E402

DSEC_TRAIN_SAMPLES = 8082
"""Labelled samples of DSEC-Semantic's train split."""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--amp", action="store_true")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--warmup", type=int, default=5, help="untimed first steps (cuDNN autotuning, allocator)")
    p.add_argument("--samples", type=int, default=16, help="fixture samples (distinct scenes: 8)")
    p.add_argument("--batch-size", type=int, default=None, help="default: the preset's (8)")
    p.add_argument("--workers", type=int, default=4)
    p.add_argument("--dir", default=str(Path(tempfile.gettempdir()) / "openess_gpu_check"))
    p.add_argument("--out", default=None, help="also write the figures as JSON")
    args = p.parse_args()
    device = DIST.resolve_device(args.device)
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    split = paper_fixture.write_samples(folder / f"dsec_fixture_{args.samples}.h5", args.samples)
    cache = paper_fixture.write_cache(split, folder / f"dsec_fixture_{args.samples}.cache.h5",
                                      n_superpixels=TC.paper_superpixels(split))
    overrides = {"steps": args.steps} | ({"batch_size": args.batch_size} if args.batch_size else {})
    cfg = TC.paper_config(split, **overrides)
    data = DD.StreamingDistillData(split, cache, cfg.setting)
    stamps = []
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)

    def tick(step, record):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        stamps.append(time.perf_counter())

    t0 = time.perf_counter()
    result = T.train(cfg, data, device=device, amp=args.amp, workers=args.workers, callback=tick, progress=True)
    total = time.perf_counter() - t0
    timed = stamps[min(args.warmup, len(stamps) - 1):]
    steps_per_s = (len(timed) - 1) / (timed[-1] - timed[0]) if len(timed) > 1 else 1.0 / total
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else float("nan")
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    bad = [r["step"] for r in result.history if not all(math.isfinite(r[k]) for k in ("loss", "f2e", "t2e"))]
    figures = {"device": name, "amp": args.amp, "steps": cfg.steps, "batch_size": cfg.batch_size,
               "resolution": [data.samples.height, data.samples.width], "wall_s": round(total, 1),
               "steps_per_s": round(steps_per_s, 3), "samples_per_s": round(steps_per_s * cfg.batch_size, 2),
               "peak_gpu_memory_gib": round(peak, 2), "last_loss": result.history[-1]["loss"] if result.history else None,
               "non_finite_steps": bad[:10], "torch": torch.__version__,
               # the full preset on DSEC-Semantic's train split at this speed: 30 epochs of 8,082 samples
               "expected_hours_paper_preset_dsec": round(TC.PAPER_TRAINING["epochs"] * DSEC_TRAIN_SAMPLES
                                                         / (steps_per_s * cfg.batch_size) / 3600, 2)}
    for k, v in figures.items():
        print(f"{k:>22}: {v}")
    if args.out:
        Path(args.out).write_text(json.dumps(figures, indent=1))
    if bad:
        print(f"FAILED: non-finite loss at step(s) {bad[:10]}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
