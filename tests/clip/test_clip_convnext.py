"""The ConvNeXt dense readout (FC-CLIP's frozen CLIP), on random weights.

The real ``convnext_large_d_320`` takes ~20 s to build with weights on one core, so its structure
and output shape are checked on the meta device (no memory, no arithmetic), and the numbers on tiny
ConvNeXt CLIPs with the same kinds of head, against two independent references: FC-CLIP's own way
of running the head (each location as a 1x1 "fake 2-D input"), and the model's image embedding,
which equals the readout when the feature map has one location.
"""
import open_clip
import pytest
import torch

from openess_lite import clip
from openess_lite.clip import convnext as CX
from openess_lite.clip import dense as D

torch.set_num_threads(1)

TEXT = dict(context_length=16, vocab_size=100, width=32, heads=2, layers=1)
# (timm_pool, timm_proj, timm_model_kwargs): the first is the head of convnext_large_d_320
# (trunk avg-pool + LayerNorm, open_clip's projection MLP); the others are the other heads
# open_clip builds around a ConvNeXt trunk: a Linear projection, the trunk's own fc as the
# projection (Linear after the pool, or a 1x1 convolution when timm does not pool), and a
# pre-logits layer (fc + tanh) before it.
HEADS = [("", "mlp", {}), ("", "linear", {}), ("avg", "", {}), ("", "", {}),
         ("avg", "", {"head_hidden_size": 48})]


def tiny_convnext_clip(pool="", proj="mlp", kwargs=None, seed=0):
    torch.manual_seed(seed)
    vision = dict(timm_model_name="convnext_atto", timm_pool=pool, timm_proj=proj, image_size=64,
                  timm_model_kwargs=kwargs or {})
    return open_clip.CLIP(embed_dim=32, vision_cfg=vision, text_cfg=TEXT).eval()


def fcclip_fake_2d_reference(visual, fmap):
    """FC-CLIP's ``visual_prediction_forward_convnext``, applied to every location: each channel
    vector becomes a (C, 1, 1) image and goes through ``trunk.head`` then ``visual.head``."""
    B, C, h, w = fmap.shape
    vectors = fmap.permute(0, 2, 3, 1).reshape(B * h * w, C, 1, 1)
    out = visual.head(visual.trunk.head(vectors)).reshape(B * h * w, -1)
    return out.reshape(B, h, w, -1).permute(0, 3, 1, 2)


def test_real_fcclip_backbone_structure_and_shape_on_meta():
    with torch.device("meta"):
        model = open_clip.create_model("convnext_large_d_320", pretrained=None, device="meta")
    vis = model.visual
    assert CX.is_timm_convnet(model) and not D.is_vit(model) and not D.is_modified_resnet(model)
    assert type(vis.trunk.head).__name__ == "NormMlpClassifierHead"
    assert isinstance(vis.trunk.head.pre_logits, torch.nn.Identity) and isinstance(vis.trunk.head.fc, torch.nn.Identity)
    assert list(dict(vis.head.named_children())) == ["mlp"]
    cfg = open_clip.get_model_config("convnext_large_d_320")["vision_cfg"]
    assert (cfg["timm_pool"], cfg["timm_proj"]) == HEADS[0][:2]      # the tiny tests use this head
    tiny = tiny_convnext_clip(*HEADS[0])
    assert type(tiny.visual.trunk.head) is type(vis.trunk.head)
    assert [type(m) for m in tiny.visual.head.modules()] == [type(m) for m in vis.head.modules()]
    with torch.no_grad():
        fmap = vis.trunk.forward_features(torch.empty(1, 3, 320, 320, device="meta"))
        feats = CX.convnext_head_per_location(vis, fmap)
    assert CX.convnext_stride(vis) == 32
    assert tuple(feats.shape) == (1, 768, 10, 10)


@pytest.mark.parametrize("pool, proj, kwargs", HEADS)
def test_dense_map_equals_the_head_run_on_each_location(pool, proj, kwargs):
    model = tiny_convnext_clip(pool, proj, kwargs)
    images = torch.rand(2, 3, 96, 128)
    feats = clip.dense_features(model, images)                # default mode for a ConvNeXt
    assert feats.shape == (2, 32, 3, 4) and feats.dtype == torch.float32
    with torch.no_grad():
        fmap = model.visual.trunk.forward_features(D.normalize_images(model, images))
        ref = fcclip_fake_2d_reference(model.visual, fmap)
    torch.testing.assert_close(feats, ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(clip.dense_features(model, images, mode="tokens"), feats)


@pytest.mark.parametrize("pool, proj, kwargs", HEADS)
def test_one_location_map_is_the_image_embedding(pool, proj, kwargs):
    # A 32x32 image gives a 1x1 map: pooling it changes nothing, so the readout must be the
    # model's own image embedding (encode_image: trunk, pool, head).
    model = tiny_convnext_clip(pool, proj, kwargs, seed=1)
    images = torch.rand(3, 3, 32, 32)
    feats = clip.dense_features(model, images)
    assert feats.shape == (3, 32, 1, 1)
    with torch.no_grad():
        embedding = model.encode_image(D.normalize_images(model, images)).reshape(3, 32)
    torch.testing.assert_close(feats[:, :, 0, 0], embedding, atol=1e-5, rtol=1e-5)


def test_sizes_round_to_the_stride_and_windows_and_logits_work():
    model = tiny_convnext_clip()
    images = torch.rand(1, 3, 100, 70)
    assert clip.dense_features(model, images).shape == (1, 32, 3, 2)   # resized to 96 x 64
    full = clip.dense_features(model, images, window=64, stride=32)
    assert full.shape == (1, 32, 100, 70) and torch.isfinite(full).all()
    text = torch.randn(5, 32)
    assert clip.dense_logits(full, text).shape == (1, 5, 100, 70)


def test_modes_without_meaning_and_attention_pools_raise():
    model = tiny_convnext_clip()
    images = torch.rand(1, 3, 64, 64)
    for mode in ("maskclip", "maskclip-value"):
        with pytest.raises(ValueError, match="no meaning for a ConvNeXt"):
            clip.dense_features(model, images, mode=mode)
    with pytest.raises(ValueError, match="has none"):
        clip.dense_features(model, images, return_keys=True)
    attention_pooled = tiny_convnext_clip("rot_attn", "")
    with pytest.raises(ValueError, match="pools with attention"):
        clip.dense_features(attention_pooled, images)
