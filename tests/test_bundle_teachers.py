"""Every bundled result was measured on the bundled teachers (issue 12's rule: a teacher is bundled
together with everything that depends on it).

The annotation-free run, the event network exported from it, the annotation-efficient study and its
ablations each record the weights hash of every teacher they distilled and the readouts the cache used.
These tests recompute those from the files in data/synthetic/ and openess_lite/clip/configs/, so
replacing a teacher without regenerating what depends on it fails here, naming the stale file.
"""
import json
from pathlib import Path

import pytest

from openess_lite import DATA_DIR
from openess_lite.datasets.synthetic_split import split_path
from openess_lite.experiments import annotation_free as AF
from openess_lite.experiments import report as R
from openess_lite.experiments.study import study_teachers
from openess_lite.models import load_model


@pytest.fixture(scope="module")
def bundled_ids():
    """What the study's config would record for the bundled teachers: {role: weights hash, ...,
    'cache_params': {...}} (the readouts chosen on the held-out teacher frames among them)."""
    return study_teachers(split_path("train"), "synthetic")[2]


def _run_teachers(run: dict) -> dict:
    """A run record's teachers in the study's form."""
    return {**{role: t["weights"] for role, t in sorted(run["teachers"].items())},
            "cache_params": run["cache_params"]}


def test_the_annotation_free_run_distilled_the_bundled_teachers(bundled_ids):
    run = json.loads((AF.BUNDLE_DIR / "run.json").read_text())
    assert _run_teachers(run) == bundled_ids, "data/annotation_free/ is stale: rerun the README's bundling command"


def test_the_bundled_event_network_distilled_the_bundled_teachers(bundled_ids):
    _, record = load_model(DATA_DIR / "openess_voxel.pt")
    assert _run_teachers(record["run"]) == bundled_ids, "openess_voxel.pt is stale: re-export it with the run"


@pytest.mark.parametrize("name", ["efficient_results.json", "recon_no_early_stop.json", "pretrain500_voxel.json",
                                  "efficient_scale04.json", "voxel_no_early_stop.json"])
def test_the_efficient_study_and_its_ablations_distilled_the_bundled_teachers(bundled_ids, name):
    study = json.loads((R.BUNDLE_DIR / name).read_text())
    for part, cfg in study["config"].items():
        assert cfg["teachers"] == bundled_ids, f"{name} ({part}) is stale: rerun it on the bundled teachers"


def test_the_quick_benchmark_timed_the_bundled_teachers(bundled_ids):
    """README quotes ``benchmarks/quick_results.json``; its cache build depends on the teachers' size."""
    timing = json.loads((Path(__file__).resolve().parents[1] / "benchmarks" / "quick_results.json").read_text())
    assert _run_teachers(timing) == bundled_ids, "benchmarks/quick_results.json is stale: rerun it alone"
