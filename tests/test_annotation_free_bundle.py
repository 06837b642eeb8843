"""The bundled 3-seed annotation-free run (data/annotation_free/): its files agree with each other,
and README.md quotes it verbatim. Skipped, with the reason, until the run is bundled
(`openess reproduce --seeds 0 1 2 --bundle`)."""
import json

import pytest

from openess_lite import DATA_DIR
from openess_lite.experiments import annotation_free as AF

BUNDLE = AF.BUNDLE_DIR
README = DATA_DIR.parents[1] / "README.md"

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


def test_readme_quotes_the_bundled_run_verbatim(summary):
    run = json.loads((BUNDLE / "run.json").read_text())
    block = AF.readme_block(summary, run["teacher_frame_pseudo_labels"])
    assert block in README.read_text(), (
        "README.md must quote the bundled run as openess_lite.experiments.annotation_free.readme_block(summary) "
        "writes it:\n" + block)


def test_readme_states_the_targets_as_the_bundled_files_give_them(summary):
    run = json.loads((BUNDLE / "run.json").read_text())
    study = json.loads((BUNDLE / "frame_teachers.json").read_text())
    sentence = AF.targets_sentence(AF.check_targets(summary, run, study))
    assert sentence in README.read_text(), "README.md must quote, verbatim:\n" + sentence


def test_readme_quotes_the_frame_teacher_table_verbatim():
    study = json.loads((BUNDLE / "frame_teachers.json").read_text())
    table = AF.frame_teacher_table(study).split("\n", 2)[2]        # without its title line
    assert (BUNDLE / "frame_teachers.md").read_text().strip() == AF.frame_teacher_table(study).strip()
    assert table in README.read_text(), "README.md must quote, verbatim:\n" + table


def test_readme_quotes_the_bundled_timings_verbatim():
    run = json.loads((BUNDLE / "run.json").read_text())
    sentence = AF.timing_sentence(run)
    assert sentence in " ".join(README.read_text().split()), "README.md must quote, verbatim:\n" + sentence
    t = run["timings_s"]                                     # the sentence's one-seed figure, by hand
    one_seed = t["cache_s"] + t["encode_s"] + sum(t[f"{m}_seed{run['seeds'][0]}_s"] for m in run["methods"])
    assert f"is {one_seed / 60:.1f} min." in sentence


def test_readme_says_how_the_one_seed_run_stands_against_its_target():
    """README: the one-seed run misses the 15-minute target by about a minute, the teacher cache its largest
    part; both from run.json."""
    run = json.loads((BUNDLE / "run.json").read_text())
    t = run["timings_s"]
    seed0 = [t[f"{m}_seed{run['seeds'][0]}_s"] for m in run["methods"]]
    one_seed_min = (t["cache_s"] + t["encode_s"] + sum(seed0)) / 60
    assert 15 < one_seed_min < 16.5                                   # "misses ... by about a minute"
    assert t["cache_s"] > sum(seed0)                                  # "the largest part of it"
    assert "misses the 15-minute target there, by about a minute" in " ".join(README.read_text().split())
