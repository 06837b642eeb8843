"""README.md's latency figures are quoted from the bundled inference benchmark results file."""
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "inference_results.json"


def _bench_module():
    spec = importlib.util.spec_from_file_location("bench_inference", ROOT / "benchmarks" / "bench_inference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _squash(text: str) -> str:
    return " ".join(text.split())


def test_readme_quotes_the_bundled_inference_benchmark_word_for_word():
    sentence = _bench_module().readme_summary(json.loads(RESULTS.read_text()))
    assert _squash(sentence) in _squash((ROOT / "README.md").read_text()), (
        "README's latency sentence differs from benchmarks/inference_results.json; rerun "
        "benchmarks/bench_inference.py --out benchmarks/inference_results.json and paste the sentence it prints")


def test_the_results_file_states_its_conditions_and_every_row():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] != "conditions not stated"
    bench = _bench_module()
    for key in (bench.EVENT, bench.BEFORE, bench.VITB):
        assert results["rows"][key]["wall_ms"] > 0 and results["rows"][key]["cpu_ms"] > 0
