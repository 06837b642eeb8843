"""The annotation-efficient study's fast paths against the computations they replace.

* Early-stopped fine-tuning as one :func:`train` run with an in-place hold-out ``monitor``, against
  the former loop (a run resumed from a temporary checkpoint every ``eval_every`` steps): the same
  steps, hold-out curve and weights, bitwise.
* :meth:`EventSegModel.classifier_scores` (classifier folded onto the half-resolution map, the class
  logits upsampled) against ``classifier(features(x))`` at full resolution: float rounding, argmax
  identical wherever the two best classes are not tied within rounding.
* The linear probe's class-major cross-entropy against ``F.cross_entropy`` on pixel-major logits:
  float rounding.
"""
from dataclasses import replace

import pytest
import torch

from openess_lite import experiments as P
from openess_lite.experiments.finetune import _train_early_stopped
from openess_lite.evaluate import fit_linear_head
from openess_lite.models.event_seg import channel_argmax
from openess_lite.evaluate import evaluate_model, iter_predictions
from openess_lite.train import load_checkpoint, train
from openess_lite.train_config import TrainConfig

from bench_modules import load_bench_module
from tiny_event_seg import INPUTS, model_and_text  # one copy of the models and inputs

ARCH = dict(feat_dim=8, network_kwargs={"base": 4, "levels": 2})


@pytest.fixture(scope="module")
def toy(toy_splits):
    return {"tr": P.labelled_data(toy_splits["train"], "frame2voxel"),
            "te": P.labelled_data(toy_splits["test"], "frame2voxel")}


# --- early stopping in one run = the former chunked, resumed run --------------------------------


def chunked_early_stopped(cfg, data, holdout, eval_every, patience, tmp):
    """The former ``_train_early_stopped``: train ``eval_every`` steps at a time, resuming a
    checkpoint, evaluating the hold-out after each chunk."""
    curve, best, best_state, best_step, since, done = [], -1.0, None, 0, 0, 0
    run = replace(cfg, checkpoint=str(tmp / "finetune.pt"), checkpoint_every=eval_every)
    while done < cfg.steps and since < patience:
        r = train(run, data, stop_after=eval_every, progress=False)
        done = min(cfg.steps, done + eval_every)
        score = evaluate_model(r.model, holdout, cfg)["miou"]
        curve.append([done, score])
        if score > best:
            best, best_step, since = score, done, 0
            best_state = {k: v.clone() for k, v in r.model.state_dict().items()}
        else:
            since += 1
    return best_state, {"best_step": best_step, "steps_run": done, "holdout_miou": best, "holdout_curve": curve}


@pytest.mark.parametrize("lr, steps, eval_every, patience", [(3e-3, 11, 3, 5),    # runs to the end (11: not a multiple)
                                                             (0.0, 40, 1, 1)])    # stops early (test below)
def test_one_monitored_run_is_the_chunked_run_bitwise(toy, tmp_path, lr, steps, eval_every, patience):
    cfg = TrainConfig(method="supervised", setting="frame2voxel", steps=steps, batch_size=2, lr=lr, seed=3,
                      warmup_steps=2, **ARCH)
    ref_state, ref = chunked_early_stopped(cfg, toy["tr"], toy["te"], eval_every, patience, tmp_path)
    model, info = _train_early_stopped(cfg, toy["tr"], toy["te"], eval_every, patience, progress=False)
    assert info == ref                                          # same evaluations, scores, best step
    state = model.state_dict()
    assert state.keys() == ref_state.keys()
    assert all(torch.equal(state[k], ref_state[k]) for k in state)   # bitwise the same weights
    if lr == 0.0:
        assert info["steps_run"] < steps                        # the early stop itself was exercised


# --- train(monitor=...) ----------------------------------------------------------------------------


