"""Tests of openess_lite.evaluate against hand-worked examples and a slow reference loop."""
import json
import math

import numpy as np
import pytest
import torch
from scipy import stats

from openess_lite import evaluate as ev

# A hand-worked example (4 classes, class 3 absent everywhere, one ignored pixel):
#   target  0 1 1      pred  0 0 1
#           1 2 255          1 2 2
# counted pixels (true, pred): (0,0) (1,0) (1,1) (1,1) (2,2)
PRED = np.array([[0, 0, 1], [1, 2, 2]])
TARGET = np.array([[0, 1, 1], [1, 2, 255]])
CM = np.array([[1, 0, 0, 0],
               [1, 2, 0, 0],
               [0, 0, 1, 0],
               [0, 0, 0, 0]])
# IoU_0 = 1 / (1 + 2 - 1) = 1/2; IoU_1 = 2 / (3 + 2 - 2) = 2/3; IoU_2 = 1/1; IoU_3 = 0/0 -> NaN
IOU = [50.0, 200.0 / 3, 100.0, math.nan]
MIOU = (50.0 + 200.0 / 3 + 100.0) / 3
ACC = 4 / 5 * 100


def test_confusion_matrix_hand_worked():
    np.testing.assert_array_equal(ev.confusion_matrix(PRED, TARGET, 4), CM)


def test_metrics_hand_worked():
    m = ev.segmentation_metrics(PRED, TARGET, 4)
    assert m["miou"] == pytest.approx(MIOU)
    assert m["acc"] == pytest.approx(ACC)
    np.testing.assert_allclose(m["iou"][:3], IOU[:3])
    assert math.isnan(m["iou"][3])


def test_predicted_but_absent_class_counts_as_zero():
    # class 1 is predicted once but never in the target: IoU_1 = 0 and it lowers the mean
    m = ev.segmentation_metrics(np.array([0, 1]), np.array([0, 0]), 2)
    assert m["iou"] == pytest.approx([50.0, 0.0])
    assert m["miou"] == pytest.approx(25.0)


def test_confusion_matrix_matches_slow_loop_and_torch_input():
    rng = np.random.default_rng(0)
    target = rng.integers(0, 6, size=(3, 17, 23))
    target[rng.random(target.shape) < 0.1] = 255
    pred = rng.integers(0, 6, size=target.shape)
    slow = np.zeros((6, 6), np.int64)
    for t, p in zip(target.ravel(), pred.ravel()):
        if t != 255:
            slow[t, p] += 1
    np.testing.assert_array_equal(ev.confusion_matrix(pred, target, 6), slow)
    np.testing.assert_array_equal(ev.confusion_matrix(torch.from_numpy(pred), torch.from_numpy(target), 6), slow)


def test_accumulator_equals_one_shot():
    rng = np.random.default_rng(1)
    t = rng.integers(0, 5, size=(4, 8, 8))
    p = rng.integers(0, 5, size=(4, 8, 8))
    acc = ev.ConfusionMatrix(5)
    for i in range(4):
        acc.update(p[i], t[i])
    assert acc.metrics() == ev.segmentation_metrics(p, t, 5)


def test_all_ignored_gives_nan():
    m = ev.segmentation_metrics(np.zeros((2, 2), int), np.full((2, 2), 255), 3)
    assert math.isnan(m["miou"]) and math.isnan(m["acc"])


@pytest.mark.parametrize("pred,target,match", [
    (np.zeros((2, 2), int), np.zeros((2, 3), int), "same shape"),
    (np.array([0, 5]), np.array([0, 1]), "pred ids"),
    (np.array([0, 1]), np.array([0, 7]), "target ids"),
    (np.array([0.0, 1.0]), np.array([0, 1]), "integer"),
])
def test_bad_inputs(pred, target, match):
    with pytest.raises(ValueError, match=match):
        ev.confusion_matrix(pred, target, 3)


def test_bad_confusion_and_num_classes():
    with pytest.raises(ValueError, match="square"):
        ev.metrics_from_confusion(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="num_classes"):
        ev.confusion_matrix(np.array([0]), np.array([0]), 0)


def test_predict_zero_shot_picks_most_similar_text():
    text = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    feats = torch.zeros(1, 2, 1, 3)
    feats[0, :, 0, 0] = torch.tensor([5.0, 0.1])    # ~ class 0 (scale does not matter)
    feats[0, :, 0, 1] = torch.tensor([0.1, 0.2])    # ~ class 1
    feats[0, :, 0, 2] = torch.tensor([-3.0, -0.5])  # ~ class 2
    assert ev.predict_zero_shot(feats, text).tolist() == [[[0, 1, 2]]]
    logits = ev.zero_shot_logits(feats, text)
    assert logits.shape == (1, 3, 1, 3) and logits.abs().max() <= 1 + 1e-6


def test_predict_zero_shot_bad_shapes():
    with pytest.raises(ValueError, match=r"\(B, D, H, W\)"):
        ev.predict_zero_shot(torch.zeros(2, 3, 4), torch.zeros(5, 2))
    with pytest.raises(ValueError, match="feature dim"):
        ev.predict_zero_shot(torch.zeros(1, 3, 4, 4), torch.zeros(5, 2))
    with pytest.raises(ValueError, match=r"\(C, D\)"):
        ev.predict_zero_shot(torch.zeros(1, 3, 4, 4), torch.zeros(3))


