"""Dense CLIP features: from an image-level CLIP to one embedding per image patch.

CLIP is trained to embed a whole image. OpenESS needs an embedding per pixel, to compare with
text embeddings pixel by pixel (pseudo-labels, the T2E loss). Two routes, as in the paper:

* **MaskCLIP** (Zhou et al., ECCV 2022) for a CLS-pooled ViT, the way real CLIP pools. The patch
  tokens at the output of a CLS-pooled ViT were never trained to mean anything alone, and only the
  class token was projected into the text space. MaskCLIP's observation: in the *last* attention
  block, the class token is a weighted sum of the *value* vectors of all tokens, so the value vector
  of each patch, sent through the same output projection, ``ln_post`` and ``proj``, already lives in
  the joint space. Concretely, for the last block with input ``x``::

      y = ln_1(x)
      v = out_proj(W_v y + b_v)          # the value path: query-key attention skipped
      official form:  v = x + v ;  v = v + mlp(ln_2(v))     (residual and MLP kept, as in the code)
      pure form:      v as it is                            (the paper's description)
      f = ln_post(v) @ proj              # per patch, shape (D,)

  This equals the block's real output whenever attention would put all weight on the token
  itself, which is exactly the case for a one-token sequence (a test checks it).
* **Direct readout** of a dense-friendly tower: an *average*-pooled ViT (its image embedding is the
  mean of the projected patch tokens, so each token is trained in the joint space) or a
  convolutional CLIP (FC-CLIP's frozen ConvNeXt; for open_clip's ModifiedResNet, MaskCLIP uses the
  attention pool's ``v_proj`` then ``c_proj`` as 1x1 convolutions). open_clip's ConvNeXt CLIP
  (``convnext_large_d_320``, FC-CLIP's) is a ``TimmModel``: a timm trunk gives a feature map,
  and its head (average pool, LayerNorm, optional pre-logits, then open_clip's projection MLP)
  turns the pooled vector into the image embedding. After the pool, every part of the head acts
  on one location at a time, so :mod:`.convnext` runs it on each location of the map instead of
  the pooled vector: FC-CLIP's out-of-vocabulary branch runs the same head on mask-pooled vectors
  (its "fake 2-D input" of 1x1 maps).

``dense_features(model, images)`` does all of these; :func:`dense_logits` turns features into
per-class scores (with MaskCLIP+'s optional prompt denoising and key smoothing) and
:func:`pseudo_labels` into a label map at image size.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .convnext import convnext_dense, convnext_stride, is_timm_convnet

OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)
MODES = ("maskclip", "maskclip-value", "tokens")


# --------------------------------------------------------------------------- input handling

def _visual(model):
    return getattr(model, "visual", model)


def _check_images(images) -> torch.Tensor:
    if not isinstance(images, torch.Tensor):
        raise ValueError(f"images must be a float tensor (B, 3, H, W) in [0, 1], got {type(images).__name__}")
    if images.ndim == 3:
        images = images[None]
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
    if not images.is_floating_point():
        raise ValueError(f"images must be floating point in [0, 1], got dtype {images.dtype} "
                         "(divide uint8 images by 255)")
    return images


def normalize_images(model, images: torch.Tensor) -> torch.Tensor:
    """Apply the model's CLIP mean/std normalisation to images in [0, 1] ``(B, 3, H, W)``.

    Taught in notebook 03.
    """
    vis = _visual(model)
    mean = torch.tensor(getattr(vis, "image_mean", None) or OPENAI_MEAN, dtype=images.dtype)
    std = torch.tensor(getattr(vis, "image_std", None) or OPENAI_STD, dtype=images.dtype)
    return (images - mean.view(1, 3, 1, 1)) / std.view(1, 3, 1, 1)


def is_vit(model) -> bool:
    vis = _visual(model)
    return hasattr(vis, "conv1") and hasattr(vis, "transformer") and hasattr(vis, "positional_embedding")


def is_modified_resnet(model) -> bool:
    return hasattr(_visual(model), "attnpool")


# --------------------------------------------------------------------------- ViT pieces

def interpolate_pos_embed(pos_embed: torch.Tensor, old_grid, new_grid) -> torch.Tensor:
    """Resize a ViT positional embedding to a new patch grid, bicubically.

    Parameters
    ----------
    pos_embed : Tensor (1 + gh * gw, C)
        Class position first, then the grid in row-major order.
    old_grid, new_grid : (int, int)
        ``(gh, gw)`` of the trained grid and of the wanted grid.

    Returns
    -------
    Tensor (1 + new_h * new_w, C); the class position is kept as it is.
    """
    old_grid, new_grid = tuple(old_grid), tuple(new_grid)
    if pos_embed.shape[0] != 1 + old_grid[0] * old_grid[1]:
        raise ValueError(f"pos_embed has {pos_embed.shape[0]} rows, expected 1 + {old_grid[0]}*{old_grid[1]}")
    if old_grid == new_grid:
        return pos_embed
    cls_pos, grid_pos = pos_embed[:1], pos_embed[1:]
    grid_pos = grid_pos.reshape(1, old_grid[0], old_grid[1], -1).permute(0, 3, 1, 2)
    grid_pos = F.interpolate(grid_pos.float(), size=new_grid, mode="bicubic", align_corners=False)
    grid_pos = grid_pos.to(pos_embed.dtype).permute(0, 2, 3, 1).reshape(new_grid[0] * new_grid[1], -1)
    return torch.cat([cls_pos, grid_pos], dim=0)


def vit_embed(visual, x: torch.Tensor):
    """Patchify, add class token and (resized) positions, ``ln_pre``: ``(B, 1+h*w, C), (h, w)``.

    Taught in notebook 03.
    """
    ph, pw = visual.conv1.kernel_size
    if x.shape[-2] % ph or x.shape[-1] % pw:
        raise ValueError(f"image size {tuple(x.shape[-2:])} must be a multiple of the patch size {(ph, pw)}")
    x = visual.conv1(x)
    grid = tuple(x.shape[-2:])
    x = x.flatten(2).transpose(1, 2)
    cls = visual.class_embedding.to(x.dtype).view(1, 1, -1).expand(x.shape[0], 1, -1)
    x = torch.cat([cls, x], dim=1)
    x = x + interpolate_pos_embed(visual.positional_embedding, visual.grid_size, grid).to(x.dtype)
    return visual.ln_pre(x), grid


def value_path(block, x: torch.Tensor, residual_mlp: bool = True) -> torch.Tensor:
    """MaskCLIP's replacement for one open_clip ``ResidualAttentionBlock``.

    Taught in notebook 03.

    Parameters
    ----------
    block : ResidualAttentionBlock (ln_1, attn with in_proj_weight/out_proj, ls_1, ln_2, mlp, ls_2)
    x : Tensor (B, L, C)
        The block's input.
    residual_mlp : bool
        True: the official MaskCLIP code (``v = x + v; v = v + mlp(ln_2(v))``); False: the pure
        value path ``out_proj(W_v ln_1(x) + b_v)``.

    Returns
    -------
    Tensor (B, L, C)
    """
    attn = block.attn
    width = x.shape[-1]
    if getattr(attn, "in_proj_weight", None) is not None:
        w_v = attn.in_proj_weight[2 * width:]
    else:
        w_v = attn.v_proj_weight
    b_v = attn.in_proj_bias[2 * width:] if getattr(attn, "in_proj_bias", None) is not None else None
    v = F.linear(block.ln_1(x), w_v, b_v)
    v = attn.out_proj(v)
    if not residual_mlp:
        return v
    v = x + block.ls_1(v)
    return v + block.ls_2(block.mlp(block.ln_2(v)))


def last_block_keys(block, x: torch.Tensor) -> torch.Tensor:
    """The key vectors ``W_k ln_1(x) + b_k`` of a block, ``(B, L, C)`` (for key smoothing)."""
    width = x.shape[-1]
    w_k = block.attn.in_proj_weight[width:2 * width]
    b_k = block.attn.in_proj_bias[width:2 * width] if block.attn.in_proj_bias is not None else None
    return F.linear(block.ln_1(x), w_k, b_k)


def _vit_dense(visual, x: torch.Tensor, mode: str, return_keys: bool):
    x, (h, w) = vit_embed(visual, x)
    blocks = visual.transformer.resblocks
    for blk in blocks[:-1]:
        x = blk(x)
    last = blocks[-1]
    keys = last_block_keys(last, x) if return_keys else None
    if mode == "tokens":
        x = last(x)
    else:
        x = value_path(last, x, residual_mlp=(mode == "maskclip"))
    x = visual.ln_post(x[:, 1:])
    if visual.proj is not None:
        x = x @ visual.proj
    feats = x.transpose(1, 2).reshape(x.shape[0], -1, h, w)
    if keys is not None:
        keys = keys[:, 1:].transpose(1, 2).reshape(x.shape[0], -1, h, w)
    return feats, keys


# --------------------------------------------------------------------------- ModifiedResNet

def _resnet_dense(visual, x: torch.Tensor, mode: str, return_keys: bool):
    x = visual.stem(x)
    x = visual.layer4(visual.layer3(visual.layer2(visual.layer1(x))))
    pool = visual.attnpool
    if mode == "tokens":
        raise ValueError("mode='tokens' has no meaning for a ModifiedResNet (it has no patch tokens); "
                         "use mode='maskclip' (v_proj then c_proj as 1x1 convolutions)")
    # v_proj and c_proj as 1x1 convolutions; the attention pool's positional embedding is dropped.
    f = F.conv2d(x, pool.v_proj.weight[:, :, None, None], pool.v_proj.bias)
    f = F.conv2d(f, pool.c_proj.weight[:, :, None, None], pool.c_proj.bias)
    keys = F.conv2d(x, pool.k_proj.weight[:, :, None, None], pool.k_proj.bias) if return_keys else None
    return f, keys


# --------------------------------------------------------------------------- public API

def _forward_dense(model, x, mode, return_keys):
    vis = _visual(model)
    if is_vit(model):
        return _vit_dense(vis, x, mode, return_keys)
    if is_modified_resnet(model):
        return _resnet_dense(vis, x, mode, return_keys)
    if is_timm_convnet(model):
        return convnext_dense(vis, x, mode, return_keys)
    raise ValueError(f"dense_features supports open_clip VisionTransformer, ModifiedResNet and "
                     f"convolutional TimmModel (ConvNeXt) towers, got {type(vis).__name__}")


def window_starts(size: int, window: int, stride: int) -> list[int]:
    """Start offsets of sliding windows covering ``[0, size)``; the last one ends at ``size``."""
    if window >= size:
        return [0]
    starts = list(range(0, size - window + 1, stride))
    if starts[-1] != size - window:
        starts.append(size - window)
    return starts


@torch.no_grad()
def dense_features(model, images: torch.Tensor, *, mode: str | None = None, normalize: bool = True,
                   input_size=None, window=None, stride=None, window_input_size=None,
                   return_keys: bool = False, batch_size: int = 256):
    """Per-patch CLIP image features, in the joint image-text space.

    Taught in notebook 03.

    Parameters
    ----------
    model : open_clip CLIP (or its ``.visual``): VisionTransformer, ModifiedResNet, or a TimmModel
        with a convolutional trunk (ConvNeXt, as FC-CLIP's ``convnext_large_d_320``)
    images : Tensor (B, 3, H, W), float in [0, 1]
    mode : {'maskclip', 'maskclip-value', 'tokens'}, optional
        ``'maskclip'``: MaskCLIP value path in the last block, with residual and MLP (the official
        code; the default for a ViT or ModifiedResNet); ``'maskclip-value'``: the pure value path;
        ``'tokens'``: the direct readout of the tower's own output at each position through its
        head: for a ViT the real output patch tokens through ``ln_post`` and ``proj`` (right for an
        average-pooled ViT, poor for a CLS-pooled one); for a ConvNeXt each location of the trunk's
        feature map through the head (:func:`~.convnext.convnext_head_per_location`, FC-CLIP's readout; the
        default and only mode there). A ModifiedResNet always uses ``v_proj`` then ``c_proj``.
    normalize : bool
        Apply the model's mean/std normalisation first (images are in [0, 1]).
    input_size : int or (int, int), optional
        Resize the whole image to this size before the tower (multiples of the patch size).
        Default: the image as it is (ViT: rounded down to a multiple of the patch size).
    window, stride : int or (int, int), optional
        Sliding-window inference: crops of ``window`` pixels every ``stride`` pixels (default
        ``window // 2``); each crop is resized to ``window_input_size`` (default: the tower's
        training size, ``model.visual.image_size``), its features are upsampled to the crop's pixels,
        and overlapping crops are averaged. The result then has the image's own size ``(H, W)``.
    return_keys : bool
        Also return the last block's key features (same grid), for MaskCLIP+ key smoothing.
    batch_size : int
        Crops per forward pass in sliding-window mode.

    Returns
    -------
    features : Tensor (B, D, h, w), float32, not normalised
        ``h, w`` = the patch grid (``H // patch``, ``W // patch``; ConvNeXt: ``H // 32``,
        ``W // 32``, the trunk's stride), or ``(H, W)`` with windows.
    keys : Tensor (B, C, h, w), only if ``return_keys``
    """
    if mode is None:
        mode = "tokens" if is_timm_convnet(model) else "maskclip"
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    images = _check_images(images)
    vis = _visual(model)
    x = normalize_images(model, images) if normalize else images
    x = x.to(next(vis.parameters()).dtype)
    if window is None:
        if input_size is not None:
            x = F.interpolate(x, size=_pair(input_size), mode="bilinear", align_corners=False)
        elif is_vit(model):
            ph, pw = vis.conv1.kernel_size
            H, W = x.shape[-2:]
            if H % ph or W % pw:
                x = F.interpolate(x, size=(max(ph, H // ph * ph), max(pw, W // pw * pw)),
                                  mode="bilinear", align_corners=False)
        elif is_timm_convnet(model):                 # same rounding, to the trunk's stride
            st = convnext_stride(vis)
            H, W = x.shape[-2:]
            if H % st or W % st:
                x = F.interpolate(x, size=(max(st, H // st * st), max(st, W // st * st)),
                                  mode="bilinear", align_corners=False)
        feats, keys = _forward_dense(model, x, mode, return_keys)
        feats = feats.float()
        return (feats, keys.float()) if return_keys else feats
    return _sliding(model, x, mode, _pair(window), _pair(stride) if stride else None,
                    _pair(window_input_size or vis.image_size), return_keys, batch_size)


def tower_input_multiple(model) -> int:
    """Pixels the tower's input size must be a multiple of: the patch size of a ViT, the trunk's
    stride of a ConvNeXt (32)."""
    vis = _visual(model)
    if is_vit(model):
        return int(vis.conv1.kernel_size[0])
    if is_timm_convnet(model):
        return convnext_stride(vis)
    raise ValueError(f"tower_input_multiple supports ViT and ConvNeXt towers, got {type(vis).__name__}")


def short_side_size(height: int, width: int, short_side: int, multiple: int) -> tuple[int, int]:
    """The input size of a frame for a tower trained at ``short_side`` pixels.

    The short side becomes ``short_side``, the long side keeps the aspect ratio; both are rounded to
    the nearest multiple of ``multiple`` (the patch size or the trunk's stride), at least one multiple.
    E.g. 440 x 640 at 224 px, patch 16: (224, 320); at 320 px, stride 32: (320, 480).

    Returns
    -------
    (int, int): ``(h, w)`` in pixels.
    """
    if min(height, width, short_side, multiple) < 1:
        raise ValueError(f"sizes must be positive, got {height}x{width}, short side {short_side}, multiple {multiple}")
    scale = short_side / min(height, width)
    return tuple(max(multiple, int(round(side * scale / multiple)) * multiple) for side in (height, width))


def _pair(v):
    if isinstance(v, int):
        return (v, v)
    v = tuple(int(a) for a in v)
    if len(v) != 2:
        raise ValueError(f"expected an int or a pair of ints, got {v!r}")
    return v


def _sliding(model, x, mode, window, stride, win_input, return_keys, batch_size):
    B, _, H, W = x.shape
    wh, ww = min(window[0], H), min(window[1], W)
    sh, sw = stride or (max(1, wh // 2), max(1, ww // 2))
    boxes = [(y, xx) for y in window_starts(H, wh, sh) for xx in window_starts(W, ww, sw)]
    crops = torch.stack([x[:, :, y:y + wh, xx:xx + ww] for y, xx in boxes], dim=1)  # B, n, 3, wh, ww
    crops = crops.flatten(0, 1)
    if (wh, ww) != tuple(win_input):
        crops = F.interpolate(crops, size=win_input, mode="bilinear", align_corners=False)
    outs, kouts = [], []
    for i in range(0, crops.shape[0], batch_size):
        f, k = _forward_dense(model, crops[i:i + batch_size], mode, return_keys)
        outs.append(f.float())
        if return_keys:
            kouts.append(k.float())
    feats = torch.cat(outs).unflatten(0, (B, len(boxes)))
    keys = torch.cat(kouts).unflatten(0, (B, len(boxes))) if return_keys else None

    def paste(per_window):
        D = per_window.shape[2]
        canvas = per_window.new_zeros(B, D, H, W)
        count = per_window.new_zeros(1, 1, H, W)
        for j, (y, xx) in enumerate(boxes):
            up = F.interpolate(per_window[:, j], size=(wh, ww), mode="bilinear", align_corners=False)
            canvas[:, :, y:y + wh, xx:xx + ww] += up
            count[:, :, y:y + wh, xx:xx + ww] += 1
        return canvas / count

    feats = paste(feats)
    return (feats, paste(keys)) if return_keys else feats


def check_text_embeddings(text_embeddings: torch.Tensor, *, distinct: bool = False) -> torch.Tensor:
    """Refuse text embeddings ``(C, D)`` that would give wrong maps; returns them unchanged.

    A row with a NaN or an infinity would make its class's cosine NaN at every pixel; with
    ``distinct=True`` two identical rows are refused too (the arg-max always picks the first of
    two equal scores, so the second class could never win). ``ValueError`` names the rows.
    """
    bad = ~torch.isfinite(text_embeddings).all(dim=-1)
    if bad.any():
        raise ValueError(f"text embedding row(s) {bad.nonzero().flatten().tolist()} are not finite (NaN or inf): "
                         "the text tower or the prompt's embedding is broken")
    if distinct and len(text_embeddings) > 1:
        _, first, counts = torch.unique(text_embeddings, dim=0, return_inverse=True, return_counts=True)
        for group in (counts > 1).nonzero().flatten().tolist():
            rows = (first == group).nonzero().flatten().tolist()
            raise ValueError(f"text embedding rows {' and '.join(map(str, rows))} are identical: "
                             "the later class could never be predicted (remove the duplicate prompt)")
    return text_embeddings


def pixel_text_cosine(features: torch.Tensor, text_embeddings: torch.Tensor) -> torch.Tensor:
    """Cosine similarity of every pixel's feature with every text embedding: ``(B, C, h, w)`` in [-1, 1].

    ``features (B, D, h, w)`` and ``text_embeddings (C, D)``, any scale (both are normalised here).
    The one copy of this computation: zero-shot prediction, pseudo-labels and the playground use it.

    Taught in notebook 09. Non-finite text embeddings raise ``ValueError`` (:func:`check_text_embeddings`).
    """
    check_text_embeddings(text_embeddings)
    f = F.normalize(features.float(), dim=1)
    t = F.normalize(text_embeddings.float().to(f.device), dim=1)
    return torch.einsum("bdhw,cd->bchw", f, t)


def dense_logits(features: torch.Tensor, text_embeddings: torch.Tensor, *, temperature: float = 100.0,
                 prompt_denoise: float | None = None, keys: torch.Tensor | None = None,
                 key_smoothing: float | None = None) -> torch.Tensor:
    """Per-pixel class scores: cosine similarity of features and text embeddings (times 100).

    Taught in notebook 03.

    Parameters
    ----------
    features : Tensor (B, D, h, w)
    text_embeddings : Tensor (C, D) (normalised here again, so any scale works)
    temperature : float
        Multiplies cosines (CLIP's logit scale, 100 in MaskCLIP).
    prompt_denoise : float, optional
        MaskCLIP+ prompt denoising: a class whose softmax confidence stays below this threshold
        (MaskCLIP: 0.5) at every pixel of an image is removed from that image (score -100).
    keys, key_smoothing : optional
        MaskCLIP+ key smoothing: with the last block's keys ``(B, Ck, h, w)`` and a threshold (MaskCLIP:
        1.0), the class probabilities of each pixel whose top probability is below the threshold are
        replaced by the key-similarity-weighted sum ``sum_j cos(k_i, k_j) p_j``: patches that look
        alike vote together. The output is then probabilities, not logits (argmax is what matters).

    Returns
    -------
    Tensor (B, C, h, w)
    """
    if features.ndim != 4:
        raise ValueError(f"features must be (B, D, h, w), got {tuple(features.shape)}")
    if text_embeddings.ndim != 2 or text_embeddings.shape[1] != features.shape[1]:
        raise ValueError(f"text_embeddings must be (C, {features.shape[1]}), got {tuple(text_embeddings.shape)}")
    out = pixel_text_cosine(features, text_embeddings) * temperature
    B, C, h, w = out.shape
    if prompt_denoise is not None:
        conf = out.softmax(dim=1).flatten(2).amax(dim=2)  # B, C
        drop = (conf < prompt_denoise)[:, :, None, None].expand_as(out)
        out = out.masked_fill(drop, -100.0)
    if key_smoothing is not None:
        if keys is None:
            raise ValueError("key_smoothing needs keys: call dense_features(..., return_keys=True)")
        if keys.shape[-2:] != (h, w):
            raise ValueError(f"keys grid {tuple(keys.shape[-2:])} must match features grid {(h, w)}")
        p = out.softmax(dim=1).flatten(2).transpose(1, 2)  # B, hw, C
        k = F.normalize(keys.float().flatten(2).transpose(1, 2), dim=-1)  # B, hw, Ck
        smoothed = (k @ k.transpose(1, 2)) @ p
        sel = (p.amax(dim=-1, keepdim=True) < key_smoothing).expand_as(p)
        out = torch.where(sel, smoothed, p).transpose(1, 2).reshape(B, C, h, w)
    return out


def upsample_to(scores: torch.Tensor, size) -> torch.Tensor:
    """Bilinear upsampling of ``(B, C, h, w)`` scores to an image size ``(H, W)``."""
    size = _pair(size)
    if tuple(scores.shape[-2:]) == size:
        return scores
    return F.interpolate(scores, size=size, mode="bilinear", align_corners=False)


def pseudo_labels(scores: torch.Tensor, size=None) -> torch.Tensor:
    """Arg-max class per pixel of ``(B, C, h, w)`` scores, upsampled to ``size``: ``(B, H, W)`` uint8.

    Taught in notebook 03.
    """
    if size is not None:
        scores = upsample_to(scores, size)
    return scores.argmax(dim=1).to(torch.uint8)


def image_scores(features: torch.Tensor, text_embeddings: torch.Tensor) -> torch.Tensor:
    """Image-level zero-shot scores ``(B, C)``: cosine of the mean dense feature with each text."""
    f = F.normalize(features.float().mean(dim=(2, 3)), dim=1)
    return f @ F.normalize(text_embeddings.float(), dim=1).T
