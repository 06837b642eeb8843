"""The annotation-free experiment (the paper's Table 1), end to end; ``openess reproduce`` drives it.

1. build (or reuse) the teacher caches of the train and test splits (:mod:`openess_lite.cache`);
2. train the annotation-free baselines and OpenESS on the train split (:mod:`openess_lite.train`):
   ``random`` (no training), ``maskclip`` (distil the MaskCLIP pseudo-labels), ``dense_teacher``
   (distil the dense teacher's pseudo-labels: the kit's stand-in for FC-CLIP) and ``openess``
   (F2E + alpha T2E); every run checkpoints, so an interrupted job resumes where it stopped;
3. evaluate each zero-shot on the test split, and the teachers' own *frame* pseudo-labels too;
4. write ``results/``: ``summary.json`` (method -> miou, acc, iou), the paper-layout tables
   (markdown + JSON, the paper's real-data numbers beside), figures (losses, per-class IoU,
   predictions, drawn by the driver :mod:`openess_lite.reproduce`) and ``run.json`` (configs, timings,
   teacher provenance).

Hyper-parameters are fixed in :func:`method_configs` (chosen on a held-out part of the *train*
split, never on the test split).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch

from .. import cache as C
from .. import evaluate as ev
from .. import train as T
from ..datasets.labels import class_names as dataset_class_names
from ..datasets.splits import holdout_by_sequence, resolve_splits, split_size
from ..models import save_model

RESULT_METHODS = ("random", "maskclip", "dense_teacher", "openess")


TEACHER_ROWS = {"maskclip": "MaskCLIP pseudo-labels on frames (teacher)",
                "dense_teacher": "Dense-teacher pseudo-labels on frames (teacher)"}
DEFAULT_STEPS, QUICK_STEPS = 500, 100


def method_configs(setting: str, steps: int, seed: int = 0, **overrides) -> dict:
    """The four runs of the annotation-free table, sharing everything but the objective."""
    base = T.TrainConfig(setting=setting, steps=steps, seed=seed, **overrides)
    return {m: replace(base, method=m) for m in RESULT_METHODS}


def teacher_set(image_size, params, teacher_dir=None) -> dict:
    """The frozen teachers of both cache roles (bundled, or ``<teacher_dir>/<name>.pt``)."""
    readouts = {"maskclip": params.maskclip_readout, "dense_teacher": params.dense_readout}
    weights = {role: (Path(teacher_dir) / f"{name}.pt" if teacher_dir else None)
               for role, name in C.TEACHER_ROLES.items()}
    return {role: C.load_teacher(role, image_size=image_size, readout=readouts[role], weights=weights[role])
            for role in C.TEACHER_ROLES}


def run_annotation_free(data: str = "synthetic", setting: str = "frame2voxel", *, quick: bool = False,
                        out="results", test: str | None = None, steps: int | None = None, seed: int = 0,
                        n_superpixels: int = 100, export: str | None = None, progress: bool = True,
                        command: str | None = None, teacher_dir: str | None = None, figures=None,
                        log=print) -> dict:
    """The main job as a function (``openess reproduce`` calls it). Returns the summary dict.

    ``figures``: optional ``figures(fig_dir, histories, results, teacher_rows, names, models, test_data,
    configs, class_set) -> list of paths`` that draws the run (the driver passes its plots); the
    paths are recorded in ``run.json``.
    """
    t_start = time.time()
    out = Path(out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    train_path, test_path, class_set = resolve_splits(data, test)
    steps = steps if steps is not None else (QUICK_STEPS if quick else DEFAULT_STEPS)
    params = C.CacheParams(n_superpixels=n_superpixels, dataset=class_set)
    size = split_size(train_path)
    teachers = teacher_set(size, params, teacher_dir)
    standin = any(t.standin for t in teachers.values())
    if standin:
        log("WARNING: bundled teachers missing; running with random STAND-IN teachers (numbers meaningless)")

    timings = {}
    t0 = time.time()
    caches = {"train": C.build_cache(train_path, params=params, teachers=teachers, progress=progress)}
    if test_path is not None:
        caches["test"] = C.build_cache(test_path, params=params, teachers=teachers, progress=progress)
    timings["cache_s"] = time.time() - t0
    t0 = time.time()
    train_data = T.load_distill_data(train_path, caches["train"], setting, progress=progress)
    if test_path is not None:
        test_data = T.load_distill_data(test_path, caches["test"], setting, progress=progress)
    else:
        is_test = holdout_by_sequence(train_data.sequence)
        train_data, test_data = (train_data.subset(torch.nonzero(~is_test).squeeze(1)),
                                 train_data.subset(torch.nonzero(is_test).squeeze(1)))
    timings["encode_s"] = time.time() - t0
    log(f"train {len(train_data)} samples, test {len(test_data)} samples, {size[0]}x{size[1]}, setting {setting}")

    configs = method_configs(setting, steps, seed)
    results, histories, models = {}, {}, {}
    for method, cfg in configs.items():
        t0 = time.time()
        cfg = replace(cfg, checkpoint=str(out / "checkpoints" / f"{setting}_{method}.pt"))
        configs[method] = cfg
        r = T.train(cfg, train_data, progress=progress)
        results[method] = T.evaluate_model(r.model, test_data, cfg)
        histories[method], models[method] = r.history, r.model
        timings[f"{method}_s"] = time.time() - t0
        log(f"{method:>14}: test mIoU {results[method]['miou']:.2f}  acc {results[method]['acc']:.2f}"
            f"  ({timings[f'{method}_s']:.0f} s)")
    teacher_rows = {TEACHER_ROWS[r]: m for r, m in T.evaluate_pseudo_labels(test_data).items()}

    names = dataset_class_names(class_set)
    dataset_name = "synthetic" if data == "synthetic" else Path(data).stem
    ev.write_tables(results, out, names, setting=setting, dataset=dataset_name, extra_rows=teacher_rows)
    summary = {m: {"miou": results[m]["miou"], "acc": results[m]["acc"], "iou": results[m]["iou"]}
               for m in RESULT_METHODS}
    (out / "summary.json").write_text(json.dumps(ev.json_safe(summary), indent=2))
    figure_paths = [] if figures is None else figures(out / "figures", histories, results, teacher_rows, names,
                                                      models, test_data, configs, class_set)
    timings["total_s"] = time.time() - t_start
    run_info = {"command": command, "data": str(data), "train_file": str(train_path),
                "test_file": str(test_path) if test_path else "held out by sequence from the train file",
                "setting": setting, "quick": quick, "steps": steps, "seed": seed, "standin_teachers": standin,
                "cache_params": asdict(params), "teachers": C.read_provenance(caches["train"])["teachers"],
                "configs": {m: asdict(c) for m, c in configs.items()}, "timings_s": timings,
                "teacher_frame_pseudo_labels": teacher_rows, "figures": [str(f) for f in figure_paths],
                "num_train": len(train_data), "num_test": len(test_data)}
    (out / "run.json").write_text(json.dumps(ev.json_safe(run_info), indent=2))
    if export:
        export_model(export, models["openess"], configs["openess"], train_data, results["openess"], run_info)
    log(f"wrote {out}/ in {timings['total_s']:.0f} s")
    return summary


def export_model(path, model, cfg, data, metrics: dict, run_info: dict) -> Path:
    """Write a small fp16 model file (plus a ``.md`` beside it with the command and the metrics it
    reached), loadable with :func:`openess_lite.models.load_model`."""
    path = Path(path)
    clean = {k: v for k, v in run_info.items() if k in ("command", "data", "setting", "steps", "seed", "quick",
                                                         "teachers", "cache_params", "standin_teachers")}
    save_model(path, model, config=asdict(cfg), text_role=cfg.text_role, metrics=metrics, run=clean)
    md = [f"# {path.name}", "", "OpenESS event network (F2E + T2E) trained by `openess reproduce`.", "",
          f"- command: `{run_info.get('command')}`", f"- setting: {cfg.setting}, steps: {cfg.steps}, seed: {cfg.seed}",
          f"- teachers: {json.dumps(run_info.get('teachers'))}",
          f"- zero-shot on the test split: mIoU {metrics['miou']:.2f}, acc {metrics['acc']:.2f} (percent)",
          "- per-class IoU: " + ", ".join(f"{n} {v:.1f}" if v == v else f"{n} n/a"
                                          for n, v in zip(data.class_names, metrics["iou"])),
          "", "Load with `openess_lite.models.load_model(path)`."]
    path.with_suffix(".md").write_text("\n".join(md) + "\n")
    return path


__all__ = ["RESULT_METHODS", "TEACHER_ROWS", "DEFAULT_STEPS", "QUICK_STEPS", "method_configs", "teacher_set",
           "run_annotation_free", "export_model"]
