"""Training losses at the network's own stride: the half-resolution map is what full resolution upsamples."""
import pytest
import torch
import torch.nn.functional as F

from openess_lite import distill_data as DD
from openess_lite import losses as L
from openess_lite import train as T
from openess_lite import train_config as TC
from openess_lite.models import build_event_network


@pytest.mark.parametrize("setting,shape", [("frame2voxel", (2, 5, 32, 48)), ("frame2recon", (2, 1, 32, 48)),
                                           ("frame2spike", (2, 3, 5, 32, 48))])
def test_half_resolution_map_is_what_the_full_output_upsamples(setting, shape):
    torch.manual_seed(0)
    net = build_event_network(setting, 5 if setting != "frame2recon" else 1, 8).eval()
    x = torch.randn(shape) if setting != "frame2spike" else (torch.rand(shape) < 0.2).float()
    with torch.no_grad():
        full, half = net(x), net(x, full_resolution=False)
    assert net.native_stride == 2 and half.shape[-2:] == (16, 24)
    # 32 x 48 needs no padding, so the full output is exactly the bilinear x2 of the half map
    assert torch.allclose(F.interpolate(half, size=(32, 48), mode="bilinear", align_corners=False), full, atol=1e-6)


def test_odd_sizes_crop_to_ceil_half():
    net = build_event_network("frame2voxel", 5, 8).eval()
    with torch.no_grad():
        assert net(torch.randn(1, 5, 33, 47), full_resolution=False).shape[-2:] == (17, 24)


def _toy(n=4, h=32, w=48):
    g = torch.Generator().manual_seed(0)
    sp = torch.arange(h * w).reshape(h, w) // 97 % 12
    return DD.DistillData(torch.randn(n, 5, h, w, generator=g), torch.randint(0, 3, (n, h, w), generator=g),
                         sp.expand(n, h, w).clone(), torch.randn(n, 6, 8, 12, generator=g),
                         {"dense_teacher": torch.randint(0, 3, (n, h, w), generator=g),
                          "maskclip": torch.randint(0, 3, (n, h, w), generator=g)},
                         {"dense_teacher": torch.randn(3, 7, generator=g), "maskclip": torch.randn(3, 7, generator=g)},
                         torch.zeros(n, dtype=torch.long), ["a", "b", "c"])


def test_compute_losses_at_stride_two_reads_the_native_map():
    data = _toy()
    cfg = TC.TrainConfig(method="openess", batch_size=2, feat_dim=8, f2e_dim=8, flip=False)
    model = T.build_model(cfg, data).train()
    batch = T.make_batch(data, cfg, 0)
    torch.manual_seed(1)
    got = T.compute_losses(model, batch, data, cfg)
    # by hand: the half-resolution map, label maps subsampled by 2 (BatchNorm in train mode: same batch)
    feats = model.features(batch["input"], full_resolution=False)
    sub = {k: batch[k][..., ::2, ::2] for k in ("superpixels", "pseudo_labels")}
    f2e = L.f2e_loss(model.f2e_head(feats), model.frame_head(batch["frame_features"]), sub["superpixels"])
    t2e = L.t2e_loss(model.text_head(feats), data.text_embeddings["dense_teacher"], sub["pseudo_labels"],
                     variant="official")
    assert got["f2e"].item() == pytest.approx(f2e.item(), rel=1e-5)
    assert got["t2e"].item() == pytest.approx(t2e.item(), rel=1e-5)


def test_other_loss_strides_still_pool_the_full_map():
    data = _toy()
    cfg = TC.TrainConfig(method="f2e_only", batch_size=2, feat_dim=8, f2e_dim=8, flip=False, loss_stride=4)
    model = T.build_model(cfg, data).train()
    batch = T.make_batch(data, cfg, 0)
    got = T.compute_losses(model, batch, data, cfg)["f2e"]
    feats = F.avg_pool2d(model.features(batch["input"]), 4, ceil_mode=True)
    want = L.f2e_loss(model.f2e_head(feats), model.frame_head(batch["frame_features"]),
                      batch["superpixels"][..., ::4, ::4])
    assert got.item() == pytest.approx(want.item(), rel=1e-5)