def test_monitor_sees_every_period_and_the_last_step_and_changes_nothing(toy):
    cfg = TrainConfig(method="supervised", setting="frame2voxel", steps=7, batch_size=2, lr=3e-3, seed=1,
                      warmup_steps=1, **ARCH)
    seen = []

    def monitor(model, done):
        assert not model.training                              # evaluated in eval mode
        seen.append(done)
        return False

    monitored = train(cfg, toy["tr"], progress=False, monitor=monitor, monitor_every=3).model
    plain = train(cfg, toy["tr"], progress=False).model
    assert seen == [3, 6, 7]
    a, b = monitored.state_dict(), plain.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_monitor_stops_the_run_and_its_checkpoint(toy, tmp_path):
    cfg = TrainConfig(method="supervised", setting="frame2voxel", steps=20, batch_size=2, seed=1,
                      checkpoint=str(tmp_path / "run.pt"), checkpoint_every=100, **ARCH)
    r = train(cfg, toy["tr"], progress=False, monitor=lambda model, done: done >= 4, monitor_every=2)
    assert len(r.history) == 4 and load_checkpoint(tmp_path / "run.pt")["step"] == 4
    with pytest.raises(ValueError, match="monitor_every"):
        train(cfg, toy["tr"], progress=False, monitor=lambda model, done: False)


# --- the classifier's half-resolution scores --------------------------------------------------------

def random_classifier_model(setting, seed=0):
    """The small random model (BatchNorm statistics that are not the identity) of the zero-shot tests."""
    return model_and_text(setting, seed)[0]


@pytest.mark.parametrize("setting", sorted(INPUTS))
@pytest.mark.parametrize("hw", [(44, 64), (37, 50)])  # the second is padded by the network
def test_classifier_scores_equal_the_full_resolution_classifier(setting, hw):
    model = random_classifier_model(setting)
    x = INPUTS[setting](2, *hw)
    with torch.no_grad():
        reference = model.classifier(model.features(x))                 # (B, C, H, W), full resolution
        fast = model.classifier_scores(x)
    assert fast.shape == reference.shape == (2, 7) + hw
    scale = reference.abs().max()
    assert (fast - reference).abs().max() <= 1e-5 * scale
    top2 = reference.topk(2, dim=1).values
    clear = (top2[:, 0] - top2[:, 1]) > 1e-4 * scale
    assert clear.float().mean() > 0.95
    assert torch.equal(channel_argmax(fast)[clear], reference.argmax(1)[clear])


def test_evaluation_predictions_are_the_full_resolution_argmax(toy):
    cfg = TrainConfig(method="supervised", setting="frame2voxel", steps=5, batch_size=2, seed=0, **ARCH)
    model = train(cfg, toy["tr"], progress=False).model
    data = toy["te"]
    with torch.no_grad():
        reference = model.classifier(model.features(data.inputs.float()))
    top2 = reference.topk(2, dim=1).values
    clear = (top2[:, 0] - top2[:, 1]) > 1e-4 * reference.abs().max()
    pred = torch.cat([p for p, _ in iter_predictions(model, data, classifier=True, batch_size=3)])
    assert torch.equal(pred[clear], reference.argmax(1)[clear])


# --- the linear probe's head ----------------------------------------------------------------------


def test_class_major_probe_is_the_pixel_major_one():
    g = torch.Generator().manual_seed(0)
    X = torch.randn(3000, 12, generator=g) * torch.rand(12, generator=g) * 4 + 2
    y = (X @ torch.randn(12, 5, generator=g) + torch.randn(3000, 5, generator=g) * 2).argmax(1)
    # the reference is the benchmark's copy of the former pixel-major loop (one copy of it)
    w_ref, b_ref = load_bench_module("bench_efficient_cell").before_fit_head(X, y, 5, steps=120, seed=4)
    w, b = fit_linear_head(X, y, 5, epochs=120, seed=4)   # full batch: one step per epoch
    assert torch.allclose(w, w_ref, rtol=1e-4, atol=1e-5 * w_ref.abs().max())
    assert torch.allclose(b, b_ref, rtol=1e-4, atol=1e-5 * b_ref.abs().max())
    logits, ref_logits = X @ w.t() + b, X @ w_ref.t() + b_ref
    top2 = ref_logits.topk(2, dim=1).values
    clear = (top2[:, 0] - top2[:, 1]) > 1e-4 * ref_logits.abs().max()
    assert torch.equal(logits.argmax(1)[clear], ref_logits.argmax(1)[clear])
