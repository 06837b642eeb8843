"""Smoke test of the main job (`openess reproduce`) on a tiny toy split, plus its helpers."""
import json
import warnings

import pytest
import torch

from openess_lite import cli
from openess_lite import reproduce as R
from openess_lite.datasets.splits import holdout_by_sequence, resolve_splits
from openess_lite.models import EventSegModel, load_model



@pytest.fixture(scope="module")
def job(tmp_path_factory, toy_splits):
    d = tmp_path_factory.mktemp("reproduce")
    train, test = toy_splits["train"], toy_splits["test"]
    out = d / "results"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(["reproduce", "--data", str(train), "--test", str(test), "--steps", "2",
                         "--superpixels", "8", "--out", str(out), "--export", str(d / "model.pt"),
                         "--no-progress", "--threads", "1"])
    return {"code": code, "out": out, "dir": d, "train": train, "test": test}


def test_summary_has_every_method(job):
    assert job["code"] == 0
    summary = json.loads((job["out"] / "summary.json").read_text())
    assert set(summary) == {"random", "maskclip", "dense_teacher", "openess", "seeds", "paired_differences",
                            "interval_method"}
    assert summary["seeds"] == [0] and summary["paired_differences"] == {}   # one seed: no interval
    for name in ("random", "maskclip", "dense_teacher", "openess"):
        m = summary[name]
        assert set(m) == {"miou", "acc", "iou", "miou_std", "acc_std", "per_seed"} and len(m["iou"]) == 11
        assert m["acc"] is None or 0 <= m["acc"] <= 100
        assert m["miou_std"] is None and m["per_seed"]["0"]["miou"] == m["miou"]


def test_tables_figures_and_run_record(job):
    out = job["out"]
    for name in ("table1_annotation_free.md", "table1_annotation_free.json", "per_class_iou.md",
                 "per_class_iou.json", "run.json", "figures/losses.png", "figures/per_class_iou.png",
                 "figures/predictions.png"):
        assert (out / name).stat().st_size > 0, name
    assert "43.31" in (out / "table1_annotation_free.md").read_text()   # the paper's number beside ours
    run = json.loads((out / "run.json").read_text())
    assert run["steps"] == 2 and set(run["configs"]) == {"random", "maskclip", "dense_teacher", "openess"}
    assert run["configs"]["openess"]["method"] == "openess"
    assert run["frame_teacher"] == "ssl" and run["seeds"] == [0]
    assert run["readouts"] == {"maskclip": run["cache_params"]["maskclip_readout"],
                               "dense_teacher": run["cache_params"]["dense_readout"]}


def test_exported_model_reloads_and_predicts_the_same(job):
    from openess_lite import train as T

    model, info = load_model(job["dir"] / "model.pt")
    assert info["model_config"].setting == "frame2voxel"
    assert (job["dir"] / "model.md").read_text().startswith("# model.pt")
    ckpt = T.load_checkpoint(job["out"] / "checkpoints" / "frame2voxel_openess_seed0.pt")
    full = EventSegModel(info["model_config"])
    full.load_state_dict(ckpt["model"])
    full.eval()
    x = torch.randn(1, 5, 32, 48)
    with torch.no_grad():
        torch.testing.assert_close(model(x), full(x), atol=2e-2, rtol=0)  # fp16 storage


def test_rerun_resumes_from_checkpoints(job, tmp_path):
    # a second run over the same output folder reuses the finished checkpoints: same numbers
    before = json.loads((job["out"] / "summary.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = R.run(str(job["train"]), test=str(job["test"]), steps=2, n_superpixels=8,
                      out=job["out"], progress=False, log=lambda *a: None)
    from openess_lite.evaluate import json_safe

    assert json_safe(again) == before


def test_holdout_by_sequence():
    seq = torch.tensor([0, 0, 0, 1, 1, 2, 2, 2, 2, 2])
    test = holdout_by_sequence(seq, 0.2)
    assert test.tolist() == [False] * 5 + [True] * 5       # the whole last sequence
    single = holdout_by_sequence(torch.zeros(10, dtype=torch.long), 0.2)
    assert single.tolist() == [False] * 8 + [True] * 2
    with pytest.raises(ValueError, match="hold out"):
        holdout_by_sequence(torch.zeros(1, dtype=torch.long), 0.2)


def test_bad_data_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        resolve_splits(str(tmp_path / "missing.h5"), None)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_model(tmp_path / "none.pt")
