"""Dense features of a convolutional CLIP tower: open_clip's ConvNeXt ``TimmModel`` (FC-CLIP's).

A timm trunk gives a feature map, and its head (average pool, LayerNorm, optional pre-logits,
then open_clip's projection MLP) turns the pooled vector into the image embedding. After the pool
every part of the head acts on one location at a time, so :func:`convnext_head_per_location` runs
it on each location of the map instead: the direct readout that
:func:`openess_lite.clip.dense.dense_features` uses for this tower.
"""
from __future__ import annotations

import torch


def is_timm_convnet(model) -> bool:
    """True for an open_clip ``TimmModel`` tower whose timm trunk gives a 2-D feature map (ConvNeXt)."""
    vis = getattr(model, "visual", model)             # a CLIP model or its tower
    trunk = getattr(vis, "trunk", None)
    return (hasattr(vis, "head") and trunk is not None and hasattr(trunk, "forward_features")
            and hasattr(trunk, "stages"))


def convnext_stride(visual) -> int:
    """Pixels per feature-map location of a timm ConvNeXt trunk (32 for ConvNeXt)."""
    return int(visual.trunk.feature_info[-1]["reduction"])


def _pointwise(module, fmap: torch.Tensor) -> torch.Tensor:
    """Apply a per-location module (Linear, MLP, 1x1 convolution, activation) to ``(B, C, h, w)``.

    ``nn.Linear`` layers act on the last dimension, so the map goes channels-last for them; a
    head built with 1x1 convolutions (timm's ``use_conv`` heads) takes the map as it is.
    """
    convs = [m for m in module.modules() if isinstance(m, torch.nn.Conv2d)]
    if convs:
        if any(c.kernel_size != (1, 1) for c in convs):
            raise ValueError("the head has a convolution wider than 1x1: it mixes locations, so it has "
                             "no per-location readout")
        return module(fmap)
    return module(fmap.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def convnext_head_per_location(visual, fmap: torch.Tensor) -> torch.Tensor:
    """Run a ConvNeXt CLIP head on every location of a trunk feature map, without pooling.

    The head of open_clip's ConvNeXt ``TimmModel`` is: the trunk's head (global average pool,
    LayerNorm over channels, an optional pre-logits Linear + activation, ``fc``: identity, or the
    projection when open_clip left it to timm), then open_clip's ``visual.head`` (a projection
    MLP ``fc1 -> GELU -> fc2``, or one Linear). Everything after the pool acts on one vector at a
    time, so here it acts on each location's channel vector: the image embedding is this map's
    readout of the *pooled* map, and on a 1x1 map the two are the same thing (a test checks it).
    FC-CLIP applies the same head to mask-pooled vectors; the head is not linear (LayerNorm,
    GELU), so the mean of this dense map over a mask is *not* FC-CLIP's mask embedding, but the
    readout at one location is. Use a model in eval mode (as ``clip.load`` returns it), where the
    head's dropout layers do nothing.

    Parameters
    ----------
    visual : open_clip TimmModel with a ConvNeXt trunk
    fmap : Tensor (B, C, h, w)
        The trunk's output, ``visual.trunk.forward_features(x)`` (stem, stages, ``norm_pre``):
        FC-CLIP's ``clip_vis_dense``.

    Returns
    -------
    Tensor (B, D, h, w): per-location embeddings in the joint image-text space (``D = embed_dim``).

    Raises
    ------
    ValueError
        An attention-pooling head (``abs_attn`` / ``rot_attn``: pooling that mixes locations
        before the projection) or a trunk pool that changes the width (``catavgmax``).
    """
    trunk_head = visual.trunk.head
    if "pool" in dict(visual.head.named_children()):
        raise ValueError("this TimmModel pools with attention (timm_pool 'abs_attn'/'rot_attn'), which "
                         "mixes locations before the projection: it has no per-location readout")
    pool = getattr(trunk_head, "global_pool", None)
    if pool is not None and hasattr(pool, "feat_mult") and pool.feat_mult() != 1:
        raise ValueError(f"the trunk's pooling {pool} changes the feature width: no per-location readout")
    y = fmap
    norm = getattr(trunk_head, "norm", None)
    if norm is not None:
        y = norm(y)                       # timm's LayerNorm2d: over channels, at each location
    for part in (getattr(trunk_head, "pre_logits", None), getattr(trunk_head, "fc", None)):
        if part is not None:
            y = _pointwise(part, y)
    return _pointwise(visual.head, y)


def convnext_dense(visual, x: torch.Tensor, mode: str = "tokens", return_keys: bool = False):
    """``(features (B, D, h, w), None)`` of a ConvNeXt tower for images ``x``: :func:`convnext_head_per_location`
    on the trunk's map (the ``dense_features`` route for this tower; only ``mode='tokens'``)."""
    if mode != "tokens":
        raise ValueError(f"mode={mode!r} has no meaning for a ConvNeXt tower (it has no attention to "
                         "bypass); use mode='tokens' (each location through the head, FC-CLIP's readout)")
    if return_keys:
        raise ValueError("return_keys needs attention keys (MaskCLIP+ key smoothing); a ConvNeXt tower has none")
    return convnext_head_per_location(visual, visual.trunk.forward_features(x)), None


__all__ = ["is_timm_convnet", "convnext_stride", "convnext_head_per_location", "convnext_dense"]
