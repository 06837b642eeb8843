"""The bundled inference benchmark results file (docs/build.py quotes its sentence)."""
import json
from pathlib import Path

from bench_modules import load_bench_module

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "inference_results.json"


def test_the_results_file_states_its_conditions_and_every_row():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] != "conditions not stated"
    bench = load_bench_module("bench_inference")
    for key in (bench.EVENT, bench.BEFORE, bench.VITB):
        assert results["rows"][key]["wall_ms"] > 0 and results["rows"][key]["cpu_ms"] > 0
