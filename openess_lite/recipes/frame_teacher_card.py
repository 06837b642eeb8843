"""The frame teacher's card: a linear probe of its frozen features, next to a random-init encoder's.

Quality figure (``--card``): a linear probe of the frozen features, trained per pixel on the
train split and scored on the test split with the kit's metrics, next to the same probe on a
randomly initialised encoder of the same architecture.

The figures are written to ``data/synthetic/frame_teacher_card.json`` and the card,
``FRAME_TEACHER_CARD.md``, is rendered from them (``openess train-frame-teacher --card``).
"""
from __future__ import annotations

import json
import math
import os
import re
import shlex
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from .. import DATA_DIR
from ..datasets.labels import DSEC11_NAMES
from ..datasets.samples import SampleFile
from ..datasets.synthetic_split import split_path
from ..evaluate import fit_linear_head, segmentation_metrics
from ..models.frame_encoder import FRAME_TEACHER_FILE, FrameEncoder, build_frame_encoder, load_frame_teacher

CARD_FILE = "FRAME_TEACHER_CARD.md"
CARD_RESULTS_FILE = "frame_teacher_card.json"
NUM_CLASSES = len(DSEC11_NAMES)


# --------------------------------------------------------------------------- the linear probe

@torch.no_grad()
def frame_feature_maps(encoder: FrameEncoder, frames_u8: np.ndarray, batch: int = 16) -> torch.Tensor:
    """Frozen features ``(N, D, ceil(H/4), ceil(W/4))`` of uint8 frames ``(N, H, W, 3)`` (eval mode)."""
    encoder.eval()
    out = []
    for i in range(0, len(frames_u8), batch):
        x = torch.from_numpy(np.ascontiguousarray(frames_u8[i:i + batch])).permute(0, 3, 1, 2).float() / 255
        out.append(encoder(x))
    return torch.cat(out)


def sample_at_pixels(feats: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor, stride: int) -> torch.Tensor:
    """Bilinearly upsampled features at pixel centres: ``(N, D, h, w)`` and ``(N, P)`` -> ``(N, P, D)``.

    Equal to upsampling the map by ``stride`` (bilinear, ``align_corners=False``) and reading the
    pixels, without building the full-resolution map.
    """
    h, w = feats.shape[-2:]
    gx = (2 * cols.float() + 1) / (w * stride) - 1
    gy = (2 * rows.float() + 1) / (h * stride) - 1
    grid = torch.stack([gx, gy], -1)[:, None]                       # (N, 1, P, 2)
    return F.grid_sample(feats, grid, mode="bilinear", padding_mode="border",
                         align_corners=False)[:, :, 0].transpose(1, 2)


def upsample_to_pixels(maps: torch.Tensor, height: int, width: int, stride: int) -> torch.Tensor:
    """``(N, C, h, w)`` at ``stride`` -> ``(N, C, height, width)``: the same upsampling as :func:`sample_at_pixels`."""
    h, w = maps.shape[-2:]
    up = F.interpolate(maps, size=(h * stride, w * stride), mode="bilinear", align_corners=False)
    return up[..., :height, :width]


