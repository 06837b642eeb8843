"""The bundled 3-seed annotation-free run (data/annotation_free/): its files agree with each other,
and docs/build.py words them (tests/docs/test_docs_blocks.py). Skipped, with the reason, until the run is bundled
(`openess reproduce --seeds 0 1 2 --bundle`)."""
import json

import pytest

from openess_lite.experiments import annotation_free as AF

BUNDLE = AF.ANNOTATION_FREE_DIR

pytestmark = pytest.mark.skipif(not (BUNDLE / "summary.json").exists(),
                                reason=f"{BUNDLE} not bundled yet: run `openess reproduce --seeds 0 1 2 --bundle`")


@pytest.fixture(scope="module")
def summary():
    return json.loads((BUNDLE / "summary.json").read_text())


def test_bundle_is_complete_small_and_real(summary):
    for name in AF.BUNDLE_FILES:
        assert (BUNDLE / name).stat().st_size < 200_000, name
    run = json.loads((BUNDLE / "run.json").read_text())
    assert run["standin_teachers"] is False and run["seeds"] == summary["seeds"]
    assert len(summary["seeds"]) >= 3 and run["frame_teacher"] == "ssl"


def test_means_and_intervals_follow_from_the_per_seed_values(summary):
    seeds = [str(s) for s in summary["seeds"]]   # JSON wrote NaN as null: read it back as NaN
    per_seed = {int(s): {m: {k: (float("nan") if v is None else v) if k != "iou" else
                             [float("nan") if x is None else x for x in v]
                             for k, v in summary[m]["per_seed"][s].items()}
                         for m in AF.result_methods(summary)} for s in seeds}
    again = AF.summarize_seeds(per_seed)
    for m in AF.result_methods(summary):
        assert summary[m]["miou"] == pytest.approx(again[m]["miou"])
        assert summary[m]["miou_std"] == pytest.approx(again[m]["miou_std"])
    for name, d in summary["paired_differences"].items():
        assert d["low"] == pytest.approx(again["paired_differences"][name]["low"])
        assert d["high"] == pytest.approx(again["paired_differences"][name]["high"])
    assert (BUNDLE / "table1_seeds.md").read_text().split("\n", 2)[2].strip() == AF.seed_table(summary).strip()


def test_frame_teacher_table_is_rendered_from_its_json():
    study = json.loads((BUNDLE / "frame_teachers.json").read_text())
    assert (BUNDLE / "frame_teachers.md").read_text().strip() == AF.frame_teacher_table(study).strip()

