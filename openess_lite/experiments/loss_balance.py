"""The F2E / T2E balance: does F2E's share of the loss keep OpenESS below T2E alone?

OpenESS trains :math:`L = L_{F2E} + \\alpha L_{T2E}` with :math:`\\alpha = 1` (the paper's equation
and the official code's default). In the bundled annotation-free run (``data/annotation_free/``)
OpenESS scores below T2E alone (the dense-teacher baseline) on every seed, for every frame teacher,
so adding F2E costs zero-shot mIoU here. The hypothesis tested: F2E's InfoNCE over the
batch's superpixels is the larger loss and shapes the shared backbone at the faithful weights.

This study tests it without touching the test split:

1. **Choose** ``alpha`` on a hold-out taken from the train split (its last sequences,
   :func:`~openess_lite.datasets.splits.holdout_by_sequence`): OpenESS at every ``alpha`` of the grid
   and T2E alone, each trained on the rest of the train split with 3 seeds and scored zero-shot on the
   hold-out. Each run also records its loss terms (mean over the first and the last
   :data:`LOSS_WINDOW` steps), so the F2E / T2E magnitudes are measured, not assumed.
2. **Measure** the chosen ``alpha`` (the best mean hold-out mIoU) once: trained on the whole train
   split with the same seeds and scored on test, beside OpenESS at ``alpha = 1`` trained again the
   same way (which must reproduce the bundled run's OpenESS: a check that the comparison is like for
   like) and the bundled run's T2E alone of the same seeds, with paired 95 % intervals.

Every run is one *cell*, stored as its own JSON file as soon as it ends, so an interrupted study
resumes where it stopped and two processes can share the cells (``--shard 0/2`` and ``--shard 1/2``);
a last call without ``--shard`` (or any call that finds every cell done) writes the summary.

Run:  openess loss-balance --out results/loss_balance [--alphas 1 3 10] [--seeds 0 1 2] [--shard I/N]
      [--threads 1]
"""
from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from .. import cache as C
from .. import distill_data as DD
from .. import evaluate as ev
from .. import train as T
from ..datasets.splits import holdout_by_sequence, resolve_splits, split_size
from ..safe_io import atomic_save
from .annotation_free import ANNOTATION_FREE_DIR, CONFIDENCE, DEFAULT_STEPS, method_configs

ALPHAS = (1.0, 3.0, 10.0)
"""The grid of T2E weights: the faithful 1 and two larger weights, a factor of about 3 apart."""
LOSS_WINDOW = 50
"""Steps averaged for the loss terms recorded at the start and at the end of a run."""
BUNDLED = ANNOTATION_FREE_DIR / "loss_balance.json"


def cell_keys(alphas, seeds, chosen_alpha=None) -> list[str]:
    """Every run of the study: ``holdout/openess/a<alpha>/s<seed>``, ``holdout/dense_teacher/s<seed>``
    and, once ``alpha`` is chosen, ``test/openess/a<alpha>/s<seed>`` for it and for ``alpha = 1``."""
    keys = [f"holdout/openess/a{a:g}/s{s}" for a in alphas for s in seeds]
    keys += [f"holdout/dense_teacher/s{s}" for s in seeds]
    if chosen_alpha is not None:
        keys += [f"test/openess/a{a:g}/s{s}" for a in sorted({float(chosen_alpha), 1.0}) for s in seeds]
    return keys


def parse_key(key: str) -> tuple[str, str, float, int]:
    """``(part, method, alpha, seed)`` of a cell key (``alpha`` 1 for T2E alone, where it has no effect)."""
    part, method, *rest = key.split("/")
    alpha = float(rest[0][1:]) if len(rest) == 2 else 1.0
    return part, method, alpha, int(rest[-1][1:])


def loss_terms(history: list[dict], window: int = LOSS_WINDOW) -> dict:
    """Mean of each loss term (``loss``, ``f2e``, ``t2e``, ``ce``) over the first and the last
    ``window`` steps of a training history: ``{'first': {...}, 'last': {...}}``."""
    terms = [k for k in history[0] if k not in ("step", "lr")]
    return {name: {k: float(np.mean([h[k] for h in part])) for k in terms}
            for name, part in (("first", history[:window]), ("last", history[-window:]))}


def choose_alpha(cells: dict, alphas, seeds) -> float:
    """The ``alpha`` with the best mean hold-out mIoU over seeds (the smaller one on a tie)."""
    means = {a: np.mean([cells[f"holdout/openess/a{a:g}/s{s}"]["miou"] for s in seeds]) for a in alphas}
    return max(sorted(alphas), key=lambda a: means[a])