def test_tables_written_with_paper_numbers_and_null_for_nan(tmp_path):
    m = ev.segmentation_metrics(PRED, TARGET, 4)
    results = {"random": m, "maskclip": m, "dense_teacher": m, "openess": m}
    names = ["a", "b", "c", "d"]
    paths = ev.write_tables(results, tmp_path, names, extra_rows={"MaskCLIP on frames": m})
    md = paths["table1_md"].read_text()
    assert "43.31" in md and "53.93" in md and "not" in md.lower()
    assert "MaskCLIP on frames" in md
    data = json.loads(paths["per_class_json"].read_text())
    assert data["kit"]["openess"][3] is None          # NaN IoU written as null
    assert data["kit"]["openess"][0] == pytest.approx(50.0)
    assert "| n/a |" in paths["per_class_md"].read_text()
    with pytest.raises(ValueError, match="class names"):
        ev.per_class_table(results, names[:2])


# --- paired difference over seeds ---------------------------------------------------------------


def test_paired_difference_interval_hand_worked():
    # d = (2, 3, 4): mean 3, sample std 1; the t quantile for 2 degrees of freedom at 97.5 % is
    # 4.303 (printed t tables), so the 95 % half-width is 4.303 / sqrt(3) = 2.484.
    r = ev.paired_difference_interval([3.0, 5.0, 7.0], [1.0, 2.0, 3.0])
    assert r["mean"] == pytest.approx(3.0) and r["std"] == pytest.approx(1.0) and r["n"] == 3
    assert r["high"] - r["mean"] == pytest.approx(4.303 / math.sqrt(3), abs=1e-3)
    assert r["mean"] - r["low"] == pytest.approx(r["high"] - r["mean"])
    assert r["diffs"] == [2.0, 3.0, 4.0]


@pytest.mark.parametrize("conf", [0.9, 0.95, 0.99])
def test_paired_difference_interval_matches_scipy_paired_t_test(conf):
    g = np.random.default_rng(3)
    a, b = g.normal(30, 2, 5), g.normal(27, 2, 5)
    r = ev.paired_difference_interval(a, b, conf)
    ci = stats.ttest_rel(a, b).confidence_interval(conf)   # scipy's own paired-t code path
    assert (r["low"], r["high"]) == pytest.approx((ci.low, ci.high))


def test_paired_difference_interval_rejects_bad_input():
    with pytest.raises(ValueError, match="equal-length"):
        ev.paired_difference_interval([1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=">= 2 seeds"):
        ev.paired_difference_interval([1.0], [2.0])
    with pytest.raises(ValueError, match="confidence"):
        ev.paired_difference_interval([1.0, 2.0], [0.0, 0.0], 1.5)


# --- the linear probe's head -----------------------------------------------------------------------


def _probe_data(n=300, d=5, classes=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(n, d, generator=g) * torch.tensor([3.0, 0.1, 1.0, 10.0, 1.0])[:d] + 2.0
    y = torch.randint(0, classes, (n,), generator=g)
    return X, y


def test_fit_linear_head_mini_batches_equal_a_hand_written_loop():
    """Shuffled mini-batches (the frame teacher card's probe) against a slow loop written out here."""
    X, y = _probe_data(n=250)
    w, b = ev.fit_linear_head(X, y, 3, epochs=4, lr=5e-3, weight_decay=0.0, seed=1, batch_size=64,
                              generator=torch.Generator().manual_seed(9))
    mean, std = X.mean(0), X.std(0)
    Z = (X - mean) / std
    torch.manual_seed(1)
    lin = torch.nn.Linear(5, 3)
    opt = torch.optim.Adam(lin.parameters(), lr=5e-3)
    order = torch.Generator().manual_seed(9)
    for _ in range(4):
        perm = torch.randperm(len(Z), generator=order)
        for start in range(0, len(Z), 64):
            idx = perm[start:start + 64]
            opt.zero_grad()
            torch.nn.functional.cross_entropy(lin(Z[idx]), y[idx]).backward()
            opt.step()
    with torch.no_grad():
        ref_logits = lin(Z)
    torch.testing.assert_close(X @ w.t() + b, ref_logits, rtol=1e-5, atol=1e-5)   # folded onto the raw X


def test_fit_linear_head_without_a_seed_follows_the_global_rng():
    X, y = _probe_data(n=100)
    kw = dict(epochs=3, lr=5e-3, batch_size=32, generator=None)
    seeded = ev.fit_linear_head(X, y, 3, seed=4, **kw)
    torch.manual_seed(4)
    unseeded = ev.fit_linear_head(X, y, 3, seed=None, **kw)      # default generator: seeded with 0
    torch.manual_seed(5)
    other = ev.fit_linear_head(X, y, 3, seed=None, **kw)
    seeded_0 = ev.fit_linear_head(X, y, 3, seed=4, **{**kw, "generator": torch.Generator().manual_seed(0)})
    assert torch.equal(unseeded[0], seeded_0[0]) and torch.equal(unseeded[1], seeded_0[1])
    assert not torch.equal(other[0], unseeded[0])
    assert not torch.equal(seeded[0], seeded_0[0])               # seed 4 shuffles with seed 4 by default
    with pytest.raises(ValueError, match="batch_size"):
        ev.fit_linear_head(X, y, 3, batch_size=0)
