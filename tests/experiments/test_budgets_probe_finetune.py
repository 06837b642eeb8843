"""Annotation-efficient experiments: label budgets, the linear probe, fine-tuning, the whole study."""
import numpy as np
import pytest
import torch

from toy_data import W

from openess_lite import experiments as P
from openess_lite import train_config as TC

ARCH = dict(feat_dim=8, network_kwargs={"base": 4, "levels": 2})


@pytest.fixture(scope="module")
def toy(tmp_path_factory, toy_splits):
    train, test = toy_splits["train"], toy_splits["test"]
    return {"dir": tmp_path_factory.mktemp("protocols"), "train": train, "test": test,
            "tr": P.labelled_data(train, "frame2voxel"), "te": P.labelled_data(test, "frame2voxel")}


# --- label budgets ----------------------------------------------------------------------------


def test_budget_mask_hand_example():
    # 3 sequences of 4 samples; 25 % of 12 = 3 samples = the first sample of every sequence.
    seq = torch.tensor([0] * 4 + [1] * 4 + [2] * 4)
    assert P.budget_mask(seq, 0.25).tolist() == [True, False, False, False] * 3
    # 2 samples out of 12: first samples of the first and last sequence (evenly spread).
    assert torch.nonzero(P.budget_mask(seq, 2 / 12)).squeeze(1).tolist() == [0, 8]
    # 5 samples: all first samples, then second samples of two sequences spread out (0 and 2).
    assert torch.nonzero(P.budget_mask(seq, 5 / 12)).squeeze(1).tolist() == [0, 1, 4, 8, 9]


def test_budget_mask_is_the_first_samples_of_each_sequence_when_the_budget_divides_it():
    seq = torch.tensor(sorted([0] * 10 + [1] * 10 + [2] * 10))
    for f in (0.1, 0.2, 0.5, 1.0):
        by_hand = torch.zeros(len(seq), dtype=torch.bool)
        for s in range(3):                                     # the first f * 10 samples of sequence s
            by_hand[s * 10: s * 10 + round(f * 10)] = True
        assert torch.equal(P.budget_mask(seq, f), by_hand), f


def test_budget_mask_counts_exactly_where_per_sequence_rounding_would_not():
    seq = torch.arange(60).repeat_interleave(4)   # the bundled split: 60 sequences x 4 samples
    for f, k in ((0.01, 2), (0.05, 12), (0.10, 24), (0.20, 48)):
        assert int(P.budget_mask(seq, f).sum()) == k   # rounding up per sequence would label 60
    rank = torch.arange(240) % 4
    assert (rank[P.budget_mask(seq, 0.2)] == 0).all()          # only first samples are labelled


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.5])
def test_budget_mask_rejects_bad_fraction(bad):
    with pytest.raises(ValueError, match="fraction must be in"):
        P.budget_mask(torch.zeros(4), bad)


def test_budget_mask_rejects_empty():
    with pytest.raises(ValueError, match="empty"):
        P.budget_mask(torch.zeros(0), 0.5)


# --- the linear probe ------------------------------------------------------------------------------


def test_fit_linear_head_separates_and_ignores_feature_scale():
    g = torch.Generator().manual_seed(0)
    X = torch.randn(600, 4, generator=g)
    y = (X[:, 0] > 0).long() + 2 * (X[:, 1] > 0).long()        # 4 classes, linearly separable
    w, b = P.fit_linear_head(X, y, 4, epochs=400, lr=0.1)
    assert ((X @ w.t() + b).argmax(1) == y).float().mean() > 0.97
    Xs = X * torch.tensor([1000.0, 0.001, 1.0, 1.0])          # standardisation makes scale irrelevant
    ws, bs = P.fit_linear_head(Xs, y, 4, epochs=400, lr=0.1)
    assert torch.equal((Xs @ ws.t() + bs).argmax(1), (X @ w.t() + b).argmax(1))


