"""Speed of one cell of the annotation-efficient study, before and after its fast paths.

A cell is a linear probe (``LP``) or an early-stopped fine-tune under a label budget
(:mod:`openess_lite.experiments.study`). Both ways run in this process, on the bundled synthetic
split (the study's fit / hold-out / test parts of the frame2voxel setting), from the same
initialisation (random, or ``--init`` a pre-training checkpoint), and print CPU and wall seconds,
the ratio before / after and both results:

* ``LP`` before: pixel-major logits and ``F.cross_entropy`` in the probe's 300 full-batch Adam
  steps, and test predictions through the full-resolution features
  (``classifier(features(x)).argmax(1)``); after: :func:`~openess_lite.experiments.probe.linear_probe`
  (class-major logits; :meth:`~openess_lite.models.EventSegModel.classifier_scores` and
  :func:`~openess_lite.models.event_seg.channel_argmax`).
* fine-tune before: the run resumed from a temporary checkpoint every ``eval_every`` steps, each
  hold-out and the test evaluated through the full-resolution features; after:
  :func:`~openess_lite.experiments.finetune.finetune` (one run, the hold-out evaluated in place by
  its ``monitor``, the classifier's half-resolution scores).

The same steps, hence the same weights, bitwise, for the fine-tune (its evaluations and the probe's
head: float rounding; ``tests/experiments/test_finetune_fast_paths.py``), so the results printed agree to rounding.

Run:  taskset -c 1 python benchmarks/bench_efficient_cell.py [--protocols LP 0.01 full] [--epoch-scale 0.4]
      [--init CHECKPOINT] [--threads 1]

Compare within one run only; on a machine shared with other jobs the wall clock also counts time
spent waiting for the core (CPU seconds do not).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch
import torch.nn.functional as F

from openess_lite.datasets.splits import budget_mask, holdout_by_sequence
from openess_lite.datasets.synthetic_split import split_path
from openess_lite.evaluate import ConfusionMatrix, official_miou
from openess_lite.experiments import labelled_data, official_steps
from openess_lite.experiments.finetune import finetune, model_from_checkpoint
from openess_lite.experiments.probe import linear_probe, random_model, sample_pixel_features, set_classifier
from openess_lite.train import train
from openess_lite.train_config import TrainConfig

SETTING = "frame2voxel"


def splits(holdout_fraction: float = 0.2) -> dict:
    """The study's fit / hold-out / test parts of the bundled split (:class:`~.study._Study`)."""
    tr = labelled_data(split_path("train"), SETTING)
    is_holdout = holdout_by_sequence(tr.sequence, holdout_fraction)
    return {"fit": tr.subset(torch.nonzero(~is_holdout).squeeze(1)),
            "holdout": tr.subset(torch.nonzero(is_holdout).squeeze(1)), "test": labelled_data(split_path("test"), SETTING)}


# --- before -------------------------------------------------------------------------------------


@torch.no_grad()
def before_evaluate(model, data, batch_size: int = 16) -> dict:
    """Classifier metrics the former way: full-resolution features, the classifier on every pixel."""
    model.eval()
    cm = ConfusionMatrix(data.num_classes)
    for i in range(0, len(data), batch_size):
        x = data.inputs[i:i + batch_size].float()
        cm.update(model.classifier(model.features(x)).argmax(1), data.labels[i:i + batch_size])
    metrics = cm.metrics()
    metrics["miou_official"] = official_miou(metrics["iou"])
    return metrics


def before_fit_head(X, y, num_classes, steps, lr=0.05, weight_decay=1e-4, seed=0):
    """The probe's former loop: pixel-major logits ``lin(Z)``, ``F.cross_entropy``."""
    mean, std = X.mean(0), X.std(0).clamp(min=1e-6)
    Z = (X - mean) / std
    torch.manual_seed(seed)
    lin = torch.nn.Linear(X.shape[1], num_classes)
    opt = torch.optim.Adam(lin.parameters(), lr=lr, weight_decay=weight_decay)
    for _ in range(steps):
        opt.zero_grad(set_to_none=True)
        F.cross_entropy(lin(Z), y).backward()
        opt.step()
    with torch.no_grad():
        weight = lin.weight / std
        return weight, lin.bias - weight @ mean


