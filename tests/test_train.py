"""Training: deterministic batches, schedule, losses per method, resume after an interruption."""
import numpy as np
import pytest
import torch

from openess_lite import cache as C
from openess_lite import distill_data as DD
from openess_lite import evaluate as EV
from openess_lite import train as T
from openess_lite import train_config as TC


from toy_data import H, W, make_toy_split, toy_teachers


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("train")
    split = make_toy_split(d / "toy.h5")
    teachers = toy_teachers(H, W)
    cache = C.build_cache(split, d / "cache.h5", C.CacheParams(n_superpixels=8), teachers=teachers, progress=False)
    return DD.load_distill_data(split, cache, "frame2voxel", progress=False)


def small(**kw):
    base = dict(steps=4, batch_size=3, warmup_steps=1, feat_dim=8, f2e_dim=8,
                network_kwargs={"base": 4, "levels": 2})
    base.update(kw)
    return TC.TrainConfig(**base)


def test_batch_indices_fixed_size_and_cover_each_epoch():
    n, b = 7, 3
    seen = np.concatenate([T.batch_indices(s, n, b, seed=1) for s in range(7)])  # 21 draws = 3 epochs
    assert all(len(T.batch_indices(s, n, b, 1)) == b for s in range(10))
    for e in range(3):
        assert sorted(seen[e * n:(e + 1) * n]) == list(range(n))
    np.testing.assert_array_equal(T.batch_indices(5, n, b, 1), T.batch_indices(5, n, b, 1))
    assert not np.array_equal(seen[:n], np.concatenate([T.batch_indices(s, n, b, 2) for s in range(7)])[:n])


