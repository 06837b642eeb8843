"""The main job with its figures: what ``openess reproduce`` runs (:mod:`openess_lite.commands.reproduce`).

:func:`run` is :func:`~openess_lite.experiments.annotation_free.run_annotation_free` (the paper's
Table 1: teacher caches, the four methods, zero-shot evaluation, ``results/summary.json``, tables,
``run.json``) with the figures drawn here (:func:`write_figures`: loss curves, per-class IoU, a
prediction gallery); :func:`run_frame_teachers` runs it once per F2E frame teacher. The
annotation-efficient protocol (Tables 3 and 4) is :func:`openess_lite.experiments.study.run_efficient`.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .evaluate import predict
from .experiments.annotation_free import run_annotation_free, run_frame_teacher_study
from .viz import prediction_gallery


def run(data: str = "synthetic", setting: str = "frame2voxel", **kw) -> dict:
    """The main job with its figures (what ``openess reproduce`` runs). Returns the summary dict;
    keywords as :func:`~openess_lite.experiments.annotation_free.run_annotation_free`."""
    return run_annotation_free(data, setting, figures=write_figures, **kw)


def run_frame_teachers(frame_teachers, data: str = "synthetic", setting: str = "frame2voxel", out="results", **kw) -> dict:
    """The job once per F2E frame teacher, in ``<out>/frame_teachers/<name>/``, and their comparison
    (:func:`~openess_lite.experiments.annotation_free.run_frame_teacher_study`)."""
    return run_frame_teacher_study(frame_teachers, Path(out) / "frame_teachers", data=data, setting=setting,
                                   figures=write_figures, **kw)


def write_figures(fig_dir, histories, results, teacher_rows, names, models, test_data, configs,
                  class_set, n_examples: int = 3) -> list:
    """Loss curves, per-class IoU bars and a prediction gallery; returns the paths written."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for m, h in histories.items():
        if h:
            ax.plot([r["step"] for r in h], _smooth([r["loss"] for r in h]), label=m)
    ax.set_xlabel("step"), ax.set_ylabel("training loss (smoothed)"), ax.legend()
    fig.tight_layout()
    paths.append(fig_dir / "losses.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    rows = {**results, **teacher_rows}
    fig, ax = plt.subplots(figsize=(10, 3.8))
    width = 0.8 / len(rows)
    for j, (m, r) in enumerate(rows.items()):
        iou = np.nan_to_num(np.asarray(r["iou"], float))
        ax.bar(np.arange(len(names)) + j * width, iou, width, label=m[:40])
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names, rotation=30)
    ax.set_ylabel("IoU (%)"), ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths.append(fig_dir / "per_class_iou.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    idx = np.linspace(0, len(test_data) - 1, n_examples).round().astype(int)
    sub = test_data.subset(idx)
    preds = {m: predict(models[m], sub, sub.text_embeddings[configs[m].text_role]).numpy()
             for m in ("maskclip", "dense_teacher", "openess")}
    columns = {"events": sub.inputs, "ground truth": sub.labels.numpy(),
               "MaskCLIP frame PL": sub.pseudo_labels["maskclip"].numpy(),
               "dense-teacher frame PL": sub.pseudo_labels["dense_teacher"].numpy(),
               "distil MaskCLIP": preds["maskclip"], "distil dense teacher": preds["dense_teacher"],
               "OpenESS (events only)": preds["openess"]}
    fig = prediction_gallery(columns, class_set)
    paths.append(fig_dir / "predictions.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def _smooth(x, k: int = 10):
    x = np.asarray(x, float)
    if len(x) < k:
        return x
    return np.convolve(np.pad(x, (k - 1, 0), mode="edge"), np.ones(k) / k, mode="valid")


__all__ = ["run", "run_frame_teachers", "write_figures"]