def summarize(cells: dict, alphas, seeds, chosen: float, bundled_summary: dict) -> dict:
    """Hold-out table (mean and std per ``alpha`` and T2E alone, the loss terms at the end), the
    chosen ``alpha``, and its test mIoU against the bundled run's OpenESS and T2E alone (paired)."""
    def per_seed(fmt):
        return [cells[fmt.format(s=s)]["miou"] for s in seeds]

    t2e = per_seed("holdout/dense_teacher/s{s}")
    rows = {}
    for a in alphas:
        scores = per_seed(f"holdout/openess/a{a:g}/s{{s}}")
        last = [cells[f"holdout/openess/a{a:g}/s{s}"]["loss_terms"]["last"] for s in seeds]
        rows[f"{a:g}"] = {"miou": scores, "mean": float(np.mean(scores)), "std": float(np.std(scores, ddof=1)),
                          "minus_t2e_alone": ev.paired_difference_interval(scores, t2e, CONFIDENCE),
                          "f2e_last": float(np.mean([x["f2e"] for x in last])),
                          "t2e_last": float(np.mean([x["t2e"] for x in last]))}
    test = per_seed(f"test/openess/a{chosen:g}/s{{s}}")
    alpha1 = per_seed("test/openess/a1/s{s}")
    bundled = {m: [bundled_summary[m]["per_seed"][str(s)]["miou"] for s in seeds]
               for m in ("openess", "dense_teacher")}
    return {"holdout": {"openess": rows, "t2e_alone": {"miou": t2e, "mean": float(np.mean(t2e)),
                                                        "std": float(np.std(t2e, ddof=1))}},
            "chosen_alpha": chosen,
            "test": {"chosen": {"miou": test, "mean": float(np.mean(test)), "std": float(np.std(test, ddof=1))},
                     "alpha1": alpha1, "bundled_openess_alpha1": bundled["openess"],
                     "alpha1_minus_bundled_max_abs": float(np.max(np.abs(np.subtract(alpha1, bundled["openess"])))),
                     "bundled_t2e_alone": bundled["dense_teacher"],
                     "chosen_minus_alpha1": ev.paired_difference_interval(test, alpha1, CONFIDENCE),
                     "chosen_minus_t2e_alone": ev.paired_difference_interval(test, bundled["dense_teacher"],
                                                                             CONFIDENCE)}}


def sentence(result: dict) -> str:
    """A loss-balance result in one paragraph, stored in its file as ``sentence`` (``docs/`` quotes it)."""
    s = result["summary"]
    rows, t2e = s["holdout"]["openess"], s["holdout"]["t2e_alone"]
    one = rows["1"]
    grid = ", ".join(f"alpha {a}: {r['mean']:.1f}" for a, r in rows.items())
    test = s["test"]
    d1, dt = test["chosen_minus_alpha1"], test["chosen_minus_t2e_alone"]
    return (f"On the hold-out of the train split ({len(t2e['miou'])} seeds, zero-shot mIoU), OpenESS scores {grid}, "
            f"against {t2e['mean']:.1f} for T2E alone; at alpha = 1 the F2E term ends at {one['f2e_last']:.2f} and "
            f"the T2E term at {one['t2e_last']:.2f}. The hold-out chooses alpha = {s['chosen_alpha']:g}; on test it "
            f"scores {test['chosen']['mean']:.1f}, {d1['mean']:+.2f} [{d1['low']:+.2f}, {d1['high']:+.2f}] against "
            f"OpenESS at alpha = 1 (trained again: within {test['alpha1_minus_bundled_max_abs']:.3f} mIoU of the "
            f"bundled run on every seed) and {dt['mean']:+.2f} [{dt['low']:+.2f}, {dt['high']:+.2f}] against "
            f"T2E alone (paired 95 % intervals).")


def run_cell(key: str, data: dict, steps: int, checkpoint_dir: Path, progress: bool) -> dict:
    """Train and score one cell: OpenESS at its ``alpha`` (or T2E alone) on the cell's part."""
    part, method, alpha, seed = parse_key(key)
    train_data, eval_data = data[part]
    cfg = method_configs("frame2voxel", steps, seed, (method,))[method]
    name = key.replace("/", "_") + ".pt"
    cfg = replace(cfg, alpha=alpha, checkpoint=str(checkpoint_dir / name))
    t0 = time.time()
    r = T.train(cfg, train_data, progress=progress)
    metrics = ev.evaluate_model(r.model, eval_data, cfg)
    return {**{k: metrics[k] for k in ("miou", "acc", "iou")}, "key": key, "alpha": alpha,
            "loss_terms": loss_terms(r.history), "seconds": time.time() - t0}


