"""The kit's own CLIP teachers: two tiny open_clip models trained here, on the synthetic world.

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

Run ``openess train-teacher --help``. Training renders a bank of frames from
``world.TEACHER_SEEDS`` once (cached), then samples crops on the fly; checkpoints every few
minutes and resumes from the last one.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .. import DATA_DIR
from ..datasets.labels import DSEC11_NAMES, IGNORE_INDEX
from . import dense as D
from .prompts import DSEC11_VOCABULARY, MASKCLIP_TEMPLATES

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
TEACHERS = {
    "openess-synthetic-vit": {"file": "teacher_vit.pt", "readout": "maskclip",
                              "about": "CLS-pooled ViT like real CLIP; densify with MaskCLIP"},
    "openess-synthetic-dense": {"file": "teacher_dense.pt", "readout": "tokens",
                                "about": "average-pooled ViT; read patch tokens out directly "
                                         "(stand-in for FC-CLIP's frozen convolutional CLIP)"},
}
NUM_CLASSES = len(DSEC11_NAMES)
CROP_SIZE = 48  # the towers' input size (vision_cfg.image_size of both configs); 64 once the retrained teachers land (issue 12)
# Classes that are small in driving scenes: crops are centred on them more often and a caption
# that mentions only one class picks them with a higher weight.
RARE_CLASSES = (2, 3, 4, 9, 10)  # fence, person, pole, wall, traffic-sign
# Thin classes: a 2-4 px pole never dominates an 8-px patch, so a caption that leaves one out
# teaches the tower to ignore it. Captions always name the thin classes a crop shows.
THIN_CLASSES = (3, 4, 10)  # person, pole, traffic-sign
CAPTION_WEIGHT = np.array([1, 1, 2, 4, 4, 1, 1.5, 1, 1.5, 2, 4], float)


def teacher_config(name: str) -> dict:
    """The open_clip model config (``embed_dim``, ``vision_cfg``, ``text_cfg``) of a bundled teacher."""
    if name not in TEACHERS:
        raise ValueError(f"unknown teacher {name!r}; expected one of {sorted(TEACHERS)}")
    return json.loads((CONFIG_DIR / f"{name}.json").read_text())


def register_configs() -> None:
    """Make ``open_clip.create_model('openess-synthetic-vit')`` etc. work (idempotent)."""
    import open_clip
    if "openess-synthetic-vit" not in open_clip.list_models():
        open_clip.add_model_config(CONFIG_DIR)


def build_teacher(name: str, seed: int = 0):
    """A randomly initialised teacher: ``(model, tokenizer)`` (open_clip CLIP, open_clip tokenizer)."""
    import open_clip
    register_configs()
    teacher_config(name)  # validates the name
    torch.manual_seed(seed)
    model = open_clip.create_model(name)
    return model, open_clip.get_tokenizer(name)


# --------------------------------------------------------------------------- the frame bank

@dataclass
class FrameBank:
    """Rendered frames of the synthetic world, read to cut crops and write their captions.

    ``rgb (N, H, W, 3)`` uint8; ``labels``, ``colour``, ``subtype`` ``(N, H, W)`` uint8 (255 = none);
    ``colour_names``, ``subtype_names`` name the ids.
    """
    rgb: np.ndarray
    labels: np.ndarray
    colour: np.ndarray
    subtype: np.ndarray
    colour_names: tuple
    subtype_names: tuple

    def __len__(self):
        return len(self.rgb)

    def subset(self, idx) -> "FrameBank":
        return FrameBank(self.rgb[idx], self.labels[idx], self.colour[idx], self.subtype[idx],
                         self.colour_names, self.subtype_names)


def _world():
    from ..synthetic import world
    return world


def render_frame_bank(seeds, fractions, height: int = 112, width: int = 160, world=None) -> FrameBank:
    """Render ``len(seeds) * len(fractions)`` frames: scene ``seed`` at ``t = fraction * duration_s``."""
    from tqdm import tqdm
    world = world or _world()
    rgb, lab, col, sub = [], [], [], []
    for seed in tqdm(list(seeds), desc="rendering teacher frames"):
        scene = world.make_scene(int(seed), height=height, width=width)
        for fr in fractions:
            r = scene.render(float(fr) * scene.duration_s)
            rgb.append(r["rgb"]); lab.append(r["labels"])
            col.append(r.get("colour", np.full((height, width), 255, np.uint8)))
            sub.append(r.get("subtype", np.full((height, width), 255, np.uint8)))
    return FrameBank(np.stack(rgb), np.stack(lab), np.stack(col), np.stack(sub),
                     tuple(world.COLOUR_NAMES), tuple(world.SUBTYPE_NAMES))


def load_or_render_bank(cache: Path, seeds, fractions, world=None, **kw) -> FrameBank:
    """Frame bank from an ``.npz`` cache, rendering (and writing the cache) if it is missing."""
    cache = Path(cache)
    if cache.exists():
        z = np.load(cache, allow_pickle=False)
        return FrameBank(z["rgb"], z["labels"], z["colour"], z["subtype"],
                         tuple(z["colour_names"]), tuple(z["subtype_names"]))
    bank = render_frame_bank(seeds, fractions, world=world, **kw)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp = cache.with_name(cache.name + ".partial.npz")
    np.savez(tmp, rgb=bank.rgb, labels=bank.labels, colour=bank.colour, subtype=bank.subtype,
             colour_names=np.array(bank.colour_names), subtype_names=np.array(bank.subtype_names))
    os.replace(tmp, cache)
    return bank


# --------------------------------------------------------------------------- crops and captions

class CaptionWriter:
    """Writes a caption for a crop from what the crop shows, and lists the facts it asserts.

    A *fact* is an id: class ``c`` (``c``), class-with-colour (``C + c*K + k``) or
    class-with-sub-type (``C + C*K + c*S + s``). A crop has the facts it shows (at least
    ``min_pixels`` pixels, or ``min_fraction`` of the crop); a caption asserts a few of them.
    """

    def __init__(self, colour_names, subtype_names, vocabulary=DSEC11_VOCABULARY,
                 templates=MASKCLIP_TEMPLATES, min_pixels: int = 6, min_fraction: float = 0.004):
        self.colour_names = tuple(colour_names)
        self.subtype_names = tuple(subtype_names)
        self.nouns = [tuple(v) for v in vocabulary.values()]
        self.templates = tuple(templates)
        self.K, self.S = max(1, len(self.colour_names)), max(1, len(self.subtype_names))
        self.num_facts = NUM_CLASSES * (1 + self.K + self.S)
        self.min_pixels, self.min_fraction = min_pixels, min_fraction

    def crop_counts(self, labels, colour, subtype):
        """Pixel counts per class ``(C,)``, per (class, colour) ``(C, K)``, per (class, sub-type) ``(C, S)``."""
        lab = labels.astype(np.int64).ravel()
        keep = lab < NUM_CLASSES
        lab = lab[keep]
        col = colour.astype(np.int64).ravel()[keep]
        sub = subtype.astype(np.int64).ravel()[keep]
        C, K, S = NUM_CLASSES, self.K, self.S
        cls = np.bincount(lab, minlength=C)[:C]
        ck = col < len(self.colour_names)
        cc = np.bincount(lab[ck] * K + col[ck], minlength=C * K)[:C * K].reshape(C, K)
        sk = sub < len(self.subtype_names)
        cs = np.bincount(lab[sk] * S + sub[sk], minlength=C * S)[:C * S].reshape(C, S)
        return cls, cc, cs

    def crop_facts(self, counts, area: int) -> np.ndarray:
        """Boolean ``(num_facts,)``: what a crop with these counts shows."""
        thr = max(self.min_pixels, self.min_fraction * area)
        cls, cc, cs = counts
        facts = np.concatenate([cls >= thr, (cc >= thr).ravel(), (cs >= thr).ravel()])
        if not facts[:NUM_CLASSES].any():  # a crop always shows its largest class
            facts[int(np.argmax(cls))] = True
        return facts

    def mention(self, rng, c: int, counts, thr: float):
        """One noun phrase about class ``c`` and the facts it asserts."""
        _, cc, cs = counts
        facts = [c]
        subs = np.flatnonzero(cs[c] >= thr) if len(self.subtype_names) else []
        cols = np.flatnonzero(cc[c] >= thr) if len(self.colour_names) else []
        if len(subs) and rng.random() < 0.5:
            s = int(rng.choice(subs))
            noun = self.subtype_names[s]
            facts.append(NUM_CLASSES + NUM_CLASSES * self.K + c * self.S + s)
        else:
            noun = self.nouns[c][int(rng.integers(len(self.nouns[c])))]
        if len(cols) and rng.random() < 0.5:
            k = int(rng.choice(cols))
            noun = f"{self.colour_names[k]} {noun}"
            facts.append(NUM_CLASSES + c * self.K + k)
        return noun, facts

    def caption(self, rng, counts, area: int, always_name=THIN_CLASSES):
        """``(text, fact ids)`` for one crop: 1-3 of its classes, rare ones more often.

        Every class of ``always_name`` that the crop shows is named (first, so the 24-token
        context never truncates it); the rest of the 1-3 mentions are drawn by ``CAPTION_WEIGHT``.
        """
        thr = max(self.min_pixels, self.min_fraction * area)
        cls = counts[0]
        present = np.flatnonzero(cls >= thr)
        if len(present) == 0:
            present = np.array([int(np.argmax(cls))])
        must = [c for c in present if c in tuple(always_name)]
        rest = np.array([c for c in present if c not in must], dtype=np.int64)
        n = min(len(rest), max(0, int(rng.choice([1, 1, 1, 2, 2, 3])) - len(must)))
        if not must:
            n = max(n, 1)
        w = CAPTION_WEIGHT[rest] if len(rest) else np.ones(0)
        extra = rng.choice(rest, size=n, replace=False, p=w / w.sum()) if n else []
        chosen = list(rng.permutation(must)) + list(extra)
        phrases, facts = [], []
        for c in chosen:
            p, f = self.mention(rng, int(c), counts, thr)
            phrases.append(p)
            facts += f
        text = phrases[0]
        for p in phrases[1:]:
            text += rng.choice([" and a ", " next to a ", " with a ", " near a "]) + p
        template = self.templates[int(rng.integers(len(self.templates)))]
        return template.format(text), facts


def sample_boxes(rng, bank: FrameBank, n: int, rare_pixels, min_size=16, max_size=112,
                 object_fraction=0.5):
    """Square crop boxes ``(n, 4)`` float ``x0, y0, x1, y1`` and their frame ids ``(n,)``.

    A fraction ``object_fraction`` is centred (with jitter) on a pixel of a rare class, picked
    uniformly among the rare classes, with a smaller size; the rest are anywhere.
    """
    N, H, W = bank.labels.shape
    max_size = min(max_size, H, W)
    sizes = np.exp(rng.uniform(np.log(min_size), np.log(max_size), n))
    frames = rng.integers(0, N, n)
    cy = rng.uniform(0, H, n)
    cx = rng.uniform(0, W, n)
    obj = rng.random(n) < object_fraction
    classes = [c for c in rare_pixels if len(rare_pixels[c][0])]
    for i in np.flatnonzero(obj) if classes else []:
        fr, ys, xs = rare_pixels[classes[int(rng.integers(len(classes)))]]
        j = int(rng.integers(len(fr)))
        frames[i] = fr[j]
        sizes[i] = np.exp(rng.uniform(np.log(min_size), np.log(max(min_size, max_size / 2))))
        cy[i] = ys[j] + rng.uniform(-0.3, 0.3) * sizes[i]
        cx[i] = xs[j] + rng.uniform(-0.3, 0.3) * sizes[i]
    sizes = np.round(sizes)
    y0 = np.clip(np.round(cy - sizes / 2), 0, H - sizes)
    x0 = np.clip(np.round(cx - sizes / 2), 0, W - sizes)
    boxes = np.stack([x0, y0, x0 + sizes, y0 + sizes], 1)
    return frames, boxes


def rare_pixel_index(bank: FrameBank, classes=RARE_CLASSES, per_frame: int = 16, seed: int = 0):
    """For each class, up to ``per_frame`` random pixels per frame: ``{c: (frames, ys, xs)}``."""
    rng = np.random.default_rng(seed)
    out = {}
    for c in classes:
        fr, ys, xs = [], [], []
        for i in range(len(bank)):
            yy, xx = np.nonzero(bank.labels[i] == c)
            if len(yy):
                k = rng.choice(len(yy), size=min(per_frame, len(yy)), replace=False)
                fr.append(np.full(len(k), i)); ys.append(yy[k]); xs.append(xx[k])
        out[c] = tuple(np.concatenate(a) if a else np.zeros(0, int) for a in (fr, ys, xs))
    return out


def make_batch(rng, bank: FrameBank, writer: CaptionWriter, rare_pixels, batch_size: int,
               crop_size: int = CROP_SIZE, **box_kw):
    """One training batch: crops ``(B, 3, crop_size, crop_size)`` in [0, 1], captions, caption facts, crop facts."""
    from torchvision.ops import roi_align
    frames, boxes = sample_boxes(rng, bank, batch_size, rare_pixels, **box_kw)
    captions, cap_facts = [], np.zeros((batch_size, writer.num_facts), bool)
    crop_facts = np.zeros((batch_size, writer.num_facts), bool)
    for i, (f, (x0, y0, x1, y1)) in enumerate(zip(frames, boxes.astype(int))):
        sl = (f, slice(y0, y1), slice(x0, x1))
        counts = writer.crop_counts(bank.labels[sl], bank.colour[sl], bank.subtype[sl])
        area = (y1 - y0) * (x1 - x0)
        crop_facts[i] = writer.crop_facts(counts, area)
        text, facts = writer.caption(rng, counts, area)
        captions.append(text)
        cap_facts[i, facts] = True
    imgs = torch.from_numpy(bank.rgb[frames]).permute(0, 3, 1, 2).float().div_(255)
    rois = torch.cat([torch.arange(batch_size, dtype=torch.float32)[:, None],
                      torch.from_numpy(boxes).float()], 1)
    crops = roi_align(imgs, rois, output_size=crop_size, spatial_scale=1.0, sampling_ratio=2, aligned=True)
    flip = torch.from_numpy(rng.random(batch_size) < 0.5)
    crops[flip] = crops[flip].flip(-1)
    return crops, captions, torch.from_numpy(cap_facts), torch.from_numpy(crop_facts)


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

def _confusion(pred, target, C=NUM_CLASSES):
    p, t = np.asarray(pred).ravel().astype(np.int64), np.asarray(target).ravel().astype(np.int64)
    k = t != IGNORE_INDEX
    return np.bincount(t[k] * C + p[k], minlength=C * C).reshape(C, C)


def metrics_from_confusion(cm) -> dict:
    """``miou``, ``acc`` (percent) and per-class ``iou`` (NaN where a class is in neither map),
    the convention of :mod:`openess_lite.evaluate` (re-implemented here: clip sits below evaluate)."""
    cm = np.asarray(cm, float)
    tp = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, tp / union, np.nan) * 100
    return {"miou": float(np.nanmean(iou)), "acc": float(tp.sum() / max(cm.sum(), 1) * 100),
            "iou": [None if np.isnan(v) else float(v) for v in iou]}


def class_text_embeddings(model, tokenizer, vocabulary=DSEC11_VOCABULARY, templates=MASKCLIP_TEMPLATES):
    from .load import text_embeddings
    return text_embeddings(model, tokenizer, vocabulary, templates=templates)


READOUTS = {
    # name: (dense_features keyword arguments, dense_logits keyword arguments); images 112 x 160
    "tokens-whole": (dict(mode="tokens"), {}),
    "maskclip-whole": (dict(mode="maskclip"), {}),
    "maskclip-value-whole": (dict(mode="maskclip-value"), {}),
    "maskclip+-whole": (dict(mode="maskclip", return_keys=True), dict(prompt_denoise=0.5, key_smoothing=1.0)),
    "tokens-win48": (dict(mode="tokens", window=48, stride=12), {}),
    "maskclip-win48": (dict(mode="maskclip", window=48, stride=12), {}),
    "tokens-win32": (dict(mode="tokens", window=32, stride=8), {}),
    "maskclip-win32": (dict(mode="maskclip", window=32, stride=8), {}),
    "tokens-win64": (dict(mode="tokens", window=64, stride=16), {}),
    "maskclip-win64": (dict(mode="maskclip", window=64, stride=16), {}),
}
"""The densification variants compared in the model card. ``whole``: the frame in one pass at its
own size (a 14 x 20 patch grid); ``winN``: N-pixel sliding windows, each resized to the tower's 64 px."""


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
            cm += _confusion(pred.numpy(), labels[i:i + batch])
        out[name] = metrics_from_confusion(cm)
    return out


