"""`openess reproduce --seeds`: per-seed runs, mean ± std, paired differences with a Student-t
interval, resumable per seed; the frame-teacher study; bundling a run into data/."""
import json
import math
import warnings

import numpy as np
import pytest
import torch
from scipy import stats

from openess_lite import cli
from openess_lite.experiments import annotation_free as AF
from openess_lite.models import load_model


def _metrics(miou, acc, iou):
    return {"miou": miou, "acc": acc, "iou": iou}


def test_summarize_seeds_by_hand():
    nan = float("nan")
    per_seed = {0: {"openess": _metrics(30.0, 80.0, [10.0, nan]), "dense_teacher": _metrics(27.0, 79.0, [5.0, nan])},
                1: {"openess": _metrics(32.0, 82.0, [20.0, nan]), "dense_teacher": _metrics(28.0, 80.0, [7.0, 4.0])},
                2: {"openess": _metrics(31.0, 81.0, [30.0, nan]), "dense_teacher": _metrics(29.5, 78.0, [9.0, nan])}}
    s = AF.summarize_seeds(per_seed)
    assert s["seeds"] == [0, 1, 2]
    assert s["openess"]["miou"] == pytest.approx(31.0) and s["openess"]["miou_std"] == pytest.approx(1.0)
    assert s["openess"]["iou"][0] == pytest.approx(20.0) and math.isnan(s["openess"]["iou"][1])
    assert s["dense_teacher"]["iou"][1] == pytest.approx(4.0)        # present in one seed: its value
    assert s["openess"]["per_seed"]["1"]["miou"] == 32.0
    # paired differences 3, 4, 1.5: mean 2.8333, sd by hand, t quantile from scipy.stats.t
    d = np.array([3.0, 4.0, 1.5])
    half = stats.t.ppf(0.975, 2) * d.std(ddof=1) / math.sqrt(3)
    got = s["paired_differences"]["openess-dense_teacher"]
    assert got["diffs"] == pytest.approx(d.tolist())
    assert got["mean"] == pytest.approx(d.mean()) and got["low"] == pytest.approx(d.mean() - half)
    assert got["high"] == pytest.approx(d.mean() + half)
    assert "Student-t" in s["interval_method"]
    table = AF.seed_table(s)
    assert "31.00 ± 1.00" in table and f"[{d.mean() - half:+.2f}, {d.mean() + half:+.2f}]" in table


def test_one_seed_has_no_spread_and_no_interval():
    s = AF.summarize_seeds({5: {"openess": _metrics(1.0, 2.0, [3.0]), "random": _metrics(0.5, 1.0, [0.0])}})
    assert s["openess"]["miou_std"] is None and s["paired_differences"] == {}


def test_bad_seed_lists_raise():
    with pytest.raises(ValueError, match="distinct"):
        AF._check_seeds([0, 0])
    with pytest.raises(ValueError, match="same methods"):
        AF.summarize_seeds({0: {"openess": _metrics(1, 1, [1])}, 1: {"random": _metrics(1, 1, [1])}})


