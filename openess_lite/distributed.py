"""Devices, mixed precision and multi-process (DDP) training: the few helpers the training loop needs.

One process on the CPU (the default, deterministic) uses only :func:`resolve_device`. Under
``torchrun --nproc-per-node N -m openess_lite.commands.train ...`` each of the N processes:

1. joins the process group (:func:`join_process_group`: NCCL between GPUs, gloo on the CPU);
2. trains on its own contiguous block of every global batch (``train.make_batch(shard=...)``),
   with the model wrapped in DistributedDataParallel (:func:`data_parallel`), which averages the
   parameter gradients over the processes;
3. gathers the F2E inputs of the whole global batch (:func:`gather_global_batch`), so every
   superpixel of the global batch is a negative, as in one process;
4. logs the mean of the losses over the processes (:func:`mean_over_processes`);
5. lets rank 0 write files while the others wait (:func:`on_rank0`).

BatchNorm statistics stay per process (SyncBatchNorm needs a GPU; on GPUs it could be switched on).
"""
from __future__ import annotations

import contextlib
import os
import warnings

import torch
import torch.distributed as dist
import torch.distributed.nn.functional as dist_nn
from torch.nn.parallel import DistributedDataParallel

DEVICES = ("auto", "cpu", "cuda", "mps")


# ---------------------------------------------------------------------------------------------
# Devices and mixed precision
# ---------------------------------------------------------------------------------------------


def resolve_device(name="auto") -> torch.device:
    """``'auto'``: CUDA when available (this process's GPU under torchrun: ``LOCAL_RANK``), else
    the CPU; ``'cpu'``, ``'cuda'``, ``'cuda:1'``, ``'mps'`` as named (ValueError if not available)."""
    if isinstance(name, torch.device):
        return name
    kind = str(name).split(":")[0]
    if kind not in DEVICES:
        raise ValueError(f"unknown device {name!r}; expected one of {DEVICES}")
    if kind == "auto":
        kind = "cuda" if torch.cuda.is_available() else "cpu"
        name = kind
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("device 'cuda' requested but torch sees no CUDA GPU")
        if str(name) == "cuda":
            return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    if kind == "mps" and not torch.backends.mps.is_available():
        raise ValueError("device 'mps' requested but torch's MPS backend is not available")
    return torch.device(name)


def check_amp(device: torch.device, amp: bool) -> None:
    """ValueError unless mixed precision is off or the device is a CUDA GPU (the only one ``amp`` supports)."""
    if amp and device.type != "cuda":
        raise ValueError(f"amp (mixed precision) needs a CUDA device, got {device.type!r}")


def mixed_precision(device: torch.device, amp: bool):
    """``(autocast, scaler)`` of a run: ``autocast()`` is the context a forward pass runs in, ``scaler``
    a :class:`torch.amp.GradScaler`. With ``amp``: bfloat16 autocast where the GPU supports it, else
    float16 with loss scaling; without: a no-op context and a disabled scaler (plain float32)."""
    dtype = torch.bfloat16 if amp and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler(device.type, enabled=amp and dtype == torch.float16)

    def autocast():
        return torch.autocast(device.type, dtype=dtype) if amp else contextlib.nullcontext()

    return autocast, scaler


# ---------------------------------------------------------------------------------------------
# The process group (torchrun)
# ---------------------------------------------------------------------------------------------


def process_group() -> tuple[int, int]:
    """``(rank, world_size)`` of the running torch.distributed job, ``(0, 1)`` without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def join_process_group(device: torch.device) -> tuple[int, int]:
    """Under torchrun (``WORLD_SIZE`` > 1) join the job's process group, NCCL on CUDA (this process's
    GPU made current), gloo on the CPU; then ``(rank, world_size)`` (``(0, 1)`` for one process)."""
    if int(os.environ.get("WORLD_SIZE", 1)) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            torch.cuda.set_device(device)
    return process_group()


def leave_process_group() -> None:
    """Destroy the process group if this process is in one (the end of a torchrun job)."""
    if dist.is_initialized():
        dist.destroy_process_group()


def on_rank0(fn, *args, rank: int, world: int, **kwargs) -> None:
    """Rank 0 calls ``fn(*args, **kwargs)``; with several processes every rank then waits for it at a
    barrier (so no rank reads a checkpoint or a cache before rank 0 has written it whole)."""
    if rank == 0:
        fn(*args, **kwargs)
    if world > 1:
        dist.barrier()


def barrier(world: int) -> None:
    """Wait for every process (nothing to wait for with one)."""
    if world > 1:
        dist.barrier()


# ---------------------------------------------------------------------------------------------
# What the loop does differently with several processes
# ---------------------------------------------------------------------------------------------


def data_parallel(module: torch.nn.Module, device: torch.device, world: int) -> torch.nn.Module:
    """``module`` itself for one process; else wrapped in DistributedDataParallel, which averages the
    gradients over the processes (``find_unused_parameters``: the heads a method does not train get none)."""
    if world == 1:
        return module
    return DistributedDataParallel(module, device_ids=[device.index] if device.type == "cuda" else None,
                                   find_unused_parameters=True)


def gather_global_batch(*tensors):
    """Each tensor (or None) concatenated over the processes along the batch axis, rank order (the
    global batch, as :func:`openess_lite.train.make_batch`'s contiguous shards split it). Float tensors
    are gathered with :func:`torch.distributed.nn.functional.all_gather`, whose backward returns each
    process the gradient of its own part: every process computes the same global F2E loss, and DDP's
    averaging of the parameter gradients then gives exactly the one-process gradient of that term."""
    out = []
    for t in tensors:
        if t is None:
            out.append(None)
        elif t.is_floating_point():
            with warnings.catch_warnings():  # deprecated for a private successor; still the public autograd gather
                warnings.simplefilter("ignore", FutureWarning)
                out.append(torch.cat(dist_nn.all_gather(t)))
        else:
            parts = [torch.empty_like(t) for _ in range(dist.get_world_size())]
            dist.all_gather(parts, t.contiguous())
            out.append(torch.cat(parts))
    return out


def mean_over_processes(values: torch.Tensor, world: int) -> torch.Tensor:
    """``values`` averaged over the processes (all-reduce, then divided by ``world``, in place); as is
    for one process. The loop logs the losses of the global batch this way."""
    if world > 1:
        dist.all_reduce(values)
        values /= world
    return values


__all__ = ["DEVICES", "resolve_device", "check_amp", "mixed_precision", "process_group", "join_process_group",
           "leave_process_group", "on_rank0", "barrier", "data_parallel", "gather_global_batch",
           "mean_over_processes"]
