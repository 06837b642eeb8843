"""The paper's literal loss forms (Eq. 4: F2E without the positive in its denominator; Eq. 6: T2E
over negatives only) against the slow references, next to the forms training uses."""
import pytest
import torch

from openess_lite import losses as L


def _inputs(seed, B=2, D=6, H=8, W=10, M=5, C=4):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(B, D, H, W, generator=g), torch.randn(B, D, H, W, generator=g),
            torch.randint(0, M, (B, H, W), generator=g), torch.randn(C, D, generator=g),
            torch.randint(0, C, (B, H, W), generator=g))


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("denominator", ["all", "negatives"])
def test_f2e_forms_equal_slow_loops(seed, denominator):
    ev, fr, sp, _, _ = _inputs(seed)
    for tau in (0.07, 0.5):
        got = L.f2e_loss(ev, fr, sp, tau=tau, denominator=denominator).item()
        assert got == pytest.approx(L.f2e_loss_reference(ev, fr, sp, tau, denominator=denominator), rel=1e-4)


def test_eq4_and_infonce_differ_by_the_positive_in_the_denominator():
    # per row, InfoNCE = log(1 + exp(Eq.4 term)); with two superpixels both rows are mirror images
    ev, fr = torch.randn(1, 3, 1, 2), torch.randn(1, 3, 1, 2)
    sp = torch.tensor([[[0, 1]]])
    _, det = L.f2e_loss(ev, fr, sp, tau=0.3, return_details=True)
    s = det["logits"].double()
    rows = [-(s[k, k] - s[k, 1 - k]) for k in range(2)]            # Eq. 4: one negative per row
    lit = L.f2e_loss(ev, fr, sp, tau=0.3, denominator="negatives").item()
    inf = L.f2e_loss(ev, fr, sp, tau=0.3).item()
    assert lit == pytest.approx(float(sum(rows) / 2), rel=1e-5)
    assert inf == pytest.approx(float(sum(torch.log1p(torch.exp(r)) for r in rows) / 2), rel=1e-5)


def test_eq4_pull_on_the_positive_never_fades():
    # d(Eq. 4)/d s_kk = -1/M whatever the margin; InfoNCE's pull -(1 - softmax_kk)/M fades to 0
    s = torch.tensor([[30.0, 0.0], [0.0, 30.0]], requires_grad=True)
    lit = -(s.diagonal() - torch.logsumexp(s.masked_fill(torch.eye(2, dtype=torch.bool), float("-inf")), 1)).mean()
    lit.backward()
    assert s.grad.diagonal().tolist() == pytest.approx([-0.5, -0.5])


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("positives", ["sum", "each"])
@pytest.mark.parametrize("denominator", ["all", "negatives"])
def test_t2e_paper_forms_equal_slow_loops(seed, positives, denominator):
    ev, _, _, text, labels = _inputs(seed)
    got = L.t2e_loss(ev, text, labels, tau=0.1, variant="paper", positives=positives, denominator=denominator).item()
    want = L.t2e_paper_reference(ev, text, labels, 0.1, denominator=denominator, positives=positives)
    assert got == pytest.approx(want, rel=1e-4)


def test_eq6_leaves_out_a_class_without_negatives_and_can_go_below_zero():
    ev = torch.randn(1, 4, 3, 3)
    text = torch.randn(3, 4)
    one_class = torch.zeros(1, 3, 3, dtype=torch.long)                # every pixel is class 0
    assert L.t2e_loss(ev, text, one_class, variant="paper", denominator="negatives").item() == 0.0
    # pixels aligned with their class's text embedding: Eq. 6 is far below 0, the softmax form >= 0
    text = torch.eye(4)[:2]
    labels = torch.tensor([[[0, 1]]])
    feats = torch.eye(4)[:2].T.reshape(1, 4, 1, 2)
    assert L.t2e_loss(feats, text, labels, tau=0.07, variant="paper", denominator="negatives").item() < -10
    assert L.t2e_loss(feats, text, labels, tau=0.07, variant="paper", denominator="all").item() >= 0


def test_official_variant_has_no_pixel_denominator_and_bad_names_raise():
    ev, fr, sp, text, labels = _inputs(0)
    with pytest.raises(ValueError, match="Eq. 6"):
        L.t2e_loss(ev, text, labels, variant="official", denominator="negatives")
    with pytest.raises(ValueError, match="denominator"):
        L.f2e_loss(ev, fr, sp, denominator="positives")
    with pytest.raises(ValueError, match="denominator"):
        L.OpenESSLoss(t2e_denominator="none")


def test_openess_loss_passes_the_literal_forms_on():
    ev, fr, sp, text, labels = _inputs(1)
    out = L.OpenESSLoss(alpha=0.5, t2e_variant="paper", f2e_denominator="negatives", t2e_denominator="negatives")(
        ev, fr, sp, ev, text, labels)
    assert out["f2e"].item() == pytest.approx(L.f2e_loss(ev, fr, sp, denominator="negatives").item(), rel=1e-6)
    assert out["t2e"].item() == pytest.approx(L.t2e_loss(ev, text, labels, variant="paper", denominator="negatives").item(),
                                               rel=1e-6)
