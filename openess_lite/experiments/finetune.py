"""Pre-training runs of the study and fine-tuning under a label budget.

Pre-training is :func:`openess_lite.train.train` with a distillation method (the same config as
the main job, :func:`~openess_lite.experiments.annotation_free.method_configs`); fine-tuning is
``method='supervised'`` with ``init_from`` a pre-training checkpoint, on the samples of a budget.
"""
from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import torch

from .. import cache as C
from .. import frozen_teachers as FT
from ..datasets.splits import budget_mask, sequence_indices, split_size
from ..datasets.synthetic_split import split_path
from ..models import load_model
from ..distill_data import load_distill_data
from ..evaluate import evaluate_model
from ..train import build_model, load_checkpoint, save_checkpoint, train
from ..train_config import TrainConfig, config_from_dict
from .annotation_free import method_configs


def finished_checkpoint(path, cfg: TrainConfig) -> bool:
    """True when ``path`` is a training checkpoint of exactly ``cfg`` that reached ``cfg.steps``
    and records its model config (so :func:`openess_lite.models.load_model` can rebuild it)."""
    if not Path(path).exists():
        return False
    ckpt = load_checkpoint(path)
    return ckpt["config"] == cfg.identity() and ckpt["step"] >= cfg.steps and "model_config" in ckpt


def pretrain(method: str, setting: str, distill_data, *, steps: int, ckpt_dir, seed: int = 0,
             tag: str = "", progress: bool = True, log=print, device="cpu", amp: bool = False, workers: int = 0,
             **overrides) -> Path:
    """Pre-train (or reuse, or resume) one run; returns the path of its training checkpoint.

    The config is :func:`~openess_lite.experiments.annotation_free.method_configs`' base with ``method`` swapped in.
    The checkpoint is ``{setting}_{method}{tag}_s{steps}.pt`` in ``ckpt_dir``; the main job's
    ``{setting}_{method}.pt`` is used instead when its config is exactly this one. A finished
    checkpoint of this config is returned without touching the data (so ``distill_data`` may be
    None, or a function that makes the data, called only when training must run); an unfinished
    one resumes. Every method of a study gets the same steps, so
    comparisons between them are fair. ``device``, ``amp``, ``workers``: as :func:`openess_lite.train.train`
    (not part of the config: a checkpoint made on one device is reused on another).
    """
    base = method_configs(setting, steps, seed, **overrides)["openess"]
    cfg = replace(base, method=method)
    main_job = Path(ckpt_dir) / f"{setting}_{method}{tag}.pt"
    path = Path(ckpt_dir) / f"{setting}_{method}{tag}_s{steps}.pt"
    for candidate in (main_job, path):
        if finished_checkpoint(candidate, cfg):
            log(f"reusing finished checkpoint {candidate}")
            return candidate
    if distill_data is None:
        raise ValueError(f"no finished checkpoint {path} and no data to pre-train on")
    data = distill_data() if callable(distill_data) else distill_data
    train(replace(cfg, checkpoint=str(path)), data, progress=progress, device=device, amp=amp, workers=workers)
    return path


def model_from_checkpoint(path):
    """The :class:`~openess_lite.models.EventSegModel` of a training checkpoint (eval mode)."""
    return load_model(path)[0]


def checkpoint_from_model(model, cfg, path) -> Path:
    """Save any :class:`~openess_lite.models.EventSegModel` (e.g. the bundled exported one) as a
    training checkpoint, so it can serve as ``TrainConfig.init_from``."""
    return save_checkpoint(path, model, None, None, cfg.steps, [], cfg)