def test_lr_schedule_warmup_then_cosine():
    cfg = TC.TrainConfig(steps=100, warmup_steps=10, min_lr_ratio=0.1)
    f = [T.schedule_factor(s, cfg) for s in range(101)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert f[10] == pytest.approx(1.0) and f[100] == pytest.approx(0.1)
    assert f[55] == pytest.approx(0.1 + 0.9 * 0.5)  # half-way through the cosine
    assert all(a >= b for a, b in zip(f[10:], f[11:]))


def test_methods_use_their_terms(data):
    torch.manual_seed(0)
    for method, active in [("openess", {"f2e", "t2e"}), ("maskclip", {"t2e"}), ("dense_teacher", {"t2e"}),
                           ("f2e_only", {"f2e"}), ("supervised", {"ce"})]:
        cfg = small(method=method)
        model = T.build_model(cfg, data)
        losses = T.compute_losses(model, T.make_batch(data, cfg, 0), data, cfg)
        for term in ("f2e", "t2e", "ce"):
            assert (float(losses[term].detach()) != 0.0) == (term in active), (method, term)
        expect = losses["f2e"] + (cfg.alpha if method == "openess" else 1.0) * losses["t2e"] + losses["ce"]
        assert float(losses["loss"].detach()) == pytest.approx(float(expect.detach()))


def test_baselines_distil_their_own_pseudo_labels(data):
    assert small(method="maskclip").label_source == "maskclip"
    assert small(method="dense_teacher").label_source == "dense_teacher"
    assert small(method="openess", pseudo_labels="maskclip").label_source == "maskclip"
    b = T.make_batch(data, small(method="maskclip", flip=False), 0)
    idx = T.batch_indices(0, len(data), 3, 0)
    assert torch.equal(b["pseudo_labels"], data.pseudo_labels["maskclip"][idx])


def test_flip_is_consistent_across_tensors(data):
    cfg = small(flip=True)
    b0 = T.make_batch(data, small(flip=False), 0)
    for step in range(4):  # find a step with at least one flipped sample
        b = T.make_batch(data, cfg, step)
        ref = T.make_batch(data, small(flip=False), step)
        for k in ("input", "superpixels", "labels", "pseudo_labels", "event_mask"):
            same = (b[k] == ref[k]).flatten(1).all(1)
            flipped = (b[k] == ref[k].flip(-1)).flatten(1).all(1)
            assert (same | flipped).all(), k
    assert b0["input"].shape == (3, 5, H, W)


def test_supervised_training_reduces_loss(data):
    r = T.train(small(method="supervised", steps=25, lr=5e-3), data, progress=False)
    first = np.mean([h["loss"] for h in r.history[:3]])
    last = np.mean([h["loss"] for h in r.history[-3:]])
    assert last < first


def _assert_same_weights(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def test_resume_after_interruption_equals_uninterrupted(data, tmp_path):
    full = T.train(small(), data, progress=False)
    cfg = small(checkpoint=str(tmp_path / "run.pt"), checkpoint_every=1)
    part = T.train(cfg, data, stop_after=2, progress=False)       # "interrupted" after 2 steps
    assert len(part.history) == 2
    resumed = T.train(cfg, data, progress=False)                   # picks up at step 2
    assert resumed.resumed_from == 2 and len(resumed.history) == 4
    _assert_same_weights(full.model, resumed.model)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]


def test_resume_after_a_crash_mid_run(data, tmp_path):
    full = T.train(small(), data, progress=False)
    cfg = small(checkpoint=str(tmp_path / "run.pt"), checkpoint_every=1)

    def crash(step, record):
        if step == 2:
            raise KeyboardInterrupt("simulated Ctrl-C")

    with pytest.raises(KeyboardInterrupt):
        T.train(cfg, data, progress=False, callback=crash)
    assert not (tmp_path / "run.pt.partial").exists()
    resumed = T.train(cfg, data, progress=False)
    assert resumed.resumed_from == 2
    _assert_same_weights(full.model, resumed.model)


def test_checkpoint_of_another_run_is_refused(data, tmp_path):
    path = str(tmp_path / "run.pt")
    T.train(small(checkpoint=path), data, progress=False)
    with pytest.raises(ValueError, match="another run"):
        T.train(small(checkpoint=path, lr=1e-4), data, progress=False)


def test_init_from_and_frozen_backbone(data, tmp_path):
    path = str(tmp_path / "pre.pt")
    pre = T.train(small(checkpoint=path), data, progress=False)
    probe = T.train(small(method="supervised", init_from=path, freeze_backbone=True, seed=5), data, progress=False)
    for k, v in pre.model.backbone.state_dict().items():
        assert torch.equal(v, probe.model.backbone.state_dict()[k]), k  # frozen, BN stats included


def test_random_and_evaluation(data):
    r = T.train(small(method="random"), data, progress=False)
    assert r.history == []
    m = EV.evaluate_model(r.model, data, r.config)
    assert set(m) == {"miou", "acc", "iou", "miou_official"} and len(m["iou"]) == 11
    # the official form: every class counts, an absent one (NaN here) as 0
    assert m["miou_official"] == pytest.approx(sum(0.0 if v != v else v for v in m["iou"]) / 11)
    pl = EV.evaluate_pseudo_labels(data)
    assert set(pl) == {"maskclip", "dense_teacher"}


def test_bad_configs():
    with pytest.raises(ValueError, match="unknown method"):
        TC.TrainConfig(method="magic")
    with pytest.raises(ValueError, match="label_fraction"):
        TC.TrainConfig(label_fraction=0.0)
    with pytest.raises(ValueError, match="steps"):
        TC.TrainConfig(steps=-1)
    with pytest.raises(ValueError, match="unknown TrainConfig"):
        TC.config_from_dict({"method": "openess", "epochs": 3})
    with pytest.raises(FileNotFoundError):
        T.load_checkpoint("/nonexistent/ckpt.pt")


def test_subset_cache_gives_matching_data(tmp_path):
    split = make_toy_split(tmp_path / "toy.h5")
    teachers = toy_teachers(H, W)
    cache = C.build_cache(split, tmp_path / "c.h5", C.CacheParams(n_superpixels=8), teachers=teachers,
                          indices=[5, 2], progress=False)
    sub = DD.load_distill_data(split, cache, "frame2voxel", progress=False)
    full_cache = C.build_cache(split, tmp_path / "f.h5", C.CacheParams(n_superpixels=8), teachers=teachers,
                               progress=False)
    full = DD.load_distill_data(split, full_cache, "frame2voxel", progress=False)
    assert len(sub) == 2
    for a, b in [(sub.labels, full.labels), (sub.inputs, full.inputs), (sub.superpixels, full.superpixels),
                 (sub.sequence, full.sequence)]:
        assert torch.equal(a, b[[5, 2]])
