"""``openess train``: train one method on a sample file, streaming it from disk, and evaluate once.

One process: ``openess train --data train.h5 --test test.h5 --out run.json``. Several processes
(GPUs, or CPU workers on gloo): ``torchrun --nproc-per-node N -m openess_lite.commands.train --data ...``;
each process joins the process group (:func:`openess_lite.distributed.join_process_group`) and trains
its block of every global batch (:func:`openess_lite.train.train`).
"""
from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import torch

from ..cache import CacheParams, build_cache, teacher_set
from ..datasets.splits import split_size
from ..distill_data import StreamingDistillData
from ..distributed import barrier, join_process_group, leave_process_group, on_rank0, resolve_device
from ..evaluate import evaluate_model
from ..safe_io import atomic_save
from ..train import train
from ..train_config import METHODS, TrainConfig, paper_config, paper_superpixels
from .guards import add_force_option, guard_outputs
from .options import add_device_args
from .validate import register_parser, validate_train


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Options of ``openess train`` (and of ``torchrun ... -m openess_lite.commands.train``)."""
    parser.add_argument("--data", required=True, help="train sample file")
    parser.add_argument("--cache", default=None, help="its teacher cache (default: openess_lite.cache's default "
                        "path, built there by rank 0 if missing)")
    parser.add_argument("--test", default=None, help="test sample file, evaluated once at the end (rank 0)")
    parser.add_argument("--test-cache", default=None, help="the test file's teacher cache (default path)")
    parser.add_argument("--preset", default=None, choices=("paper",),
                        help="'paper': the paper's DSEC / DDD17 pre-training (paper_config); options below override it")
    parser.add_argument("--method", default=None, choices=METHODS)
    parser.add_argument("--setting", default=None, choices=("frame2voxel", "frame2recon", "frame2spike"))
    parser.add_argument("--e2vid-checkpoint", default=None, metavar="PATH",
                        help="frame2recon only: reconstructions from this E2VID checkpoint (rpg_e2vid's format, e.g. "
                             "E2VID_lightweight.pth.tar) instead of the kit's ReconNet")
    parser.add_argument("--teacher-dir", default=None, metavar="DIR",
                        help="build missing default caches with this folder's CLIP teachers (the paper's real "
                             "backbones by file name, e.g. ViT-B-16.openai.safetensors, or <bundled name>.pt; "
                             "see README) instead of the bundled ones")
    for name, kind in (("steps", int), ("batch-size", int), ("lr", float), ("seed", int)):
        parser.add_argument(f"--{name}", type=kind, default=None)
    parser.add_argument("--checkpoint", default=None, help="checkpoint to write every --checkpoint-every steps "
                        "and to resume from")
    parser.add_argument("--checkpoint-every", type=int, default=50)
    parser.add_argument("--stop-after", type=int, default=None, help="stop after this many steps of this call "
                        "(checkpoint written; rerun the command to resume)")
    parser.add_argument("--out", default=None, help="write config, loss history and metrics here (JSON, rank 0)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads per process")
    parser.add_argument("--no-progress", action="store_true")
    add_device_args(parser)
    add_force_option(parser)   # writing into the kit's data/ folder needs it
    register_parser(parser)   # bad or conflicting options: one argparse-style line


def config_from_args(args) -> TrainConfig:
    """The run's :class:`~openess_lite.train_config.TrainConfig`: the preset (if any), then every option given."""
    given = {k: v for k, v in (("method", args.method), ("setting", args.setting), ("steps", args.steps),
                               ("batch_size", args.batch_size), ("lr", args.lr), ("seed", args.seed),
                               ("checkpoint", args.checkpoint)) if v is not None}
    given["checkpoint_every"] = args.checkpoint_every
    if args.preset == "paper":
        return paper_config(args.data, **given)
    return TrainConfig(**given)


def _cache_for(split, cache, n_superpixels: int, rank: int, world: int, teacher_dir=None) -> Path:
    """The split's teacher cache: the given file, or the default one (of ``teacher_dir``'s teachers
    when given: :func:`openess_lite.cache.teacher_set`), built by rank 0 if missing."""
    if cache is not None:
        if teacher_dir is not None:
            raise ValueError("--teacher-dir builds the default cache; it cannot apply to a given --cache file")
        return Path(cache)
    params = CacheParams(n_superpixels=n_superpixels)
    teachers = None if teacher_dir is None else teacher_set(split_size(split), params, teacher_dir)
    on_rank0(build_cache, split, None, params, teachers=teachers, rank=rank, world=world)
    return build_cache(split, None, params, teachers=teachers, progress=False)   # built: every rank gets its path


def main(args) -> int:
    """Train (and evaluate once) from the command line; under ``torchrun`` one process per GPU / CPU
    worker, joined in a process group (NCCL on CUDA, gloo on the CPU)."""
    validate_train(args)   # every option, output path and input file checked before any work
    guard_outputs("train", args)   # before any work: nothing bundled or foreign is overwritten
    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    rank, world = join_process_group(device)
    try:
        cfg = config_from_args(args)
        m = paper_superpixels(args.data) if args.preset == "paper" else 100
        data = StreamingDistillData(args.data, _cache_for(args.data, args.cache, m, rank, world, args.teacher_dir),
                                    cfg.setting, seed=cfg.seed, e2vid_checkpoint=args.e2vid_checkpoint)
        result = train(cfg, data, progress=not args.no_progress, amp=args.amp, workers=args.workers, device=device,
                       stop_after=args.stop_after)
        if rank == 0:
            record = {"config": asdict(cfg), "world_size": world, "device": str(device), "amp": bool(args.amp),
                      "reconstruction": data.encoder.reconstruction,
                      "resumed_from": result.resumed_from, "history": result.history}
            if args.test:
                test_cache = _cache_for(args.test, args.test_cache, m, 0, 1, args.teacher_dir)
                test = StreamingDistillData(args.test, test_cache, cfg.setting, seed=cfg.seed,
                                            e2vid_checkpoint=args.e2vid_checkpoint)
                record["metrics"] = evaluate_model(result.model, test, cfg, workers=args.workers)
                print(f"test mIoU {record['metrics']['miou']:.2f} (official: all classes, absent = 0: "
                      f"{record['metrics']['miou_official']:.2f}), acc {record['metrics']['acc']:.2f}")
            if args.out:
                with atomic_save(args.out) as tmp:
                    tmp.write_text(json.dumps(record, indent=1))
        barrier(world)
    finally:
        leave_process_group()
    return 0


__all__ = ["configure_parser", "config_from_args", "main"]


if __name__ == "__main__":   # torchrun --nproc-per-node N -m openess_lite.commands.train ...
    _parser = argparse.ArgumentParser(prog="python -m openess_lite.commands.train", description=__doc__.splitlines()[0])
    configure_parser(_parser)
    raise SystemExit(main(_parser.parse_args()))
