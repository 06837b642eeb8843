"""Latency at DSEC-Semantic size (640 x 440), batch 1, 2 threads: event branch vs frame branch.

The paper's point: at inference OpenESS needs the event network only (events -> voxel grid ->
network -> features . text embeddings), not the CLIP teacher on frames. We time both:

* event branch: voxel grid of a 100k-event window (the ``VoxelEncoder``) + the frame2voxel
  network + text head + zero-shot argmax (and the other two settings' networks, for reference);
* frame branch: a CLIP image tower densified by MaskCLIP + pseudo-labels, for the bundled
  synthetic ViT teacher and for the ViT-B/16 architecture the paper uses (random weights: the
  cost does not depend on the values).

Run:  python benchmarks/bench_inference.py [--repeats 10]
Prints milliseconds per sample (median) and the frame/event ratio. Numbers depend on the machine
and its load; compare within one run.
"""
from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np
import torch

H, W = 440, 640


def timed(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in milliseconds (one warm-up call first)."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


def random_window(n: int = 100_000, seed: int = 0):
    from openess_lite import events as E

    rng = np.random.default_rng(seed)
    return E.make_events(rng.integers(0, W, n), rng.integers(0, H, n), np.sort(rng.integers(0, 50_000, n)),
                         rng.choice([-1, 1], n), height=H, width=W)


def event_branch(setting: str, text: torch.Tensor):
    from openess_lite.encodings import VoxelEncoder
    from openess_lite.evaluate import predict_zero_shot
    from openess_lite.models import EventSegModel, ModelConfig

    in_ch = {"frame2voxel": 5, "frame2recon": 1, "frame2spike": 5}[setting]
    model = EventSegModel(ModelConfig(setting, in_ch, frame_dim=64, text_dim=text.shape[1],
                                      num_classes=len(text))).eval()
    encode = VoxelEncoder(5, normalize=True)
    ev = random_window()

    @torch.no_grad()
    def run():
        x = encode(ev, H, W)[None]
        if setting == "frame2recon":
            x = x[:, :1]  # the reconstruction network's cost is not included here
        return predict_zero_shot(model(x), text)

    return run


def frame_branch(model, text: torch.Tensor, mode: str):
    from openess_lite import clip

    image = torch.rand(1, 3, H, W)

    @torch.no_grad()
    def run():
        feats = clip.dense_features(model, image, mode=mode)
        return clip.pseudo_labels(clip.dense_logits(feats, text), size=(H, W))

    return run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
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
    rows[f"frame branch: {teacher_name}, MaskCLIP"] = timed(frame_branch(teacher, text_small, "maskclip"),
                                                          args.repeats)
    vitb = open_clip.create_model("ViT-B-16").eval()  # the paper's MaskCLIP backbone, random weights
    text_b = torch.nn.functional.normalize(torch.randn(11, vitb.visual.output_dim), dim=1)
    rows["frame branch: ViT-B/16 (paper's MaskCLIP architecture), MaskCLIP"] = timed(
        frame_branch(vitb, text_b, "maskclip"), max(3, args.repeats // 3))

    print(f"\n{W}x{H}, batch 1, {torch.get_num_threads()} threads, median of {args.repeats} runs")
    for k, v in rows.items():
        print(f"  {v:8.1f} ms  {k}")
    ev_ms = rows["event branch: frame2voxel (voxel grid + network + zero-shot)"]
    for k, v in rows.items():
        if k.startswith("frame branch"):
            print(f"ratio frame/event (frame2voxel): {v / ev_ms:6.2f}x  [{k.split(': ', 1)[1]}]")
    print(f"target: event branch <= 100 ms per sample -> {'met' if ev_ms <= 100 else 'NOT met'} ({ev_ms:.1f} ms)")


if __name__ == "__main__":
    main()