def openess_model(path=None, *, setting: str = "frame2voxel", fallback_sequences: int = 2,
                  fallback_steps: int = 6, work_dir=None, progress: bool = False) -> dict:
    """A pre-trained OpenESS event network for the notebooks: the bundled one, or a tiny run.

    Uses :func:`openess_lite.models.load_model` (default: the bundled
    ``data/synthetic/openess_voxel.pt``). When that file is missing, distils OpenESS for
    ``fallback_steps`` steps on the first ``fallback_sequences`` training sequences (teacher
    stand-ins if the bundled teachers are missing too): enough to run the notebooks, not to
    learn much.

    Returns
    -------
    dict: ``model`` (EventSegModel, eval), ``config`` (its TrainConfig), ``source``
    (``'bundled'`` or ``'quick distillation'``), ``info`` (the exported file's record, or None),
    ``checkpoint`` (a training-checkpoint path usable as ``init_from``).
    """
    work = Path(work_dir) if work_dir else Path(tempfile.gettempdir()) / "openess_lite_notebooks"
    work.mkdir(parents=True, exist_ok=True)
    try:
        model, info = load_model(path)
        names = {f.name for f in TrainConfig.__dataclass_fields__.values()}
        cfg = config_from_dict({k: v for k, v in info["config"].items() if k in names})
        ckpt = checkpoint_from_model(model, cfg, work / f"bundled_{cfg.setting}_openess.pt")
        return {"model": model, "config": cfg, "source": "bundled", "info": info, "checkpoint": ckpt}
    except FileNotFoundError:
        pass
    train_path = split_path("train")
    idx = sequence_indices(train_path, fallback_sequences)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        teachers = {r: FT.load_teacher(r, image_size=split_size(train_path)) for r in FT.TEACHER_ROLES}
        cache = C.build_cache(train_path, work / "quick_cache.h5", teachers=teachers, indices=idx, progress=progress)
    data = load_distill_data(train_path, cache, setting, progress=progress)
    teacher_tag = "-".join(t.weights_hash[:6] for _, t in sorted(teachers.items()))  # new teachers: new run
    cfg = TrainConfig(method="openess", setting=setting, steps=fallback_steps, warmup_steps=2, batch_size=4,
                      checkpoint=str(work / f"quick_{setting}_openess_s{fallback_steps}_{teacher_tag}.pt"))
    r = train(cfg, data, progress=progress)
    return {"model": r.model, "config": cfg, "source": "quick distillation", "info": None,
            "checkpoint": Path(cfg.checkpoint)}


# The official fine-tuning configs (config/finetunes): epochs per label budget, so that every budget
# sees a similar number of optimiser steps (lr 1e-5, batch 8); see ../shared/REFERENCE.md.
OFFICIAL_EPOCHS = {0.01: 1000, 0.05: 200, 0.10: 100, 0.20: 50, 1.0: 20}
OFFICIAL_LR = 1e-5


def official_steps(fraction: float, n_labelled: int, batch_size: int = 8, scale: float = 1.0) -> int:
    """Optimiser steps of the official schedule for a budget: ``epochs * n_labelled / batch_size``.

    ``epochs`` is :data:`OFFICIAL_EPOCHS` (``10 / fraction`` for a budget the configs do not list),
    times ``scale`` (the kit's CPU-sized runs use a fraction of the official length; the shape,
    similar steps for every budget and twice as many for full supervision, is kept).
    """
    if n_labelled < 1 or batch_size < 1 or scale <= 0:
        raise ValueError(f"need n_labelled >= 1, batch_size >= 1, scale > 0; got {n_labelled}, {batch_size}, {scale}")
    epochs = OFFICIAL_EPOCHS.get(round(float(fraction), 4), 10.0 / float(fraction))
    return max(1, int(math.ceil(scale * epochs * n_labelled / batch_size)))


