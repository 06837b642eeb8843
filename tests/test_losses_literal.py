"""The paper's literal loss forms (Eq. 4: F2E without the positive in its denominator; Eq. 6: T2E
over negatives only) against slow loops, next to the forms training uses."""
import math

import pytest
import torch

from openess_lite import losses as L


def _pooled_unit(event_feats, frame_feats, superpixels):
    """Per-superpixel means (boolean-mask loop, float64), L2-normalised."""
    ev, fr = [], []
    for b in range(event_feats.shape[0]):
        for k in superpixels[b].unique().tolist():
            m = superpixels[b] == k
            ev.append(event_feats[b][:, m].double().mean(1))
            fr.append(frame_feats[b][:, m].double().mean(1))
    return [e / e.norm() for e in ev], [f / f.norm() for f in fr]


def slow_f2e(event_feats, frame_feats, superpixels, tau, literal):
    ev, fr = _pooled_unit(event_feats, frame_feats, superpixels)
    total = 0.0
    for k in range(len(ev)):
        sims = [float(ev[k] @ fr[j]) / tau for j in range(len(fr))]
        den = sum(math.exp(s) for j, s in enumerate(sims) if not (literal and j == k))
        total += -(sims[k] - math.log(den))
    return total / len(ev)


def slow_t2e(event_feats, text, labels, tau, literal, positives="sum"):
    D = event_feats.shape[1]
    x = event_feats.double().permute(0, 2, 3, 1).reshape(-1, D)
    y = labels.reshape(-1).tolist()
    x = x / x.norm(dim=1, keepdim=True)
    t = text.double() / text.double().norm(dim=1, keepdim=True)
    terms = []
    for q in sorted(set(y)):
        s = (x @ t[q] / tau).tolist()
        pos = [v for v, c in zip(s, y) if c == q]
        neg = [v for v, c in zip(s, y) if c != q]
        if literal and not neg:
            continue
        den = sum(math.exp(v) for v in (neg if literal else s))
        if positives == "sum":
            terms.append(-math.log(sum(math.exp(v) for v in pos) / den))
        else:
            terms.append(-sum(v - math.log(den) for v in pos) / len(pos))
    return sum(terms) / len(terms)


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
        assert got == pytest.approx(slow_f2e(ev, fr, sp, tau, literal=denominator == "negatives"), rel=1e-4)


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
    got = L.t2e_loss(ev, text, labels, tau=0.1, positives=positives, denominator=denominator).item()
    want = slow_t2e(ev, text, labels, 0.1, literal=denominator == "negatives", positives=positives)
    assert got == pytest.approx(want, rel=1e-4)


def test_eq6_leaves_out_a_class_without_negatives_and_can_go_below_zero():
    ev = torch.randn(1, 4, 3, 3)
    text = torch.randn(3, 4)
    one_class = torch.zeros(1, 3, 3, dtype=torch.long)                # every pixel is class 0
    assert L.t2e_loss(ev, text, one_class, denominator="negatives").item() == 0.0
    # pixels aligned with their class's text embedding: Eq. 6 is far below 0, the softmax form >= 0
    text = torch.eye(4)[:2]
    labels = torch.tensor([[[0, 1]]])
    feats = torch.eye(4)[:2].T.reshape(1, 4, 1, 2)
    assert L.t2e_loss(feats, text, labels, tau=0.07, denominator="negatives").item() < -10
    assert L.t2e_loss(feats, text, labels, tau=0.07, denominator="all").item() >= 0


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
    out = L.OpenESSLoss(alpha=0.5, f2e_denominator="negatives", t2e_denominator="negatives")(
        ev, fr, sp, ev, text, labels)
    assert out["f2e"].item() == pytest.approx(L.f2e_loss(ev, fr, sp, denominator="negatives").item(), rel=1e-6)
    assert out["t2e"].item() == pytest.approx(L.t2e_loss(ev, text, labels, denominator="negatives").item(), rel=1e-6)