def probe_frame_features(encoder: FrameEncoder, train_frames, train_labels, test_frames, test_labels,
                         pixels_per_frame: int = 1024, epochs: int = 30, lr: float = 5e-3, seed: int = 0) -> dict:
    """Per-pixel linear probe of frozen dense features: train on ``train_*``, score on ``test_*``.

    Features are upsampled bilinearly to pixels. Training uses ``pixels_per_frame`` random
    labelled pixels per train frame and the kit's one probe head,
    :func:`~openess_lite.evaluate.fit_linear_head` (features standardised with their train mean
    and std, a linear layer and cross-entropy; Adam, ``epochs`` passes in shuffled mini-batches of
    4,096 pixels drawn by the pixel sampler's generator, no weight decay). The layer is initialised
    from torch's global RNG as the caller left it, which is how the bundled card was measured.
    Because the probe is linear, test logits are computed on the feature grid and *then* upsampled,
    which equals classifying the upsampled features. Returns
    :func:`~openess_lite.evaluate.segmentation_metrics` (percent) of the argmax over all test pixels.
    """
    g = torch.Generator().manual_seed(seed)
    stride = encoder.stride
    feats = frame_feature_maps(encoder, train_frames)
    labels = torch.from_numpy(np.asarray(train_labels).astype(np.int64))
    N, H, W = labels.shape
    rows = torch.randint(0, H, (N, pixels_per_frame), generator=g)
    cols = torch.randint(0, W, (N, pixels_per_frame), generator=g)
    x = sample_at_pixels(feats, rows, cols, stride).reshape(-1, feats.shape[1])
    y = labels[torch.arange(N)[:, None], rows, cols].reshape(-1)
    keep = y < NUM_CLASSES                                          # drop ignore (255)
    # seed=None: not re-seeded, so the bundled card's figures still follow (seeding moves them by ~0.01)
    weight, bias = fit_linear_head(x[keep], y[keep], NUM_CLASSES, epochs=epochs, lr=lr, weight_decay=0.0,
                                   seed=None, batch_size=4096, generator=g)
    with torch.no_grad():
        tf = frame_feature_maps(encoder, test_frames)
        logits = torch.einsum("kd,ndhw->nkhw", weight, tf) + bias.view(1, -1, 1, 1)
        test_labels = np.asarray(test_labels)
        pred = upsample_to_pixels(logits, test_labels.shape[1], test_labels.shape[2], stride).argmax(1)
    return segmentation_metrics(pred.numpy(), test_labels, NUM_CLASSES)


@torch.no_grad()
def random_init_encoder(config: dict | None, frames_u8: np.ndarray, seed: int = 0, n: int = 256) -> FrameEncoder:
    """The baseline: a randomly initialised encoder of the same architecture, frozen.

    Its BatchNorm statistics are re-estimated on ``n`` unlabelled frames (a cumulative average in
    train mode, no gradient), so the baseline's features are not mis-scaled by the untrained
    running statistics; nothing else is fitted.
    """
    enc = build_frame_encoder(config, seed=seed)
    for m in enc.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None                      # cumulative average over the batches seen
    enc.train()
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(frames_u8), min(n, len(frames_u8)), replace=False))
    for i in range(0, len(idx), 32):
        enc(torch.from_numpy(frames_u8[idx[i:i + 32]]).permute(0, 3, 1, 2).float() / 255)
    enc.eval()
    return enc.requires_grad_(False)


# --------------------------------------------------------------------------- model card

def measure_card(teacher_path=None, seed: int = 0, log=print) -> dict:
    """The card's figures: probe metrics of the bundled teacher and of a random-init encoder.

    The probe trains on ``train.h5`` (frames and labels) and scores on ``test.h5``; the random
    encoder's BatchNorm statistics come from the train frames (no labels).
    """
    teacher = load_frame_teacher(teacher_path)
    with SampleFile(split_path("train")) as train, SampleFile(split_path("test")) as test:
        tr_f, tr_l, te_f, te_l = train.frames(), train.labels(), test.frames(), test.labels()
    results = {}
    for name, enc in (("ssl", teacher), ("random-init", random_init_encoder(asdict(teacher.config), tr_f, seed))):
        t0 = time.time()
        m = probe_frame_features(enc, tr_f, tr_l, te_f, te_l, seed=seed)
        results[name] = {"miou": round(m["miou"], 2), "acc": round(m["acc"], 2),
                         "iou": [None if math.isnan(v) else round(v, 2) for v in m["iou"]]}
        log(f"probe {name}: mIoU {m['miou']:.2f} acc {m['acc']:.2f} ({time.time() - t0:.0f} s)")
    path = Path(teacher_path) if teacher_path else DATA_DIR / FRAME_TEACHER_FILE
    return {"teacher_file": path.name, "bytes": path.stat().st_size, "meta": teacher.meta,
            "params": sum(p.numel() for p in teacher.parameters()), "config": asdict(teacher.config),
            "probe": {"protocol": "per-pixel linear probe, features bilinearly upsampled to pixels; "
                                  "1024 random labelled pixels per train frame (240 frames of train.h5), "
                                  "standardised, Adam lr 5e-3, 30 epochs; test logits upsampled; all "
                                  "80 frames of test.h5; openess_lite.evaluate.segmentation_metrics",
                      "seed": seed, **results}}


