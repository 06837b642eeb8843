"""MaskCLIP densification on randomly initialised open_clip ViT-B-16 and RN50 (and the tiny teachers)."""
import open_clip
import pytest
import torch
import torch.nn.functional as F

from openess_lite.clip import dense as D
from openess_lite.clip.teacher import build_teacher, crop_size


@pytest.fixture(scope="module")
def vit_b16():
    torch.manual_seed(0)
    return open_clip.create_model("ViT-B-16").eval()


@pytest.fixture(scope="module")
def rn50():
    torch.manual_seed(0)
    return open_clip.create_model("RN50").eval()


@pytest.fixture(scope="module")
def tiny_dense():
    return build_teacher("openess-synthetic-dense", seed=1)[0].eval()


def test_vit_b16_shapes_any_size(vit_b16):
    x = torch.rand(2, 3, 32, 48)
    for mode in D.MODES:
        f = D.dense_features(vit_b16, x, mode=mode)
        assert f.shape == (2, 512, 2, 3), mode
        assert torch.isfinite(f).all()
    f, k = D.dense_features(vit_b16, x, return_keys=True)
    assert k.shape == (2, 768, 2, 3)


def test_rn50_shapes_and_v_c_projection(rn50):
    x = torch.rand(1, 3, 64, 96)
    f = D.dense_features(rn50, x)
    assert f.shape == (1, 1024, 2, 3)
    # independent computation: the trunk, then v_proj and c_proj applied location by location
    vis = rn50.visual
    with torch.no_grad():
        h = D.normalize_images(rn50, x)
        h = vis.layer4(vis.layer3(vis.layer2(vis.layer1(vis.stem(h)))))
        for i in range(2):
            for j in range(3):
                ref = vis.attnpool.c_proj(vis.attnpool.v_proj(h[0, :, i, j]))
                assert torch.allclose(f[0, :, i, j], ref, atol=1e-4)
    with pytest.raises(ValueError, match="ModifiedResNet"):
        D.dense_features(rn50, x, mode="tokens")


def test_value_path_equals_attention_with_one_token(vit_b16):
    block = vit_b16.visual.transformer.resblocks[-1]
    x = torch.randn(3, 1, 768)
    with torch.no_grad():
        # with a single token, softmax attention gives weight 1 to the token itself
        assert torch.allclose(D.value_path(block, x, residual_mlp=True), block(x), atol=1e-4)
        attn_out = block.attention(q_x=block.ln_1(x))
        assert torch.allclose(D.value_path(block, x, residual_mlp=False), attn_out, atol=1e-4)
        # with several tokens the two differ: that difference is MaskCLIP's point
        x2 = torch.randn(1, 5, 768)
        assert not torch.allclose(D.value_path(block, x2), block(x2), atol=1e-3)


def test_pos_embed_interpolation():
    pe = torch.randn(1 + 4 * 4, 8)
    assert D.interpolate_pos_embed(pe, (4, 4), (4, 4)) is pe
    out = D.interpolate_pos_embed(pe, (4, 4), (6, 2))
    assert out.shape == (1 + 12, 8)
    assert torch.equal(out[0], pe[0])  # class position kept
    const = torch.cat([torch.zeros(1, 3), torch.ones(16, 3) * 2.5])
    assert torch.allclose(D.interpolate_pos_embed(const, (4, 4), (7, 5))[1:], torch.full((35, 3), 2.5), atol=1e-5)
    with pytest.raises(ValueError, match="rows"):
        D.interpolate_pos_embed(pe, (3, 3), (4, 4))


