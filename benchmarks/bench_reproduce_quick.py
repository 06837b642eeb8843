"""Wall time of ``openess reproduce --quick`` as a new user meets it (the kit's ≤ 3 min target).

Runs the command in a child process with a fresh, empty teacher-cache folder (``OPENESS_CACHE_DIR``),
so the first cache build is included as on a fresh clone, and records the child's wall time beside
the phases the run itself timed (``run.json``'s ``timings_s``: cache, encoding, each method).
Run it alone on the machine (nothing else running) for a figure the documents may quote:

    python benchmarks/bench_reproduce_quick.py --out benchmarks/quick_results.json --conditions "ran alone ..."

It ends with the sentence the documents quote (:func:`docs_sentence`; ``docs/build.py`` writes it from
``benchmarks/quick_results.json``).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 180.0


def docs_sentence(results: dict) -> str:
    """The sentence the documents quote from a results file (``docs/build.py`` writes it into them)."""
    t = results["timings_s"]
    training = sum(v for k, v in t.items() if k.endswith("_s") and k not in ("cache_s", "encode_s", "total_s"))
    met = "within" if results["wall_s"] <= results["target_s"] else "above"
    return (f"`openess reproduce --quick` on a fresh clone (empty teacher cache, torch's default threads) took "
            f"{results['wall_s']:.0f} s wall, {met} the {results['target_s']:.0f} s target: the teacher cache "
            f"{t['cache_s']:.0f} s, encoding {t['encode_s']:.0f} s, training and evaluating the methods "
            f"{training:.0f} s ({results['conditions']}).")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the measurement to this JSON file")
    ap.add_argument("--conditions", default="conditions not stated", help="how the machine was loaded")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="openess_quick_") as tmp:
        env = {**os.environ, "OPENESS_CACHE_DIR": str(Path(tmp) / "cache")}
        cmd = [sys.executable, "-m", "openess_lite.cli", "reproduce", "--quick", "--out", str(Path(tmp) / "results"),
               "--no-progress"]
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, check=True)
        wall = time.perf_counter() - t0
        run = json.loads((Path(tmp) / "results" / "run.json").read_text())
    results = {"command": "openess reproduce --quick (fresh OPENESS_CACHE_DIR)", "wall_s": wall,
               "target_s": TARGET_S, "timings_s": run["timings_s"], "conditions": args.conditions,
               "cpu_count": os.cpu_count(),
               # which teachers the timing is of (tests/test_bundle_teachers.py checks they are the bundled ones)
               "teachers": run["teachers"], "cache_params": run["cache_params"]}
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(docs_sentence(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
