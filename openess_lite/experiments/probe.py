r"""Linear probing: how linearly separable the classes are in a frozen network's features.

Only a per-pixel linear head :math:`\hat y = \arg\max_c (W f_{evt}(x, y) + b)_c` is trained, on
*all* labels, by multinomial logistic regression on sampled pixels; the network stays frozen.
"""
from __future__ import annotations

import math

import torch

from ..datasets.labels import IGNORE_INDEX
from ..distributed import resolve_device
from ..evaluate import ConfusionMatrix, fit_linear_head, predict  # the probe's head: one copy, also the frame card's
from ..train import build_model
from ..train_config import TrainConfig


@torch.no_grad()
def sample_pixel_features(model, data, n_pixels: int = 100_000, *, seed: int = 0, batch_size: int = 8):
    """Frozen per-pixel features and labels of labelled pixels, for fitting a linear probe.

    Runs ``model.features`` (eval mode, on the model's device) over every sample once and keeps up
    to ``n_pixels / N`` random labelled pixels per sample (chosen on the CPU, so the same pixels
    on any device).

    Returns
    -------
    X : Tensor (P, D) float32
    y : LongTensor (P,)
    """
    if n_pixels < 1:
        raise ValueError(f"n_pixels must be >= 1, got {n_pixels}")
    model.eval()
    device = next(model.parameters()).device
    per_sample = max(1, int(math.ceil(n_pixels / len(data))))
    gen = torch.Generator().manual_seed(seed)
    xs, ys = [], []
    for i0 in range(0, len(data), batch_size):
        feats = model.features(data.inputs[i0:i0 + batch_size].float().to(device))
        for j in range(len(feats)):
            lab = data.labels[i0 + j].reshape(-1)
            valid = torch.nonzero(lab != IGNORE_INDEX).squeeze(1)
            if len(valid) == 0:
                continue
            pick = valid[torch.randperm(len(valid), generator=gen)[:per_sample]]
            xs.append(feats[j].reshape(feats.shape[1], -1)[:, pick.to(device)].t().cpu())
            ys.append(lab[pick])
    if not xs:
        raise ValueError("no labelled pixel in the data: nothing to probe")
    return torch.cat(xs).float(), torch.cat(ys)


def set_classifier(model, weight: torch.Tensor, bias: torch.Tensor) -> None:
    """Write a linear head ``(C, D)``, ``(C,)`` into ``model.classifier`` (a 1x1 convolution)."""
    conv = model.classifier.proj
    if not isinstance(conv, torch.nn.Conv2d) or conv.weight.shape[:2] != weight.shape:
        raise ValueError(f"model.classifier must be a 1x1 conv of shape {tuple(weight.shape)}, "
                         f"got {getattr(conv, 'weight', None) is not None and tuple(conv.weight.shape)}")
    with torch.no_grad():
        conv.weight.copy_(weight[:, :, None, None])
        conv.bias.copy_(bias)


def linear_probe(model, train_data, test_data, *, n_pixels: int = 100_000, steps: int = 300,
                 lr: float = 0.05, seed: int = 0, device=None) -> dict:
    """Linear probing: fit the model's classifier on frozen features of ``train_data`` (all labels),
    evaluate it on ``test_data``. Returns the test metrics ``{miou, acc, iou}`` (percent); the
    model's ``classifier`` holds the fitted head afterwards. ``device`` (``'cpu'``, ``'cuda'``,
    ``'auto'``, see :func:`~openess_lite.train.resolve_device`; None: where the model is): the model
    is moved there to compute the features and the test predictions; the small head is fitted on
    the CPU."""
    if device is not None:
        model.to(resolve_device(device))
    X, y = sample_pixel_features(model, train_data, n_pixels, seed=seed)
    weight, bias = fit_linear_head(X, y, train_data.num_classes, epochs=steps, lr=lr, seed=seed)  # full batch
    set_classifier(model, weight, bias)
    cm = ConfusionMatrix(test_data.num_classes)
    cm.update(predict(model, test_data, classifier=True), test_data.labels)
    return cm.metrics()


def random_model(setting: str, data, seed: int = 0, **arch):
    """A randomly initialised :class:`~openess_lite.models.EventSegModel` (eval mode)."""
    cfg = TrainConfig(method="random", setting=setting, seed=seed, **arch)
    return build_model(cfg, data).eval()


__all__ = ["sample_pixel_features", "fit_linear_head", "set_classifier", "linear_probe", "random_model"]