def _row(label: str, m: dict) -> str:
    iou = " | ".join("-" if v is None else f"{v:.1f}" for v in m["iou"])
    return f"| {label} | {m['miou']:.1f} | {m['acc']:.1f} | {iou} |"


def card_command(command: str) -> str:
    """A recorded training command with this machine's paths replaced by placeholders, for the card.

    ``--out-dir``'s value becomes ``<dir>``, an absolute path inside it ``<dir>/<the rest>``, any
    other absolute path ``<path>/<its name>``; every other word is kept, quoted for a POSIX shell
    (placeholders are left bare, so the command reads as a template). Applied twice, nothing changes.

    Examples
    --------
    >>> card_command("openess train-frame-teacher --out-dir /work/ft_out --dest /work/ft_out/t.pt --meanwhile 'a b'")
    "openess train-frame-teacher --out-dir <dir> --dest <dir>/t.pt --meanwhile 'a b'"
    """
    words = shlex.split(command)
    out_dir = None
    for i, word in enumerate(words):
        if word == "--out-dir" and i + 1 < len(words):
            out_dir = words[i + 1]
        elif word.startswith("--out-dir="):
            out_dir = word.split("=", 1)[1]

    def placeholder(value: str) -> str | None:
        path = Path(value)
        if out_dir is not None and value == out_dir:
            return "<dir>"
        if out_dir is not None and os.path.isabs(out_dir) and path.is_relative_to(out_dir):
            return f"<dir>/{path.relative_to(out_dir).as_posix()}"
        return f"<path>/{path.name}" if path.is_absolute() else None

    parts = []
    for word in words:
        opt, eq, value = word.partition("=") if word.startswith("--") else ("", "", word)
        if re.fullmatch(r"<(dir|path)>(/.*)?", value):    # already a placeholder
            new = value
        else:
            new = placeholder(value) if (eq or not opt) else None
        parts.append(shlex.quote(word) if new is None else f"{opt}{eq}{new}")
    return " ".join(parts)


