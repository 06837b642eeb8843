"""Evaluation: confusion matrix, mIoU, pixel accuracy, per-class IoU, zero-shot prediction, tables.

Everything here works on label maps, features and trained models; nothing trains a network (the one
fit, :func:`fit_linear_head`, is the linear probe's head on frozen features). A trained model is
evaluated on a split batch by batch (:func:`iter_predictions`, :func:`evaluate_model`), so a split
larger than memory streams through.

The metrics follow the usual semantic-segmentation convention (and ESS / OpenESS's evaluation code):

* a confusion matrix ``cm[c_true, c_pred]`` counts pixels, ignoring pixels whose *target* is
  ``ignore_index`` (255);
* ``IoU_c = cm[c, c] / (row_c + col_c - cm[c, c])`` (true positives over the union of "is c" and
  "predicted c");
* ``mIoU`` is the mean of IoU over the classes that are *present*: a class that appears neither in
  the target nor in the prediction has an undefined IoU (0 / 0). It is reported as ``NaN`` in
  ``iou`` and left out of ``miou``. (A class that is predicted but never in the target has IoU 0
  and *does* count: predicting a class that is not there is a mistake.)
* pixel accuracy ``acc = trace(cm) / cm.sum()``.

All three are reported in **percent** (0-100), like the paper's tables.

Zero-shot prediction (the paper's inference, Sec. 3): L2-normalise the event network's per-pixel
features and the CLIP text embeddings of the class prompts; the class of a pixel is the text
embedding with the highest cosine similarity.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy import stats

from torch.utils.data import DataLoader, Dataset

from .clip.dense import check_text_embeddings, pixel_text_cosine
from .datasets.labels import IGNORE_INDEX, confusion_matrix, metrics_from_confusion
from .distill_data import DistillData
from .models import EventSegModel
from .models.event_seg import channel_argmax
from .paper_numbers import (PAPER_PER_CLASS_DSEC, PAPER_TABLE1_ANNOTATION_FREE, PAPER_TABLE1_FULLY_SUPERVISED,
                            PAPER_TABLE1_OPEN_VOCABULARY)
from .train_config import TrainConfig

# ---------------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------------


def segmentation_metrics(pred, target, num_classes: int, ignore_index: int = IGNORE_INDEX) -> dict:
    """mIoU, pixel accuracy and per-class IoU (percent) of a prediction against its labels.
    Taught in notebooks 03 and 07.

    ``pred`` and ``target`` are integer label maps of the same shape (numpy or torch); pixels with
    ``target == ignore_index`` are not counted. A class present in neither has IoU ``NaN`` and is
    left out of the mean (see the module docstring). Returns ``{'miou', 'acc', 'iou'}``.
    """
    return metrics_from_confusion(confusion_matrix(pred, target, num_classes, ignore_index))


class ConfusionMatrix:
    """Accumulate a confusion matrix over batches, then read the metrics once.

    Examples
    --------
    >>> cm = ConfusionMatrix(3)
    >>> cm.update(np.array([0, 1, 2]), np.array([0, 1, 1]))
    >>> round(cm.metrics()["acc"], 1)
    66.7
    """

    def __init__(self, num_classes: int, ignore_index: int = IGNORE_INDEX):
        self.num_classes = int(num_classes)
        self.ignore_index = ignore_index
        self.matrix = np.zeros((self.num_classes, self.num_classes), np.int64)

    def update(self, pred, target) -> None:
        self.matrix += confusion_matrix(pred, target, self.num_classes, self.ignore_index)

    def metrics(self) -> dict:
        return metrics_from_confusion(self.matrix)


# ---------------------------------------------------------------------------------------------
# Linear probe head
# ---------------------------------------------------------------------------------------------


def fit_linear_head(X: torch.Tensor, y: torch.Tensor, num_classes: int, *, epochs: int = 300, lr: float = 0.05,
                    weight_decay: float = 1e-4, seed: int | None = 0, batch_size: int | None = None,
                    generator: torch.Generator | None = None):
    """Multinomial logistic regression on frozen features: the point-wise linear probe's head. Taught in notebook 08.

    The one copy behind both probes: the event network's
    (:func:`openess_lite.experiments.probe.linear_probe`, full batch) and the frame teacher's card
    (:func:`openess_lite.recipes.frame_teacher.linear_probe`, shuffled mini-batches). Features are
    standardised per channel (so a random network's features, whatever their scale, get a fair
    probe); the fitted weights are folded back, so the returned head applies to the raw features:
    ``logits = X @ weight.T + bias``. Adam on cross-entropy.

    The logits are computed class-major, ``(C, P) = W Z^T + b``, and the cross-entropy as the mean
    of ``-log_softmax`` over that first axis: the same loss as ``F.cross_entropy(lin(Z), y)`` up to
    float rounding, and several times faster on a CPU (a log-softmax over a last axis of a few
    classes is much slower than over the first axis of a ``(C, P)`` tensor).

    Parameters
    ----------
    X : Tensor (P, D) float
        One feature vector per labelled pixel.
    y : LongTensor (P,), values in [0, num_classes)
    num_classes : int
    epochs : int
        Passes over the ``P`` pixels. Full batch (``batch_size=None``) takes one Adam step per
        pass, so ``epochs`` is the number of steps.
    lr, weight_decay : float
        Adam's.
    seed : int or None
        ``torch.manual_seed(seed)`` before the layer is initialised (it seeds torch's global RNG,
        as any ``manual_seed`` does); None initialises it from the global RNG as the caller left it.
    batch_size : int, optional
        Mini-batches of this many pixels, in a new random order every pass; None: full batch.
    generator : torch.Generator, optional
        Draws the mini-batch order (a caller that sampled the pixels with it passes it on);
        default: a new one seeded with ``seed`` (0 when None).

    Returns
    -------
    weight : Tensor (C, D); bias : Tensor (C,)
    """
    if X.ndim != 2 or y.ndim != 1 or len(X) != len(y):
        raise ValueError(f"expected X (P, D) and y (P,), got {tuple(X.shape)} and {tuple(y.shape)}")
    if len(y) and (int(y.min()) < 0 or int(y.max()) >= num_classes):
        raise ValueError(f"labels must be in [0, {num_classes}), got [{int(y.min())}, {int(y.max())}]")
    if batch_size is not None and batch_size < 1:
        raise ValueError(f"batch_size must be >= 1 or None (full batch), got {batch_size}")
    mean, std = X.mean(0), X.std(0).clamp(min=1e-6)
    Z = (X - mean) / std
    if seed is not None:
        torch.manual_seed(seed)
    lin = torch.nn.Linear(X.shape[1], num_classes)
    opt = torch.optim.Adam(lin.parameters(), lr=lr, weight_decay=weight_decay)
    if batch_size is not None and generator is None:
        generator = torch.Generator().manual_seed(0 if seed is None else seed)
    ZT, target = Z.t().contiguous(), y[None]           # (D, P), (1, P): class-major logits, see above
    for _ in range(epochs):
        order = [slice(None)] if batch_size is None else torch.randperm(len(Z), generator=generator).split(batch_size)
        for b in order:
            opt.zero_grad(set_to_none=True)
            logits = torch.addmm(lin.bias[:, None], lin.weight, ZT[:, b])                 # (C, B)
            (-F.log_softmax(logits, dim=0).gather(0, target[:, b]).mean()).backward()     # cross-entropy
            opt.step()
    with torch.no_grad():
        weight = lin.weight / std                       # W z = W (x - m) / s = (W / s) x - (W / s) m
        bias = lin.bias - weight @ mean
    return weight.detach(), bias.detach()


# ---------------------------------------------------------------------------------------------
# Zero-shot prediction
# ---------------------------------------------------------------------------------------------


def zero_shot_logits(features: torch.Tensor, text_embeddings: torch.Tensor) -> torch.Tensor:
    """Cosine similarity of every pixel's feature with every class's text embedding. Taught in notebook 09.

    Parameters
    ----------
    features : torch.Tensor, float, ``(B, D, H, W)``
        Per-pixel features in CLIP's text space (e.g. the event network after its text head).
    text_embeddings : torch.Tensor, float, ``(C, D)``
        One embedding per class (prompt ensemble), as from ``clip.text_embeddings``.

    Returns
    -------
    torch.Tensor, ``(B, C, H, W)``, values in [-1, 1].
    """
    if features.ndim != 4:
        raise ValueError(f"features must be (B, D, H, W), got shape {tuple(features.shape)}")
    if text_embeddings.ndim != 2:
        raise ValueError(f"text_embeddings must be (C, D), got shape {tuple(text_embeddings.shape)}")
    if features.shape[1] != text_embeddings.shape[1]:
        raise ValueError(f"feature dim D differs: features have {features.shape[1]}, "
                         f"text embeddings {text_embeddings.shape[1]}")
    return pixel_text_cosine(features, text_embeddings)


def predict_zero_shot(features: torch.Tensor, text_embeddings: torch.Tensor) -> torch.Tensor:
    """Open-vocabulary segmentation: the most similar text embedding per pixel. Taught in notebook 07.

    ``features (B, D, H, W)`` and ``text_embeddings (C, D)`` -> class ids ``(B, H, W)`` int64.
    Two identical rows are refused (``ValueError`` naming them): the arg-max would always pick the
    first, so the second class could never be predicted.
    """
    logits = zero_shot_logits(features, text_embeddings)      # checks the shapes first
    check_text_embeddings(text_embeddings, distinct=True)
    return logits.argmax(dim=1)


# ---------------------------------------------------------------------------------------------
# A trained model on a split: predictions batch by batch, metrics
# ---------------------------------------------------------------------------------------------


class _EvalBatches(Dataset):
    """Item ``j``: inputs and labels of samples ``j * batch_size ...`` in split order (for a DataLoader)."""

    def __init__(self, data, batch_size: int, label_role: str):
        self.data, self.batch_size, self.role = data, batch_size, label_role

    def __len__(self) -> int:
        return -(-len(self.data) // self.batch_size)

    def __getitem__(self, j: int) -> dict:
        idx = np.arange(j * self.batch_size, min(len(self.data), (j + 1) * self.batch_size))
        b = self.data.batch(idx, self.role)
        return {"input": b["input"], "labels": b["labels"]}


@torch.no_grad()
def iter_predictions(model: EventSegModel, data, text_embeddings: torch.Tensor | None = None, *,
                     batch_size: int = 16, classifier: bool = False, workers: int = 0):
    """Yield ``(pred (B, H, W), labels (B, H, W))`` batch by batch, in split order, on the CPU.

    Zero-shot through :meth:`EventSegModel.predict_zero_shot` (class scores at the network's half
    resolution, upsampled last; the same argmax as the full-resolution cosines up to float
    rounding), or through the linear classifier if ``classifier`` (:meth:`EventSegModel.classifier_scores`:
    the same fold, so the argmax of ``classifier(features(x))`` up to float rounding, without the
    ``feat_dim``-wide full-resolution map; ``tests/experiments/test_finetune_fast_paths.py``). Runs on the model's device.
    """
    model.eval()
    device = next(model.parameters()).device
    role = next(iter(data.text_embeddings))  # any role: only inputs and labels are used
    loader = DataLoader(_EvalBatches(data, batch_size, role), batch_size=None, num_workers=workers,
                        pin_memory=device.type == "cuda")
    for b in loader:
        x = b["input"].to(device, non_blocking=True)
        if classifier:
            pred = channel_argmax(model.classifier_scores(x))
        else:
            pred = model.predict_zero_shot(x, text_embeddings)
        yield pred.cpu(), b["labels"]


def predict(model: EventSegModel, data, text_embeddings: torch.Tensor | None = None,
            batch_size: int = 16, classifier: bool = False) -> torch.Tensor:
    """Zero-shot predictions ``(N, H, W)`` (or through the linear classifier if ``classifier``);
    Taught in notebook 07.
    for a large split use :func:`iter_predictions` (this holds all N maps)."""
    return torch.cat([p for p, _ in iter_predictions(model, data, text_embeddings, batch_size=batch_size,
                                                     classifier=classifier)])


def official_miou(iou) -> float:
    """mIoU the way ESS / OpenESS's ``evaluation/metrics.py`` reports it: the mean over *all* classes,
    a class absent from both labels and predictions (IoU ``NaN`` here) counting as 0."""
    return float(np.nan_to_num(np.asarray(iou, np.float64), nan=0.0).mean())


def evaluate_model(model: EventSegModel, data, cfg: TrainConfig, *, workers: int = 0) -> dict:
    """mIoU / acc / per-class IoU of a trained model on a split (zero-shot unless ``supervised``),
    accumulated batch by batch; ``miou_official``: :func:`official_miou` beside the kit's ``miou``
    Taught in notebook 06.
    (which leaves absent classes out)."""
    cm = ConfusionMatrix(data.num_classes)
    for pred, labels in iter_predictions(model, data, data.text_embeddings[cfg.text_role],
                                         classifier=cfg.method == "supervised", workers=workers):
        cm.update(pred, labels)
    metrics = cm.metrics()
    metrics["miou_official"] = official_miou(metrics["iou"])
    return metrics


def evaluate_pseudo_labels(data: DistillData) -> dict:
    """The teachers' own frame pseudo-labels against the ground truth: ``{role: metrics}``. Taught in notebook 07."""
    out = {}
    for role, pl in data.pseudo_labels.items():
        cm = ConfusionMatrix(data.num_classes)
        cm.update(pl, data.labels)
        out[role] = cm.metrics()
    return out