def test_fit_linear_head_rejects_bad_input():
    with pytest.raises(ValueError, match="expected X"):
        P.fit_linear_head(torch.zeros(5, 3), torch.zeros(4, dtype=torch.long), 2)
    with pytest.raises(ValueError, match="labels must be in"):
        P.fit_linear_head(torch.zeros(2, 3), torch.tensor([0, 7]), 2)


def test_set_classifier_is_a_pointwise_linear_map(toy):
    model = P.random_model("frame2voxel", toy["tr"], **ARCH)
    C, D = toy["tr"].num_classes, 8
    w, b = torch.randn(C, D), torch.randn(C)
    P.set_classifier(model, w, b)
    x = toy["tr"].inputs[:2].float()
    with torch.no_grad():
        feats = model.features(x)
        by_hand = torch.einsum("bdhw,cd->bchw", feats, w) + b[None, :, None, None]
        np.testing.assert_allclose(model.classifier(feats).numpy(), by_hand.numpy(), atol=1e-4)
    with pytest.raises(ValueError, match="1x1 conv"):
        P.set_classifier(model, torch.zeros(C, D + 1), torch.zeros(C))


def test_sample_pixel_features_only_labelled_pixels(toy):
    tr = toy["tr"]
    labels = tr.labels.clone()
    labels[:, :, : W // 2] = 255
    data = tr.subset(range(len(tr)))
    data.labels = labels
    model = P.random_model("frame2voxel", data, **ARCH)
    X, y = P.sample_pixel_features(model, data, n_pixels=80, seed=0)
    assert X.shape == (80, 8) and len(y) == 80 and (y != 255).all()
    with pytest.raises(ValueError, match="n_pixels"):
        P.sample_pixel_features(model, data, n_pixels=0)


def test_linear_probe_fits_the_frozen_model(toy):
    model = P.random_model("frame2voxel", toy["tr"], **ARCH)
    before = {k: v.clone() for k, v in model.backbone.state_dict().items()}
    m = P.linear_probe(model, toy["tr"], toy["te"], n_pixels=2000, steps=100)
    assert set(m) == {"miou", "acc", "iou"} and 0 <= m["acc"] <= 100
    assert all(torch.equal(before[k], v) for k, v in model.backbone.state_dict().items())   # frozen
    # The toy task (road left, car right) is about the frame, but events fall only on the car side,
    # so even random event features separate the two classes well above the 50 % chance level.
    assert m["acc"] > 60


# --- pre-training and fine-tuning --------------------------------------------------------------------


def test_finetune_trains_on_the_budget_only(toy, tmp_path):
    r = P.finetune(None, toy["tr"], toy["te"], 0.25, steps=2, batch_size=2, progress=False, **ARCH)
    assert r["labelled"] == 2 and set(r) >= {"miou", "acc", "iou"}


def test_checkpoint_roundtrip_and_finetune_from_it(toy, tmp_path):
    model = P.random_model("frame2voxel", toy["tr"], **ARCH)
    cfg = TC.TrainConfig(method="random", steps=0, **ARCH)
    path = P.checkpoint_from_model(model, cfg, tmp_path / "init.pt")
    again = P.model_from_checkpoint(path)
    x = toy["tr"].inputs[:1].float()
    with torch.no_grad():
        torch.testing.assert_close(again.features(x), model.features(x))
    r = P.finetune(path, toy["tr"], toy["te"], 1.0, steps=1, batch_size=2, progress=False)
    assert r["labelled"] == len(toy["tr"])
    with pytest.raises(ValueError, match="not frame2spike"):
        P.finetune(path, toy["tr"], toy["te"], 1.0, setting="frame2spike", steps=1, progress=False)


def test_labelled_data_rejects_bad_indices(toy):
    with pytest.raises(ValueError, match="indices must be"):
        P.labelled_data(toy["train"], indices=[0, 99])