def before_lp(model, sp, seed, n_pixels, steps) -> dict:
    X, y = sample_pixel_features(model, sp["fit"], n_pixels, seed=seed)
    set_classifier(model, *before_fit_head(X, y, sp["fit"].num_classes, steps, seed=seed))
    return before_evaluate(model, sp["test"])


def before_finetune(init, sp, fraction, steps, lr, seed, eval_every, patience) -> dict:
    """The former early-stopped fine-tune: chunks of ``eval_every`` steps resumed from a checkpoint."""
    keep = torch.nonzero(budget_mask(sp["fit"].sequence, fraction)).squeeze(1)
    data = sp["fit"].subset(keep)
    cfg = TrainConfig(method="supervised", setting=SETTING, steps=steps, lr=lr, seed=seed,
                      warmup_steps=min(10, max(1, steps // 10)), init_from=str(init) if init else None)
    curve, best, best_state, best_step, since, done = [], -1.0, None, 0, 0, 0
    with tempfile.TemporaryDirectory() as tmp:
        run = replace(cfg, checkpoint=str(Path(tmp) / "finetune.pt"), checkpoint_every=eval_every)
        while done < cfg.steps and since < patience:
            r = train(run, data, stop_after=eval_every, progress=False)
            done = min(cfg.steps, done + eval_every)
            score = before_evaluate(r.model, sp["holdout"])["miou"]
            curve.append([done, score])
            if score > best:
                best, best_step, since = score, done, 0
                best_state = {k: v.clone() for k, v in r.model.state_dict().items()}
            else:
                since += 1
    r.model.load_state_dict(best_state)
    return {**before_evaluate(r.model, sp["test"]), "best_step": best_step, "steps_run": done}


# --- timing ---------------------------------------------------------------------------------------


def timed(fn):
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - w0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--protocols", nargs="+", default=["LP", "0.01"], help="LP, budgets (0.01 ...) or full")
    ap.add_argument("--epoch-scale", type=float, default=0.4, help="fine-tuning length (the study's)")
    ap.add_argument("--lr", type=float, default=1e-3, help="fine-tuning learning rate (the study's choice)")
    ap.add_argument("--init", default=None, help="a pre-training checkpoint (default: random initialisation)")
    ap.add_argument("--eval-every", type=int, default=20)
    ap.add_argument("--patience", type=int, default=3)
    ap.add_argument("--probe-pixels", type=int, default=100_000)
    ap.add_argument("--probe-steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    sp = splits()
    _ = before_evaluate(random_model(SETTING, sp["fit"], 0), sp["holdout"])   # warm-up (first calls are slower)
    print(f"{'cell':>8} {'way':>7} {'CPU s':>7} {'wall s':>7}  result")
    for protocol in args.protocols:
        def make_model():
            return (random_model(SETTING, sp["fit"], args.seed) if args.init is None
                    else model_from_checkpoint(args.init))
        if protocol == "LP":
            before = lambda: before_lp(make_model(), sp, args.seed, args.probe_pixels, args.probe_steps)  # noqa: E731
            after = lambda: linear_probe(make_model(), sp["fit"], sp["test"], n_pixels=args.probe_pixels,  # noqa: E731
                                         steps=args.probe_steps, seed=args.seed)
        else:
            fraction = 1.0 if protocol == "full" else float(protocol)
            n = int(budget_mask(sp["fit"].sequence, fraction).sum())
            steps = official_steps(fraction, n, 8, args.epoch_scale)
            before = lambda: before_finetune(args.init, sp, fraction, steps, args.lr, args.seed,  # noqa: E731
                                             args.eval_every, args.patience)
            after = lambda: finetune(args.init, sp["fit"], sp["test"], fraction, setting=SETTING, steps=steps,  # noqa: E731
                                     seed=args.seed, lr=args.lr, progress=False, holdout=sp["holdout"],
                                     eval_every=args.eval_every, patience=args.patience)
        rb, cb, wb = timed(before)
        ra, ca, wa = timed(after)
        for way, r, c, w in (("before", rb, cb, wb), ("after", ra, ca, wa)):
            extra = f", best step {r['best_step']} of {r['steps_run']}" if "best_step" in r else ""
            print(f"{protocol:>8} {way:>7} {c:7.1f} {w:7.1f}  mIoU {r['miou']:.4f}{extra}")
        print(f"{protocol:>8} ratio before / after: CPU {cb / ca:.2f}x, wall {wb / wa:.2f}x; "
              f"mIoU difference {ra['miou'] - rb['miou']:+.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
