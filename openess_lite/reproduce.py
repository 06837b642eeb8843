"""``openess reproduce``: the main job, a thin driver over :mod:`openess_lite.experiments`.

``--protocol annotation-free`` (default) runs
:func:`~openess_lite.experiments.annotation_free.run_annotation_free` (the paper's Table 1: teacher
caches, the four methods, zero-shot evaluation, ``results/summary.json``, tables, ``run.json``) and
draws its figures here (loss curves, per-class IoU, a prediction gallery); ``--protocol efficient``
runs :func:`~openess_lite.experiments.study.run_efficient` (Tables 3 and 4). ``--device``, ``--amp``,
``--workers`` (:func:`openess_lite.train.add_device_args`) go to every training run and evaluation of either;
``--teacher-dir`` and ``--e2vid-checkpoint`` (the real-data options) to either too.
"""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from .cache import FRAME_TEACHERS
from .experiments.annotation_free import (BUNDLE_DIR, DEFAULT_STEPS, QUICK_STEPS, bundle_run, run_annotation_free,
                                          run_frame_teacher_study)
from .experiments.study import run_efficient
from .models import SETTINGS
from .train import add_device_args, device_kwargs, predict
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


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--protocol", default="annotation-free", choices=("annotation-free", "efficient"),
                        help="'annotation-free' (default): distil and evaluate zero-shot (Table 1); "
                             "'efficient': linear probing, label budgets and ablations (Tables 3 and 4), "
                             "see openess_lite.experiments and `python -m openess_lite.experiments --help`")
    parser.add_argument("--data", default="synthetic",
                        help="'synthetic' (the bundled split) or a sample FILE (e.g. a DSEC subsample)")
    parser.add_argument("--test", default=None,
                        help="test sample file for --data FILE (default: hold out the last sequences)")
    parser.add_argument("--setting", default="frame2voxel", choices=SETTINGS)
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_STEPS} steps per method (a few minutes)")
    parser.add_argument("--steps", type=int, default=None,
                        help=f"training steps per method (default {DEFAULT_STEPS}, --quick {QUICK_STEPS})")
    parser.add_argument("--superpixels", type=int, default=100, help="SLIC superpixels per frame (M)")
    parser.add_argument("--seed", type=int, default=0, help="one seed (see --seeds)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="train every method once per seed and report mean ± std and OpenESS minus each "
                             "baseline with a 95%% paired Student-t interval (e.g. --seeds 0 1 2)")
    parser.add_argument("--frame-teacher", default="ssl", choices=sorted(FRAME_TEACHERS),
                        help="F2E frame teacher: 'ssl' (default, the self-supervised frame encoder, as in the "
                             "paper's experiments), 'dense' or 'vit' (a CLIP teacher's features)")
    parser.add_argument("--frame-teachers", nargs="+", default=None, choices=sorted(FRAME_TEACHERS),
                        help="the frame-teacher study: run once per frame teacher (baselines once) into "
                             "OUT/frame_teachers/ and compare OpenESS across them (e.g. --frame-teachers ssl dense vit)")
    parser.add_argument("--bundle", nargs="?", const=str(BUNDLE_DIR), default=None, metavar="DIR",
                        help="after the run, copy summary.json, run.json and the tables into DIR "
                             "(default data/annotation_free/) for the README and notebook quotes; with "
                             "--frame-teachers, the first frame teacher's run and the study's comparison")
    parser.add_argument("--out", default="results", help="output folder (default results/)")
    parser.add_argument("--export", default=None, help="also write the OpenESS model to this .pt file (first seed; "
                                                       "with --frame-teachers, the first frame teacher's)")
    parser.add_argument("--teacher-dir", default=None, metavar="DIR",
                        help="teachers from DIR instead of the bundled ones, one weights file per role: the paper's "
                             "real backbones ViT-B-16.openai.<suffix> (MaskCLIP) and "
                             "convnext_large_d_320.laion2b_s29b_b131k_ft_soup.<suffix> (FC-CLIP's CLIP), suffix "
                             ".safetensors/.bin/.pt/.pth (openess_lite.cache.fetch_real_teacher writes them), or "
                             "<bundled-name>.pt checkpoints (openess-synthetic-vit.pt, openess-synthetic-dense.pt)")
    parser.add_argument("--e2vid-checkpoint", default=None, metavar="PATH",
                        help="with --setting frame2recon (or --protocol efficient: its frame2recon cells): the "
                             "reconstructions come from this E2VID checkpoint (rpg_e2vid's format, e.g. "
                             "E2VID_lightweight.pth.tar) instead of the kit's ReconNet")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument("--no-progress", action="store_true")
    add_device_args(parser)   # --device, --amp, --workers: every training run and evaluation of the job


def main(args) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    devices = device_kwargs(args)   # an unavailable --device (or --amp off CUDA) fails here, before any work
    if args.protocol == "efficient":   # the study takes the real-data options too (its settings are its own)
        run_efficient(args.out, args.data, quick=args.quick, test=args.test, progress=not args.no_progress,
                      teacher_dir=args.teacher_dir, e2vid_checkpoint=args.e2vid_checkpoint, **devices)
        return 0
    command = "openess reproduce " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 1 else None
    common = dict(quick=args.quick, test=args.test, steps=args.steps, seed=args.seed, seeds=args.seeds,
                  n_superpixels=args.superpixels, progress=not args.no_progress, command=command,
                  teacher_dir=args.teacher_dir, e2vid_checkpoint=args.e2vid_checkpoint, **devices)
    if args.frame_teachers:
        # the first frame teacher's run is the reference: it is exported and bundled, with the comparison
        run_frame_teachers(args.frame_teachers, args.data, args.setting, out=args.out, export=args.export, **common)
        bundled = Path(args.out) / "frame_teachers" / args.frame_teachers[0]
    else:
        run(args.data, args.setting, out=args.out, export=args.export, frame_teacher=args.frame_teacher, **common)
        bundled = Path(args.out)
    if args.bundle:
        for path in bundle_run(bundled, args.bundle):
            print(f"bundled {path}")
    return 0


__all__ = ["run", "run_frame_teachers", "write_figures", "configure_parser", "main"]
