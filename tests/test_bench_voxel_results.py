"""README.md's voxel-grid speed figures are quoted from the bundled benchmark results file."""
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "voxel_results.json"


def _bench_module():
    spec = importlib.util.spec_from_file_location("bench_voxel", ROOT / "benchmarks" / "bench_voxel.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _squash(text: str) -> str:
    return " ".join(text.split())                     # README wraps lines; compare words only


def test_readme_quotes_the_bundled_voxel_benchmark_word_for_word():
    results = json.loads(RESULTS.read_text())
    sentence = _bench_module().readme_summary(results)
    assert _squash(sentence) in _squash((ROOT / "README.md").read_text()), (
        "README's voxel speed sentence differs from benchmarks/voxel_results.json; rerun "
        "benchmarks/bench_voxel.py --out benchmarks/voxel_results.json and paste the sentence it prints")


def test_the_results_file_holds_every_contender_at_both_sizes():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] and results["conditions"] != "conditions not stated"
    for size in ("100000", "1000000"):
        times = results["sizes"][size]
        for name in ("kit (auto)", "kit numpy fallback", "np.add.at baseline", "index_add baseline"):
            assert times[name]["wall_ms"] >= times[name]["cpu_ms"] * 0.9 > 0, (size, name)