def finetune(init: str | None, train_data, test_data, fraction: float = 1.0, *, setting: str = "frame2voxel",
             steps: int = 150, seed: int = 0, batch_size: int = 8, lr: float = 2e-3, progress: bool = True,
             holdout=None, eval_every: int = 25, patience: int = 3, device="cpu", amp: bool = False,
             workers: int = 0, **arch) -> dict:
    """Fine-tune the whole network + a linear head with cross-entropy on a label budget.

    Parameters
    ----------
    init : path of a training checkpoint, or None (random initialisation)
    train_data, test_data : DistillData (e.g. from :func:`~openess_lite.experiments.budgets.labelled_data`)
    fraction : float in (0, 1]
        Label budget: the samples of :func:`budget_mask` are the only ones trained on.
    setting, steps, seed, batch_size, lr : see :class:`~openess_lite.train_config.TrainConfig`
        ``steps`` is the most steps (the cosine schedule spans it).
    holdout : DistillData, optional
        A labelled hold-out taken from the *training* split (never the test split). Given, the run
        is evaluated on it every ``eval_every`` steps, stops after ``patience`` evaluations without
        a better hold-out mIoU (early stopping), and the test metrics are those of the weights with
        the best hold-out mIoU. Without it, the run trains ``steps`` steps.
    device, amp, workers
        Where the fine-tuning and its evaluations run (:func:`openess_lite.train.train`; default the CPU).
    **arch : ``feat_dim``, ``network_kwargs`` (taken from ``init``'s config when given)

    Returns
    -------
    dict: test ``miou``, ``acc``, ``iou``; ``labelled`` (samples trained on); with a hold-out also
    ``best_step``, ``steps_run``, ``holdout_miou`` (best) and ``holdout_curve`` ([step, mIoU] pairs).
    """
    if init is not None:
        icfg = load_checkpoint(init)["config"]
        arch = {"feat_dim": icfg["feat_dim"], "network_kwargs": icfg["network_kwargs"]}
        if icfg["setting"] != setting:
            raise ValueError(f"checkpoint {init} is a {icfg['setting']} network, not {setting}")
    keep = torch.nonzero(budget_mask(train_data.sequence, fraction)).squeeze(1)
    subset = train_data.subset(keep)
    cfg = TrainConfig(method="supervised", setting=setting, steps=steps, batch_size=batch_size, lr=lr, seed=seed,
                      warmup_steps=min(10, max(1, steps // 10)), init_from=str(init) if init else None, **arch)
    if init is not None:
        _check_backbone_loads(init, cfg, subset)
    train_kw = {"device": device, "amp": amp, "workers": workers}
    if holdout is None:
        r = train(cfg, subset, progress=progress, **train_kw)
        return {**evaluate_model(r.model, test_data, cfg, workers=workers), "labelled": int(len(keep))}
    model, info = _train_early_stopped(cfg, subset, holdout, eval_every, patience, progress, train_kw)
    return {**evaluate_model(model, test_data, cfg, workers=workers), "labelled": int(len(keep)), **info}


def _train_early_stopped(cfg: TrainConfig, data, holdout, eval_every: int, patience: int, progress: bool,
                         train_kw: dict | None = None):
    """Train with a hold-out evaluation every ``eval_every`` steps (and after the last), keep the
    weights of the best hold-out mIoU, stop after ``patience`` evaluations without improvement.

    One uninterrupted :func:`~openess_lite.train.train` run whose ``monitor`` evaluates in place
    (formerly a run resumed from a temporary checkpoint every ``eval_every`` steps: the same steps
    and weights, bitwise, without rebuilding the model and writing and reading the checkpoint each
    time; ``tests/experiments/test_finetune_fast_paths.py``). ``train_kw``: ``device``, ``amp``, ``workers`` of
    :func:`~openess_lite.train.train`. Returns (best model, record)."""
    train_kw = train_kw or {}
    if eval_every < 1 or patience < 1:
        raise ValueError(f"eval_every and patience must be >= 1, got {eval_every}, {patience}")
    state = {"curve": [], "best": -1.0, "best_state": None, "best_step": 0, "since": 0}

    def monitor(model, done: int) -> bool:
        score = evaluate_model(model, holdout, cfg, workers=train_kw.get("workers", 0))["miou"]
        state["curve"].append([done, score])
        if score > state["best"]:
            state.update(best=score, best_step=done, since=0,
                         best_state={k: v.clone() for k, v in model.state_dict().items()})
        else:
            state["since"] += 1
        return state["since"] >= patience

    model = train(cfg, data, progress=progress, monitor=monitor, monitor_every=eval_every, **train_kw).model
    model.load_state_dict(state["best_state"])
    return model.eval(), {"best_step": state["best_step"], "steps_run": state["curve"][-1][0],
                          "holdout_miou": state["best"], "holdout_curve": state["curve"]}


def _check_backbone_loads(init, cfg, data) -> None:
    """``init_from`` copies only tensors whose shapes match; make sure the whole backbone does."""
    state = load_checkpoint(init)["model"]
    own = build_model(cfg, data).state_dict()
    missing = [k for k in own if k.startswith("backbone.") and (k not in state or state[k].shape != own[k].shape)]
    if missing:
        raise ValueError(f"checkpoint {init} does not fit the fine-tuned network ({len(missing)} backbone "
                         f"tensors differ, e.g. {missing[0]})")


__all__ = ["OFFICIAL_EPOCHS", "OFFICIAL_LR", "official_steps", "finished_checkpoint", "pretrain", "model_from_checkpoint", "checkpoint_from_model", "openess_model",
           "finetune"]
