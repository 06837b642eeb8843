"""Peak memory of training on a large split: batch-bounded, not split-bounded.

Writes (once) a ``--samples``-sample fixture split at DSEC-Semantic's 640x440 and its teacher cache
(``benchmarks/paper_fixture.py``: the fixtures' procedural street; the cache has the real layout and
synthetic contents), then trains ``--steps`` steps on the CPU in a child process,
``python -m openess_lite.commands.train`` (the kit's default config, or ``--preset paper``; streaming: the
split and the cache are read batch by batch), and reports the child's peak resident memory (``ru_maxrss``) against the 4 GB target.
Beside it, what the in-memory path (``distill_data.load_distill_data``) would have to hold for the same
split, computed from the shapes (it is not run: it would not fit).

Run (writing the 2,000 samples takes a while, once):
    taskset -c 1 env MALLOC_ARENA_MAX=2 python benchmarks/bench_memory.py --samples 2000 --steps 20
    (add ``--out benchmarks/memory_results.json --conditions "how the machine was loaded"`` to bundle it)
Quick check of the script:  python benchmarks/bench_memory.py --samples 32 --steps 2 --batch-size 2
With ``--workers N`` each worker is its own process; ``ru_maxrss`` is then the largest single process.
It ends with the sentence the documents quote (:func:`docs_sentence`; ``docs/build.py`` writes it from
``benchmarks/memory_results.json``); ``--before`` quotes an earlier run's
results file beside this one (e.g. the same measurement before a change).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import paper_fixture  # noqa: E402  (the benchmarks' shared fixture writer, beside this file)

from openess_lite import distill_data as DD  # noqa: E402
from openess_lite import train_config as TC  # noqa: E402

TARGET_GB = 4.0


def in_memory_bytes(data: DD.StreamingDistillData) -> int:
    """What :func:`openess_lite.distill_data.load_distill_data` holds for the split: float32 inputs, int64
    labels, superpixels and one pseudo-label map per role, float32 frame features."""
    n, h, w = len(data), data.samples.height, data.samples.width
    ff = data.cache["frame_features"].shape[1:]
    per_sample = data.in_channels * h * w * 4 + (2 + len(data.roles)) * h * w * 8 + 4 * int(ff[0] * ff[1] * ff[2])
    return n * per_sample


def docs_sentence(results: dict) -> str:
    """The sentence the documents quote from a results file (``docs/build.py`` writes it into them)."""
    h, w = results["resolution"]
    config = "the kit's default config" if results["preset"] == "none" else "--preset paper"
    met = "within" if results["peak_rss_gb"] <= results["target_gb"] else "above"
    text = (f"Training {results['steps']} steps of {config} (batch {results['batch_size']}, "
            f"{results['workers']} loader workers) on a {results['samples']:,}-sample {w}×{h} fixture split "
            f"streamed from its files peaks at {results['peak_rss_gb']:.2f} GB resident memory, {met} the "
            f"{results['target_gb']:g} GB target ({results['conditions']}); the in-memory path would hold "
            f"{results['in_memory_path_would_hold_gb']:g} GB for the split.")
    before = results.get("before")
    if before:
        text += (f" {before['label']}, the same measurement (batch {before['batch_size']}) peaked at "
                 f"{before['peak_rss_gb']:.2f} GB.")
    return text


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=2000)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--batch-size", type=int, default=None, help="default: the config's (8)")
    p.add_argument("--preset", default="none", choices=("none", "paper"),
                   help="'none' (default): the kit's TrainConfig defaults; 'paper': --preset paper (the "
                        "E2VID-width network and full-resolution losses need more memory per sample)")
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--dir", default=str(Path(tempfile.gettempdir()) / "openess_bench_memory"))
    p.add_argument("--out", default=None, help="also write the figures as JSON")
    p.add_argument("--conditions", default="conditions not stated",
                   help="how the machine was loaded (stored with --out, quoted in the sentence)")
    p.add_argument("--before", default=None, metavar="JSON",
                   help="an earlier results file of this script, quoted beside this run (see --before-label)")
    p.add_argument("--before-label", default="Before", help="what the earlier run was, e.g. 'Before the change'")
    args = p.parse_args()
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    split = paper_fixture.write_samples(folder / f"dsec_fixture_{args.samples}.h5", args.samples)
    cache = paper_fixture.write_cache(split, folder / f"dsec_fixture_{args.samples}.cache.h5",
                                      n_superpixels=TC.paper_superpixels(split))
    print(f"fixture split and cache ready in {time.perf_counter() - t0:.0f} s: {split}")
    data = DD.StreamingDistillData(split, cache)
    cmd = [sys.executable, "-m", "openess_lite.commands.train", "--data", str(split), "--cache", str(cache),
           "--steps", str(args.steps), "--device", "cpu", "--workers", str(args.workers),
           "--threads", str(args.threads), "--no-progress"] + (["--preset", "paper"] if args.preset == "paper" else [])
    if args.batch_size:
        cmd += ["--batch-size", str(args.batch_size)]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env={**os.environ, "OMP_NUM_THREADS": str(args.threads)})
    wall = time.perf_counter() - t0
    if done.returncode:
        print(f"training failed (status {done.returncode})", file=sys.stderr)
        return done.returncode
    peak_gb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024 / 1e9  # Linux: KiB
    figures = {"samples": len(data), "resolution": [data.samples.height, data.samples.width], "steps": args.steps,
               "preset": args.preset, "batch_size": args.batch_size or TC.TrainConfig().batch_size,
               "workers": args.workers,
               "peak_rss_gb": round(peak_gb, 2), "target_gb": TARGET_GB,
               "in_memory_path_would_hold_gb": round(in_memory_bytes(data) / 1e9, 1), "train_wall_s": round(wall, 1),
               "conditions": args.conditions}
    for k, v in figures.items():
        print(f"{k:>30}: {v}")
    print(f"target: peak RSS <= {TARGET_GB} GB -> {'met' if peak_gb <= TARGET_GB else 'NOT met'}")
    if args.before:
        old = json.loads(Path(args.before).read_text())
        figures["before"] = {"label": args.before_label, "peak_rss_gb": old["peak_rss_gb"],
                             "batch_size": old["batch_size"], "steps": old["steps"], "samples": old["samples"]}
    print(docs_sentence(figures))
    if args.out:
        Path(args.out).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
