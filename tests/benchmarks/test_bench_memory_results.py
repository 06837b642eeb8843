"""The bundled memory benchmark results file (docs/build.py quotes its sentence)."""
import json
from pathlib import Path

from bench_modules import load_bench_module

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "memory_results.json"


def test_the_results_file_is_the_kits_measurement_and_states_its_conditions():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] != "conditions not stated"
    assert results["samples"] == 2000 and results["resolution"] == [440, 640] and results["steps"] >= 20
    assert 0 < results["peak_rss_gb"] and results["target_gb"] == load_bench_module("bench_memory").TARGET_GB


def test_the_sentence_follows_the_file():
    results = json.loads(RESULTS.read_text())
    bench = load_bench_module("bench_memory")
    over = {**results, "peak_rss_gb": results["target_gb"] + 1.0}
    assert "above the" in bench.docs_sentence(over) and f"{over['peak_rss_gb']:.2f} GB" in bench.docs_sentence(over)
    under = {**results, "peak_rss_gb": results["target_gb"] - 1.0}
    assert "within the" in bench.docs_sentence(under)
