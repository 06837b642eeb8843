"""The annotation-efficient study: pre-train each initialisation, then linear probing, fine-tuning
under label budgets, the F2E / T2E ablation and the superpixel-count study (``openess reproduce
--protocol efficient``; the same options as ``python -m openess_lite.experiments``).

See :mod:`openess_lite.experiments` for what each part measures. Results go to ``results/``
(:func:`~openess_lite.experiments.report.write_efficient`).
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from .. import cache as C
from ..datasets.samples import SampleFile
from ..datasets.splits import holdout_by_sequence, resolve_splits, sequence_indices, split_size
from ..models import SETTINGS
from ..superpixels import sam_superpixels
from ..train import load_distill_data
from .budgets import BUDGETS, labelled_data
from .finetune import finetune, model_from_checkpoint, pretrain
from .probe import linear_probe, random_model
from .report import INITS, check_targets, merge_studies, write_efficient

ABLATION = {(False, False): "random", (True, False): "f2e_only", (False, True): "dense_teacher",
            (True, True): "openess"}


SUPERPIXEL_COUNTS = (25, 50, 100, 150, 200)


PARTS = ("probe", "budgets", "superpixels")


@dataclass
class EfficientConfig:
    """Sizes of one ``run_efficient`` (the defaults are the kit's measured run, sized for a shared
    2-core CPU: short pre-training and fine-tuning runs; ``quick`` shrinks further).

    Attributes
    ----------
    settings : tuple of str
        Event representations of the ablation (the budget study uses ``settings[0]``).
    pretrain_steps, finetune_steps : int
        Optimiser steps of every pre-training and fine-tuning run.
    probe_steps, probe_pixels : int
        Full-batch Adam steps and sampled pixels of every linear probe.
    budgets : tuple of float
    superpixel_counts : tuple of int
        SLIC M of the superpixel study (empty: skip it).
    train_sequences, test_sequences : int or None
        Use only the first sequences of each split (None = all).
    sam_checkpoint : str or None
        A local SAM checkpoint: adds a SAM row to the superpixel study.
    seed : int
    parts : tuple of str
        Which parts to run (of :data:`PARTS`): ``probe`` (linear probing of every pre-training, for
        every setting: the ablation), ``budgets`` (fine-tuning, first setting), ``superpixels``.
        A run into a folder that holds an earlier run of the same sizes keeps the other parts.
    inits : tuple of str
        Initialisations fine-tuned under the budgets (of :data:`INITS`).
    full : bool
        Also fine-tune with every label (full supervision).
    train_overrides : dict
        Extra :class:`~openess_lite.train.TrainConfig` fields of every run (e.g. ``feat_dim``,
        ``network_kwargs``, ``batch_size``: a smaller network for tests).
    """

    settings: tuple = SETTINGS
    pretrain_steps: int = 60
    finetune_steps: int = 40
    probe_steps: int = 300
    probe_pixels: int = 100_000
    budgets: tuple = BUDGETS
    superpixel_counts: tuple = SUPERPIXEL_COUNTS
    train_sequences: int | None = None
    test_sequences: int | None = None
    sam_checkpoint: str | None = None
    seed: int = 0
    parts: tuple = PARTS
    inits: tuple = INITS
    full: bool = True
    train_overrides: dict = field(default_factory=dict)

    @classmethod
    def quick(cls, **kw) -> "EfficientConfig":
        base = dict(settings=("frame2voxel",), pretrain_steps=30, finetune_steps=30, probe_steps=150,
                    probe_pixels=30_000, superpixel_counts=(25, 100), train_sequences=12, test_sequences=4)
        base.update(kw)
        return cls(**base)


def _caches(train_path, params, teachers, indices, out, progress):
    """The train split's teacher cache at ``params`` (the protocols never need the test split's).

    Kept in ``out/caches/`` rather than beside the split, so a study never rewrites the cache
    another job (``openess reproduce``) may be reading at the same time.
    """
    n = "all" if indices is None else len(indices)
    path = Path(out) / f"{Path(train_path).stem}_M{params.n_superpixels}_n{n}.h5"
    path.parent.mkdir(parents=True, exist_ok=True)
    return C.build_cache(train_path, path, params=params, teachers=teachers, indices=indices, progress=progress)


@dataclass
class _Study:
    """What the parts of one study share: its sizes, splits, teachers and folders."""

    cfg: EfficientConfig
    train_path: Path
    test_path: Path | None
    train_idx: list | None
    params: C.CacheParams
    teachers: dict
    ckpt_dir: Path
    cache_dir: Path
    tag: str
    progress: bool
    log: object

    @property
    def probe_kw(self) -> dict:
        return dict(n_pixels=self.cfg.probe_pixels, steps=self.cfg.probe_steps, seed=self.cfg.seed)

    @property
    def arch(self) -> dict:
        return {k: self.cfg.train_overrides[k] for k in ("feat_dim", "network_kwargs") if k in self.cfg.train_overrides}

    def labelled(self, setting: str):
        """(train, test, train-part ids of the train file's samples or None) for the supervised parts."""
        tr = labelled_data(self.train_path, setting, indices=self.train_idx, progress=self.progress)
        if self.test_path is not None:
            te = labelled_data(self.test_path, setting, progress=self.progress,
                               indices=sequence_indices(self.test_path, self.cfg.test_sequences))
            return tr, te, None
        is_test = holdout_by_sequence(tr.sequence)   # no test split: hold out the last sequences
        keep = torch.nonzero(~is_test).squeeze(1)
        return tr.subset(keep), tr.subset(torch.nonzero(is_test).squeeze(1)), keep

    def distill_data(self, setting: str, inputs, keep, n_superpixels: int = 100):
        """The teacher cache of the train samples (pre-training never sees a held-out sample)."""
        p = replace(self.params, n_superpixels=n_superpixels)
        cache = _caches(self.train_path, p, self.teachers, self.train_idx, self.cache_dir, self.progress)
        dd = load_distill_data(self.train_path, cache, setting, inputs=inputs, progress=self.progress)
        return dd if keep is None else dd.subset(keep)

    def pretrain(self, method: str, setting: str, data, tag: str = "") -> Path:
        """:func:`~openess_lite.experiments.finetune.pretrain` with the study's sizes (``data`` may be
        a function that makes the data: it is called only if the run must train)."""
        return pretrain(method, setting, data, steps=self.cfg.pretrain_steps, ckpt_dir=self.ckpt_dir,
                        seed=self.cfg.seed, tag=self.tag + tag, progress=self.progress, log=self.log,
                        **self.cfg.train_overrides)


def _wanted_pretraining(cfg: EfficientConfig, parts: set, is_main: bool, default_m: int) -> set:
    """The pre-training methods the requested parts need for one setting."""
    wanted = set()
    if "probe" in parts:
        wanted |= set(ABLATION.values()) - {"random"} | ({"maskclip"} if is_main else set())
    if is_main and "budgets" in parts:
        wanted |= set(cfg.inits) - {"random"}
    if is_main and "superpixels" in parts and default_m in cfg.superpixel_counts:
        wanted |= {"openess"}
    return wanted


def _probe_part(study: _Study, setting: str, tr, te, ckpts: dict) -> dict:
    """Linear probing of a random network and of every pre-training: ``{method: metrics}``."""
    probes = {"random": linear_probe(random_model(setting, tr, study.cfg.seed, **study.arch), tr, te,
                                     **study.probe_kw)}
    for m, p in ckpts.items():
        probes[m] = linear_probe(model_from_checkpoint(p), tr, te, **study.probe_kw)
    study.log(f"[{setting}] linear probing mIoU: " + ", ".join(f"{k} {v['miou']:.1f}" for k, v in probes.items()))
    return probes


def _budget_part(study: _Study, setting: str, tr, te, ckpts: dict) -> tuple[dict, dict]:
    """Fine-tuning of every initialisation under every budget (and with all labels):
    ``(budgets: init -> {fraction -> metrics}, full: init -> metrics)``."""
    cfg = study.cfg
    ft_kw = {k: cfg.train_overrides[k] for k in ("batch_size", "lr") if k in cfg.train_overrides}
    budgets, full = {}, {}
    for init in cfg.inits:
        init_path = None if init == "random" else ckpts[init]
        budgets[init] = {}
        for f in tuple(cfg.budgets) + ((1.0,) if cfg.full else ()):
            r = finetune(init_path, tr, te, f, setting=setting, steps=cfg.finetune_steps, seed=cfg.seed,
                         progress=study.progress, **ft_kw, **study.arch)
            if f < 1.0:
                budgets[init][f"{f:g}"] = r
            else:
                full[init] = r
        rows = ", ".join(f"{k} {v['miou']:.1f}" for k, v in budgets[init].items())
        study.log(f"[{setting}] fine-tuning {init}: {rows}" + (f", full {full[init]['miou']:.1f}" if init in full else ""))
    return budgets, full


def _superpixel_part(study: _Study, setting: str, tr, te, ckpts: dict, inputs, keep, dd_once) -> dict:
    """OpenESS pre-trained with SLIC at every M (and SAM with a checkpoint), linear-probed:
    ``{'SLIC M=..': metrics, ..., 'SAM': metrics}``."""
    cfg, sp = study.cfg, {}
    for M in cfg.superpixel_counts:
        if M == study.params.n_superpixels:   # the cache's default M: the OpenESS run above
            p = ckpts["openess"]
        else:
            p = study.pretrain("openess", setting, study.distill_data(setting, inputs, keep, M), tag=f"_M{M}")
        sp[f"SLIC M={M}"] = linear_probe(model_from_checkpoint(p), tr, te, **study.probe_kw)
        study.log(f"[{setting}] superpixels SLIC M={M}: LP mIoU {sp[f'SLIC M={M}']['miou']:.1f}")
    if cfg.sam_checkpoint:
        sp["SAM"] = _sam_row(cfg, setting, dd_once(), tr, te, study.train_path, study.train_idx, study.ckpt_dir,
                             study.tag, study.probe_kw, study.progress, study.log)
    return sp


def run_efficient(out_dir="results", data: str = "synthetic", quick: bool = False, *, test: str | None = None,
                  config: EfficientConfig | None = None, progress: bool = True, log=print,
                  checkpoint_dir=None, cache_dir=None, **overrides) -> dict:
    """Run the annotation-efficient study and write its tables and figures into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder (``results/``); pre-training checkpoints go to ``out_dir/checkpoints``
        (shared with ``openess reproduce``, whose finished checkpoints are reused).
    data : ``'synthetic'`` or a sample FILE (then ``test`` or a held-out part by sequence)
    quick : bool
        Use :meth:`EfficientConfig.quick` (a few minutes).
    config : EfficientConfig, optional
    checkpoint_dir, cache_dir : path, optional
        Where pre-training checkpoints and teacher caches live (default ``out_dir/checkpoints``,
        ``out_dir/caches``): point several runs of one study (e.g. parts run one after the other
        into separate folders) at the same ones.
    **overrides : fields of :class:`EfficientConfig`

    Returns
    -------
    dict, also written to ``out_dir/efficient.json``: ``linear_probe`` (init -> metrics),
    ``budgets`` (init -> {fraction -> metrics}), ``full`` (init -> metrics), ``ablation``
    (setting -> row -> metrics), ``superpixels`` (M -> metrics), ``targets``, sizes and timings.
    """
    cfg = config or (EfficientConfig.quick(**overrides) if quick else EfficientConfig(**overrides))
    parts = set(cfg.parts)
    if parts - set(PARTS):
        raise ValueError(f"unknown part(s) {sorted(parts - set(PARTS))}; expected some of {PARTS}")
    t_start = time.time()
    out = Path(out_dir)
    ckpt_dir = Path(checkpoint_dir) if checkpoint_dir else out / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    train_path, test_path, class_set = resolve_splits(data, test)
    train_idx = sequence_indices(train_path, cfg.train_sequences)
    teachers = {role: C.load_teacher(role, image_size=split_size(train_path)) for role in C.TEACHER_ROLES}
    standin = any(t.standin for t in teachers.values())
    if standin:
        log("WARNING: bundled teachers missing; pre-training uses random STAND-IN teachers (numbers meaningless)")
    teacher_ids = {role: t.weights_hash for role, t in sorted(teachers.items())}
    # A training checkpoint's config does not record the teachers: name the checkpoints after
    # them, so new teacher weights never resume (or reuse) a run distilled from the old ones.
    tag = ("" if train_idx is None else f"_n{len(train_idx)}") + \
        "_t" + hashlib.sha256(json.dumps(teacher_ids, sort_keys=True).encode()).hexdigest()[:8]
    study = _Study(cfg, train_path, test_path, train_idx, C.CacheParams(dataset=class_set), teachers, ckpt_dir,
                   Path(cache_dir) if cache_dir else out / "caches", tag, progress, log)
    main_setting = cfg.settings[0]
    timings = {}
    result = _previous(out, cfg, teacher_ids, log) or {}
    result.update(config=asdict(cfg), standin_teachers=standin, teachers=teacher_ids, data=str(data),
                  setting=main_setting)
    for setting in cfg.settings:
        is_main = setting == main_setting
        wanted = _wanted_pretraining(cfg, parts, is_main, study.params.n_superpixels)
        if not wanted and not (is_main and parts & {"superpixels", "budgets"}):
            continue
        t0 = time.time()
        tr, te, keep = study.labelled(setting)
        all_inputs = tr.inputs if keep is None else None   # re-encode when a part is held out
        # the teacher cache is built only if some pre-training must run, and then once
        dd_once = functools.cache(functools.partial(study.distill_data, setting, all_inputs, keep))
        ckpts = {m: study.pretrain(m, setting, dd_once) for m in sorted(wanted)}
        result.setdefault("checkpoints", {}).setdefault(setting, {}).update({m: str(p) for m, p in ckpts.items()})
        timings[f"{setting}_pretrain_s"] = time.time() - t0
        result.update(class_names=list(tr.class_names), num_train=len(tr), num_test=len(te))
        if "probe" in parts:
            t0 = time.time()
            probes = _probe_part(study, setting, tr, te, ckpts)
            result.setdefault("ablation", {})[setting] = {
                "Random init.": probes["random"], "F2E only": probes["f2e_only"],
                "T2E only": probes["dense_teacher"], "F2E + T2E": probes["openess"]}
            if is_main:
                result["linear_probe"] = {m: probes[m] for m in INITS}
            timings[f"{setting}_probe_s"] = time.time() - t0
        if is_main and "budgets" in parts:
            t0 = time.time()
            result["budgets"], result["full"] = _budget_part(study, setting, tr, te, ckpts)
            timings["finetune_s"] = time.time() - t0
        if is_main and "superpixels" in parts:
            t0 = time.time()
            result["superpixels"] = _superpixel_part(study, setting, tr, te, ckpts, all_inputs, keep, dd_once)
            result["superpixel_note"] = ("SAM: see the SAM row" if cfg.sam_checkpoint else
                                         "SAM: not run (no checkpoint given; pass --sam-checkpoint PATH "
                                         "with segment_anything installed)")
            timings["superpixels_s"] = time.time() - t0
    result["targets"] = check_targets(result)
    timings["total_s"] = time.time() - t_start
    result.setdefault("timings_s", {}).update(timings)
    write_efficient(result, out)
    log(f"wrote {out}/ (annotation-efficient study) in {timings['total_s']:.0f} s")
    return result


def _previous(out: Path, cfg: "EfficientConfig", teacher_ids: dict, log) -> dict | None:
    """The ``efficient.json`` of an earlier run into ``out`` with the same sizes and teacher
    weights (its parts are kept; the parts run now replace theirs), or None."""
    path = Path(out) / "efficient.json"
    if not path.exists():
        return None
    old = json.loads(path.read_text())
    same = {k: v for k, v in asdict(cfg).items() if k not in ("settings", "parts", "superpixel_counts")}
    prev = {k: old.get("config", {}).get(k) for k in same}
    if json.loads(json.dumps(same)) != prev or old.get("teachers") != teacher_ids:
        log(f"{path}: another configuration or other teacher weights; starting a fresh study")
        return None
    return old


def _sam_row(cfg, setting, dd, tr, te, train_path, train_idx, ckpt_dir, tag, probe_kw, progress, log):
    """Pre-train OpenESS on SAM superpixels instead of SLIC, then probe (needs a SAM checkpoint)."""
    with SampleFile(train_path) as sf:
        frames = sf.frames()
    frames = frames if train_idx is None else frames[np.asarray(train_idx)]
    if len(frames) != len(dd):
        raise ValueError(f"SAM row: {len(frames)} frames for {len(dd)} pre-training samples "
                         "(a held-out test part is not supported with SAM; pass --test)")
    maps = [torch.from_numpy(sam_superpixels(f, cfg.sam_checkpoint).astype(np.int64))
            for f in tqdm(frames, desc="SAM superpixels", disable=not progress)]
    dd_sam = replace(dd, superpixels=torch.stack(maps))
    p = pretrain("openess", setting, dd_sam, steps=cfg.pretrain_steps, ckpt_dir=ckpt_dir, seed=cfg.seed,
                 tag=f"{tag}_SAM", progress=progress, log=log, **cfg.train_overrides)
    return linear_probe(model_from_checkpoint(p), tr, te, **probe_kw)


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", default="synthetic", help="'synthetic' or a sample FILE")
    parser.add_argument("--test", default=None, help="test sample file for --data FILE")
    parser.add_argument("--out", default="results", help="output folder (default results/)")
    parser.add_argument("--quick", action="store_true", help="a few minutes: one setting, tiny runs")
    parser.add_argument("--settings", nargs="+", default=None, choices=SETTINGS,
                        help="event representations of the ablation (the first one also gets the budget study)")
    parser.add_argument("--pretrain-steps", type=int, default=None)
    parser.add_argument("--finetune-steps", type=int, default=None)
    parser.add_argument("--probe-steps", type=int, default=None)
    parser.add_argument("--superpixels", type=int, nargs="*", default=None, help="SLIC counts M of the study")
    parser.add_argument("--train-sequences", type=int, default=None, help="use only the first sequences")
    parser.add_argument("--test-sequences", type=int, default=None)
    parser.add_argument("--sam-checkpoint", default=None, help="local SAM weights: adds a SAM row")
    parser.add_argument("--budgets", type=float, nargs="+", default=None, help="label budgets (fractions)")
    parser.add_argument("--inits", nargs="+", default=None, choices=INITS, help="initialisations to fine-tune")
    parser.add_argument("--no-full", action="store_true", help="skip full supervision")
    parser.add_argument("--checkpoints", default=None, help="pre-training checkpoint folder (default OUT/checkpoints)")
    parser.add_argument("--caches", default=None, help="teacher cache folder (default OUT/caches)")
    parser.add_argument("--merge", nargs="+", default=None, metavar="EFFICIENT_JSON",
                        help="only merge these runs' efficient.json into --out (tables and figures)")
    parser.add_argument("--parts", nargs="+", default=None, choices=PARTS,
                        help="run only these parts (an earlier run of the same sizes in --out keeps the others)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--no-progress", action="store_true")


def main(args) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    over = {k: v for k, v in dict(settings=tuple(args.settings) if args.settings else None,
                                  pretrain_steps=args.pretrain_steps, finetune_steps=args.finetune_steps,
                                  probe_steps=args.probe_steps,
                                  superpixel_counts=tuple(args.superpixels) if args.superpixels is not None else None,
                                  train_sequences=args.train_sequences, test_sequences=args.test_sequences,
                                  sam_checkpoint=args.sam_checkpoint, seed=args.seed,
                                  parts=tuple(args.parts) if args.parts else None,
                                  budgets=tuple(args.budgets) if args.budgets else None,
                                  inits=tuple(args.inits) if args.inits else None,
                                  full=False if args.no_full else None).items() if v is not None}
    if args.merge:
        merge_studies(args.merge, args.out)
        return 0
    run_efficient(args.out, args.data, quick=args.quick, test=args.test, progress=not args.no_progress,
                  checkpoint_dir=args.checkpoints, cache_dir=args.caches, **over)
    return 0


__all__ = ["ABLATION", "SUPERPIXEL_COUNTS", "PARTS", "EfficientConfig", "run_efficient", "configure_parser", "main"]
