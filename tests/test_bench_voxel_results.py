"""README.md's voxel-grid speed figures are quoted from the bundled benchmark results file."""
import json
from pathlib import Path

from bench_modules import load_bench_module, squash

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "voxel_results.json"


def test_readme_quotes_the_bundled_voxel_benchmark_word_for_word():
    results = json.loads(RESULTS.read_text())
    sentence = load_bench_module("bench_voxel").readme_summary(results)
    assert squash(sentence) in squash((ROOT / "README.md").read_text()), (
        "README's voxel speed sentence differs from benchmarks/voxel_results.json; rerun "
        "benchmarks/bench_voxel.py --out benchmarks/voxel_results.json and paste the sentence it prints")


def test_the_results_file_holds_every_contender_at_both_sizes():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] and results["conditions"] != "conditions not stated"
    for size in ("100000", "1000000"):
        times = results["sizes"][size]
        for name in ("kit (auto)", "kit numpy fallback", "np.add.at baseline", "index_add baseline"):
            assert times[name]["wall_ms"] >= times[name]["cpu_ms"] * 0.9 > 0, (size, name)