# ---------------------------------------------------------------------------------------------
# Comparing two methods over seeds
# ---------------------------------------------------------------------------------------------


def paired_difference_interval(a, b, confidence: float = 0.95) -> dict:
    r"""Mean paired difference ``a - b`` over seeds with its Student-t confidence interval.

    The runs are paired by seed (seed ``s`` of ``a`` and of ``b`` share the data order and, for
    fine-tuning, the head's initialisation), so the interval is on the per-seed differences
    :math:`d_s = a_s - b_s`: :math:`\bar d \pm t_{(1+\gamma)/2,\,n-1}\, s_d / \sqrt n`, with
    :math:`s_d` the sample standard deviation (``ddof=1``). With 3 seeds, :math:`t = 4.30` at 95 %.

    Parameters
    ----------
    a, b : sequence of float, shape (n,), n >= 2
        Per-seed scores (e.g. mIoU in percent), in the same seed order.
    confidence : float in (0, 1)

    Returns
    -------
    dict: ``mean``, ``low``, ``high`` (same unit as the scores), ``std`` (of the differences),
    ``n``, ``confidence`` and the per-seed ``diffs``.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1 or len(a) < 2:
        raise ValueError(f"need two equal-length 1-d score lists with >= 2 seeds, got shapes {a.shape} and {b.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    d = a - b
    n, mean, std = len(d), float(d.mean()), float(d.std(ddof=1))
    half = float(stats.t.ppf((1 + confidence) / 2, n - 1)) * std / math.sqrt(n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "std": std, "n": n,
            "confidence": confidence, "diffs": d.tolist()}


# ---------------------------------------------------------------------------------------------
# Result tables in the paper's layout
# ---------------------------------------------------------------------------------------------

# The kit's methods, in table order, and what they correspond to in the paper.
TABLE1_ROWS = {
    "random": ("Random init.", "-"),
    "maskclip": ("MaskCLIP pseudo-labels (distilled)", "MaskCLIP"),
    "dense_teacher": ("Dense-teacher pseudo-labels (distilled; stand-in for FC-CLIP)", "FC-CLIP"),
    "openess": ("OpenESS (F2E + T2E)", "OpenESS (best)"),
}

NOT_COMPARABLE = ("Paper numbers are on real DSEC-Semantic / DDD17-Seg with full-size CLIP models; "
                  "the kit's numbers are on its synthetic world with tiny bundled teachers. "
                  "Compare orderings, not absolute values.")


def fmt_cell(v, digits: int = 2) -> str:
    """A table cell: a number with ``digits`` decimals, ``?`` for None (a value not reported),
    ``n/a`` for NaN (a class absent from labels and prediction); a string is kept as it is."""
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "?" if v is None else "n/a"
    return f"{v:.{digits}f}"


def annotation_free_table(results: dict, *, setting: str = "frame2voxel", dataset: str = "synthetic",
                          extra_rows: dict | None = None) -> str:
    """Markdown table in the layout of the paper's Table 1 (annotation-free block). Taught in notebook 07.

    Parameters
    ----------
    results : dict
        ``{method: {'miou', 'acc', ...}}`` for methods named in :data:`TABLE1_ROWS` (others are
        listed after them under their own name).
    setting : str
        The event representation the kit used (``frame2voxel`` ...), shown in every kit row.
    dataset : str
        Name of the split the kit evaluated on.
    extra_rows : dict, optional
        More kit rows, e.g. the teachers' own frame pseudo-labels ``{'MaskCLIP on frames': metrics}``.
    """
    head = ("| Method | Paper row | Paper DDD17 mIoU | Paper DDD17 Acc | Paper DSEC mIoU | "
            f"Paper DSEC Acc | Kit setting | Kit {dataset} mIoU | Kit {dataset} Acc |")
    lines = [head, "|" + "---|" * 9]
    order = [m for m in TABLE1_ROWS if m in results] + [m for m in results if m not in TABLE1_ROWS]
    rows = [(m, results[m]) for m in order] + list((extra_rows or {}).items())
    for method, metrics in rows:
        label, paper_row = TABLE1_ROWS.get(method, (method, "-"))
        paper = PAPER_TABLE1_ANNOTATION_FREE.get(paper_row, {})
        dd, ds = paper.get("DDD17-Seg", {}), paper.get("DSEC-Semantic", {})
        p = [fmt_cell(dd.get("miou")) if paper else "-", fmt_cell(dd.get("acc")) if paper else "-",
             fmt_cell(ds.get("miou")) if paper else "-", fmt_cell(ds.get("acc")) if paper else "-"]
        lines.append(f"| {label} | {paper_row} | " + " | ".join(p) +
                     f" | {setting} | {fmt_cell(metrics['miou'])} | {fmt_cell(metrics['acc'])} |")
    lines.append("")
    lines.append(f"*{NOT_COMPARABLE}* Paper values: `evaluate.PAPER_TABLE1_ANNOTATION_FREE`.")
    return "\n".join(lines)


def per_class_table(results: dict, class_names, *, extra_rows: dict | None = None) -> str:
    """Markdown table of per-class IoU (percent): one row per method, one column per class. Taught in notebook 07."""
    names = list(class_names)
    lines = ["| Method | mIoU | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 2)]
    order = [m for m in TABLE1_ROWS if m in results] + [m for m in results if m not in TABLE1_ROWS]
    rows = [(m, results[m]) for m in order] + list((extra_rows or {}).items())
    for method, metrics in rows:
        if len(metrics["iou"]) != len(names):
            raise ValueError(f"{method}: {len(metrics['iou'])} IoU values for {len(names)} class names")
        label = TABLE1_ROWS.get(method, (method,))[0]
        lines.append(f"| {label} | {fmt_cell(metrics['miou'])} | " +
                     " | ".join(fmt_cell(v, 1) for v in metrics["iou"]) + " |")
    lines.append("")
    lines.append("IoU in percent; n/a = class absent from both labels and prediction (left out of mIoU).")
    return "\n".join(lines)


def json_safe(obj):
    """NaN -> None recursively, so the JSON is standard (json.dump would write NaN)."""
    if isinstance(obj, float):
        return None if math.isnan(obj) else obj
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    return obj


def write_tables(results: dict, out_dir, class_names, *, setting: str = "frame2voxel",
                 dataset: str = "synthetic", extra_rows: dict | None = None) -> dict:
    """Write ``table1_annotation_free.{md,json}`` and ``per_class_iou.{md,json}`` into ``out_dir``.

    The JSON files hold the kit's numbers, the paper's numbers and the not-comparable note, with
    NaN written as ``null``. Returns ``{name: path}`` of the files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    extra_rows = extra_rows or {}
    paths = {}
    md = annotation_free_table(results, setting=setting, dataset=dataset, extra_rows=extra_rows)
    paths["table1_md"] = out / "table1_annotation_free.md"
    paths["table1_md"].write_text("# Annotation-free ESS (layout of the paper's Table 1)\n\n" + md + "\n")
    paths["table1_json"] = out / "table1_annotation_free.json"
    paths["table1_json"].write_text(json.dumps(json_safe({
        "note": NOT_COMPARABLE, "setting": setting, "dataset": dataset,
        "kit": {m: {"miou": r["miou"], "acc": r["acc"]} for m, r in {**results, **extra_rows}.items()},
        "paper_real_data": PAPER_TABLE1_ANNOTATION_FREE}), indent=2))
    md = per_class_table(results, class_names, extra_rows=extra_rows)
    paths["per_class_md"] = out / "per_class_iou.md"
    paths["per_class_md"].write_text("# Per-class IoU (percent)\n\n" + md + "\n")
    paths["per_class_json"] = out / "per_class_iou.json"
    paths["per_class_json"].write_text(json.dumps(json_safe({
        "note": NOT_COMPARABLE, "class_names": list(class_names),
        "kit": {m: r["iou"] for m, r in {**results, **extra_rows}.items()},
        "paper_real_data_dsec": PAPER_PER_CLASS_DSEC}), indent=2))
    return paths


__all__ = ["confusion_matrix", "metrics_from_confusion", "segmentation_metrics", "ConfusionMatrix",
           "paired_difference_interval", "fit_linear_head", "iter_predictions", "predict", "official_miou",
           "evaluate_model", "evaluate_pseudo_labels",
           "zero_shot_logits", "predict_zero_shot", "annotation_free_table", "per_class_table",
           "write_tables", "json_safe", "fmt_cell", "PAPER_TABLE1_ANNOTATION_FREE", "PAPER_TABLE1_FULLY_SUPERVISED",
           "PAPER_TABLE1_OPEN_VOCABULARY", "PAPER_PER_CLASS_DSEC",
           "TABLE1_ROWS"]