def location_prior(train_labels: np.ndarray) -> np.ndarray:
    """The majority class at each pixel over ``(N, H, W)`` label maps (see datasets.synthetic)."""
    from ..datasets.synthetic import location_prior as prior
    return prior(train_labels, NUM_CLASSES)


def _roc_auc(scores: np.ndarray, truth: np.ndarray) -> float:
    """Area under the ROC curve by the rank-sum formula (ties get average ranks)."""
    from scipy.stats import rankdata
    truth = truth.astype(bool)
    n1, n0 = truth.sum(), (~truth).sum()
    if n1 == 0 or n0 == 0:
        return float("nan")
    r = rankdata(scores)
    return float((r[truth].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


@torch.no_grad()
def image_level_auc(model, text_emb, bank: FrameBank, n: int = 1024, seed: int = 123, min_size=24,
                    max_size=96) -> dict:
    """Which classes does a crop show? Mean over classes of the ROC AUC of the crop-text cosine.

    Crops are random squares (no rare-class centring), resized to 48 px, embedded with the
    model's own image head; a class is present if it covers >= 2% of the crop.
    """
    from torchvision.ops import roi_align
    rng = np.random.default_rng(seed)
    frames, boxes = sample_boxes(rng, bank, n, {}, min_size=min_size, max_size=max_size, object_fraction=0)
    truth = np.zeros((n, NUM_CLASSES), bool)
    for i, (f, (x0, y0, x1, y1)) in enumerate(zip(frames, boxes.astype(int))):
        cnt = np.bincount(bank.labels[f, y0:y1, x0:x1].ravel(), minlength=256)[:NUM_CLASSES]
        truth[i] = cnt >= 0.02 * (y1 - y0) * (x1 - x0)
    imgs = torch.from_numpy(bank.rgb[frames]).permute(0, 3, 1, 2).float().div_(255)
    rois = torch.cat([torch.arange(n, dtype=torch.float32)[:, None], torch.from_numpy(boxes).float()], 1)
    crops = roi_align(imgs, rois, output_size=CROP_SIZE, spatial_scale=1.0, sampling_ratio=2, aligned=True)
    emb = torch.cat([model.encode_image(D.normalize_images(model, crops[i:i + 256]), normalize=True)
                     for i in range(0, n, 256)])
    scores = (emb @ F.normalize(text_emb, dim=1).T).numpy()
    aucs = [_roc_auc(scores[:, c], truth[:, c]) for c in range(NUM_CLASSES)]
    return {"mean_auc": float(np.nanmean(aucs)) * 100, "auc": [None if np.isnan(a) else a * 100 for a in aucs]}


# --------------------------------------------------------------------------- training

@dataclass
class TrainConfig:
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
    object_fraction: float = 0.25
    seed: int = 0
    threads: int = 1
    ckpt_every_s: float = 180.0
    eval_every_s: float = 600.0
    val_frames: int = 48


def _lr_factor(cfg: TrainConfig, step: int, progress: float) -> float:
    warm = min(1.0, (step + 1) / cfg.warmup_steps)
    return warm * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def _param_groups(model, wd):
    decay, no_decay = [], []
    for n, p in model.named_parameters():
        (no_decay if p.ndim < 2 or "embedding" in n or "logit_scale" in n else decay).append(p)
    return [{"params": decay, "weight_decay": wd}, {"params": no_decay, "weight_decay": 0.0}]


def _save_atomic(obj, path: Path):
    tmp = path.with_name(path.name + ".partial")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def train_teacher(cfg: TrainConfig, bank: FrameBank | None = None, log=print) -> Path:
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
        world = _world()
        bank = load_or_render_bank(Path(cfg.bank_cache), world.TEACHER_SEEDS[:cfg.scenes],
                                   np.linspace(0, 1, cfg.frames_per_scene), world=world)
    n_val = min(cfg.val_frames, len(bank) // 10)
    rng_split = np.random.default_rng(12345)
    perm = rng_split.permutation(len(bank))
    val, train = bank.subset(np.sort(perm[:n_val])), bank.subset(np.sort(perm[n_val:]))
    n_frames = len(bank)
    del bank  # the two subsets are copies
    writer = CaptionWriter(train.colour_names, train.subtype_names)
    rare = rare_pixel_index(train)
    model, tokenizer = build_teacher(cfg.name, seed=cfg.seed)
    opt = torch.optim.AdamW(_param_groups(model, cfg.weight_decay), lr=cfg.lr, betas=(0.9, 0.98), eps=1e-6)
    step, elapsed, history = 0, 0.0, []
    if ckpt_path.exists():
        ck = torch.load(ckpt_path, weights_only=False)
        model.load_state_dict(ck["model"]); opt.load_state_dict(ck["opt"])
        step, elapsed, history = ck["step"], ck["elapsed_s"], ck["history"]
        log(f"resumed {cfg.name} at step {step} ({elapsed / 60:.1f} min done)")

    def save():
        _save_atomic({"model": model.state_dict(), "opt": opt.state_dict(), "step": step,
                      "elapsed_s": elapsed, "history": history, "config": vars(cfg),
                      "frames": n_frames, "val_frames": n_val}, ckpt_path)

    def progress():
        return step / cfg.steps if cfg.steps > 0 else elapsed / (cfg.minutes * 60)

    text_emb_needed = TEACHERS[cfg.name]["readout"]
    t_last, t_ckpt, t_eval = time.time(), time.time(), time.time()
    loss_avg = None
    model.train()
    while progress() < 1.0:
        rng = np.random.default_rng([cfg.seed, step])
        crops, captions, cap_f, crop_f = make_batch(
            rng, train, writer, rare, cfg.batch_size, min_size=cfg.min_size, max_size=cfg.max_size,
            object_fraction=cfg.object_fraction)
        pos = positives(cap_f, crop_f)
        pos |= torch.eye(len(pos), dtype=torch.bool)
        for g in opt.param_groups:
            g["lr"] = cfg.lr * _lr_factor(cfg, step, progress())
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
                + " | iou " + " ".join(f"{x:.0f}" if x is not None else "-" for x in res[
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


def export_teacher(ckpt_path, name: str, dest=None) -> Path:
    """Write a checkpoint's weights as fp16 to ``data/synthetic/<file>`` (what :func:`clip.load` reads)."""
    ck = torch.load(ckpt_path, weights_only=False)
    sd = {k: v.half() if v.is_floating_point() else v for k, v in ck["model"].items()}
    dest = Path(dest) if dest else DATA_DIR / TEACHERS[name]["file"]
    dest.parent.mkdir(parents=True, exist_ok=True)
    meta = {"name": name, "steps": ck["step"], "train_minutes": round(ck["elapsed_s"] / 60, 1),
            "config": ck["config"], "history": ck["history"]}
    _save_atomic({"state_dict": sd, "openess_teacher": json.dumps(meta)}, dest)
    return dest


# --------------------------------------------------------------------------- model card

def bank_from_sample_file(path) -> FrameBank:
    """The frames, labels and attribute maps of a sample file (e.g. the bundled ``test.h5``)."""
    from ..datasets.samples import SampleFile
    sf = SampleFile(path)
    f = sf.file
    n, H, W = len(sf), sf.height, sf.width
    none = np.full((n, H, W), 255, np.uint8)
    bank = FrameBank(f["frames"][:], f["labels"][:], f["colour"][:] if "colour" in f else none,
                     f["subtype"][:] if "subtype" in f else none,
                     tuple(sf.attrs.get("colour_names", ())), tuple(sf.attrs.get("subtype_names", ())))
    sf.close()
    return bank


def evaluate_teacher(name: str, test: FrameBank, train_labels: np.ndarray, model=None, readouts=None) -> dict:
    """Everything the model card reports for one teacher, zero-shot on ``test``.

    Returns ``{"readouts": {name: metrics}, "location_prior": metrics, "image_auc": {...}}``.
    """
    from .load import load
    if model is None:
        model, _, tokenizer = load(name)
    else:
        import open_clip
        tokenizer = open_clip.get_tokenizer(name)
    temb = class_text_embeddings(model, tokenizer)
    prior = location_prior(train_labels)
    cm = _confusion(np.broadcast_to(prior, test.labels.shape), test.labels)
    return {"readouts": evaluate_readouts(model, temb, test.rgb, test.labels, readouts),
            "location_prior": metrics_from_confusion(cm),
            "image_auc": image_level_auc(model, temb, test)}


def _fmt_row(label, m):
    iou = " | ".join("-" if v is None else f"{v:.1f}" for v in m["iou"])
    return f"| {label} | {m['miou']:.1f} | {m['acc']:.1f} | {iou} |"


def card_tables(results: dict) -> str:
    """Markdown tables (mIoU, accuracy, per-class IoU; image-level AUC) of :func:`evaluate_teacher` results."""
    head = ("| readout | mIoU | Acc | " + " | ".join(DSEC11_NAMES) + " |\n|" + "---|" * (3 + NUM_CLASSES))
    lines = []
    for name, r in results.items():
        lines += [f"**{name}** ({TEACHERS[name]['about']})", "", head]
        lines.append(_fmt_row("location prior (no image)", r["location_prior"]))
        for ro, m in r["readouts"].items():
            lines.append(_fmt_row(ro, m))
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


def teacher_meta(name: str) -> dict:
    """Training facts stored beside the bundled weights (steps, minutes, config, history)."""
    from .load import bundled_weight_path
    return json.loads(torch.load(bundled_weight_path(name), weights_only=False)["openess_teacher"])


def write_card(results: dict, path=None, notes: str = "") -> Path:
    """Write ``TEACHER_CARD.md``: configs, data, training facts and the measured metrics."""
    path = Path(path) if path else DATA_DIR / "TEACHER_CARD.md"
    lines = ["# Model card: the bundled synthetic CLIP teachers", "",
             "Two tiny open_clip CLIP models trained by `openess train-teacher` on this kit's synthetic",
             "world, contrastively, from image crops paired with captions only (no label map is ever a",
             "training target). Weights: fp16 state dicts in `data/synthetic/`; load with",
             "`openess_lite.clip.load(name)`.", ""]
    for name in results:
        meta = teacher_meta(name)
        cfg = meta["config"]
        size = (DATA_DIR / TEACHERS[name]["file"]).stat().st_size / 1e6
        lines += [f"## `{name}`: {TEACHERS[name]['about']}", "",
                  f"* file `data/synthetic/{TEACHERS[name]['file']}` ({size:.1f} MB, fp16)",
                  f"* open_clip config: `{json.dumps(teacher_config(name))}`",
                  f"* training: {meta['steps']} steps of batch {cfg['batch_size']} "
                  f"({meta['steps'] * cfg['batch_size']:,} crop-caption pairs), {meta['train_minutes']} min wall-clock "
                  f"on the 2-core CI machine shared with other jobs, {cfg['threads']} thread; AdamW lr {cfg['lr']} "
                  f"(warm-up {cfg['warmup_steps']} steps, cosine over the time budget), weight decay "
                  f"{cfg['weight_decay']}, seed {cfg['seed']}",
                  f"* data: {cfg['scenes']} scenes of `world.TEACHER_SEEDS` x {cfg['frames_per_scene']} frames "
                  f"(112 x 160), {cfg['val_frames']} held out for validation; square crops of {cfg['min_size']}-"
                  f"{cfg['max_size']} px resized to {CROP_SIZE}, {cfg['object_fraction']:.0%} centred on a rare class",
                  "* validation during training (held-out teacher frames, mIoU): " + "; ".join(
                      f"step {h['step']}: " + ", ".join(f"{k} {v}" for k, v in h.items() if k in READOUTS)
                      for h in meta["history"]), ""]
    lines += ["## Zero-shot quality on the bundled test split (`test.h5`, 80 frames, 112 x 160)", "",
              "Pseudo-label of a pixel = the class (DSEC-11, the paper's vocabulary x 85 templates) whose",
              "text embedding has the highest cosine with the pixel's feature. mIoU / Acc / IoU in percent;",
              "'-' = class absent from target and prediction. The location prior is the majority training",
              "class at each pixel (it never looks at the image).", "", card_tables(results), "",
              "Reproduce: `openess train-teacher --teacher NAME --minutes 70 --export`, then",
              "`openess train-teacher --card` (re-measures these tables).", ""]
    if notes:
        lines += ["## Notes", "", notes.strip(), ""]
    path.write_text("\n".join(lines))
    return path


# --------------------------------------------------------------------------- command line

def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--teacher", choices=sorted(TEACHERS), default="openess-synthetic-dense")
    p.add_argument("--minutes", type=float, default=TrainConfig.minutes,
                   help="wall-clock training time (the schedule follows it); ignored with --steps")
    p.add_argument("--steps", type=int, default=0, help="train a fixed number of steps instead")
    p.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    p.add_argument("--lr", type=float, default=TrainConfig.lr)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out-dir", default=TrainConfig.out_dir, help="checkpoints (resumed if present)")
    p.add_argument("--bank-cache", default=TrainConfig.bank_cache, help="rendered frames cache (.npz)")
    p.add_argument("--export", action="store_true", help="write fp16 weights to data/synthetic/ at the end")
    p.add_argument("--card", action="store_true",
                   help="do not train: measure both bundled teachers on test.h5 and write TEACHER_CARD.md")


def main(args) -> int:
    if args.card:
        from ..datasets.samples import SampleFile
        from ..datasets.synthetic import split_path
        torch.set_num_threads(args.threads)
        test = bank_from_sample_file(split_path("test"))
        train_labels = SampleFile(split_path("train")).labels()
        results = {n: evaluate_teacher(n, test, train_labels, readouts={k: READOUTS[k] for k in CARD_READOUTS[n]})
                   for n in TEACHERS}
        card = DATA_DIR / "TEACHER_CARD.md"
        old = card.read_text() if card.exists() else ""
        notes = old.split("## Notes\n", 1)[1] if "## Notes\n" in old else ""  # hand-written notes are kept
        print("wrote", write_card(results, card, notes=notes))
        return 0
    cfg = TrainConfig(name=args.teacher, minutes=args.minutes, steps=args.steps, batch_size=args.batch_size,
                      lr=args.lr, threads=args.threads, seed=args.seed, out_dir=args.out_dir,
                      bank_cache=args.bank_cache)
    ckpt = train_teacher(cfg, log=lambda s: print(s, flush=True))
    if args.export:
        print("wrote", export_teacher(ckpt, args.teacher))
    return 0
