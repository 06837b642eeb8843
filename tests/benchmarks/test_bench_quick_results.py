"""The bundled `openess reproduce --quick` timing (docs/build.py quotes its sentence)."""
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "quick_results.json"

pytestmark = pytest.mark.skipif(not RESULTS.exists(), reason="benchmarks/quick_results.json not measured yet")


def test_the_measurement_states_its_conditions_and_its_phases_add_up():
    r = json.loads(RESULTS.read_text())
    assert r["conditions"] != "conditions not stated"
    assert r["timings_s"]["total_s"] <= r["wall_s"]                # the child's own timing fits in its wall time
    assert r["timings_s"]["cache_s"] + r["timings_s"]["encode_s"] <= r["timings_s"]["total_s"]
