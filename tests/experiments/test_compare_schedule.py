"""The fine-tuning-length check (:func:`~openess_lite.experiments.report.schedule_comparison`): two
studies' shared cells at their two ``epoch_scale`` values, against a hand-built pair, and what
docs/annotation_efficient.md claims of the bundled pair, checked on the files (docs/build.py writes its figures)."""
import json

import pytest

from openess_lite.experiments import compare as CMP
from openess_lite.experiments import report as R
from openess_lite.experiments.study import OFFICIAL_LR

from bench_modules import load_docs_module

SHORT_FILE = R.ANNOTATION_EFFICIENT_DIR / "efficient_scale04.json"     # the same grid at epoch_scale 0.4
LONG_FILE = R.BUNDLED_STUDY                              # the bundled one
prose = load_docs_module("prose")


def fake_study(scale, means, curves, lrs, diff=None):
    """A study file with the fields the comparison reads: ``means[init][protocol]``, fine-tuning
    ``curves[(init, protocol)]`` and the chosen ``lrs[protocol]``."""
    return {"config": {"table3": {"epoch_scale": scale}},
            "summary": {"frame2voxel": {i: {p: {"miou_mean": v} for p, v in per.items()} for i, per in means.items()}},
            "differences": {"frame2voxel": {"0.01": {"openess - random": diff}}} if diff else {},
            "cells": [{"setting": "frame2voxel", "init": i, "protocol": p, "holdout_curve": c}
                      for (i, p), c in curves.items()],
            "schedules": {p: {"lr": lr} for p, lr in lrs.items()}}


def test_comparison_and_sentence_by_hand():
    short = fake_study(0.4, {"random": {"LP": 5.0, "0.01": 10.0, "full": 20.0, "0.05": 12.0},
                             "openess": {"LP": 25.0, "0.01": 15.0, "full": 30.0, "0.05": 18.0}},
                       {("random", "full"): [[20, 1.0], [40, 2.0]],          # best at the last evaluation
                        ("openess", "full"): [[20, 3.0], [40, 2.0]],
                        ("random", "0.05"): [[20, 1.0], [40, 2.0]]},         # a protocol the long study lacks
                       {"0.01": 1e-3, "full": 1e-3}, diff={"mean": 5.0, "low": -1.0, "high": 11.0})
    long = fake_study(1.0, {"random": {"LP": 5.0, "0.01": 12.0, "full": 26.0},
                            "openess": {"LP": 25.0, "0.01": 20.0, "full": 40.0}},
                      {("random", "full"): [[20, 1.0], [40, 2.0], [60, 1.5]],
                       ("openess", "full"): [[20, 3.0], [40, 4.0]]},
                      {"0.01": 1e-4, "full": 1e-3}, diff={"mean": 8.0, "low": 2.0, "high": 14.0})
    cmp = CMP.schedule_comparison(short, long)
    assert cmp["protocols"] == ["LP", "0.01", "full"] and cmp["inits"] == ["random", "openess"]
    assert cmp["full_minus_lp"] == {"random": {"short": 15.0, "long": 21.0}, "openess": {"short": 5.0, "long": 15.0}}
    assert cmp["still_improving"] == {"short": [1, 2], "long": [1, 2]}      # the 5 % curve is not compared
    assert cmp["lr"] == {"0.01": {"short": 1e-3, "long": 1e-4}, "full": {"short": 1e-3, "long": 1e-3}}
    text = prose.schedule_sentence(cmp)
    assert "Full minus LP is random +21.0 (was +15.0); openess +15.0 (was +5.0) mIoU" in text
    assert "OpenESS minus random at 1% is +8.0 [+2.0, +14.0] (was +5.0 [-1.0, +11.0])" in text
    assert "1 of 2 of these fine-tuning runs" in text and "1% 0.0001 (was 0.001)" in text


def test_comparison_refuses_a_study_without_a_complete_row():
    short = fake_study(0.4, {"random": {"LP": 5.0}}, {}, {})
    with pytest.raises(ValueError, match="complete"):
        CMP.schedule_comparison(short, fake_study(1.0, {}, {}, {}))


