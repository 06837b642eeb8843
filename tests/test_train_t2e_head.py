"""Training's T2E through the folded text head equals T2E on the text head's CLIP-wide map.

``ProjectionHead.cosine_scores`` computes the pixel-class cosines from the event network's own
features (the dot products through ``T W``, the length through the Gram matrix ``W^T W``), and
``train.compute_losses`` feeds them to ``losses.t2e_loss_from_logits``. The reference is the
unfolded computation: ``losses.t2e_loss`` on ``text_head(feats)`` (a ``D``-channel map). Values and
gradients must agree at float32 tolerance, for every form of T2E, and no ``D``-channel tensor may
be kept for the backward pass (the point of the fold: memory).
"""
import types

import pytest
import torch
import torch.nn.functional as F

from openess_lite import losses as L
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.models import EventSegModel, ModelConfig
from openess_lite.models.heads import ProjectionHead

TOL = dict(rtol=1e-5, atol=1e-5)   # float32: the two orders of summation differ in the last bits
FORMS = [dict(variant="official"), dict(variant="paper", denominator="all", positives="sum"),
         dict(variant="paper", denominator="negatives", positives="sum"),
         dict(variant="paper", denominator="all", positives="each")]


def _inputs(seed=0, B=2, F_in=8, D=32, C=5, H=6, W=7):
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    head = ProjectionHead(F_in, D)
    feats = torch.randn(B, F_in, H, W, generator=g, requires_grad=True)
    text = torch.randn(C, D, generator=g) * 3.0                       # any scale: normalised inside
    labels = torch.randint(0, C, (B, H, W), generator=g)
    labels[0, 0, :3] = 255                                             # some ignored pixels
    return head, feats, text, labels


def _grads(loss, tensors):
    return torch.autograd.grad(loss, tensors)


def test_cosine_scores_equal_the_normalised_projection_values_and_gradients():
    head, feats, text, _ = _inputs()
    reference = torch.einsum("bdhw,cd->bchw", F.normalize(head(feats), dim=1), F.normalize(text, dim=1))
    folded = head.cosine_scores(feats, text)
    torch.testing.assert_close(folded, reference, **TOL)
    upstream = torch.randn_like(reference)
    params = [feats, head.proj.weight, head.proj.bias]
    for a, b in zip(_grads((folded * upstream).sum(), params), _grads((reference * upstream).sum(), params)):
        torch.testing.assert_close(a, b, **TOL)


@pytest.mark.parametrize("form", FORMS, ids=lambda f: "-".join(f.values()))
@pytest.mark.parametrize("masked", [False, True])
def test_t2e_from_folded_logits_equals_t2e_on_the_wide_map(form, masked):
    head, feats, text, labels = _inputs(seed=1)
    tau = 0.07
    mask = (torch.arange(labels.numel()).reshape(labels.shape) % 3 > 0) if masked else None
    wide = L.t2e_loss(head(feats), text, labels, tau=tau, event_mask=mask, **form)
    folded = L.t2e_loss_from_logits(head.cosine_scores(feats, text) / tau, labels, event_mask=mask, **form)
    torch.testing.assert_close(folded, wide, **TOL)
    params = [feats, head.proj.weight, head.proj.bias]
    for a, b in zip(_grads(folded, params), _grads(wide, params)):
        torch.testing.assert_close(a, b, **TOL)


def test_a_head_that_is_not_linear_computes_the_wide_map_instead():
    torch.manual_seed(2)
    head = ProjectionHead(8, 32, hidden_channels=16).eval()
    feats, text = torch.randn(2, 8, 5, 6), torch.randn(4, 32)
    assert not head.is_linear
    expected = torch.einsum("bdhw,cd->bchw", F.normalize(head(feats), dim=1), F.normalize(text, dim=1))
    torch.testing.assert_close(head.cosine_scores(feats, text), expected, **TOL)
    with pytest.raises(ValueError, match="only a linear head"):
        head.fold_text(text)


def test_a_zero_length_projection_scores_zero_without_nan_gradients():
    head, feats, text, _ = _inputs(seed=3)
    with torch.no_grad():                              # W f + b = 0 at every pixel: F.normalize gives 0
        head.proj.weight.zero_()
        head.proj.bias.zero_()
    scores = head.cosine_scores(feats, text)
    assert torch.equal(scores, torch.zeros_like(scores))
    for g in _grads(scores.sum(), [feats, head.proj.weight, head.proj.bias]):
        assert torch.isfinite(g).all()


def _toy_step(text_dim=48, seed=4):
    g = torch.Generator().manual_seed(seed)
    B, H, W, C = 2, 16, 24, 6
    cfg = TC.TrainConfig(method="openess", feat_dim=8, network_kwargs={"base": 4, "levels": 2})
    torch.manual_seed(seed)
    model = EventSegModel(ModelConfig("frame2voxel", 5, 10, text_dim, C, cfg.feat_dim, cfg.f2e_dim,
                                      cfg.network_kwargs)).train()
    data = types.SimpleNamespace(text_embeddings={cfg.text_role: torch.randn(C, text_dim, generator=g)})
    batch = {"input": torch.randn(B, 5, H, W, generator=g),
             "superpixels": (torch.arange(H * W).reshape(H, W) // 37).expand(B, H, W).clone(),
             "frame_features": torch.randn(B, 10, H // 4, W // 4, generator=g),
             "labels": torch.randint(0, C, (B, H, W), generator=g),
             "pseudo_labels": torch.randint(0, C, (B, H, W), generator=g),
             "event_mask": torch.ones(B, H, W, dtype=torch.bool)}
    return model, batch, data, cfg


def _unfolded_losses(model, batch, data, cfg):
    """One OpenESS step's losses, T2E on the text head's full text_dim-wide map (the pre-fold code)."""
    feats = model.features(batch["input"], full_resolution=False)
    sp, pl = batch["superpixels"][..., ::2, ::2], batch["pseudo_labels"][..., ::2, ::2]
    f2e = L.f2e_loss(model.f2e_head(feats), model.frame_head(batch["frame_features"]), sp, tau=cfg.tau_f2e)
    t2e = L.t2e_loss(model.text_head(feats), data.text_embeddings[cfg.text_role], pl, tau=cfg.tau_t2e,
                     variant=cfg.t2e_variant)
    return {"f2e": f2e, "t2e": t2e, "loss": f2e + cfg.alpha * t2e}


def test_compute_losses_equals_the_unfolded_step_values_and_every_gradient():
    model, batch, data, cfg = _toy_step()
    ours = T.compute_losses(model, batch, data, cfg)
    reference = _unfolded_losses(model, batch, data, cfg)
    for key in ("f2e", "t2e", "loss"):
        torch.testing.assert_close(ours[key], reference[key], **TOL)
    names, params = zip(*[(n, p) for n, p in model.named_parameters() if not n.startswith("classifier.")])
    for name, a, b in zip(names, _grads(ours["loss"], params), _grads(reference["loss"], params)):
        torch.testing.assert_close(a, b, **TOL, msg=lambda m, name=name: f"{name}: {m}")


def test_training_keeps_no_text_dim_wide_tensor_for_the_backward_pass():
    text_dim = 48                                      # wider than every other map of the toy model
    model, batch, data, cfg = _toy_step(text_dim)
    widths = []

    def pack(t):
        if t.ndim == 4:
            widths.append(t.shape[1])
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        T.compute_losses(model, batch, data, cfg)["loss"].backward()
    assert widths and text_dim not in widths
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):   # the check can fail: the wide map is kept
        _unfolded_losses(model, batch, data, cfg)["loss"].backward()
    assert text_dim in widths
