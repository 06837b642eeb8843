"""The fast zero-shot path (:meth:`EventSegModel.class_scores`) against the full-resolution one.

Reference, computed the slow way: the network's full-resolution features, the text head's 1x1 conv
on every full-resolution pixel, then the dot product with each normalised text embedding. The fast
path folds head and text into one conv on the half-resolution map and upsamples the class scores.
"""
import pytest
import torch
import torch.nn.functional as F

from openess_lite.evaluate import predict_zero_shot
from openess_lite.models.event_seg import PointwiseConv, channel_argmax, pointwise_weights

from tiny_event_seg import INPUTS, model_and_text


@pytest.mark.parametrize("setting", sorted(INPUTS))
@pytest.mark.parametrize("hw", [(44, 64), (37, 50)])  # the second is padded by the network
def test_class_scores_equal_the_full_resolution_head(setting, hw):
    model, text = model_and_text(setting)
    x = INPUTS[setting](2, *hw)
    with torch.no_grad():
        full = model.features(x)                                       # (B, feat_dim, H, W)
        reference = torch.einsum("bdhw,cd->bchw", model.text_head.proj(full), F.normalize(text, dim=1))
        fast = model.class_scores(x, text)
    assert fast.shape == reference.shape == (2, 7) + hw
    scale = reference.abs().max()
    assert (fast - reference).abs().max() <= 1e-5 * scale
    # predictions: identical wherever the two best classes are not tied within rounding
    top2 = reference.topk(2, dim=1).values
    clear = (top2[:, 0] - top2[:, 1]) > 1e-4 * scale
    pred_fast = model.predict_zero_shot(x, text)
    with torch.no_grad():
        pred_full = predict_zero_shot(model(x), text)
    assert clear.float().mean() > 0.95
    assert torch.equal(pred_fast[clear], pred_full[clear])


def test_hidden_layer_text_head_falls_back_to_cosines():
    model, text = model_and_text("frame2voxel")
    model.text_head.proj = torch.nn.Sequential(torch.nn.Conv2d(24, 8, 1), torch.nn.ReLU(), torch.nn.Conv2d(8, 32, 1))
    x = torch.randn(1, 5, 32, 48)
    with torch.no_grad():
        expected = torch.einsum("bdhw,cd->bchw", model(x), F.normalize(text, dim=1))
        assert torch.allclose(model.class_scores(x, text), expected)


def test_channel_argmax_is_torch_argmax_first_maximum_on_ties():
    g = torch.Generator().manual_seed(0)
    scores = torch.randint(0, 4, (3, 6, 9, 11), generator=g).float()  # many ties
    assert torch.equal(channel_argmax(scores), scores.argmax(dim=1))
    assert torch.equal(channel_argmax(scores[:, :1]), torch.zeros(3, 9, 11, dtype=torch.long))
    channels_last = scores.contiguous(memory_format=torch.channels_last)     # the reduction path
    assert torch.equal(channel_argmax(channels_last), scores.argmax(dim=1))


def test_pointwise_linear_channels_last_is_the_conv():
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(6, 4, 1)
    x = torch.randn(2, 6, 5, 7).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        out = PointwiseConv(conv)(x)
        assert torch.allclose(out, conv(x.contiguous()), atol=1e-6)
    assert out.is_contiguous(memory_format=torch.channels_last)   # stays in the layout it came in


def test_pointwise_weights_of_both_layer_forms():
    conv = torch.nn.Conv2d(6, 4, 1, bias=False)
    w, b = pointwise_weights(conv)
    assert w.shape == (4, 6) and torch.equal(b, torch.zeros(4))
    w2, _ = pointwise_weights(PointwiseConv(conv))
    assert torch.equal(w, w2)
    with pytest.raises(ValueError, match="1x1 convolution"):
        pointwise_weights(torch.nn.Conv2d(6, 4, 3))


@pytest.mark.parametrize("setting", ["frame2voxel", "frame2recon"])
def test_prediction_layer_folds_into_the_text_scores(setting):
    """Networks with a ``trunk`` and a 1x1 ``pred``: the fast path never runs ``pred`` itself."""
    model, text = model_and_text(setting)
    calls = []
    model.backbone.pred.register_forward_hook(lambda *a: calls.append(1))
    x = INPUTS[setting](1, 44, 64)
    with torch.no_grad():
        fast = model.class_scores(x, text)
        half = model.backbone.pred(model.backbone.trunk(x))  # of the padded input: crop to compare
    assert calls == [1]                                      # only the reference call above
    assert torch.allclose(model.features(x, full_resolution=False), half[..., :22, :32], atol=1e-6)
    assert fast.shape == (1, 7, 44, 64)


@pytest.mark.parametrize("setting", sorted(INPUTS))
def test_for_inference_folds_batchnorm_without_changing_the_map(setting):
    model, text = model_and_text(setting)
    fused = model.for_inference()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.backbone.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.backbone.modules())  # a copy
    x = INPUTS[setting](2, 37, 50)
    with torch.no_grad():
        ref, out = model.class_scores(x, text), fused.class_scores(x, text)
    scale = ref.abs().max()
    assert (out - ref).abs().max() <= 1e-4 * scale
    top2 = ref.topk(2, dim=1).values
    clear = (top2[:, 0] - top2[:, 1]) > 1e-3 * scale
    assert torch.equal(fused.predict_zero_shot(x, text)[clear], model.predict_zero_shot(x, text)[clear])


def test_pointwise_conv_is_the_conv_it_replaces():
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(6, 4, 1)
    x = torch.randn(2, 6, 5, 7)
    with torch.no_grad():
        assert torch.allclose(PointwiseConv(conv)(x), conv(x), atol=1e-6)
    assert not PointwiseConv.can_replace(torch.nn.Conv2d(6, 4, 3))
    assert not PointwiseConv.can_replace(torch.nn.Conv2d(6, 4, 1, stride=2))

