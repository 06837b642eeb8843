"""README.md's latency figures are quoted from the bundled inference benchmark results file."""
import json
from pathlib import Path

from bench_modules import load_bench_module, squash

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "inference_results.json"


def test_readme_quotes_the_bundled_inference_benchmark_word_for_word():
    sentence = load_bench_module("bench_inference").readme_summary(json.loads(RESULTS.read_text()))
    assert squash(sentence) in squash((ROOT / "README.md").read_text()), (
        "README's latency sentence differs from benchmarks/inference_results.json; rerun "
        "benchmarks/bench_inference.py --out benchmarks/inference_results.json and paste the sentence it prints")


def test_the_results_file_states_its_conditions_and_every_row():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] != "conditions not stated"
    bench = load_bench_module("bench_inference")
    for key in (bench.EVENT, bench.BEFORE, bench.VITB):
        assert results["rows"][key]["wall_ms"] > 0 and results["rows"][key]["cpu_ms"] > 0
