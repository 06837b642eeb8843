"""The teacher recipe's data: a bank of rendered frames, captions written from what a crop shows,
crops sampled with rare classes centred, and the training batches made of them.

No label map is ever a training target; label maps are only read to *write* captions, the way a
human captioner would look at the crop (see :mod:`openess_lite.recipes.teacher`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torchvision.ops import roi_align

from ..clip.prompts import DSEC11_VOCABULARY, MASKCLIP_TEMPLATES
from ..datasets.labels import DSEC11_NAMES
from ..datasets.samples import SampleFile
from ..datasets.synthetic_split import location_prior as prior
from ..safe_io import atomic_save
from ..synthetic import world as synthetic_world
from .frame_bank import render_frames

NUM_CLASSES = len(DSEC11_NAMES)
# Classes that are small in driving scenes: crops are centred on them more often and a caption
# that mentions only one class picks them with a higher weight.
RARE_CLASSES = (2, 3, 4, 9, 10)  # fence, person, pole, wall, traffic-sign
# Thin classes: a 2-4 px pole never dominates an 8-px patch, so a caption that leaves one out
# teaches the tower to ignore it. Captions always name the thin classes a crop shows.
THIN_CLASSES = (3, 4, 10)  # person, pole, traffic-sign
CAPTION_WEIGHT = np.array([1, 1, 2, 4, 4, 1, 1.5, 1, 1.5, 2, 4], float)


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


def render_frame_bank(seeds, fractions, height: int = 112, width: int = 160, world=None) -> FrameBank:
    """Render ``len(seeds) * len(fractions)`` frames: scene ``seed`` at ``t = fraction * duration_s``, with the
    label and attribute maps the captions are written from (:func:`~openess_lite.recipes.frame_bank.render_frames`)."""
    world = world or synthetic_world
    rgb, lab, col, sub = [], [], [], []
    for r in render_frames(seeds, fractions, height, width, world, desc="rendering teacher frames"):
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
    with atomic_save(cache, suffix=".npz") as tmp:     # np.savez appends .npz to any other name
        np.savez(tmp, rgb=bank.rgb, labels=bank.labels, colour=bank.colour, subtype=bank.subtype,
                 colour_names=np.array(bank.colour_names), subtype_names=np.array(bank.subtype_names))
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

    def caption(self, rng, counts, area: int, always_name=(), max_mentions: int = 4):
        """``(text, fact ids)`` for one crop: 1-3 of its classes drawn by ``CAPTION_WEIGHT``.

        ``always_name`` (e.g. :data:`THIN_CLASSES`): classes named whenever the crop shows them, *on
        top of* the drawn mentions. The bundled teachers do not use it: poles and people stand in
        most crops, so their names then join nearly every caption, single-class prompts ("a photo of
        a building") become captions the text tower never sees, and on held-out frames the class text
        embeddings collapsed together (cosine 0.9+ between building, pole and sign) and cars fell to
        0 IoU; the card lists the runs. At most ``max_mentions`` phrases, so a caption fits the
        32-token context and no asserted fact is truncated away.
        """
        thr = max(self.min_pixels, self.min_fraction * area)
        cls = counts[0]
        present = np.flatnonzero(cls >= thr)
        if len(present) == 0:
            present = np.array([int(np.argmax(cls))])
        must = [int(c) for c in rng.permutation(present) if c in tuple(always_name)][:max_mentions]
        rest = np.array([c for c in present if c not in must], dtype=np.int64)
        n = min(len(rest), int(rng.choice([1, 1, 1, 2, 2, 3])), max_mentions - len(must))
        if not must:
            n = max(n, 1)
        w = CAPTION_WEIGHT[rest] if len(rest) else np.ones(0)
        extra = rng.choice(rest, size=n, replace=False, p=w / w.sum()) if n > 0 else []
        chosen = must + [int(c) for c in extra]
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


def make_caption_batch(rng, bank: FrameBank, writer: CaptionWriter, rare_pixels, batch_size: int, *,
                       crop_size: int, always_name=(), **box_kw):
    """One training batch: crops ``(B, 3, crop_size, crop_size)`` in [0, 1], captions, caption facts, crop facts.

    ``crop_size``: the tower's input size, :func:`openess_lite.clip.teacher.crop_size` of the teacher.
    """
    frames, boxes = sample_boxes(rng, bank, batch_size, rare_pixels, **box_kw)
    captions, cap_facts = [], np.zeros((batch_size, writer.num_facts), bool)
    crop_facts = np.zeros((batch_size, writer.num_facts), bool)
    for i, (f, (x0, y0, x1, y1)) in enumerate(zip(frames, boxes.astype(int))):
        sl = (f, slice(y0, y1), slice(x0, x1))
        counts = writer.crop_counts(bank.labels[sl], bank.colour[sl], bank.subtype[sl])
        area = (y1 - y0) * (x1 - x0)
        crop_facts[i] = writer.crop_facts(counts, area)
        text, facts = writer.caption(rng, counts, area, always_name=always_name)
        captions.append(text)
        cap_facts[i, facts] = True
    imgs = torch.from_numpy(bank.rgb[frames]).permute(0, 3, 1, 2).float().div_(255)
    rois = torch.cat([torch.arange(batch_size, dtype=torch.float32)[:, None],
                      torch.from_numpy(boxes).float()], 1)
    crops = roi_align(imgs, rois, output_size=crop_size, spatial_scale=1.0, sampling_ratio=2, aligned=True)
    flip = torch.from_numpy(rng.random(batch_size) < 0.5)
    crops[flip] = crops[flip].flip(-1)
    return crops, captions, torch.from_numpy(cap_facts), torch.from_numpy(crop_facts)


def location_prior(train_labels: np.ndarray) -> np.ndarray:
    """The majority class at each pixel over ``(N, H, W)`` label maps (see datasets.synthetic_split)."""
    return prior(train_labels, NUM_CLASSES)


def bank_from_sample_file(path) -> FrameBank:
    """The frames, labels and attribute maps of a sample file (e.g. the bundled ``test.h5``)."""
    with SampleFile(path) as sf:
        f = sf.file
        n, H, W = len(sf), sf.height, sf.width
        none = np.full((n, H, W), 255, np.uint8)
        return FrameBank(f["frames"][:], f["labels"][:], f["colour"][:] if "colour" in f else none,
                         f["subtype"][:] if "subtype" in f else none,
                         tuple(sf.attrs.get("colour_names", ())), tuple(sf.attrs.get("subtype_names", ())))


__all__ = ["NUM_CLASSES", "RARE_CLASSES", "THIN_CLASSES", "CAPTION_WEIGHT", "FrameBank", "render_frame_bank",
           "load_or_render_bank", "CaptionWriter", "sample_boxes", "rare_pixel_index", "make_caption_batch",
           "location_prior", "bank_from_sample_file"]