def test_tokens_readout_of_avg_pooled_vit_averages_to_image_embedding(tiny_dense):
    # For an average-pooled ViT the image embedding IS the mean of the projected patch tokens:
    # this is why its patch tokens can be read out directly.
    size = crop_size("openess-synthetic-dense")                 # the tower's input: its own patch grid
    x = torch.rand(2, 3, size, size)
    with torch.no_grad():
        f = D.dense_features(tiny_dense, x, mode="tokens")
        img = tiny_dense.encode_image(D.normalize_images(tiny_dense, x))
    assert f.shape == (2, 128, size // 8, size // 8)
    assert torch.allclose(f.mean(dim=(2, 3)), img, atol=1e-4)


def test_sliding_window_over_the_whole_image_equals_one_pass(tiny_dense):
    size = crop_size("openess-synthetic-dense")                 # one window the tower's own size
    x = torch.rand(1, 3, size, size)
    whole = D.upsample_to(D.dense_features(tiny_dense, x, mode="tokens"), (size, size))
    slid = D.dense_features(tiny_dense, x, mode="tokens", window=size, stride=size)
    assert slid.shape == (1, 128, size, size)
    assert torch.allclose(whole, slid, atol=1e-4)
    many = D.dense_features(tiny_dense, torch.rand(2, 3, 40, 56), mode="maskclip", window=24, stride=8)
    assert many.shape == (2, 128, 40, 56) and torch.isfinite(many).all()


def test_window_starts_cover_the_image():
    assert D.window_starts(112, 48, 12) == [0, 12, 24, 36, 48, 60, 64]
    assert D.window_starts(40, 48, 12) == [0]


def test_logits_pseudo_labels_and_maskclip_plus():
    torch.manual_seed(0)
    text = F.normalize(torch.randn(3, 16), dim=1)
    # features built from the text embeddings: pixel (i, j) is class (i + j) % 2 (class 2 never)
    cls = torch.tensor([[(i + j) % 2 for j in range(5)] for i in range(4)])
    feats = text[cls].permute(2, 0, 1)[None] * 3.0
    logits = D.dense_logits(feats, text)
    assert logits.shape == (1, 3, 4, 5)
    assert torch.allclose(logits.amax(1), torch.full((1, 4, 5), 100.0), atol=1e-3)  # cosine 1 x 100
    lab = D.pseudo_labels(logits, size=(8, 10))
    assert lab.shape == (1, 8, 10) and lab.dtype == torch.uint8
    assert torch.equal(lab[0, ::2, ::2], cls.to(torch.uint8))
    den = D.dense_logits(feats, text, prompt_denoise=0.5)
    assert (den[:, 2] == -100).all() and torch.equal(den[:, :2], logits[:, :2])
    keys = torch.randn(1, 7, 4, 5)
    # temperature 1: probabilities stay below 1, so every pixel is smoothed
    ks = D.dense_logits(feats, text, temperature=1.0, keys=keys, key_smoothing=1.0)
    assert ks.shape == (1, 3, 4, 5)
    p = D.dense_logits(feats, text, temperature=1.0).softmax(1).flatten(2)[0].T
    k = F.normalize(keys.flatten(2)[0].T, dim=1)
    assert torch.allclose(ks.flatten(2)[0].T, (k @ k.T) @ p, atol=1e-5)
    with pytest.raises(ValueError, match="keys"):
        D.dense_logits(feats, text, key_smoothing=1.0)
    with pytest.raises(ValueError, match="text_embeddings"):
        D.dense_logits(feats, torch.randn(3, 15))


def test_image_scores_shape():
    s = D.image_scores(torch.randn(2, 16, 3, 3), torch.randn(4, 16))
    assert s.shape == (2, 4) and (s.abs() <= 1 + 1e-6).all()


@pytest.mark.parametrize("bad, match", [
    (torch.rand(1, 1, 32, 32), r"\(B, 3, H, W\)"),
    (torch.zeros(1, 3, 32, 32, dtype=torch.uint8), "floating point"),
    ("image", "float tensor"),
])
def test_bad_images_raise(tiny_dense, bad, match):
    with pytest.raises(ValueError, match=match):
        D.dense_features(tiny_dense, bad)


def test_bad_mode_and_non_multiple_size(tiny_dense):
    with pytest.raises(ValueError, match="mode"):
        D.dense_features(tiny_dense, torch.rand(1, 3, 48, 48), mode="attention")
    # a size that is no multiple of the patch is resized down to one
    assert D.dense_features(tiny_dense, torch.rand(1, 3, 50, 61)).shape == (1, 128, 6, 7)
