"""Shapes and gradient flow of the three event networks."""
import pytest
import torch

from openess_lite.models import SETTINGS, build_event_network


INPUTS = {  # setting -> (in_channels, input maker)
    "frame2voxel": (5, lambda b, h, w: torch.randn(b, 5, h, w)),
    "frame2recon": (1, lambda b, h, w: torch.rand(b, 1, h, w)),
    "frame2spike": (5, lambda b, h, w: (torch.rand(b, 3, 5, h, w) < 0.3).float()),
}


@pytest.mark.parametrize("setting", SETTINGS)
@pytest.mark.parametrize("hw", [(32, 48), (37, 50)])  # the second is not a multiple of 8
def test_features_at_input_resolution(setting, hw):
    torch.manual_seed(0)
    c, make = INPUTS[setting]
    net = build_event_network(setting, c, feat_dim=12)
    y = net(make(2, *hw))
    assert y.shape == (2, 12) + hw
    assert torch.isfinite(y).all()


@pytest.mark.parametrize("setting", SETTINGS)
def test_gradient_reaches_first_layer(setting):
    torch.manual_seed(0)
    c, make = INPUTS[setting]
    net = build_event_network(setting, c, feat_dim=8)
    x = make(2, 32, 32)
    if setting == "frame2spike":
        x = x * 3.0  # strong input so the first layer surely fires (surrogate gradient non-zero)
    net(x).square().mean().backward()
    first = next(m for m in net.modules() if isinstance(m, torch.nn.Conv2d))
    assert first.weight.grad is not None and first.weight.grad.abs().sum() > 0
    # and every parameter receives a gradient
    missing = [n for n, p in net.named_parameters() if p.grad is None]
    assert not missing, missing


def test_output_depends_on_each_pixel_region():
    # a change in one corner of the input changes features near that corner (receptive field)
    torch.manual_seed(0)
    net = build_event_network("frame2voxel", 5, 8).eval()
    x = torch.zeros(1, 5, 32, 32)
    x2 = x.clone()
    x2[0, :, :4, :4] = 1.0
    with torch.no_grad():
        d = (net(x2) - net(x)).abs().sum(1)[0]
    assert d[:4, :4].sum() > 0


def test_spiking_analog_input_equals_repeated_spikes():
    torch.manual_seed(0)
    net = build_event_network("frame2spike", 2, 4, time_steps=3).eval()
    x = torch.rand(1, 2, 16, 16) * 2
    with torch.no_grad():
        a = net(x)
        b = net(x.unsqueeze(1).repeat(1, 3, 1, 1, 1))
    torch.testing.assert_close(a, b)


def test_bad_inputs():
    with pytest.raises(ValueError, match="unknown setting"):
        build_event_network("frame2pixels", 5, 8)
    with pytest.raises(ValueError, match="voxel grids"):
        build_event_network("frame2voxel", 5, 8)(torch.zeros(1, 3, 16, 16))
    with pytest.raises(ValueError, match="reconstructions"):
        build_event_network("frame2recon", 1, 8)(torch.zeros(1, 16, 16))
    with pytest.raises(ValueError, match="spikes"):
        build_event_network("frame2spike", 5, 8)(torch.zeros(1, 2, 4, 16, 16))
    with pytest.raises(ValueError, match="in_channels"):
        build_event_network("frame2voxel", 0, 8)