@pytest.fixture(scope="module")
def seeds_job(tmp_path_factory, toy_splits):
    """One study on the toy split: an "interrupted" job (seed 0 only) in the place of the study's
    first frame teacher, then ``--seeds 0 1 --frame-teachers ssl dense`` over it (resumes seed 0)."""
    d = tmp_path_factory.mktemp("seeds")
    root = d / "study" / "frame_teachers"
    args = ["reproduce", "--data", str(toy_splits["train"]), "--test", str(toy_splits["test"]), "--steps", "2",
            "--superpixels", "8", "--no-progress", "--threads", "1"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli.main(args + ["--seeds", "0", "--out", str(root / "ssl")]) == 0
        first = json.loads((root / "ssl" / "summary.json").read_text())
        assert cli.main(args + ["--seeds", "0", "1", "--frame-teachers", "ssl", "dense", "--out", str(d / "study")]) == 0
    return {"out": root / "ssl", "root": root, "first": first}


def test_seeds_run_every_method_per_seed_and_resume(seeds_job):
    out = seeds_job["out"]
    s = json.loads((out / "summary.json").read_text())
    assert s["seeds"] == [0, 1]
    for m in AF.RESULT_METHODS:
        assert set(s[m]["per_seed"]) == {"0", "1"}
        for seed in (0, 1):
            assert (out / "checkpoints" / f"frame2voxel_{m}_seed{seed}.pt").exists()
        # seed 0 resumed from its checkpoints: the same numbers as the first call
        assert s[m]["per_seed"]["0"] == seeds_job["first"][m]["per_seed"]["0"]
        vals = [s[m]["per_seed"][k]["miou"] for k in ("0", "1")]
        assert s[m]["miou"] == pytest.approx(np.mean(vals))
    assert set(s["paired_differences"]) == {"openess-dense_teacher", "openess-maskclip", "openess-random"}
    seeds_md = (out / "table1_seeds.md").read_text()
    assert "seed 0" in seeds_md and "seed 1" in seeds_md and "95 % interval" in seeds_md
    table = json.loads((out / "table1_seeds.json").read_text())
    assert table["methods"]["openess"]["per_seed_miou"]["1"] == s["openess"]["per_seed"]["1"]["miou"]
    run = json.loads((out / "run.json").read_text())
    assert run["seeds"] == [0, 1] and run["frame_teacher"] == "ssl"


def test_bundle_refuses_standin_runs_and_copies_real_ones(seeds_job, tmp_path):
    out = seeds_job["out"]
    run = json.loads((out / "run.json").read_text())
    copies = {}
    for flag in (True, False):  # the same run, recorded once with a stand-in teacher and once without
        copies[flag] = tmp_path / f"standin_{flag}"
        copies[flag].mkdir()
        for name in AF.BUNDLE_FILES:
            (copies[flag] / name).write_bytes((out / name).read_bytes())
        (copies[flag] / "run.json").write_text(json.dumps({**run, "standin_teachers": flag}))
    with pytest.raises(ValueError, match="STAND-IN"):
        AF.bundle_run(copies[True], tmp_path / "bundle")
    with pytest.raises(FileNotFoundError, match="openess reproduce --seeds"):
        AF.bundle_run(tmp_path / "empty", tmp_path / "bundle")
    real = copies[False]
    written = AF.bundle_run(real, tmp_path / "bundle")
    assert sorted(p.name for p in written) == sorted(AF.BUNDLE_FILES)
    assert (tmp_path / "bundle" / "summary.json").read_text() == (out / "summary.json").read_text()


def test_frame_teacher_study_trains_baselines_once(seeds_job):
    root = seeds_job["root"]
    ssl = json.loads((root / "ssl" / "summary.json").read_text())
    dense = json.loads((root / "dense" / "summary.json").read_text())
    assert set(AF.result_methods(ssl)) == set(AF.RESULT_METHODS) and AF.result_methods(dense) == ["openess"]
    assert json.loads((root / "dense" / "run.json").read_text())["frame_teacher"] == "dense"
    study = json.loads((root / "frame_teachers.json").read_text())
    ours = [dense["openess"]["per_seed"][k]["miou"] for k in ("0", "1")]
    base = [ssl["dense_teacher"]["per_seed"][k]["miou"] for k in ("0", "1")]
    got = study["frame_teachers"]["dense"]["differences"]["openess-dense_teacher"]
    assert got["diffs"] == pytest.approx([a - b for a, b in zip(ours, base)])
    assert "openess(ssl)-openess(dense)" in study["frame_teachers"]["dense"]["differences"]
    assert "| dense |" in (root / "frame_teachers.md").read_text()


def test_bundle_of_a_frame_teacher_study_takes_its_comparison(seeds_job, tmp_path):
    """The study's reference run (its first frame teacher) is bundled with frame_teachers.{md,json};
    any other run of the study, or a lone run, is bundled without them."""
    root = seeds_job["root"]
    study = tmp_path / "frame_teachers"
    for ft in ("ssl", "dense"):
        (study / ft).mkdir(parents=True)
        for name in AF.BUNDLE_FILES:
            src = root / ft / name
            if src.exists():
                (study / ft / name).write_bytes(src.read_bytes())
        run = json.loads((root / ft / "run.json").read_text())
        (study / ft / "run.json").write_text(json.dumps({**run, "standin_teachers": False}))
    for name in AF.STUDY_FILES:
        (study / name).write_bytes((root / name).read_bytes())
    written = AF.bundle_run(study / "ssl", tmp_path / "bundle")
    assert sorted(p.name for p in written) == sorted(AF.BUNDLE_FILES + AF.STUDY_FILES)
    assert (tmp_path / "bundle" / "frame_teachers.json").read_text() == (root / "frame_teachers.json").read_text()
    (study / "frame_teachers.json").unlink()                       # a lone run: no comparison to take
    assert sorted(p.name for p in AF.bundle_run(study / "ssl", tmp_path / "lone")) == sorted(AF.BUNDLE_FILES)


def test_export_finished_run_writes_the_checkpoints_model(seeds_job, tmp_path):
    """A finished run exports its OpenESS model afterwards: the seed's checkpoint weights (fp16), with
    that seed's metrics from summary.json; a seed the run lacks is refused."""
    out = seeds_job["out"]
    path = AF.export_finished_run(out, tmp_path / "openess.pt", seed=1)
    model, info = load_model(path)
    trained, _ = load_model(out / "checkpoints" / "frame2voxel_openess_seed1.pt")
    for (name, a), (_, b) in zip(model.state_dict().items(), trained.state_dict().items()):
        if a.is_floating_point():
            assert torch.allclose(a.float(), b.float(), atol=1e-2, rtol=1e-2), name
    summary = json.loads((out / "summary.json").read_text())
    assert info["metrics"]["miou"] == pytest.approx(summary["openess"]["per_seed"]["1"]["miou"])
    assert "export_finished_run" in (tmp_path / "openess.md").read_text()
    with pytest.raises(ValueError, match="seed 7"):
        AF.export_finished_run(out, tmp_path / "x.pt", seed=7)
