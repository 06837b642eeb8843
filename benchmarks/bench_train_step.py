"""Speed of one OpenESS training step (forward, both losses, backward, AdamW), variants side by side.

Contenders, interleaved in one process on the same model, optimiser and batches:

* ``native``: what :func:`openess_lite.train.compute_losses` does now: at ``loss_stride=2`` the
  losses read the event network's own half-resolution map (``model.features(x,
  full_resolution=False)``);
* ``upsample+pool`` (the baseline, what training did before): the network's map bilinearly upsampled
  to full resolution, then average-pooled back by 2 for the losses;
* ``f2e_only`` / ``t2e_only`` (``--parts``): one loss at a time, to see where the rest goes.

Inputs have the bundled split's shapes (batch 8 of 112 x 160, 5-bin voxel grids with 30 % of pixels
non-zero, about 100 superpixels a frame, 11 classes, 128-d text embeddings) and F2E frame features of
either frame teacher: the self-supervised one (128 x 28 x 40, stride 4) or a CLIP whole-frame
readout (128 x 14 x 20). The values are random: only shapes matter for speed.

Run:  taskset -c 1 python benchmarks/bench_train_step.py [--steps 6] [--threads 1] [--frame ssl|clip]

Prints CPU seconds per step (``time.process_time``: on a machine shared with other jobs the wall
clock also counts time spent waiting for the core), wall seconds, minor page faults per step (fresh
pages the allocator had to map: every large tensor freed and allocated again costs them), and the
ratios baseline / native. Compare within one run only.
"""
from __future__ import annotations

import argparse
import resource
import statistics
import time

import torch

from openess_lite import distill_data as DD
from openess_lite import train as T
from openess_lite import train_config as TC

H, W, N, CLASSES = 112, 160, 64, 11


def toy_data(frame: str, seed: int = 0) -> DD.DistillData:
    """Random tensors with the bundled split's shapes (see the module docstring)."""
    g = torch.Generator().manual_seed(seed)
    inputs = torch.randn(N, 5, H, W, generator=g) * (torch.rand(N, 1, H, W, generator=g) < 0.3)
    rows, cols = torch.meshgrid(torch.arange(H), torch.arange(W), indexing="ij")
    superpixels = ((rows // 11) * 15 + cols // 11).expand(N, H, W).clone()       # ~150 square regions
    fh, fw = (28, 40) if frame == "ssl" else (14, 20)
    labels = {r: torch.randint(0, CLASSES, (N, H, W), generator=g) for r in ("maskclip", "dense_teacher")}
    text = {r: torch.randn(CLASSES, 128, generator=g) for r in ("maskclip", "dense_teacher")}
    return DD.DistillData(inputs, torch.randint(0, CLASSES, (N, H, W), generator=g), superpixels,
                         torch.randn(N, 128, fh, fw, generator=g), labels, text,
                         torch.zeros(N, dtype=torch.long), [f"c{i}" for i in range(CLASSES)])


class Contender:
    """One variant: its own model copy (same init) and optimiser, so variants never share state."""

    def __init__(self, name: str, data: DD.DistillData, cfg: TC.TrainConfig, pooled: bool):
        self.name, self.data, self.cfg = name, data, cfg
        self.model = T.build_model(cfg, data).train()
        if pooled:  # an instance attribute hides the class's native stride: compute_losses pools
            self.model.backbone.native_stride = 1
        self.opt, _ = T.make_optimizer(self.model, cfg)
        self.cpu, self.wall, self.faults = [], [], []

    def step(self, s: int, record: bool = True) -> None:
        r0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        c0, w0 = time.process_time(), time.perf_counter()
        batch = T.make_batch(self.data, self.cfg, s)
        losses = T.compute_losses(self.model, batch, self.data, self.cfg)
        self.opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        self.opt.step()
        if record:
            self.cpu.append(time.process_time() - c0)
            self.wall.append(time.perf_counter() - w0)
            self.faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=6, help="timed steps per contender (after 2 untimed)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frame", choices=("ssl", "clip"), default="ssl", help="shape of the F2E frame features")
    ap.add_argument("--parts", action="store_true", help="also time F2E alone and T2E alone")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data = toy_data(args.frame)
    cfg = TC.TrainConfig(method="openess", steps=10_000)
    contenders = [Contender("native", data, cfg, pooled=False),
                  Contender("upsample+pool", data, cfg, pooled=True)]
    if args.parts:
        contenders += [Contender("f2e_only (native)", data, TC.TrainConfig(method="f2e_only"), pooled=False),
                       Contender("t2e_only (native)", data, TC.TrainConfig(method="dense_teacher"), pooled=False)]
    for c in contenders:
        for s in range(2):
            c.step(s, record=False)                       # warm-up: allocator, oneDNN primitives
    for s in range(args.steps):                           # interleaved: load changes hit all alike
        for c in contenders:
            c.step(s)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), frame features {args.frame}, "
          f"batch {cfg.batch_size} x {H} x {W}, {args.steps} steps each (median)")
    print(f"{'contender':>22} {'CPU s/step':>11} {'wall s/step':>12} {'page faults':>12}")
    for c in contenders:
        print(f"{c.name:>22} {statistics.median(c.cpu):11.3f} {statistics.median(c.wall):12.3f} "
              f"{statistics.median(c.faults):12.0f}")
    base, new = contenders[1], contenders[0]
    print(f"ratio upsample+pool / native: CPU {statistics.median(base.cpu) / statistics.median(new.cpu):.2f}x, "
          f"wall {statistics.median(base.wall) / statistics.median(new.wall):.2f}x, "
          f"page faults {statistics.median(base.faults) / max(1, statistics.median(new.faults)):.1f}x")


if __name__ == "__main__":
    main()
