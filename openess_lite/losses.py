r"""The two OpenESS training losses: frame-to-event (F2E) and text-to-event (T2E).

Notation (shapes are per batch; ``B`` samples of ``H x W`` event pixels):

- ``event_feats``  :math:`F^{evt}` (B, D, H, W): the event network's features after a projection
  head (:mod:`openess_lite.models.heads`).
- ``frame_feats``  :math:`F^{img}` (B, D, H, W), or (B, D, h, w) resized here: the frozen frame
  teacher's features after its own projection head.
- ``superpixels`` (B, H, W) long: per-sample superpixel ids (:func:`openess_lite.superpixels.slic`).
- ``text_embeddings`` :math:`h^{txt}` (C, D): CLIP text embeddings, one per class.
- ``pseudo_labels`` (B, H, W) long: CLIP's frame pseudo-labels, 255 = ignore.

**F2E** (superpixel-driven contrastive distillation). Superpixel :math:`k` of the batch gives
a mean event feature :math:`\bar e_k` and a mean frame feature :math:`\bar f_k` (both L2
normalised); with :math:`s_{kj} = \langle \bar e_k, \bar f_j\rangle/\tau` and :math:`\tau = 0.07`,
two forms (:func:`f2e_loss`, argument ``denominator``):

* ``'all'`` (**training**: standard InfoNCE, as SLidR and the official OpenESS code compute it, a
  cross-entropy against the diagonal): the positive is part of its own denominator,

  .. math::  L_{F2E} = -\frac{1}{M}\sum_{k} \log \frac{e^{s_{kk}}}{\sum_{j=1}^{M} e^{s_{kj}}}

* ``'negatives'`` (**the paper's Eq. 4 as printed**): the denominator sums over :math:`j \ne k`,

  .. math::  L^{Eq.4}_{F2E} = -\frac{1}{M}\sum_{k} \log \frac{e^{s_{kk}}}{\sum_{j \ne k} e^{s_{kj}}}

  (the "decoupled" contrastive loss of Yeh et al., 2022). Per anchor the InfoNCE term is
  :math:`\log(1 + e^{\ell^{Eq.4}_k})`, so the two differ by :math:`\log(1 + e^{s_{kk}}/\sum_{j\ne k}
  e^{s_{kj}})`. Eq. 4 goes below 0 once the positive outweighs all negatives together (it is
  bounded below only because cosines are, by :math:`\log(M-1) - 2/\tau`), and it keeps pulling:
  InfoNCE's gradient of an anchor's term is Eq. 4's times :math:`1 - p_{kk}` (the softmax
  probability of the positive), which fades as the softmax saturates. Notebook 05 works both out.
  The same relation holds per class between the two denominators of the paper's T2E below.

**T2E** (text-to-event consistency). For every class :math:`q` present in the pseudo-labels, the
event pixels labelled :math:`q` (:math:`P_q`) are the positives of its text embedding and the other
valid pixels its negatives; :math:`s_{iq} = \langle \hat e_i, \hat h^{txt}_q\rangle/\tau`.
Three forms (:func:`t2e_loss`):

* ``variant='official'`` (**training**, what the released code trains): per-pixel cross-entropy
  over classes plus soft Dice against the pseudo-labels, the frozen text embeddings as classifier.
* ``variant='paper', denominator='negatives'`` (**the paper's Eq. 6 as printed**): the
  denominator sums over the negatives only,

  .. math::  L^{Eq.6}_{T2E} = -\frac{1}{|Q|}\sum_{q\in Q} \log
             \frac{\sum_{i \in P_q} e^{s_{iq}}}{\sum_{i \notin P_q} e^{s_{iq}}}

* ``variant='paper', denominator='all'`` (the kit's earlier reading of Eq. 6, a softmax over
  pixels): the same with the positives in the denominator too, :math:`\sum_i e^{s_{iq}}`.

Training feeds T2E the logits themselves (:func:`t2e_loss_from_logits`), computed through the
folded text head from the event network's own features
(:meth:`openess_lite.models.heads.ProjectionHead.cosine_scores`): the same loss as :func:`t2e_loss`
on the text head's output up to float rounding, without its CLIP-wide map.

The objective is :math:`L = L_{F2E} + \alpha L_{T2E}` (:func:`total_loss`, :class:`OpenESSLoss`).

**Superpixels without events.** Both losses take an optional ``event_mask``. Training does not
use it (``TrainConfig.event_mask=False``), as the official code does not: every superpixel takes
part in F2E whether or not events fell inside it, and T2E scores every pixel.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .datasets.labels import IGNORE_INDEX


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------
def _check_feature_map(name: str, x) -> None:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor (B, D, H, W), got {type(x).__name__}")
    if x.ndim != 4:
        raise ValueError(f"{name} must be (B, D, H, W), got shape {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name} must be a float tensor, got dtype {x.dtype}")


def _check_id_map(name: str, ids, batch: int, height: int, width: int) -> None:
    if not isinstance(ids, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor (B, H, W), got {type(ids).__name__}")
    if tuple(ids.shape) != (batch, height, width):
        raise ValueError(f"{name} must be (B, H, W) = {(batch, height, width)} to match the event "
                         f"features, got shape {tuple(ids.shape)}")
    if ids.is_floating_point() or ids.dtype == torch.bool:
        raise ValueError(f"{name} must hold integer ids (long), got dtype {ids.dtype}")


def _check_mask(event_mask, batch: int, height: int, width: int):
    if event_mask is None:
        return None
    if not isinstance(event_mask, torch.Tensor) or tuple(event_mask.shape) != (batch, height, width):
        shape = tuple(event_mask.shape) if isinstance(event_mask, torch.Tensor) else type(event_mask).__name__
        raise ValueError(f"event_mask must be a (B, H, W) = {(batch, height, width)} tensor, got {shape}")
    return event_mask.bool()


def _check_tau(tau: float) -> None:
    if not tau > 0:
        raise ValueError(f"temperature tau must be positive, got {tau}")


DENOMINATORS = ("all", "negatives")
"""Contrastive denominators: ``'all'`` (positives included: InfoNCE / softmax) or ``'negatives'``
(the paper's Eq. 4 and Eq. 6 as printed)."""


def _check_denominator(denominator: str) -> None:
    if denominator not in DENOMINATORS:
        raise ValueError(f"unknown denominator {denominator!r}; expected one of {DENOMINATORS}")


# --------------------------------------------------------------------------------------------
# superpixel pooling
# --------------------------------------------------------------------------------------------
def offset_superpixels(superpixels: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Make superpixel ids unique across a batch by offsetting each sample's ids.

    Sample ``b``'s ids are shifted by the number of ids used by samples ``0 .. b-1`` (each
    sample's ``max + 1``), so id ``k`` of sample 1 never collides with id ``k`` of sample 0.
    Negative ids mean "no superpixel" and stay ``-1``.

    Parameters
    ----------
    superpixels : LongTensor (B, H, W)

    Returns
    -------
    global_ids : LongTensor (B, H, W)
    num_ids : int
        Total number of ids over the batch (some may own no pixel: "empty" superpixels).
    """
    sp = superpixels.long()
    per_sample = sp.flatten(1).amax(dim=1).clamp(min=-1) + 1  # ids used by each sample
    offsets = torch.cumsum(per_sample, 0) - per_sample
    global_ids = torch.where(sp >= 0, sp + offsets.view(-1, 1, 1), torch.full_like(sp, -1))
    return global_ids, int(per_sample.sum())


def superpixel_mean_pool(features: torch.Tensor, superpixels: torch.Tensor,
                         mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean feature of every superpixel in a batch (a scatter mean with per-sample offsets).

    Parameters
    ----------
    features : Tensor (B, D, H, W)
    superpixels : LongTensor (B, H, W)
        Per-sample ids ``0 .. M_b - 1``; negative = pixel belongs to no superpixel.
    mask : BoolTensor (B, H, W), optional
        Pool only over these pixels (e.g. pixels that carry events).

    Returns
    -------
    pooled : Tensor (N, D)
        Row ``offset_b + k`` is the mean over sample ``b``'s superpixel ``k``; zeros where empty.
    counts : Tensor (N,)
        Pixels that went into each mean (0 = empty superpixel).
    """
    _check_feature_map("features", features)
    B, D, H, W = features.shape
    _check_id_map("superpixels", superpixels, B, H, W)
    mask = _check_mask(mask, B, H, W)
    ids, n = offset_superpixels(superpixels.to(features.device))
    keep = ids >= 0
    if mask is not None:
        keep = keep & mask.to(features.device)
    # Excluded pixels go to a spare column n that is dropped afterwards: cheaper than gathering
    # the kept pixels with a boolean mask (a copy of the whole feature map, forward and backward).
    index = torch.where(keep, ids, torch.full_like(ids, n)).reshape(-1)   # (B*H*W,) in (b, h, w) order
    flat = features.transpose(0, 1).reshape(D, -1)                        # (D, B*H*W), same order
    sums = features.new_zeros(D, n + 1).index_add_(1, index, flat)[:, :n]
    counts = torch.bincount(index, minlength=n + 1)[:n].to(features.dtype)
    return (sums / counts.clamp(min=1)).t(), counts


def _match_frame_features(frame_feats: torch.Tensor, event_feats: torch.Tensor) -> torch.Tensor:
    """Bilinearly resize the frame features to the event grid when their sizes differ."""
    if frame_feats.shape[0] != event_feats.shape[0]:
        raise ValueError(f"frame_feats batch {frame_feats.shape[0]} != event_feats batch {event_feats.shape[0]}")
    if frame_feats.shape[1] != event_feats.shape[1]:
        raise ValueError(f"frame_feats have D={frame_feats.shape[1]} channels but event_feats D={event_feats.shape[1]}; "
                         "project both to one dimension first (openess_lite.models.heads.f2e_heads)")
    if frame_feats.shape[-2:] != event_feats.shape[-2:]:
        frame_feats = F.interpolate(frame_feats, size=event_feats.shape[-2:], mode="bilinear",
                                    align_corners=False)
    return frame_feats


# --------------------------------------------------------------------------------------------
# F2E
# --------------------------------------------------------------------------------------------
def f2e_loss(event_feats: torch.Tensor, frame_feats: torch.Tensor, superpixels: torch.Tensor,
             tau: float = 0.07, event_mask: torch.Tensor | None = None,
             return_details: bool = False, denominator: str = "all"):
    r"""Frame-to-event contrastive distillation over superpixels.

    Both feature maps are mean-pooled over every superpixel of the batch (ids offset per
    sample, so all superpixels of all samples are distinct), L2-normalised, and contrasted:
    superpixel :math:`k`'s event feature must pick its own frame feature out of the others.
    ``denominator='all'`` is standard InfoNCE (SLidR, the official code; what training uses),
    :math:`L = -\frac1M\sum_k \log \mathrm{softmax}_j(s_{kj})_k`; ``'negatives'`` is the paper's
    Eq. 4 as printed, :math:`L = -\frac1M\sum_k [s_{kk} - \log\sum_{j\ne k} e^{s_{kj}}]`.

    Superpixels that own no pixel, and (given ``event_mask``) superpixels with no event
    pixel, are left out of both sides: a region without events gives the event network
    nothing to distil. **The official OpenESS code does not mask these**: every superpixel
    takes part, whether or not events fell inside it (SLidR, the template, drops empty ones).

    Parameters
    ----------
    event_feats : Tensor (B, D, H, W)
        Event features after the F2E projection head.
    frame_feats : Tensor (B, D, H, W) or (B, D, h, w)
        Frame-teacher features after its projection head; resized bilinearly to (H, W).
    superpixels : LongTensor (B, H, W)
        Per-sample superpixel ids (negative = no superpixel).
    tau : float
        Temperature (0.07 in the paper, as in SLidR).
    event_mask : BoolTensor (B, H, W), optional
        Pixels that carry events; superpixels without any are masked.
    return_details : bool
        Also return a dict with the logits (M, M), the kept global ids and the counts.
    denominator : {'all', 'negatives'}
        ``'all'``: InfoNCE, the positive in its own denominator (training); ``'negatives'``: the
        paper's Eq. 4 literally (sum over j != k; can go below 0).

    Returns
    -------
    loss : scalar Tensor (0 when fewer than 2 superpixels remain: no negatives, nothing to contrast)
    """
    _check_denominator(denominator)
    _check_feature_map("event_feats", event_feats)
    _check_feature_map("frame_feats", frame_feats)
    _check_tau(tau)
    B, D, H, W = event_feats.shape
    frame_feats = _match_frame_features(frame_feats, event_feats)
    _check_id_map("superpixels", superpixels, B, H, W)
    event_mask = _check_mask(event_mask, B, H, W)

    ev_pooled, pixel_counts = superpixel_mean_pool(event_feats, superpixels)
    fr_pooled, _ = superpixel_mean_pool(frame_feats, superpixels)
    keep = pixel_counts > 0
    event_counts = None
    if event_mask is not None:
        _, event_counts = superpixel_mean_pool(event_feats.detach()[:, :1], superpixels, mask=event_mask)
        keep = keep & (event_counts > 0)
    kept = torch.nonzero(keep).squeeze(1)
    if kept.numel() < 2:
        loss = (event_feats.sum() + frame_feats.sum()) * 0.0  # keeps the graph; no gradient signal
        logits = event_feats.new_zeros(kept.numel(), kept.numel())
    else:
        e = F.normalize(ev_pooled[kept], dim=1)
        f = F.normalize(fr_pooled[kept], dim=1)
        logits = e @ f.t() / tau                               # (M, M): row k, column j
        target = torch.arange(kept.numel(), device=logits.device)
        if denominator == "all":
            loss = F.cross_entropy(logits, target)
        else:  # Eq. 4: the diagonal (each row's positive) leaves the row's log-sum-exp
            diagonal = torch.eye(kept.numel(), dtype=torch.bool, device=logits.device)
            loss = -(logits.diagonal() - torch.logsumexp(logits.masked_fill(diagonal, float("-inf")), dim=1)).mean()
    if return_details:
        return loss, {"logits": logits, "kept_ids": kept, "pixel_counts": pixel_counts,
                      "event_counts": event_counts}
    return loss


# --------------------------------------------------------------------------------------------
# T2E
# --------------------------------------------------------------------------------------------
def _check_text_inputs(event_feats, text_embeddings, pseudo_labels, ignore_index):
    _check_feature_map("event_feats", event_feats)
    B, D, H, W = event_feats.shape
    if not isinstance(text_embeddings, torch.Tensor) or text_embeddings.ndim != 2:
        shape = tuple(text_embeddings.shape) if isinstance(text_embeddings, torch.Tensor) else type(text_embeddings).__name__
        raise ValueError(f"text_embeddings must be a (C, D) tensor, got {shape}")
    if text_embeddings.shape[1] != D:
        raise ValueError(f"text_embeddings have D={text_embeddings.shape[1]} but event_feats D={D}; project the "
                         "event features into CLIP's text space first (openess_lite.models.heads.text_head)")
    _check_class_ids(pseudo_labels, text_embeddings.shape[0], ignore_index, (B, H, W))


def _check_class_ids(pseudo_labels, num_classes: int, ignore_index: int, size: tuple) -> None:
    _check_id_map("pseudo_labels", pseudo_labels, *size)
    C = num_classes
    bad = (pseudo_labels != ignore_index) & ((pseudo_labels < 0) | (pseudo_labels >= C))
    if bad.any():
        raise ValueError(f"pseudo_labels hold class ids outside 0..{C - 1} (and not the ignore index "
                         f"{ignore_index}), e.g. {int(pseudo_labels[bad][0])}; one text embedding per class is needed")


def _check_t2e_options(variant: str, positives: str, denominator: str) -> None:
    if variant not in ("paper", "official"):
        raise ValueError(f"unknown T2E variant {variant!r}; expected 'paper' or 'official'")
    if positives not in ("sum", "each"):
        raise ValueError(f"unknown positives mode {positives!r}; expected 'sum' or 'each'")
    _check_denominator(denominator)
    if variant == "official" and denominator != "all":
        raise ValueError("denominator='negatives' belongs to the paper's Eq. 6 (variant='paper'); the official "
                         "variant is a per-pixel cross-entropy + Dice and has no pixel denominator")


def _pixel_logits(event_feats, text_embeddings, tau):
    """Cosine similarity of every pixel with every class embedding, over tau: (B, C, H, W).

    Computed as a 1x1 convolution with the unit text embeddings, divided by the pixel norms:
    the same numbers as normalising the feature map first, without materialising a second
    (B, D, H, W) tensor (D is CLIP's width, the biggest tensor in the step).
    """
    t = F.normalize(text_embeddings.to(event_feats.dtype), dim=1)
    dots = F.conv2d(event_feats, t[:, :, None, None])                    # (B, C, H, W)
    norms = event_feats.pow(2).sum(dim=1, keepdim=True).sqrt().clamp(min=1e-12)  # as F.normalize
    return dots / (norms * tau)


def dice_loss(logits: torch.Tensor, labels: torch.Tensor, ignore_index: int = IGNORE_INDEX,
              smooth: float = 1.0) -> torch.Tensor:
    r"""Soft multi-class Dice loss, :math:`1 - \frac1C\sum_c \frac{2\sum p_c y_c + s}{\sum p_c + \sum y_c + s}`.

    ``logits`` (B, C, H, W), ``labels`` (B, H, W) long; ignored pixels are left out of all sums.
    """
    C = logits.shape[1]
    valid = labels != ignore_index
    probs = logits.softmax(dim=1).permute(0, 2, 3, 1)[valid]          # (P, C)
    onehot = F.one_hot(labels[valid], C).to(probs.dtype)              # (P, C)
    inter = (probs * onehot).sum(0)
    dice = (2 * inter + smooth) / (probs.sum(0) + onehot.sum(0) + smooth)
    return 1 - dice.mean()


def t2e_loss(event_feats: torch.Tensor, text_embeddings: torch.Tensor, pseudo_labels: torch.Tensor,
             tau: float = 0.07, *, variant: str = "paper", positives: str = "sum",
             denominator: str = "all", ignore_index: int = IGNORE_INDEX,
             event_mask: torch.Tensor | None = None, dice_weight: float = 1.0) -> torch.Tensor:
    r"""Text-to-event consistency: pull event features towards the CLIP text embedding of their class.

    ``variant='paper'`` - the class-grouped contrastive objective of the paper's Eq. 6. For each
    class :math:`q` present in the pseudo-labels, the event pixels labelled :math:`q`
    (:math:`P_q`) are the positives of text embedding :math:`h^{txt}_q`, every other valid pixel
    a negative; :math:`s_{iq} = \langle \hat e_i, \hat h^{txt}_q\rangle/\tau` (hats =
    L2-normalised). The denominator is

    * ``denominator='negatives'``: the negatives only, **Eq. 6 as printed**,
      :math:`L = -\frac{1}{|Q|}\sum_{q}\big[\log\sum_{i\in P_q} e^{s_{iq}} - \log\sum_{i\notin P_q} e^{s_{iq}}\big]`
      (a class without negatives, one that covers every valid pixel, contrasts nothing and is
      left out; the loss can go below 0);
    * ``denominator='all'``: every valid pixel, positives included (a softmax over pixels, the
      InfoNCE-style reading the kit used so far),
      :math:`L = -\frac{1}{|Q|}\sum_{q}\big[\log\sum_{i\in P_q} e^{s_{iq}} - \log\sum_i e^{s_{iq}}\big]`.

    Each text embedding "retrieves" its class among the pixels, so pixels of one class are never
    pushed apart from each other: the remedy for the F2E self-conflict, where two superpixels of
    one class are negatives.

    With ``positives='sum'`` (as written) the positives are summed *inside* the log: the term of
    class :math:`q` is already small when a few of its pixels score far above the rest, and
    pixels that score low get almost no gradient (each positive's share is its softmax weight
    among the positives). ``positives='each'`` gives every positive its own term,
    :math:`-\frac{1}{|P_q|}\sum_{i \in P_q} [s_{iq} - \log \mathrm{den}_q]` (SupCon's "outside"
    form), so every pixel of the class is pulled toward the text embedding. Notebook 05 shows
    the difference.

    ``variant='official'`` - what the released code trains (and the kit's training default):
    per-pixel logits :math:`s_{iq}` (features convolved with the frozen text embeddings),
    cross-entropy plus ``dice_weight`` x soft Dice against the pseudo-labels. Each *pixel* picks
    its class among the text embeddings (a softmax over classes), where the paper's form has each
    *text embedding* pick its pixels (a softmax over pixels). Both pull pixel features toward
    their class's text embedding; the official one is a segmentation loss with a fixed classifier.

    Parameters
    ----------
    event_feats : Tensor (B, D, H, W)
        Event features already projected into CLIP's text space (D = CLIP's embedding width).
    text_embeddings : Tensor (C, D)
        One CLIP text embedding per class (normalised here anyway).
    pseudo_labels : LongTensor (B, H, W)
        Frame pseudo-labels from CLIP; ``ignore_index`` pixels take no part.
    tau : float
        Temperature.
    variant : {'paper', 'official'}
    positives : {'sum', 'each'}
        Paper variant only: positives summed inside the log (the equation as written) or one
        log term per positive.
    denominator : {'all', 'negatives'}
        Paper variant only: ``'negatives'`` is Eq. 6 literally; ``'all'`` keeps the positives in.
    event_mask : BoolTensor (B, H, W), optional
        Use only pixels that carry events (both variants).
    dice_weight : float
        Weight of the Dice term in the official variant.

    Returns
    -------
    scalar Tensor (0, still attached to the graph, when no pixel is valid or nothing contrasts)
    """
    _check_t2e_options(variant, positives, denominator)
    _check_tau(tau)
    _check_text_inputs(event_feats, text_embeddings, pseudo_labels, ignore_index)
    return t2e_loss_from_logits(_pixel_logits(event_feats, text_embeddings, tau), pseudo_labels, variant=variant,
                                positives=positives, denominator=denominator, ignore_index=ignore_index,
                                event_mask=event_mask, dice_weight=dice_weight)


def t2e_loss_from_logits(logits: torch.Tensor, pseudo_labels: torch.Tensor, *, variant: str = "paper",
                         positives: str = "sum", denominator: str = "all", ignore_index: int = IGNORE_INDEX,
                         event_mask: torch.Tensor | None = None, dice_weight: float = 1.0) -> torch.Tensor:
    r""":func:`t2e_loss` from the pixel-class logits :math:`s_{iq} = \cos(e_i, h^{txt}_q)/\tau` themselves.

    ``logits (B, C, H, W)``; every other argument as :func:`t2e_loss`, which is this function applied
    to the cosines of its ``D``-wide feature map. Training computes the logits without that map,
    from the event network's own features through the folded text head
    (``model.text_head.cosine_scores(feats, text) / tau``,
    :meth:`openess_lite.models.heads.ProjectionHead.cosine_scores`): the same loss up to float
    rounding, with CLIP's 512 channels never materialised (``tests/test_folded_t2e.py``).
    """
    _check_t2e_options(variant, positives, denominator)
    _check_feature_map("logits", logits)
    B, C, H, W = logits.shape
    _check_class_ids(pseudo_labels, C, ignore_index, (B, H, W))
    event_mask = _check_mask(event_mask, B, H, W)
    labels = pseudo_labels.long().to(logits.device)
    if event_mask is not None:
        labels = torch.where(event_mask.to(labels.device), labels, torch.full_like(labels, ignore_index))
    valid = labels != ignore_index
    if not valid.any():
        return logits.sum() * 0.0
    if variant == "official":
        ce = F.cross_entropy(logits, labels, ignore_index=ignore_index)
        return ce + dice_weight * dice_loss(logits, labels, ignore_index)

    s = logits.permute(0, 2, 3, 1)[valid]                              # (P, C) valid pixels
    y = labels[valid]                                                  # (P,)
    positive = F.one_hot(y, s.shape[1]).bool()                         # (P, C)
    present = positive.any(dim=0)
    if denominator == "all":
        log_den = torch.logsumexp(s, dim=0)                            # (C,) over all valid pixels
    else:  # Eq. 6: negatives only; a class without negatives has -inf here and is left out
        log_den = torch.logsumexp(s.masked_fill(positive, float("-inf")), dim=0)
        present = present & (~positive).any(dim=0)
        if not present.any():
            return logits.sum() * 0.0
    if positives == "sum":
        log_num = torch.logsumexp(s.masked_fill(~positive, float("-inf")), dim=0)  # (C,) -inf if absent
        return -(log_num[present] - log_den[present]).mean()
    # 'each': mean over a class's positives of s_iq - log den_q, i.e. pixel i's own term
    mean_pos = (s * positive).sum(0) / positive.sum(0).clamp(min=1)   # (C,)
    return -(mean_pos[present] - log_den[present]).mean()


# --------------------------------------------------------------------------------------------
# the objective
# --------------------------------------------------------------------------------------------
def total_loss(l_f2e: torch.Tensor, l_t2e: torch.Tensor, alpha: float = 1.0) -> torch.Tensor:
    """OpenESS's objective ``L = L_F2E + alpha * L_T2E``."""
    if alpha < 0:
        raise ValueError(f"alpha must be >= 0, got {alpha}")
    return l_f2e + alpha * l_t2e


class OpenESSLoss(nn.Module):
    """``L = L_F2E + alpha * L_T2E`` as a module; ``forward`` returns a dict of the three terms.

    Parameters
    ----------
    alpha : float
        Weight of the T2E term.
    tau_f2e, tau_t2e : float
        Temperatures of the two losses.
    t2e_variant : {'paper', 'official'}
    t2e_positives : {'sum', 'each'}
    f2e_denominator, t2e_denominator : {'all', 'negatives'}
        ``'negatives'``: the paper's Eq. 4 / Eq. 6 as printed (see :func:`f2e_loss`, :func:`t2e_loss`).
    """

    def __init__(self, alpha: float = 1.0, tau_f2e: float = 0.07, tau_t2e: float = 0.07,
                 t2e_variant: str = "paper", t2e_positives: str = "sum", f2e_denominator: str = "all",
                 t2e_denominator: str = "all"):
        super().__init__()
        if t2e_variant not in ("paper", "official"):
            raise ValueError(f"unknown T2E variant {t2e_variant!r}; expected 'paper' or 'official'")
        if t2e_positives not in ("sum", "each"):
            raise ValueError(f"unknown positives mode {t2e_positives!r}; expected 'sum' or 'each'")
        _check_denominator(f2e_denominator)
        _check_denominator(t2e_denominator)
        self.alpha, self.tau_f2e, self.tau_t2e, self.t2e_variant = alpha, tau_f2e, tau_t2e, t2e_variant
        self.t2e_positives = t2e_positives
        self.f2e_denominator, self.t2e_denominator = f2e_denominator, t2e_denominator

    def forward(self, event_f2e_feats, frame_feats, superpixels, event_text_feats, text_embeddings,
                pseudo_labels, event_mask=None) -> dict:
        """Both losses and their sum: ``{'loss', 'f2e', 't2e'}`` (scalar tensors)."""
        l_f2e = f2e_loss(event_f2e_feats, frame_feats, superpixels, tau=self.tau_f2e, event_mask=event_mask,
                         denominator=self.f2e_denominator)
        l_t2e = t2e_loss(event_text_feats, text_embeddings, pseudo_labels, tau=self.tau_t2e,
                         variant=self.t2e_variant, positives=self.t2e_positives,
                         denominator=self.t2e_denominator, event_mask=event_mask)
        return {"loss": total_loss(l_f2e, l_t2e, self.alpha), "f2e": l_f2e, "t2e": l_t2e}

    def extra_repr(self) -> str:
        return (f"alpha={self.alpha}, tau_f2e={self.tau_f2e}, tau_t2e={self.tau_t2e}, "
                f"t2e_variant={self.t2e_variant!r}, t2e_positives={self.t2e_positives!r}, "
                f"f2e_denominator={self.f2e_denominator!r}, t2e_denominator={self.t2e_denominator!r}")


__all__ = ["DENOMINATORS", "offset_superpixels", "superpixel_mean_pool", "f2e_loss", "t2e_loss", "t2e_loss_from_logits",
           "dice_loss", "total_loss", "OpenESSLoss"]
