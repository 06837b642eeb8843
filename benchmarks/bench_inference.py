"""Latency at DSEC-Semantic size (640 x 440), batch 1, 2 threads: event branch vs frame branch.

The paper's point: at inference OpenESS needs the event network only (events -> voxel grid ->
network -> features . text embeddings), not the CLIP teacher on frames. We time both:

* event branch: voxel grid of a 100k-event window (the ``VoxelEncoder``, standardised) + the
  frame2voxel network + zero-shot argmax through :meth:`EventSegModel.predict_zero_shot` (the
  network's 1x1 prediction layer, the text head and the text embeddings folded into one small map
  on the half-resolution trunk, channels-last, class scores upsampled last), and the other two
  settings' networks for reference;
* the same event branch the full-resolution way (``forward``: features upsampled, text head on
  every pixel, cosine, argmax: what inference did before), with the share of pixels on which the
  two predictions agree;
* frame branch: a CLIP image tower densified by MaskCLIP + pseudo-labels, for the bundled
  synthetic ViT teacher and for the ViT-B/16 architecture the paper uses (random weights: the
  cost does not depend on the values).

Run:  taskset -c 1 python benchmarks/bench_inference.py [--repeats 10] [--threads 1] \
          [--out benchmarks/inference_results.json --conditions "how the machine was loaded"]
Prints milliseconds per sample (median) and the frame/event ratio. Numbers depend on the machine
and its load; compare within one run.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings

import numpy as np
import torch

H, W = 440, 640


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time (``time.process_time``) of ``fn()`` in milliseconds
    (one warm-up call first). On a machine shared with other jobs the wall clock also counts the
    time spent waiting for the core; the CPU time does not."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        fn()
        wall.append((time.perf_counter() - t) * 1000)
        cpu.append((time.process_time() - c) * 1000)
    return statistics.median(wall), statistics.median(cpu)


def random_window(n: int = 100_000, seed: int = 0):
    from openess_lite import events as E

    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, W, n), rng.integers(0, H, n), np.sort(rng.integers(0, 50_000, n)),
                         rng.choice([-1, 1], n), height=H, width=W)


def event_branch(setting: str, text: torch.Tensor, full_resolution_head: bool = False):
    """``run()`` -> (1, H, W) class ids; ``full_resolution_head``: the ``forward`` + cosine way."""
    from openess_lite.encodings import VoxelEncoder
    from openess_lite.evaluate import predict_zero_shot
    from openess_lite.models import EventSegModel, ModelConfig

    in_ch = {"frame2voxel": 5, "frame2recon": 1, "frame2spike": 5}[setting]
    torch.manual_seed(0)
    model = EventSegModel(ModelConfig(setting, in_ch, frame_dim=64, text_dim=text.shape[1],
                                      num_classes=len(text))).eval()
    if not full_resolution_head:
        model = model.for_inference()  # BatchNorm folded into the convolutions
    encode = VoxelEncoder(5, normalize=True)
    ev = random_window()

    @torch.no_grad()
    def run():
        x = encode(ev, H, W)[None]
        if setting == "frame2recon":
            x = x[:, :1]  # the reconstruction network's cost is not included here
        if full_resolution_head:
            return predict_zero_shot(model(x), text)
        return model.predict_zero_shot(x, text)

    return run


def frame_branch(model, text: torch.Tensor, mode: str):
    from openess_lite import clip

    image = torch.rand(1, 3, H, W)

    @torch.no_grad()
    def run():
        feats = clip.dense_features(model, image, mode=mode)
        return clip.pseudo_labels(clip.dense_logits(feats, text), size=(H, W))

    return run


EVENT = "event branch: frame2voxel (voxel grid + network + zero-shot)"
BEFORE = "event branch: frame2voxel, full-resolution text head (before)"
VITB = "frame branch: ViT-B/16 (paper's MaskCLIP architecture), MaskCLIP"


def docs_sentence(results: dict) -> str:
    """The sentence the documents quote from a results file (``docs/build.py`` writes it into them)."""
    rows, th = results["rows"], results["threads"]
    ev, before, vit = rows[EVENT], rows[BEFORE], rows[VITB]
    verdict = "meets" if ev["cpu_ms"] <= 100 else "misses"
    return (f"At 640x440, batch 1, {th} thread{'s' if th > 1 else ''} ({results['conditions']}), the event branch "
            f"(voxel grid + frame2voxel network + zero-shot argmax) takes {ev['cpu_ms']:.0f} ms of CPU time "
            f"({ev['wall_ms']:.0f} ms wall) and so {verdict} the 100 ms target; the full-resolution text head took "
            f"{before['cpu_ms']:.0f} ms CPU, with the same predictions on {results['agreement_percent']:.4f} % of "
            f"pixels; a ViT-B/16 MaskCLIP frame branch takes {vit['cpu_ms']:.0f} ms CPU, "
            f"{vit['cpu_ms'] / ev['cpu_ms']:.1f}x the event branch.")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=None, help="write the times to this JSON file")
    p.add_argument("--conditions", default="conditions not stated",
                   help="how the machine was loaded (stored with --out)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    import open_clip

    from openess_lite import clip

    rows = {}
    try:
        teacher, _, _ = clip.load("openess-synthetic-vit")
        teacher_name = "bundled openess-synthetic-vit"
    except FileNotFoundError:
        warnings.warn("bundled teacher missing: timing its architecture with random weights")
        from openess_lite.clip.teacher import build_teacher

        teacher, _ = build_teacher("openess-synthetic-vit")
        teacher_name = "openess-synthetic-vit architecture (random weights)"
    teacher.eval()
    text_small = torch.nn.functional.normalize(torch.randn(11, teacher.visual.output_dim), dim=1)
    for setting in ("frame2voxel", "frame2recon", "frame2spike"):
        rows[f"event branch: {setting} (voxel grid + network + zero-shot)"] = timed(
            event_branch(setting, text_small), args.repeats)
    slow = event_branch("frame2voxel", text_small, full_resolution_head=True)
    rows["event branch: frame2voxel, full-resolution text head (before)"] = timed(slow, args.repeats)
    agree = (event_branch("frame2voxel", text_small)() == slow()).float().mean().item()
    rows[f"frame branch: {teacher_name}, MaskCLIP"] = timed(frame_branch(teacher, text_small, "maskclip"),
                                                          args.repeats)
    vitb = open_clip.create_model("ViT-B-16").eval()  # the paper's MaskCLIP backbone, random weights
    text_b = torch.nn.functional.normalize(torch.randn(11, vitb.visual.output_dim), dim=1)
    rows["frame branch: ViT-B/16 (paper's MaskCLIP architecture), MaskCLIP"] = timed(
        frame_branch(vitb, text_b, "maskclip"), max(3, args.repeats // 3))

    print(f"\n{W}x{H}, batch 1, {torch.get_num_threads()} threads, median of {args.repeats} runs "
          f"(ViT-B/16: {max(3, args.repeats // 3)}); wall ms / CPU ms")
    for k, (wall, cpu) in rows.items():
        print(f"  {wall:8.1f} / {cpu:8.1f} ms  {k}")
    ev_wall, ev_cpu = rows["event branch: frame2voxel (voxel grid + network + zero-shot)"]
    for k, (wall, cpu) in rows.items():
        if k.startswith("frame branch"):
            print(f"ratio frame/event (frame2voxel): {wall / ev_wall:6.2f}x wall, {cpu / ev_cpu:6.2f}x CPU  "
                  f"[{k.split(': ', 1)[1]}]")
    before_wall, before_cpu = rows["event branch: frame2voxel, full-resolution text head (before)"]
    print(f"speed-up over the full-resolution text head: {before_wall / ev_wall:6.2f}x wall, "
          f"{before_cpu / ev_cpu:6.2f}x CPU; identical predictions on {100 * agree:.4f} % of pixels")
    print(f"target: event branch <= 100 ms per sample (CPU time) -> {'met' if ev_cpu <= 100 else 'NOT met'} "
          f"({ev_cpu:.1f} ms CPU, {ev_wall:.1f} ms wall)")
    results = {"threads": torch.get_num_threads(), "repeats": args.repeats, "conditions": args.conditions,
               "agreement_percent": 100 * agree,
               "rows": {k: {"wall_ms": round(w, 1), "cpu_ms": round(c, 1)} for k, (w, c) in rows.items()}}
    print(docs_sentence(results))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
