"""Training the kit's own CLIP teachers: two tiny open_clip models trained here, on the synthetic world.

Why one file of 538 lines: one recipe read top to bottom (loss, evaluation, the training loop,
export, the model card and its targets; the command line is :mod:`openess_lite.commands.train_teacher`); the crops and captions are in
:mod:`openess_lite.recipes.teacher_data`.

No pretrained CLIP can be downloaded offline, so the kit trains its own. Both teachers are plain
open_clip ``CLIP`` models (configs in ``configs/``), trained *contrastively from scratch on image
crops paired with captions only*: a caption names what the crop shows ("a photo of a red van next
to a tree"), written with the synonyms of the paper's prompt tables, colour adjectives and
sub-types. No label map is ever a training target; label maps are only read to *write* captions,
the way a human captioner would look at the crop.

* ``openess-synthetic-vit``: class-token pooled ViT, like real CLIP. Its patch tokens are not
  trained to mean anything, so it needs MaskCLIP to become dense (the paper's MaskCLIP row).
* ``openess-synthetic-dense``: the same ViT, *average* pooled: the image embedding is the mean of
  the projected patch tokens, so every token is pushed into the joint space and can be read out
  directly. This is the kit's stand-in for FC-CLIP's frozen convolutional CLIP (a dense-friendly
  tower); it is not FC-CLIP.

The loss is CLIP's symmetric InfoNCE with one change: a caption counts as a positive for every
crop in the batch that it describes truthfully (its named classes, colours and sub-types are all
in the crop), not only for its own crop. "A photo of a road" is true for most crops; treating those
pairs as negatives would fight the data. This is the MIL-NCE form: the log of the summed softmax
probability of all positives.

This module is the recipe (run rarely, by command: ``openess train-teacher --help``); what the
library needs at use time (names, configs, readouts) is :mod:`openess_lite.clip.teacher`. Training renders a bank of frames from
``world.TEACHER_SEEDS`` once (cached), then samples crops on the fly; checkpoints every few
minutes and resumes from the last one.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import open_clip
import torch
import torch.nn.functional as F
from scipy.stats import rankdata
from torchvision.ops import roi_align

from .. import CACHE_DIR, DATA_DIR
from ..clip import dense as D
from ..clip.load import bundled_weight_path, load, teacher_file_meta, text_embeddings
from ..clip.prompts import DSEC11_VOCABULARY, MASKCLIP_TEMPLATES
from ..clip.teacher import BUNDLED_TEACHERS, READOUTS, build_teacher, crop_size, teacher_config
from ..datasets.labels import DSEC11_NAMES
from ..datasets.samples import SampleFile
from ..datasets.synthetic_split import split_path
from ..evaluate import confusion_matrix, json_safe, metrics_from_confusion
from ..safe_io import atomic_save, load_or_set_aside, load_torch_file
from ..synthetic import world as synthetic_world
from .frame_teacher import budget_lr_factor
from .teacher_data import (NUM_CLASSES, CaptionWriter, FrameBank, bank_from_sample_file, load_or_render_bank,
                           location_prior, make_caption_batch, rare_pixel_index, sample_boxes,
                           THIN_CLASSES)


def positives(cap_facts: torch.Tensor, crop_facts: torch.Tensor) -> torch.Tensor:
    """``pos[i, k]``: caption ``k`` is true of crop ``i`` (every fact it asserts is shown in crop ``i``)."""
    missing = cap_facts.float() @ (~crop_facts).float().T  # (k, i): facts of k absent from i
    return (missing == 0).T


def multi_positive_clip_loss(img: torch.Tensor, txt: torch.Tensor, pos: torch.Tensor,
                             logit_scale: torch.Tensor) -> torch.Tensor:
    """Symmetric MIL-NCE: ``-log sum_{positives} softmax`` for images->texts and texts->images.

    ``img``, ``txt``: normalised ``(B, D)``; ``pos``: bool ``(B_img, B_txt)`` with a true diagonal.
    With ``pos = eye`` this is exactly CLIP's loss.
    """
    logits = logit_scale * img @ txt.T
    neg_inf = torch.finfo(logits.dtype).min
    pos_logits = logits.masked_fill(~pos, neg_inf)
    i2t = torch.logsumexp(logits, 1) - torch.logsumexp(pos_logits, 1)
    t2i = torch.logsumexp(logits, 0) - torch.logsumexp(pos_logits, 0)
    return 0.5 * (i2t.mean() + t2i.mean())


# --------------------------------------------------------------------------- evaluation

def class_text_embeddings(model, tokenizer, vocabulary=DSEC11_VOCABULARY, templates=MASKCLIP_TEMPLATES):
    return text_embeddings(model, tokenizer, vocabulary, templates=templates)


@torch.no_grad()
def evaluate_readouts(model, text_emb, images_u8: np.ndarray, labels: np.ndarray, readouts=None,
                      batch: int = 8) -> dict:
    """Zero-shot pseudo-label quality of each readout: ``{name: {miou, acc, iou}}``.

    ``images_u8 (N, H, W, 3)`` uint8, ``labels (N, H, W)`` uint8. Pseudo-label of a pixel = the class
    whose text embedding has the highest cosine with the pixel's (upsampled) feature.
    """
    readouts = READOUTS if readouts is None else readouts
    model.eval()
    out = {}
    for name, (fkw, lkw) in readouts.items():
        cm = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
        for i in range(0, len(images_u8), batch):
            x = torch.from_numpy(images_u8[i:i + batch]).permute(0, 3, 1, 2).float() / 255
            res = D.dense_features(model, x, **fkw)
            feats, keys = res if fkw.get("return_keys") else (res, None)
            logits = D.dense_logits(feats, text_emb, keys=keys, **lkw)
            pred = D.pseudo_labels(logits, size=x.shape[-2:])
            cm += confusion_matrix(pred.numpy(), labels[i:i + batch], NUM_CLASSES)
        out[name] = metrics_from_confusion(cm)
    return out


def _roc_auc(scores: np.ndarray, truth: np.ndarray) -> float:
    """Area under the ROC curve by the rank-sum formula (ties get average ranks)."""
    truth = truth.astype(bool)
    n1, n0 = truth.sum(), (~truth).sum()
    if n1 == 0 or n0 == 0:
        return float("nan")
    r = rankdata(scores)
    return float((r[truth].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def _tower_size(model) -> int:
    """Input size of an open_clip tower in pixels (its config's ``vision_cfg.image_size``)."""
    size = model.visual.image_size
    return int(size if isinstance(size, int) else size[0])


@torch.no_grad()
def image_level_auc(model, text_emb, bank: FrameBank, n: int = 1024, seed: int = 123, min_size=24,
                    max_size=96) -> dict:
    """Which classes does a crop show? Mean over classes of the ROC AUC of the crop-text cosine.
    Taught in notebook 03.

    Crops are random squares (no rare-class centring), resized to the tower's input size, embedded with the
    model's own image head; a class is present if it covers >= 2% of the crop.
    """
    rng = np.random.default_rng(seed)
    frames, boxes = sample_boxes(rng, bank, n, {}, min_size=min_size, max_size=max_size, object_fraction=0)
    truth = np.zeros((n, NUM_CLASSES), bool)
    for i, (f, (x0, y0, x1, y1)) in enumerate(zip(frames, boxes.astype(int))):
        cnt = np.bincount(bank.labels[f, y0:y1, x0:x1].ravel(), minlength=256)[:NUM_CLASSES]
        truth[i] = cnt >= 0.02 * (y1 - y0) * (x1 - x0)
    imgs = torch.from_numpy(bank.rgb[frames]).permute(0, 3, 1, 2).float().div_(255)
    rois = torch.cat([torch.arange(n, dtype=torch.float32)[:, None], torch.from_numpy(boxes).float()], 1)
    crops = roi_align(imgs, rois, output_size=_tower_size(model), spatial_scale=1.0, sampling_ratio=2, aligned=True)
    emb = torch.cat([model.encode_image(D.normalize_images(model, crops[i:i + 256]), normalize=True)
                     for i in range(0, n, 256)])
    scores = (emb @ F.normalize(text_emb, dim=1).T).numpy()
    aucs = [_roc_auc(scores[:, c], truth[:, c]) for c in range(NUM_CLASSES)]
    return {"mean_auc": float(np.nanmean(aucs)) * 100, "auc": [None if np.isnan(a) else a * 100 for a in aucs]}


# --------------------------------------------------------------------------- training

@dataclass
class TeacherTrainConfig:
    name: str = "openess-synthetic-dense"
    out_dir: str = "/tmp/openess_teacher"
    bank_cache: str = "/tmp/openess_teacher/bank.npz"
    scenes: int = 500            # the first scenes of world.TEACHER_SEEDS
    frames_per_scene: int = 6    # evenly spread over each scene's duration
    steps: int = 0               # > 0: a fixed number of steps (schedule over steps)
    minutes: float = 30.0        # steps == 0: train for this wall-clock time (schedule over time)
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 0.1
    warmup_steps: int = 100
    min_size: int = 16
    max_size: int = 112
    object_fraction: float = 0.5
    always_name_thin: bool = False  # captions name every person / pole / sign shown (see CaptionWriter.caption)
    seed: int = 0
    threads: int = 1
    ckpt_every_s: float = 180.0
    eval_every_s: float = 600.0
    val_frames: int = 48


def _param_groups(model, wd):
    decay, no_decay = [], []
    for n, p in model.named_parameters():
        (no_decay if p.ndim < 2 or "embedding" in n or "logit_scale" in n else decay).append(p)
    return [{"params": decay, "weight_decay": wd}, {"params": no_decay, "weight_decay": 0.0}]


def _save_atomic(obj, path: Path):
    with atomic_save(path) as tmp:         # whole or not at all; a killed writer's leftover is removed
        torch.save(obj, tmp)


def split_heldout(bank: FrameBank, val_frames: int) -> tuple[FrameBank, FrameBank]:
    """``(held-out, train)`` frames of a teacher bank: a fixed random ``val_frames`` (at most a tenth).

    Training never sees the held-out frames; the model card picks each teacher's readout on them.
    """
    n_val = min(val_frames, len(bank) // 10)
    perm = np.random.default_rng(12345).permutation(len(bank))
    return bank.subset(np.sort(perm[:n_val])), bank.subset(np.sort(perm[n_val:]))


def teacher_bank(cfg: TeacherTrainConfig) -> FrameBank:
    """The rendered teacher frames of a training config (from its ``.npz`` cache when present)."""
    return load_or_render_bank(Path(cfg.bank_cache), synthetic_world.TEACHER_SEEDS[:cfg.scenes],
                               np.linspace(0, 1, cfg.frames_per_scene), world=synthetic_world)


def train_teacher(cfg: TeacherTrainConfig, bank: FrameBank | None = None, log=print) -> Path:
    """Train (or resume) one teacher; returns the path of its last checkpoint.

    The schedule is linear warm-up then cosine decay over ``cfg.steps`` steps, or over
    ``cfg.minutes`` of wall-clock time when ``steps == 0`` (so a run on a busy machine still ends
    annealed); the step count reached is recorded. Batches are seeded by ``(seed, step)``, so a
    resumed run draws the same crops it would have drawn without the interruption.
    """
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out_dir) / cfg.name
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    if bank is None:
        bank = teacher_bank(cfg)
    val, train = split_heldout(bank, cfg.val_frames)
    n_frames, n_val = len(bank), len(val)
    del bank  # the two subsets are copies
    writer = CaptionWriter(train.colour_names, train.subtype_names)
    rare = rare_pixel_index(train)
    model, tokenizer = build_teacher(cfg.name, seed=cfg.seed)
    opt = torch.optim.AdamW(_param_groups(model, cfg.weight_decay), lr=cfg.lr, betas=(0.9, 0.98), eps=1e-6)
    step, elapsed, history, cpu_done = 0, 0.0, [], 0.0
    # an unreadable checkpoint (truncated, garbage) is set aside as .corrupt with a warning naming
    # it, and the run starts afresh, as train.train does; a missing one gives None
    ck = load_or_set_aside(ckpt_path, lambda p: load_torch_file(p, "teacher training checkpoint",
                                                                "it cannot be resumed"), f"{cfg.name} training")
    if ck is not None:
        model.load_state_dict(ck["model"]); opt.load_state_dict(ck["opt"])
        step, elapsed, history = ck["step"], ck["elapsed_s"], ck["history"]
        cpu_done = ck.get("cpu_s") or 0.0
        log(f"resumed {cfg.name} at step {step} ({elapsed / 60:.1f} min done)")

    def save():
        _save_atomic({"model": model.state_dict(), "opt": opt.state_dict(), "step": step,
                      "elapsed_s": elapsed, "history": history, "config": vars(cfg),
                      "cpu_s": cpu_done + time.process_time() - cpu_start,
                      "frames": n_frames, "val_frames": n_val}, ckpt_path)

    def progress():
        return step / cfg.steps if cfg.steps > 0 else elapsed / (cfg.minutes * 60)

    text_emb_needed = BUNDLED_TEACHERS[cfg.name]["readout"]
    tower_size = crop_size(cfg.name)
    t_last, t_ckpt, t_eval = time.time(), time.time(), time.time()
    cpu_start = time.process_time()  # CPU time of this process's loop (validation included)
    loss_avg = None
    model.train()
    while progress() < 1.0:
        rng = np.random.default_rng([cfg.seed, step])
        crops, captions, cap_f, crop_f = make_caption_batch(
            rng, train, writer, rare, cfg.batch_size, crop_size=tower_size, min_size=cfg.min_size,
            max_size=cfg.max_size, object_fraction=cfg.object_fraction,
            always_name=THIN_CLASSES if cfg.always_name_thin else ())
        pos = positives(cap_f, crop_f)
        pos |= torch.eye(len(pos), dtype=torch.bool)
        for g in opt.param_groups:
            g["lr"] = cfg.lr * budget_lr_factor(cfg, step, progress())  # warm-up, then cosine
        img = model.encode_image(D.normalize_images(model, crops), normalize=True)
        txt = model.encode_text(tokenizer(captions), normalize=True)
        loss = multi_positive_clip_loss(img, txt, pos, model.logit_scale.exp().clamp(max=100))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        now = time.time()
        elapsed += now - t_last
        t_last = now
        loss_avg = loss.item() if loss_avg is None else 0.98 * loss_avg + 0.02 * loss.item()
        if step % 25 == 0:
            log(f"{cfg.name} step {step} loss {loss_avg:.3f} lr {opt.param_groups[0]['lr']:.2e} "
                f"scale {model.logit_scale.exp().item():.1f} {step * cfg.batch_size / max(elapsed, 1e-9):.0f} img/s "
                f"({elapsed / 60:.1f} min, progress {progress():.2f})")
        if now - t_eval > cfg.eval_every_s:
            model.eval()
            temb = class_text_embeddings(model, tokenizer)
            ro = {k: READOUTS[k] for k in ("tokens-whole", "maskclip-whole",
                                           "tokens-win48" if text_emb_needed == "tokens" else "maskclip-win48")}
            res = evaluate_readouts(model, temb, val.rgb, val.labels, ro)
            history.append({"step": step, "elapsed_s": elapsed, "loss": loss_avg,
                            **{k: round(v["miou"], 2) for k, v in res.items()}})
            log(f"{cfg.name} VAL step {step}: " + ", ".join(f"{k} mIoU {v['miou']:.1f}" for k, v in res.items())
                + " | iou " + " ".join("-" if math.isnan(x) else f"{x:.0f}" for x in res[
                    list(res)[-1]]["iou"]))
            model.train()
            t_eval = time.time()
            t_last = time.time()  # evaluation time is not training time
        if now - t_ckpt > cfg.ckpt_every_s:
            save()
            t_ckpt = time.time()
    save()
    log(f"{cfg.name} finished: {step} steps, {elapsed / 60:.1f} min")
    return ckpt_path


def export_teacher(ckpt_path, name: str, dest=None, run_facts: dict | None = None) -> Path:
    """Write a checkpoint's weights as fp16 to ``data/synthetic/<file>`` (what :func:`clip.load` reads).

    ``run_facts`` (e.g. ``{"cpu_minutes": 51.2, "meanwhile": "..."}``) is stored beside the training
    facts; the model card quotes it.
    """
    ck = load_torch_file(ckpt_path, "teacher training checkpoint",
                         "rerun `openess train-teacher` (it resumes from the last readable checkpoint) and export again")
    sd = {k: v.half() if v.is_floating_point() else v for k, v in ck["model"].items()}
    dest = Path(dest) if dest else DATA_DIR / BUNDLED_TEACHERS[name]["file"]
    dest.parent.mkdir(parents=True, exist_ok=True)
    cpu_s = ck.get("cpu_s")
    # the open_clip config travels with the weights, so clip.load can refuse a file trained at another
    # tower size (say 64 px against configs/'s 48); open_clip itself would interpolate and load it
    meta = {"name": name, "steps": ck["step"], "train_minutes": round(ck["elapsed_s"] / 60, 1),
            "cpu_minutes": None if cpu_s is None else round(cpu_s / 60, 1),
            "config": ck["config"], "open_clip_config": teacher_config(name), "history": ck["history"],
            **(run_facts or {})}
    _save_atomic({"state_dict": sd, "openess_teacher": json.dumps(meta)}, dest)
    return dest


# --------------------------------------------------------------------------- model card

def evaluate_teacher(name: str, test: FrameBank, train_labels: np.ndarray, model=None, readouts=None) -> dict:
    """Everything the model card reports for one teacher, zero-shot on ``test``.

    Returns ``{"readouts": {name: metrics}, "location_prior": metrics, "image_auc": {...}}``.
    """
    if model is None:
        model, _, tokenizer = load(name)
    else:
        tokenizer = open_clip.get_tokenizer(name)
    temb = class_text_embeddings(model, tokenizer)
    prior = location_prior(train_labels)
    cm = confusion_matrix(np.broadcast_to(prior, test.labels.shape), test.labels, NUM_CLASSES)
    return {"readouts": evaluate_readouts(model, temb, test.rgb, test.labels, readouts),
            "location_prior": metrics_from_confusion(cm),
            "image_auc": image_level_auc(model, temb, test)}


CARD_FILE, CARD_RESULTS_FILE = "TEACHER_CARD.md", "teacher_card.json"
CANDIDATES_FILE = "teacher_candidates.json"  # other recipes tried, scored on the held-out frames
CANDIDATES_PATH = DATA_DIR.parent / "teacher_candidates" / CANDIDATES_FILE
"""Where the record of every teacher recipe tried lives: beside the pending weights, outside
``data/synthetic/`` (which holds only what the kit loads, under its 60 MiB budget)."""
THIN = ("person", "pole", "traffic-sign")  # the classes the targets single out


def _fmt_row(label, m):
    iou = " | ".join("-" if v is None or math.isnan(v) else f"{v:.1f}" for v in m["iou"])
    return f"| {label} | {m['miou']:.1f} | {m['acc']:.1f} | {iou} |"


def card_tables(results: dict) -> str:
    """Markdown tables (mIoU, accuracy, per-class IoU; image-level AUC) of :func:`card_results` results."""
    head = ("| readout | held-out mIoU | mIoU | Acc | " + " | ".join(DSEC11_NAMES) + " |\n|"
            + "---|" * (4 + NUM_CLASSES))
    lines = []
    for name, r in results.items():
        lines += [f"**{name}** ({BUNDLED_TEACHERS[name]['about']}); readout chosen on the held-out teacher "
                  f"frames: `{r['chosen_readout']}`", "", head]
        lines.append(_fmt_row("location prior (no image) | -", r["location_prior"]))
        for ro, m in r["readouts"].items():
            mark = " (chosen)" if ro == r["chosen_readout"] else ""
            lines.append(_fmt_row(f"{ro}{mark} | {r['heldout_miou'][ro]:.1f}", m))
        auc = r["image_auc"]
        lines += ["", f"Image level (which classes does a crop show; ROC AUC per class, mean "
                      f"{auc['mean_auc']:.1f}): " + ", ".join(
                          f"{c} {'-' if a is None else f'{a:.0f}'}" for c, a in zip(DSEC11_NAMES, auc["auc"])), ""]
    return "\n".join(lines)


CARD_READOUTS = {
    "openess-synthetic-vit": ("tokens-whole", "maskclip-whole", "maskclip-value-whole", "maskclip+-whole",
                              "tokens-win64", "maskclip-win64", "tokens-win48", "maskclip-win48", "maskclip-win32"),
    "openess-synthetic-dense": ("tokens-whole", "maskclip-whole", "tokens-win64", "tokens-win48", "tokens-win32",
                                "maskclip-win48", "maskclip-win32"),
}
"""Which densification variants the model card measures for each teacher."""


def teacher_meta(name: str, path=None) -> dict:
    """Training facts stored beside the bundled weights (steps, minutes, config, history)."""
    path = path or bundled_weight_path(name)
    meta = teacher_file_meta(path)
    if not meta:
        raise ValueError(f"{path} holds no training record: not a file `openess train-teacher --export` wrote")
    return meta


def heldout_frames(meta: dict) -> FrameBank:
    """The teacher frames a bundled teacher's training held out (re-rendered if not cached)."""
    known = {f.name for f in fields(TeacherTrainConfig)}
    cfg = TeacherTrainConfig(**{k: v for k, v in meta["config"].items() if k in known})
    cfg.bank_cache = str(CACHE_DIR / f"teacher_bank_{cfg.scenes}x{cfg.frames_per_scene}.npz")
    return split_heldout(teacher_bank(cfg), cfg.val_frames)[0]


def card_results(names=tuple(BUNDLED_TEACHERS)) -> dict:
    """Everything the model card reports, for each bundled teacher.

    The readout is chosen on the teacher frames held out from its training (never on test); then every
    readout, the location prior and the image-level AUC are measured on the bundled test split.
    Returns ``{name: {chosen_readout, heldout_miou, readouts, location_prior, image_auc, training}}``.
    """
    test = bank_from_sample_file(split_path("test"))
    with SampleFile(split_path("train")) as sf:
        train_labels = sf.labels()
    out = {}
    for name in names:
        meta = teacher_meta(name)
        model, _, tokenizer = load(name)
        readouts = {k: READOUTS[k] for k in CARD_READOUTS[name]}
        val = heldout_frames(meta)
        held = evaluate_readouts(model, class_text_embeddings(model, tokenizer), val.rgb, val.labels, readouts)
        chosen = max(held, key=lambda k: held[k]["miou"])
        measured = evaluate_teacher(name, test, train_labels, model=model, readouts=readouts)
        training = {k: meta.get(k) for k in ("steps", "train_minutes", "cpu_minutes", "wall_minutes", "meanwhile")}
        training.update(batch_size=meta["config"]["batch_size"], history=meta["history"],
                        file_mb=round(bundled_weight_path(name).stat().st_size / 1e6, 1),
                        heldout_frames=len(val))
        out[name] = {"chosen_readout": chosen, "heldout_miou": {k: v["miou"] for k, v in held.items()},
                     **measured, "training": training}
    return out


def target_checks(results: dict) -> list[tuple[str, bool, str]]:
    """The card's targets against the measured results: ``[(target, met, measured)]`` (test split)."""
    dense, vit = results["openess-synthetic-dense"], results["openess-synthetic-vit"]
    d = dense["readouts"][dense["chosen_readout"]]
    prior = dense["location_prior"]["miou"]
    thin = {c: d["iou"][DSEC11_NAMES.index(c)] for c in THIN}
    v = vit["readouts"][vit["chosen_readout"]]["miou"]
    naive = vit["readouts"]["tokens-whole"]["miou"]
    return [
        ("dense teacher >= 45 % mIoU", d["miou"] >= 45, f"{d['miou']:.1f}"),
        ("dense teacher >= 2.5x the location prior", d["miou"] >= 2.5 * prior, f"{d['miou'] / prior:.2f}x"),
        *[(f"dense teacher {c} >= 10 % IoU", thin[c] >= 10, f"{thin[c]:.1f}") for c in THIN],
        ("MaskCLIP >= 2x the naive patch readout (tokens-whole)", v >= 2 * naive, f"{v / max(naive, 1e-9):.2f}x"),
        ("MaskCLIP >= location prior + 5", v >= prior + 5, f"{v:.1f} vs {prior:.1f}"),
    ]


def card_summary(results: dict) -> str:
    """The card's one-sentence summary of the teachers' zero-shot quality (``docs/teachers.md`` quotes it)."""
    dense, vit = results["openess-synthetic-dense"], results["openess-synthetic-vit"]
    d = dense["readouts"][dense["chosen_readout"]]
    prior = dense["location_prior"]["miou"]
    v = vit["readouts"][vit["chosen_readout"]]
    naive = vit["readouts"]["tokens-whole"]["miou"]
    thin = " / ".join(f"{d['iou'][DSEC11_NAMES.index(c)]:.1f}" for c in THIN)
    return (f"Zero-shot on the bundled test split (mIoU / pixel accuracy, %; each readout chosen on held-out "
            f"teacher frames): dense teacher {d['miou']:.1f} / {d['acc']:.1f} (`{dense['chosen_readout']}`), "
            f"{d['miou'] / prior:.1f}x the location prior ({prior:.1f}), person / pole / traffic-sign {thin} % IoU; "
            f"CLS-pooled teacher with MaskCLIP {v['miou']:.1f} (`{vit['chosen_readout']}`) against {naive:.1f} for "
            f"its naive patch tokens on the whole frame.")


def candidates_section(candidates: dict) -> list[str]:
    """Markdown lines: every candidate weight tried for each teacher, its recipe and its best held-out
    readout, from ``teacher_candidates.json`` (which candidate is bundled is the held-out arg-max of
    those whose weights were kept; ``"weights_kept": false`` marks a run scored but lost before bundling;
    ``"pending": DIR`` marks weights kept in ``DIR`` that beat the bundled ones on held-out frames and wait
    for everything that depends on the teachers to be regenerated on them, see ``DIR/README.md``)."""
    lines = ["## Recipes tried (held-out teacher frames, mIoU %, best readout of each)", "",
             candidates["about"], "", "| candidate | teacher | bundled | best held-out readout | mIoU | recipe | training |",
             "|---|---|---|---|---|---|---|"]
    for c in candidates["candidates"]:
        best = max(c["heldout_miou"], key=c["heldout_miou"].get)
        bundled = ("yes" if c["bundled"] else f"no (pending in `{c['pending']}`)" if c.get("pending")
                   else "no" if c.get("weights_kept", True) else "no (weights lost)")
        lines.append(f"| {c['label']} | {c['teacher']} | {bundled} | {best} | "
                     f"{c['heldout_miou'][best]:.1f} | {c['recipe']} | {c['training']} |")
    return lines + [""]


def write_card(results: dict, path=None, notes: str = "", candidates: dict | None = None) -> Path:
    """Write ``teacher_card.json`` (the measurements) and ``TEACHER_CARD.md`` rendered from it."""
    path = Path(path) if path else DATA_DIR / CARD_FILE
    path.with_name(CARD_RESULTS_FILE).write_text(json.dumps(json_safe(results), indent=1) + "\n")
    lines = ["# Model card: the bundled synthetic CLIP teachers", "",
             "Two tiny open_clip CLIP models trained by `openess train-teacher` on this kit's synthetic",
             "world, contrastively, from image crops paired with captions only (no label map is ever a",
             "training target). Weights: fp16 state dicts in `data/synthetic/`; load with",
             f"`openess_lite.clip.load(name)`. Every figure below is in `{CARD_RESULTS_FILE}`.", ""]
    for name, r in results.items():
        meta, tr = teacher_meta(name), r["training"]
        cfg = meta["config"]
        cpu = f"{tr['cpu_minutes']} CPU-min" if tr.get("cpu_minutes") is not None else "CPU time not recorded"
        lines += [f"## `{name}`: {BUNDLED_TEACHERS[name]['about']}", "",
                  f"* file `data/synthetic/{BUNDLED_TEACHERS[name]['file']}` ({tr['file_mb']:.1f} MB, fp16)",
                  f"* open_clip config: `{json.dumps(meta.get('open_clip_config') or teacher_config(name))}`",
                  f"* training: {tr['steps']} steps of batch {tr['batch_size']} "
                  f"({tr['steps'] * tr['batch_size']:,} crop-caption pairs), {tr['train_minutes']} min of training "
                  f"loop ({cpu}; wall clock of the whole command {tr.get('wall_minutes') or '-'} min), "
                  f"{cfg['threads']} thread; meanwhile: {tr.get('meanwhile') or 'not recorded'}; AdamW lr {cfg['lr']} "
                  f"(warm-up {cfg['warmup_steps']} steps, cosine over the "
                  f"{'step budget' if cfg.get('steps') else 'time budget'}), weight decay "
                  f"{cfg['weight_decay']}, seed {cfg['seed']}",
                  f"* data: {cfg['scenes']} scenes of `world.TEACHER_SEEDS` x {cfg['frames_per_scene']} frames "
                  f"(112 x 160), {tr['heldout_frames']} held out; square crops of {cfg['min_size']}-"
                  f"{cfg['max_size']} px resized to {crop_size(name)}, {cfg['object_fraction']:.0%} centred on a "
                  f"rare class; captions {'always' if cfg.get('always_name_thin') else 'do not always'} name the "
                  f"person / pole / traffic-sign a crop shows",
                  "* validation during training (held-out teacher frames, mIoU): " + "; ".join(
                      f"step {h['step']}: " + ", ".join(f"{k} {v}" for k, v in h.items() if k in READOUTS)
                      for h in tr["history"]), ""]
    lines += ["## Zero-shot quality on the bundled test split (`test.h5`, 80 frames, 112 x 160)", "",
              "Pseudo-label of a pixel = the class (DSEC-11, the paper's vocabulary x 85 templates) whose",
              "text embedding has the highest cosine with the pixel's feature. mIoU / Acc / IoU in percent;",
              "'-' = class absent from target and prediction. The location prior is the majority training",
              "class at each pixel (it never looks at the image). The readout of each teacher is the one with",
              "the best mIoU on the held-out teacher frames (column 2); the kit's pseudo-labels use it.", "",
              card_tables(results), "", "## Targets, measured on test with the chosen readouts", ""]
    lines += [f"* {'met' if ok else 'NOT met'}: {t} (measured {m})" for t, ok, m in target_checks(results)]
    if candidates is None and CANDIDATES_PATH.exists():
        candidates = json.loads(CANDIDATES_PATH.read_text())
    if candidates:
        lines += [""] + candidates_section(candidates)
    lines += ["", f"In one sentence: {card_summary(results)}", "",
              "Reproduce: `openess train-teacher --teacher NAME --minutes M --export`, then",
              "`openess train-teacher --card` (re-measures everything above and rewrites both files).", ""]
    if notes:
        lines += ["## Notes", "", notes.strip(), ""]
    path.write_text("\n".join(lines))
    return path


__all__ = ["positives", "multi_positive_clip_loss", "class_text_embeddings", "evaluate_readouts", "image_level_auc",
           "TeacherTrainConfig", "train_teacher", "export_teacher", "evaluate_teacher", "card_tables",
           "CARD_READOUTS", "CARD_FILE", "CARD_RESULTS_FILE", "CANDIDATES_FILE", "CANDIDATES_PATH", "candidates_section", "teacher_meta", "heldout_frames", "split_heldout",
           "teacher_bank", "card_results", "target_checks", "card_summary", "write_card"]
