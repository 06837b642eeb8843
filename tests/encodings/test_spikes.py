"""Spike tests: rate coding converges to the intensities; LIF dynamics and surrogate gradients."""
import pytest
import torch

from openess_lite.encodings import poisson_encode, spike_rates
from openess_lite.models import LIF, spike_fn


def test_poisson_rates_converge_to_intensities():
    g = torch.Generator().manual_seed(0)
    x = torch.linspace(-1, 1, 41)
    spikes = poisson_encode(x, 4000, generator=g)
    assert spikes.shape == (4000, 41)
    assert set(spikes.unique().tolist()) <= {-1.0, 0.0, 1.0}
    # sign(x)·Bernoulli(|x|) has std <= 0.5 per step: 5 sigma over 4000 steps is 0.04
    assert (spike_rates(spikes) - x).abs().max() < 0.04
    # and the error shrinks with T (law of large numbers)
    short = (spike_rates(poisson_encode(x, 40, generator=g)) - x).abs().mean()
    long = (spike_rates(spikes) - x).abs().mean()
    assert long < short


def test_poisson_extremes_and_signs():
    x = torch.tensor([0.0, 1.0, -1.0, 2.5])
    s = poisson_encode(x, 50, generator=torch.Generator().manual_seed(1))
    assert (s[:, 0] == 0).all() and (s[:, 1] == 1).all() and (s[:, 2] == -1).all()
    assert (s[:, 3] == 1).all()                      # clamped: fires every step


def test_poisson_bad_inputs():
    with pytest.raises(ValueError, match="num_steps must be a positive integer"):
        poisson_encode(torch.zeros(3), 0)
    with pytest.raises(ValueError, match="expects \\|x\\| <= 1"):
        poisson_encode(torch.tensor([1.5]), 5, clamp=False)
    with pytest.raises(ValueError, match="NaN"):
        poisson_encode(torch.tensor([float("nan")]), 5)


def test_lif_matches_hand_simulation():
    beta, thr = 0.9, 1.0
    inputs = torch.tensor([0.6, 0.6, 0.6, 0.0, 1.5, 0.2])
    spikes, _ = LIF(beta=beta, threshold=thr).run(inputs[:, None])
    mem, expected = 0.0, []
    for i in inputs.tolist():                         # mem = beta*mem + input; fire at >= thr; soft reset
        mem = beta * mem + i
        s = 1.0 if mem >= thr else 0.0
        mem -= s * thr
        expected.append(s)
    assert spikes[:, 0].tolist() == expected


def test_lif_rate_grows_with_input():
    lif = LIF(beta=1.0)
    currents = torch.tensor([0.0, 0.1, 0.25, 0.5, 1.0])
    spikes, _ = lif.run(currents.expand(200, 5))
    rates = spike_rates(spikes)
    # with no leak and soft reset, the rate is the input current (up to one spike of rounding)
    assert torch.allclose(rates, currents, atol=1 / 200 + 1e-6)


def test_surrogate_gradient_flows_where_a_step_has_none():
    u = torch.tensor([-0.1, 0.5, -2.0, 0.05], requires_grad=True)
    spike_fn(u, 0.3).sum().backward()
    # triangle 0.3 * max(0, 1 - |u|): nonzero near threshold, zero far away
    assert torch.allclose(u.grad, torch.tensor([0.27, 0.15, 0.0, 0.285]))
    # a hard step has zero gradient everywhere (autograd gives none through a comparison)
    v = torch.tensor([-0.1, 0.5], requires_grad=True)
    assert not (v >= 0).float().requires_grad


def test_gradients_reach_the_weights_through_time():
    torch.manual_seed(0)
    layer = torch.nn.Linear(4, 3)
    torch.nn.init.uniform_(layer.weight, 0.0, 0.4)   # drive the membranes into the surrogate's reach
    lif = LIF(beta=0.95)
    x = torch.rand(10, 2, 4)
    mem, total = None, 0.0
    for t in range(10):
        s, mem = lif(layer(x[t]), mem)
        total = total + s.sum()
    total.backward()
    assert layer.weight.grad is not None and layer.weight.grad.abs().sum() > 0


def test_lif_bad_parameters():
    with pytest.raises(ValueError, match="beta"):
        LIF(beta=0.0)
    with pytest.raises(ValueError, match="threshold"):
        LIF(threshold=-1)