def test_bundled_longer_study_holds_what_the_documents_say_of_it():
    """The documents' prose beside the comparison: the same study at the official length for Table 3's
    whole frame2voxel half, every Full run at least LP + 10, the step budgets and how many runs used
    them up or still improved, the gains' intervals above 0 at every budget but Full."""
    long = R.load_efficient(LONG_FILE)
    cfg = long["config"]["table3"]
    assert cfg["epoch_scale"] == 1.0 and cfg["settings"][0] == "frame2voxel" and len(cfg["seeds"]) >= 3
    cmp = CMP.schedule_comparison(R.load_efficient(SHORT_FILE), long)
    budgets = ["0.01", "0.05", "0.1", "0.2"]
    assert cmp["inits"] == list(R.INITS) and cmp["protocols"] == ["LP", *budgets, "full"]
    table3_voxel = [c for c in long["cells"] if c["setting"] == "frame2voxel" and c["init"] in R.INITS]
    assert len(table3_voxel) == 72 == len(R.INITS) * 6 * len(cfg["seeds"])
    assert all(v["long"] >= 10 for v in cmp["full_minus_lp"].values())
    max_steps = {p: s["max_steps"] for p, s in long["schedules"].items()}
    selection = [r for s in long["schedules"].values() for per in s["grid"].values() for r in per.values()]
    assert max_steps["0.01"] == max_steps["0.05"] and max_steps["0.1"] == max_steps["0.2"]
    assert selection
    n = prose.stopping_counts(long)   # per budget: (runs, runs that used all their steps, runs still improving)
    assert n["0.01"][1:] == n["0.05"][1:] == (0, 0)          # "every 1 % and 5 % run stops early"
    assert n["0.2"][2] + n["full"][2] > 0                     # "20 % and Full could gain a little more"
    d = cmp["openess_minus_random"]
    assert all(d[p]["long"]["low"] > 0 for p in budgets)
    assert all(d[p]["long"]["high"] - d[p]["long"]["low"] < d[p]["short"]["high"] - d[p]["short"]["low"]
               for p in budgets)                              # "each is narrower than at the shorter length"
    assert d["full"]["long"]["low"] < 0 < d["full"]["long"]["high"]


def test_the_shorter_studys_schedule():
    """The 0.4 file is Table 3's frame2voxel half of the same study at ``--epoch-scale 0.4``, at
    most 100 steps per budget and 192 for Full (from its own schedules), from the bundled study's
    pre-training checkpoints."""
    short = R.load_efficient(SHORT_FILE)
    assert list(short["config"]) == ["table3"] and {c["setting"] for c in short["cells"]} == {"frame2voxel"}
    assert len(short["cells"]) == 72 and "--checkpoints results/efficient/checkpoints" in short["config"]["table3"]["command"]
    long_cfg = R.load_efficient(LONG_FILE)["config"]["table3"]
    for key in ("seeds", "pretrain_steps", "lr_grid", "patience", "eval_every", "probe_steps", "teachers"):
        assert short["config"]["table3"][key] == long_cfg[key], key
    steps = {p: s["max_steps"] for p, s in short["schedules"].items()}
    assert all(c["epoch_scale"] == 0.4 for c in short["config"].values())
    assert max(v for p, v in steps.items() if p != "full") == 100 and steps["full"] == 192


@pytest.mark.parametrize("path", [SHORT_FILE, LONG_FILE], ids=["scale0.4", "scale1"])
def test_bundled_studies_keep_their_learning_rates(path):
    """Every schedule-selection run stores the learning rate its key names, and the grid starts at the
    official 1e-5 (a rounding to 4 decimals once stored it as 0)."""
    study = R.load_efficient(path)
    for part in study["config"].values():
        assert part["lr_grid"][0] == OFFICIAL_LR
    runs = [r for s in study["schedules"].values() for per in s["grid"].values() for r in per.values()]
    assert runs and all(r["lr"] == float(r["key"].split("/lr")[1].split("/")[0]) for r in runs)
    assert all(r["lr"] > 0 for r in study["cells"] if r["protocol"] != "LP")
