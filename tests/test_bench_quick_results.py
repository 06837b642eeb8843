"""README.md's `openess reproduce --quick` timing is quoted from the bundled benchmark results file."""
import json
from pathlib import Path

import pytest

from bench_modules import load_bench_module, squash

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "quick_results.json"

pytestmark = pytest.mark.skipif(not RESULTS.exists(), reason="benchmarks/quick_results.json not measured yet")


def test_readme_quotes_the_quick_timing_word_for_word():
    sentence = load_bench_module("bench_reproduce_quick").readme_sentence(json.loads(RESULTS.read_text()))
    assert squash(sentence) in squash((ROOT / "README.md").read_text()), sentence


def test_the_measurement_states_its_conditions_and_its_phases_add_up():
    r = json.loads(RESULTS.read_text())
    assert r["conditions"] != "conditions not stated"
    assert r["timings_s"]["total_s"] <= r["wall_s"]                # the child's own timing fits in its wall time
    assert r["timings_s"]["cache_s"] + r["timings_s"]["encode_s"] <= r["timings_s"]["total_s"]
