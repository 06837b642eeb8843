"""The F2E / T2E balance study (:mod:`openess_lite.experiments.loss_balance`): its bookkeeping by hand,
its resume and sharding with the training replaced by a fast fake, and the bundled result
(``data/annotation_free/loss_balance.json``) against its own cells and the annotation-free run."""
import json
import math

import numpy as np
import pytest
from scipy import stats

from openess_lite import cli
from openess_lite import evaluate as ev
from openess_lite.commands.loss_balance import shard
from openess_lite.experiments import loss_balance as LB




def test_cell_keys_round_trip():
    keys = LB.cell_keys((1.0, 3.0), (0, 1), chosen_alpha=3.0)
    assert len(keys) == 2 * 2 + 2 + 2 * 2 and len(set(keys)) == len(keys)     # alpha 3 and 1 on test
    assert len(LB.cell_keys((1.0, 3.0), (0, 1), chosen_alpha=1.0)) == 2 * 2 + 2 + 2
    assert LB.parse_key("holdout/openess/a3/s1") == ("holdout", "openess", 3.0, 1)
    assert LB.parse_key("holdout/dense_teacher/s2") == ("holdout", "dense_teacher", 1.0, 2)
    assert LB.parse_key("test/openess/a10/s0") == ("test", "openess", 10.0, 0)


def test_loss_terms_are_window_means():
    history = [{"step": i, "lr": 0.1, "loss": float(i), "f2e": 2.0 * i, "t2e": 1.0} for i in range(10)]
    terms = LB.loss_terms(history, window=3)
    assert terms["first"] == {"loss": 1.0, "f2e": 2.0, "t2e": 1.0}          # steps 0, 1, 2
    assert terms["last"] == {"loss": 8.0, "f2e": 16.0, "t2e": 1.0}          # steps 7, 8, 9


def fake_cells(alphas, seeds, chosen=None):
    """Cells whose mIoU is a known function of (part, alpha, seed)."""
    cells = {}
    for key in LB.cell_keys(alphas, seeds, chosen):
        part, method, alpha, seed = LB.parse_key(key)
        base = 30.0 if method == "dense_teacher" else 20.0 + 2 * math.log(alpha)
        cells[key] = {"miou": base + seed + (5 if part == "test" else 0),
                      "loss_terms": {"last": {"f2e": 4.0 / alpha, "t2e": 1.0 + seed}}}
    return cells


def test_choose_alpha_takes_the_best_mean_and_the_smaller_on_ties():
    assert LB.choose_alpha(fake_cells((1.0, 3.0, 10.0), (0, 1, 2)), (1.0, 3.0, 10.0), (0, 1, 2)) == 10.0
    tied = {f"holdout/openess/a{a:g}/s{s}": {"miou": 5.0} for a in (1.0, 3.0) for s in (0, 1)}
    assert LB.choose_alpha(tied, (3.0, 1.0), (0, 1)) == 1.0


def test_summary_against_a_hand_computation():
    alphas, seeds = (1.0, 3.0), (0, 1, 2)
    cells = fake_cells(alphas, seeds, chosen=3.0)
    bundled = {m: {"per_seed": {str(s): {"miou": v + s} for s in seeds}}
               for m, v in (("openess", 21.0), ("dense_teacher", 32.0))}
    s = LB.summarize(cells, alphas, seeds, 3.0, bundled)
    row = s["holdout"]["openess"]["3"]
    assert row["mean"] == pytest.approx(20 + 2 * math.log(3) + 1)
    assert row["minus_t2e_alone"]["mean"] == pytest.approx(2 * math.log(3) - 10)   # constant difference
    assert row["f2e_last"] == pytest.approx(4 / 3) and row["t2e_last"] == pytest.approx(2.0)
    test = s["test"]
    alpha1 = [25.0 + seed for seed in seeds]                 # fake_cells' test cells at alpha 1
    assert test["alpha1"] == alpha1 and test["alpha1_minus_bundled_max_abs"] == pytest.approx(4.0)
    d = np.array(test["chosen"]["miou"]) - np.array(alpha1)
    half = stats.t.ppf(0.975, 2) * d.std(ddof=1) / math.sqrt(3)
    assert test["chosen_minus_alpha1"]["mean"] == pytest.approx(d.mean())
    assert test["chosen_minus_alpha1"]["high"] - test["chosen_minus_alpha1"]["mean"] == pytest.approx(half)


