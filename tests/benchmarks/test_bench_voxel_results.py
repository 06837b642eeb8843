"""The bundled voxel-grid benchmark results file (docs/build.py quotes its sentence)."""
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "voxel_results.json"


def test_the_results_file_holds_every_contender_at_both_sizes():
    results = json.loads(RESULTS.read_text())
    assert results["conditions"] and results["conditions"] != "conditions not stated"
    for size in ("100000", "1000000"):
        times = results["sizes"][size]
        for name in ("kit (auto)", "kit numpy fallback", "np.add.at baseline", "index_add baseline"):
            assert times[name]["wall_ms"] >= times[name]["cpu_ms"] * 0.9 > 0, (size, name)