def card_markdown(res: dict) -> str:
    """The card's text, every number taken from ``res`` (as written to ``frame_teacher_card.json``)."""
    meta, cfg, p = res["meta"], res["meta"].get("config", {}), res["probe"]
    enc = res["config"]
    val_hist = [h for h in meta.get("history", []) if "heldout_infonce" in h]
    n_val = meta.get("heldout_frames")
    loss_hist = [h for h in meta.get("history", []) if "loss" in h]
    head = "| encoder | mIoU | Acc | " + " | ".join(DSEC11_NAMES) + " |\n|" + "---|" * (3 + NUM_CLASSES)
    lines = [
        "# Model card: the self-supervised frame teacher (F2E's frame branch)", "",
        "A small ResNet trained by `openess train-frame-teacher` on synthetic RGB frames only: no labels,",
        "no captions. It stands in for the paper's frozen self-supervised ResNet-50 (DINO / MoCo v2 /",
        "SwAV) whose dense features F2E pools inside superpixels. Load it with",
        "`openess_lite.models.frame_encoder.load_frame_teacher()`.", "",
        "## Objective and why", "",
        f"* {meta.get('objective', 'MoCo v2')}: two augmented views of a frame; the query's positive is the",
        "  key of the other view (momentum encoder), its negatives the queue of earlier keys; InfoNCE",
        f"  at temperature {cfg.get('tau')}, queue {cfg.get('queue_size')}, momentum {cfg.get('momentum')}, "
        "loss on the global average of the dense map.",
        "* Why MoCo v2: the queue gives thousands of negatives whatever the batch, and a single CPU core",
        f"  affords batch {cfg.get('batch_size')}; SimCLR would then see {2 * cfg.get('batch_size', 0) - 2} "
        "negatives, DINO and SwAV need",
        "  large batches or multi-crop to avoid collapse. It is one of the three objectives the paper names.", "",
        "## Architecture and file", "",
        f"* `FrameEncoder`: BasicBlock ResNet, stages {list(enc['widths'])} x {list(enc['blocks'])} blocks at "
        f"strides 2-16, FPN-style head ({enc['head_width']} ch) -> {enc['feat_dim']}-d dense features at "
        f"stride 4; {res['params']:,} parameters",
        f"* file `data/synthetic/{res['teacher_file']}`: {res['bytes'] / 1e6:.2f} MB (fp16 state dict, "
        "config inside)", "",
        "## Training", "",
        f"* command: `{card_command(meta.get('command', ''))}`",
        f"* {meta.get('steps')} steps of batch {cfg.get('batch_size')}, {meta.get('cpu_minutes')} CPU minutes "
        f"of the training loop ({cfg.get('threads')} thread), {meta.get('wall_minutes')} wall minutes of it "
        "(rendering the frame bank, once, is not counted)",
        f"* data: {meta.get('frames')} frames, {meta.get('heldout_frames')} of them held out ({cfg.get('bank')}"
        + (f": {cfg.get('scenes')} scenes of `world.TEACHER_SEEDS` x {cfg.get('frames_per_scene')} frames"
           if cfg.get("bank") == "teacher-seeds" else ": the train split's frames") + "), RGB only",
        f"* what else ran meanwhile: {cfg.get('meanwhile') or 'not recorded'}; load average (1, 5, 15 min) "
        f"at start and end: {meta.get('loadavg_start_end')}",
        "* held-out InfoNCE (label-free progress: fixed views of held-out bank frames, the other held-out",
        f"  frames as negatives; chance log({n_val}) = {math.log(n_val or 1):.2f}): "
        + ", ".join(f"step {h['step']} {h['heldout_infonce']}" for h in val_hist),
        "* training loss, and how often the positive key beats every queued key (mean over each logging",
        "  window; MoCo's loss rises as the queue becomes consistent, see `heldout_infonce`): "
        + ", ".join(f"step {h['step']} {h['loss']}" + (f" ({h['instance_acc']} %)" if "instance_acc" in h else "")
                    for h in loss_hist[:: max(1, len(loss_hist) // 8)]),
        "",
        "## Quality: linear probe of the frozen features", "",
        f"Protocol: {p['protocol']} (seed {p['seed']}). The random-init row is the same architecture,",
        "randomly initialised, BatchNorm statistics re-estimated on train frames: what SSL adds is the",
        "difference. mIoU / Acc / IoU in percent; '-' = class absent from target and prediction.", "",
        head, _row("MoCo v2 (this teacher)", p["ssl"]), _row("random init", p["random-init"]), "",
        "Reproduce: the command above, then `openess train-frame-teacher --card`.", ""]
    return "\n".join(lines)


def write_card(res: dict, card_path=None, json_path=None) -> Path:
    """Write the card's figures to ``frame_teacher_card.json`` and the card rendered from them."""
    card_path = Path(card_path) if card_path else DATA_DIR / CARD_FILE
    json_path = Path(json_path) if json_path else card_path.with_name(CARD_RESULTS_FILE)
    json_path.write_text(json.dumps(res, indent=1) + "\n")
    card_path.write_text(card_markdown(res))
    return card_path


__all__ = ["CARD_FILE", "CARD_RESULTS_FILE", "NUM_CLASSES", "frame_feature_maps", "sample_at_pixels",
           "upsample_to_pixels", "probe_frame_features", "random_init_encoder", "measure_card", "card_command",
           "card_markdown", "write_card"]