def test_study_resumes_and_two_shards_run_every_cell_once(tmp_path, monkeypatch):
    calls = []
    truth = fake_cells((1.0, 3.0), (0, 1), chosen=3.0)

    def fake_run_cell(key, data, steps, checkpoint_dir, progress):
        calls.append(key)
        return {**truth[key], "key": key, "seconds": 0.0}

    monkeypatch.setattr(LB, "run_cell", fake_run_cell)
    monkeypatch.setattr(LB, "load_parts", lambda progress: {"identity": "teachers-a"})
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "summary.json").write_text(json.dumps(
        {m: {"per_seed": {str(s): {"miou": 20.0 + s} for s in (0, 1)}} for m in ("openess", "dense_teacher")}))
    monkeypatch.setattr(LB, "ANNOTATION_FREE_DIR", bundle)
    monkeypatch.setattr(LB, "sentence", lambda result: "sentence")
    kw = dict(alphas=(1.0, 3.0), seeds=(0, 1), steps=2, progress=False, log=lambda *a: None)
    assert LB.run_study(tmp_path / "out", shard=(0, 2), **kw) is None      # the other shard's cells are missing
    result = LB.run_study(tmp_path / "out", shard=(1, 2), **kw)             # ... and it finishes its own
    assert result is None or result["summary"]["chosen_alpha"] == 3.0
    LB.run_study(tmp_path / "out", shard=(0, 2), **kw)                      # shard 0's test cells
    result = LB.run_study(tmp_path / "out", **kw)                           # nothing left: only the summary
    assert sorted(calls) == sorted(truth) and len(calls) == len(set(calls))
    assert result["summary"]["chosen_alpha"] == 3.0
    assert json.loads((tmp_path / "out" / "loss_balance.json").read_text())["sentence"] == "sentence"
    monkeypatch.setattr(LB, "load_parts", lambda progress: {"identity": "teachers-b"})   # other teachers
    with pytest.raises(ValueError, match="fresh --out"):
        LB.run_study(tmp_path / "out", **kw)
    monkeypatch.setattr(LB, "load_parts", lambda progress: {"identity": "teachers-a"})
    with pytest.raises(ValueError, match="fresh --out"):                     # other steps
        LB.run_study(tmp_path / "out", **{**kw, "steps": 3})


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="seeds"):
        LB.run_study(tmp_path, seeds=(0,))
    with pytest.raises(ValueError, match="alphas"):
        LB.run_study(tmp_path, alphas=(0.0,))
    with pytest.raises(SystemExit):                         # the command refuses a shard that is not I/N, I < N
        cli.main(["loss-balance", "--shard", "2/2", "--out", str(tmp_path)])
    assert shard("1/2") == (1, 2)


def test_sentence_quotes_the_summary():
    alphas, seeds = (1.0, 3.0), (0, 1, 2)
    bundled = {m: {"per_seed": {str(s): {"miou": 25.0 + s} for s in seeds}} for m in ("openess", "dense_teacher")}
    result = {"summary": LB.summarize(fake_cells(alphas, seeds, chosen=3.0), alphas, seeds, 3.0, bundled)}
    text = LB.sentence(result)
    rows = result["summary"]["holdout"]["openess"]
    assert f"alpha 1: {rows['1']['mean']:.1f}, alpha 3: {rows['3']['mean']:.1f}" in text
    assert "chooses alpha = 3" in text and "(3 seeds" in text
    assert f"within {0.0:.3f} mIoU of the bundled run" in text      # the fake alpha-1 test cells equal it


# --------------------------------------------------------------------------- the bundled result

@pytest.fixture(scope="module")
def bundled():
    return json.loads(LB.BUNDLED.read_text())


def test_bundled_result_holds_every_cell_and_its_own_summary(bundled):
    alphas, seeds = bundled["alphas"], bundled["seeds"]
    cells = bundled["cells"]
    assert len(seeds) >= 3 and len(cells) == 18 and bundled["steps"] == 500   # 18 runs of 500 steps
    assert set(cells) == set(LB.cell_keys(alphas, seeds, bundled["summary"]["chosen_alpha"]))
    summary_of_run = json.loads((LB.ANNOTATION_FREE_DIR / "summary.json").read_text())
    again = LB.summarize(cells, alphas, seeds, bundled["summary"]["chosen_alpha"], summary_of_run)
    # the file stores what summarize() returned, through JSON: compare both as JSON
    assert json.loads(json.dumps(ev.json_safe(again))) == bundled["summary"]


def test_bundled_choice_is_the_best_hold_out_mean(bundled):
    """The chosen alpha has the highest mean hold-out mIoU (a loop over the cells), never a test score."""
    seeds = bundled["seeds"]
    means = {a: sum(bundled["cells"][f"holdout/openess/a{a:g}/s{s}"]["miou"] for s in seeds) / len(seeds)
             for a in bundled["alphas"]}
    chosen = bundled["summary"]["chosen_alpha"]
    assert all(means[chosen] >= m for m in means.values())


def test_bundled_alpha1_reproduces_the_annotation_free_run(bundled):
    """OpenESS at alpha = 1 trained again matches the bundled annotation-free run seed by seed (same
    teachers, data and steps), so the test comparison is like for like."""
    run = json.loads((LB.ANNOTATION_FREE_DIR / "run.json").read_text())
    assert bundled["steps"] == run["steps"]
    test = bundled["summary"]["test"]
    assert test["alpha1_minus_bundled_max_abs"] == pytest.approx(
        max(abs(a - b) for a, b in zip(test["alpha1"], test["bundled_openess_alpha1"])))
    # not asserted bitwise: on one machine it is (the bundled pair ran on the same one), but another machine's
    # math kernels round differently, which moved a 500-step run by under a fifth of a point in an earlier
    # pair; the seeds' own spread is about 0.3, and a different teacher moves OpenESS by about 1 point
    assert test["alpha1_minus_bundled_max_abs"] < 0.5


def test_the_bundled_sentence_is_what_the_summary_gives(bundled):
    assert bundled["sentence"] == LB.sentence(bundled)