def load_parts(progress: bool) -> dict:
    """``{'holdout': (fit, holdout), 'test': (train, test), 'identity': str}``: the bundled split's
    encoded samples, and the train cache's provenance key (its teachers, readouts and parameters)."""
    train_path, test_path, class_set = resolve_splits("synthetic", None)
    params = C.CacheParams(dataset=class_set)
    teachers = C.teacher_set(split_size(train_path), params)
    caches = {p: C.build_cache(path, params=params, teachers=teachers, progress=progress)
              for p, path in (("train", train_path), ("test", test_path))}
    train_data = DD.load_distill_data(train_path, caches["train"], "frame2voxel", progress=progress)
    test_data = DD.load_distill_data(test_path, caches["test"], "frame2voxel", progress=progress)
    held = holdout_by_sequence(train_data.sequence)
    fit = train_data.subset(torch.nonzero(~held).squeeze(1))
    holdout = train_data.subset(torch.nonzero(held).squeeze(1))
    return {"holdout": (fit, holdout), "test": (train_data, test_data),
            "identity": C.provenance_key(C.read_provenance(caches["train"]))}


def check_identity(out: Path, identity: dict) -> None:
    """Record what the study's cells depend on in ``out/identity.json`` on the first call; refuse a
    folder whose cells were made with other teachers, readouts or steps (they would be reused)."""
    path = out / "identity.json"
    if path.exists() and json.loads(path.read_text()) != identity:
        raise ValueError(f"{out} holds cells made with {json.loads(path.read_text())}, not {identity} "
                         "(other teachers, readouts or steps): use a fresh --out")
    path.write_text(json.dumps(identity))


def run_study(out, alphas=ALPHAS, seeds=(0, 1, 2), steps: int = DEFAULT_STEPS, shard=(0, 1),
              progress: bool = True, log=print) -> dict | None:
    """Run this shard's missing cells; return the result once every cell exists (else None)."""
    out = Path(out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    (out / "checkpoints").mkdir(exist_ok=True)
    alphas, seeds = tuple(float(a) for a in alphas), tuple(int(s) for s in seeds)
    if len(seeds) < 2 or not alphas or any(a <= 0 for a in alphas):
        raise ValueError(f"need >= 2 seeds and positive alphas, got seeds {seeds}, alphas {alphas}")
    index, count = shard
    data = load_parts(progress)
    check_identity(out, {"cache": data.get("identity"), "steps": steps})

    def cell_file(key):
        return out / "cells" / (key.replace("/", "_") + ".json")

    def run_missing(keys):
        for i, key in enumerate(keys):
            if i % count != index or cell_file(key).exists():
                continue
            cell = run_cell(key, data, steps, out / "checkpoints", progress)
            with atomic_save(cell_file(key)) as tmp:
                tmp.write_text(json.dumps(ev.json_safe(cell), indent=1))
            log(f"{key}: mIoU {cell['miou']:.2f} ({cell['seconds']:.0f} s)")

    def done(keys):
        return all(cell_file(k).exists() for k in keys)

    def read(keys):
        return {k: json.loads(cell_file(k).read_text()) for k in keys}

    first = cell_keys(alphas, seeds)
    run_missing(first)
    if not done(first):
        return None
    chosen = choose_alpha(read(first), alphas, seeds)
    every = cell_keys(alphas, seeds, chosen)
    run_missing(every)
    if not done(every):
        return None
    cells = read(every)
    bundled_summary = json.loads((ANNOTATION_FREE_DIR / "summary.json").read_text())
    run_file = ANNOTATION_FREE_DIR / "run.json"
    bundled_steps = json.loads(run_file.read_text())["steps"] if run_file.exists() else None
    if bundled_steps is not None and bundled_steps != steps:
        log(f"WARNING: {steps} steps per run, the bundled run has {bundled_steps}: the test comparison is not like for like")
    result = {"about": __doc__.splitlines()[0], "alphas": list(alphas), "seeds": list(seeds), "steps": steps,
              "bundled_run_steps": bundled_steps,
              "holdout": "the last sequences of the train split (holdout_by_sequence, 20 %)",
              "bundled_run": str(ANNOTATION_FREE_DIR.name), "cells": cells,
              "summary": summarize(cells, alphas, seeds, chosen, bundled_summary)}
    result["sentence"] = sentence(result)
    with atomic_save(out / "loss_balance.json") as tmp:   # two shards may both get here: each writes whole
        tmp.write_text(json.dumps(ev.json_safe(result), indent=1))
    log(result["sentence"])
    return result


__all__ = ["ALPHAS", "LOSS_WINDOW", "BUNDLED", "cell_keys", "parse_key", "loss_terms", "choose_alpha", "summarize",
           "sentence", "run_cell", "load_parts", "check_identity", "run_study"]
