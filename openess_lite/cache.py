"""The teacher cache: everything the frozen teachers say about a split, computed once, on disk.

Why one file of ~850 lines: it is one job read top to bottom (the teachers as the cache sees them,
bundled or the paper's real backbones, which readout and which frame teacher, the provenance that keys
the file, writing and reading);
the teacher adapters exist only for the cache, and splitting them off would scatter the key.

Distillation runs the student (the event network) many times over the same samples, but the
teachers are frozen, so their outputs never change. We compute them once per split and store
them in one HDF5 file next to the split::

    /                          attrs: format, provenance (JSON), key (sha256 of the provenance),
                                      complete = True (written last)
    /superpixels               (N, H, W) int16   SLIC ids at the chosen M (frame superpixels)
    /pseudo_labels/<teacher>   (N, H, W) uint8   the teacher's frame pseudo-labels (class ids)
    /clip_features/<teacher>   (N, D, h, w) float16  densified CLIP features on the patch grid
    /text_embeddings/<teacher> (C, D) float32    class embeddings (prompt ensemble)
    /frame_features            (N, Df, h', w') float16  the frame teacher's features (for F2E)

with ``<teacher>`` = ``maskclip`` (the CLS-pooled ViT teacher densified by MaskCLIP, like real CLIP)
and ``dense_teacher`` (the dense-friendly tower: the kit's stand-in for FC-CLIP's frozen
convolutional CLIP; it is *not* FC-CLIP).

**Which readout.** Each CLIP teacher is read out densely the way that won on its *held-out teacher
frames* (the model card's selection, never the test split): :func:`chosen_readout` reads it from
``data/synthetic/teacher_card.json`` (``{teacher name: {"chosen_readout": ...}}``, written with the
card), falling back to the choice the bundled card records (:data:`FALLBACK_READOUTS`). Pseudo-labels
and stored features both come from that readout, computed once; its name is part of the key.

**The paper's real backbones** (:data:`REAL_TEACHERS`, ``openess reproduce --teacher-dir DIR``):
MaskCLIP on OpenAI's ViT-B/16 for the ``maskclip`` role and FC-CLIP's frozen ConvNeXt-L CLIP
(``convnext_large_d_320``) for ``dense_teacher``, each from a weights file named
``<model>.<tag>.<suffix>`` in DIR (:func:`teacher_dir_files`) and read out its own way (MaskCLIP, or the
head at every location) on the frame resized to the tower's training size (:func:`load_real_teacher`);
the bundled card's choice does not apply to them. Their provenance holds model, tag and the file's
sha256, and their caches get their own file name (:func:`real_teacher_tag`).

**Which frame teacher** (F2E's frame features, :data:`FRAME_TEACHERS`): ``'ssl'`` (default, as in
the paper's experiments: a frozen ResNet trained self-supervised, here the kit's own
:mod:`openess_lite.models.frame_encoder`, ``data/synthetic/frame_teacher_ssl.pt``), or the stored
features of a CLIP teacher, ``'dense'`` or ``'vit'`` (the paper's method section allows CLIP too).

**Provenance and invalidation.** The provenance records the teachers' names and a hash of their
weights, the split file's identity (name, size, sha256 of its label and frame data) and every
parameter that changes an output (M, SLIC compactness, prompt set). Its sha256 is the cache
*key*; :func:`build_cache` reuses a file only when the keys match, so a changed teacher or
parameter recomputes everything.

**Atomic writes.** The file is written as ``<name>.<pid>.partial`` and renamed with ``os.replace``
only when complete (and a ``complete`` attribute is set just before closing), so an interrupted
run leaves either the old valid cache or no cache, never a half-written one under the real name.
"""
from __future__ import annotations

import hashlib
import json
import os
import warnings
import shutil
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import h5py
import numpy as np
import open_clip
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from . import CACHE_DIR, DATA_DIR
from . import clip
from .clip.dense import is_timm_convnet, is_vit, short_side_size, tower_input_multiple
from .clip.teacher import BUNDLED_TEACHERS, READOUTS, REAL_READOUTS
from .datasets.labels import class_names as dataset_class_names
from .datasets.samples import SampleFile
from .models.frame_encoder import FRAME_TEACHER_FILE, build_frame_encoder, load_frame_teacher
from .safe_io import CorruptFileError, file_sha256
from .superpixels import slic

CACHE_FORMAT = "openess-lite-teacher-cache/1"
TEACHER_ROLES = {"maskclip": "openess-synthetic-vit", "dense_teacher": "openess-synthetic-dense"}
"""Cache role -> bundled teacher name (see :func:`openess_lite.clip.load`)."""

FRAME_TEACHERS = {"ssl": "frame_ssl", "dense": "dense_teacher", "vit": "maskclip"}
"""F2E frame-teacher choice -> the teachers-dict role whose dense features become ``frame_features``:
the self-supervised frame encoder (``'ssl'``, the paper's experiments) or a CLIP teacher's stored
features (``'dense'``, ``'vit'``)."""
_LEGACY_FRAME_TEACHERS = {"dense_teacher": "dense", "maskclip": "vit"}  # names runs recorded before

TEACHER_CARD_JSON = "teacher_card.json"
FALLBACK_READOUTS = {"openess-synthetic-vit": "maskclip-win32", "openess-synthetic-dense": "tokens-win32"}
"""The readouts that won on the 48 held-out teacher frames, as ``TEACHER_CARD.md``'s notes record
them; used until ``data/synthetic/teacher_card.json`` records the choice itself."""


def chosen_readout(teacher_name: str, card_json=None) -> str:
    """The readout a CLIP teacher's pseudo-labels use: the one that won on its held-out teacher frames.

    Parameters
    ----------
    teacher_name : str
        A bundled teacher (``'openess-synthetic-vit'``, ``'openess-synthetic-dense'``) or a cache role.
    card_json : path, optional
        Default ``data/synthetic/teacher_card.json``: ``{teacher_name: {"chosen_readout": str, ...}}``,
        written with the teacher card. Without the file (or the teacher in it), the choice in
        :data:`FALLBACK_READOUTS`.

    Returns
    -------
    A key of :data:`openess_lite.clip.teacher.READOUTS` (e.g. ``'tokens-win32'``).
    """
    name = TEACHER_ROLES.get(teacher_name, teacher_name)
    path = Path(card_json) if card_json is not None else DATA_DIR / TEACHER_CARD_JSON
    entry = json.loads(path.read_text()).get(name) if path.exists() else None
    if entry is None:
        if name not in FALLBACK_READOUTS:
            raise ValueError(f"no chosen readout for teacher {name!r}: not in {path} and not one of "
                             f"{sorted(FALLBACK_READOUTS)}")
        return FALLBACK_READOUTS[name]
    readout = entry.get("chosen_readout") if isinstance(entry, dict) else None
    if readout not in READOUTS:
        raise ValueError(f"{path}: teacher {name!r} has chosen_readout {readout!r}; expected one of {sorted(READOUTS)}")
    return readout


# ---------------------------------------------------------------------------------------------
# Teachers: a thin adapter so the cache sees one interface (bundled CLIP, or a stand-in)
# ---------------------------------------------------------------------------------------------


def state_dict_hash(module: torch.nn.Module) -> str:
    """sha256 over a module's parameters and buffers (names, shapes, bytes): a weights fingerprint."""
    h = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    return h.hexdigest()[:16]


_TEXT_EMBEDDINGS: dict = {}
"""(teacher name, weights hash, dataset) -> (C, D) class embeddings, computed once per process."""


class FrozenTeacher:
    """A frozen CLIP teacher seen through three calls: dense features, text embeddings, pseudo-labels.

    Parameters
    ----------
    name : str
        What the provenance records (e.g. ``'openess-synthetic-vit'``).
    model : torch.nn.Module
        The CLIP model (kept in eval mode, no gradients).
    dense_fn : callable
        ``dense_fn(model, images (B, 3, H, W) in [0, 1]) -> (B, D, h, w)`` densified features.
    text_fn : callable
        ``text_fn(model, dataset) -> (C, D)`` class embeddings for a dataset's classes.
    pseudo_fn : callable, optional
        ``pseudo_fn(features (B, D, h, w), text (C, D), size (H, W)) -> (B, H, W) long``; default:
        bilinear upsampling of the cosine-similarity maps, then argmax (MaskCLIP without its
        "+" refinements).
    standin : bool
        True for the randomly initialised development stand-in (recorded in the provenance).
    readout : str, optional
        The readout the teacher brings itself (a real backbone's, :data:`REAL_TEACHERS`); None: the
        cache params' choice (:class:`CacheParams`) applies.
    source : dict, optional
        Where the weights came from (a real backbone: model, tag, file, sha256, ...): recorded in the
        provenance, so in the key; None for the bundled teachers (their provenance stays as it was).
    """

    def __init__(self, name, model, dense_fn, text_fn, pseudo_fn=None, standin: bool = False,
                 readout: str | None = None, source: dict | None = None):
        self.name, self.model, self.standin = name, model.eval(), standin
        self.readout, self.source = readout, source
        for p in self.model.parameters():
            p.requires_grad_(False)
        self._dense, self._text = dense_fn, text_fn
        self._pseudo = pseudo_fn or default_pseudo_labels
        self.weights_hash = state_dict_hash(self.model)

    @torch.no_grad()
    def dense_features(self, images: torch.Tensor) -> torch.Tensor:
        return self._dense(self.model, images).float()

    @torch.no_grad()
    def text_embeddings(self, dataset: str = "synthetic") -> torch.Tensor:
        """``(C, D)`` unit class embeddings, computed once per dataset (the prompt ensemble runs every
        template of every class through the text tower, seconds per teacher: the train and test caches,
        and every run in one process, share it; the weights hash in the key keeps teachers apart)."""
        key = (self.name, self.weights_hash, dataset)
        if key not in _TEXT_EMBEDDINGS:
            _TEXT_EMBEDDINGS[key] = F.normalize(self._text(self.model, dataset).float(), dim=-1)
        return _TEXT_EMBEDDINGS[key].clone()

    @torch.no_grad()
    def pseudo_labels(self, features: torch.Tensor, text: torch.Tensor, size) -> torch.Tensor:
        return self._pseudo(features, text, size)

    def __repr__(self) -> str:
        return f"FrozenTeacher({self.name!r}, weights={self.weights_hash}{', STAND-IN' if self.standin else ''})"


@torch.no_grad()
def default_pseudo_labels(features: torch.Tensor, text: torch.Tensor, size) -> torch.Tensor:
    """Per-pixel argmax of cosine similarity, after bilinear upsampling to ``size = (H, W)``."""
    logits = clip.pixel_text_cosine(features, text)
    logits = F.interpolate(logits, size=tuple(size), mode="bilinear", align_corners=False)
    return logits.argmax(1)


def _standin_model(seed: int, image_size) -> torch.nn.Module:
    """A tiny, randomly initialised open_clip ViT (for developing the pipeline before the
    bundled teachers exist; its predictions are meaningless)."""
    g = torch.random.get_rng_state()
    torch.manual_seed(seed)
    model = open_clip.CLIP(
        embed_dim=64,
        vision_cfg=dict(image_size=tuple(image_size), layers=2, width=64, head_width=32, patch_size=8),
        text_cfg=dict(context_length=32, vocab_size=49408, width=64, heads=2, layers=1))
    torch.random.set_rng_state(g)
    model.visual.output_tokens = True
    return model


def _standin_dense(model, images):
    size = model.visual.image_size if hasattr(model.visual, "image_size") else images.shape[-2:]
    x = F.interpolate(images, size=tuple(size), mode="bilinear", align_corners=False)
    _, tokens = model.visual(x)                                # (B, L, width) patch tokens
    tokens = tokens @ model.visual.proj                        # into the joint embedding space
    gh, gw = model.visual.grid_size
    return tokens.transpose(1, 2).reshape(len(images), -1, gh, gw)


def _standin_text(model, dataset):
    names = dataset_class_names(dataset)
    tokens = open_clip.tokenize([f"a photo of a {n}." for n in names], context_length=32)
    return model.encode_text(tokens)


def load_teacher(role_or_name: str, *, image_size=(112, 160), readout: str = "default",
                 weights=None, allow_standin: bool = True) -> FrozenTeacher:
    """The frozen teacher for a cache role (``'maskclip'``, ``'dense_teacher'``) or a clip name.

    Uses :func:`openess_lite.clip.load` (the bundled teachers, or any open_clip model), read out
    densely with ``readout``: a key of ``openess_lite.clip.teacher.READOUTS`` (e.g.
    ``'maskclip-win48'``), or ``'default'`` = the teacher's own readout (MaskCLIP for the ViT
    teacher, direct patch tokens for the dense teacher) on the whole image. If the bundled weights
    are not there yet and ``allow_standin`` is True, returns a randomly initialised tiny ViT
    *stand-in* with a warning, so the pipeline can be exercised; the cache provenance records it,
    and a later run with the real weights invalidates that cache. ``weights``: a local checkpoint
    to load instead of the bundled file (passed to :func:`openess_lite.clip.load` as ``pretrained``).
    """
    name = TEACHER_ROLES.get(role_or_name, role_or_name)
    try:
        model, _, tokenizer = clip.load(name, pretrained=weights)
    except (ImportError, FileNotFoundError) as err:
        if not allow_standin or weights is not None:
            raise
        warnings.warn(f"teacher {name!r} unavailable ({err.__class__.__name__}: {err}); "
                      "using a randomly initialised STAND-IN (results are meaningless)", stacklevel=2)
        return standin_teacher(name, image_size)
    if readout == "chosen":
        readout = chosen_readout(name)
    if readout == "default":
        dense_kw, logits_kw = {"mode": BUNDLED_TEACHERS.get(name, {}).get("readout", "maskclip")}, {}
    elif readout in READOUTS:
        dense_kw, logits_kw = (dict(kw) for kw in READOUTS[readout])
    else:
        raise ValueError(f"unknown readout {readout!r}; expected 'default', 'chosen' or one of {sorted(READOUTS)}")
    if dense_kw.pop("return_keys", False):
        raise ValueError(f"readout {readout!r} needs MaskCLIP+ key smoothing at the pseudo-label step; the cache "
                         "stores features without keys, so choose a readout without '+'")

    def dense_fn(m, images):
        return clip.dense_features(m, images, **dense_kw)

    return FrozenTeacher(name, model, dense_fn, _prompt_text_fn(tokenizer), pseudo_fn=_scores_pseudo_fn(logits_kw))


def _prompt_text_fn(tokenizer):
    """``text_fn(model, dataset)``: the class embeddings of the dataset's prompt ensemble."""
    def text_fn(m, dataset):
        return clip.text_embeddings(m, tokenizer, dataset)
    return text_fn


def _scores_pseudo_fn(logits_kw: dict):
    """``pseudo_fn(features, text, size)``: class scores (``dense_logits``), upsampled to ``size``, argmax."""
    def pseudo_fn(feats, text, size):  # the same two calls as the teacher card's evaluation
        return clip.pseudo_labels(clip.dense_logits(feats, text, **logits_kw), size).long()
    return pseudo_fn


def standin_teacher(name: str, image_size=(112, 160), seed: int | None = None) -> FrozenTeacher:
    """A randomly initialised tiny open_clip ViT wrapped as a teacher (tests, development).

    The seed defaults to a hash of ``name``, so two stand-ins of one name are identical.
    """
    if seed is None:
        seed = int(hashlib.sha256(name.encode()).hexdigest()[:8], 16)
    return FrozenTeacher(name, _standin_model(seed, image_size), _standin_dense, _standin_text, standin=True)


def teachers_available() -> bool:
    """True when both bundled teacher weight files exist in ``data/synthetic/``."""
    return all((DATA_DIR / f"teacher_{k}.pt").exists() for k in ("vit", "dense"))


# ---------------------------------------------------------------------------------------------
# The paper's real CLIP backbones (``openess reproduce --teacher-dir DIR``)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RealTeacher:
    """A real CLIP backbone for a cache role.

    Attributes
    ----------
    model : str
        open_clip architecture (``open_clip.list_models()``).
    tag : str
        The open_clip pretrained tag its weights were downloaded as (its settings, such as QuickGELU
        for OpenAI's weights, apply to the local file).
    readout : str
        Key of :data:`openess_lite.clip.teacher.REAL_READOUTS`: the backbone's own readout.
    """

    model: str
    tag: str
    readout: str

    def filename(self, suffix: str = ".safetensors") -> str:
        """The weights file's name in a teacher dir: ``<model>.<tag><suffix>``."""
        return f"{self.model}.{self.tag}{suffix}"


REAL_TEACHERS = {
    "maskclip": RealTeacher("ViT-B-16", "openai", "maskclip-resized"),
    "dense_teacher": RealTeacher("convnext_large_d_320", "laion2b_s29b_b131k_ft_soup", "convnext-head-resized"),
}
"""Cache role -> the paper's backbone: MaskCLIP on OpenAI's ViT-B/16 (the paper's CLIP, 512-d) and
FC-CLIP's frozen ConvNeXt-L CLIP (its pseudo-labels are the official T2E targets, 768-d); the tags are the
README's (FC-CLIP's ``CLIP_PRETRAINED_WEIGHTS``)."""

WEIGHT_SUFFIXES = (".safetensors", ".bin", ".pt", ".pth")
"""File endings of the state-dict files open_clip loads (``create_model(name, pretrained=FILE)``)."""


def teacher_dir_files(teacher_dir) -> dict:
    """The weights file of ``teacher_dir`` that each CLIP cache role takes: ``{role: (kind, path)}``.

    A role takes either its real backbone, ``<model>.<tag><suffix>`` (:data:`REAL_TEACHERS`,
    e.g. ``ViT-B-16.openai.safetensors``; ``kind='real'``, suffix one of :data:`WEIGHT_SUFFIXES`), or a
    checkpoint of its bundled teacher's architecture, ``<bundled name>.pt`` (e.g. a retrained
    ``openess-synthetic-vit.pt``; ``kind='bundled'``). The two roles choose independently.

    Raises
    ------
    FileNotFoundError
        ``teacher_dir`` is not a folder, or a role has none of its files (the message lists the names).
    ValueError
        A role has more than one of them (which one to take would be a guess).
    """
    folder = Path(teacher_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"teacher dir {folder} is not a folder")
    out = {}
    for role, bundled in TEACHER_ROLES.items():
        spec = REAL_TEACHERS[role]
        candidates = [("real", folder / spec.filename(sfx)) for sfx in WEIGHT_SUFFIXES]
        candidates.append(("bundled", folder / f"{bundled}.pt"))
        found = [(kind, path) for kind, path in candidates if path.is_file()]
        if not found:
            raise FileNotFoundError(f"teacher dir {folder} has no weights for the {role!r} role: looked for "
                                    f"{', '.join(p.name for _, p in candidates)}")
        if len(found) > 1:
            raise ValueError(f"teacher dir {folder} has {len(found)} weights files for the {role!r} role "
                             f"({', '.join(p.name for _, p in found)}); keep one")
        out[role] = found[0]
    return out


def load_real_teacher(role: str, weights_file) -> FrozenTeacher:
    """A cache role's real backbone (:data:`REAL_TEACHERS`) from a local weights file, read out its own way.

    open_clip builds the model with the file as its ``pretrained`` weights and the tag's settings
    (:func:`openess_lite.clip.load` with ``tag``). Dense features: the backbone's readout
    (:data:`~openess_lite.clip.teacher.REAL_READOUTS`) on each frame resized so that its short side is
    the tower's training size (``visual.image_size``: 224 px for ViT-B/16, 320 px for
    ``convnext_large_d_320``; :func:`~openess_lite.clip.dense.short_side_size`), giving the patch grid;
    pseudo-labels: the class scores upsampled bilinearly to the label size, then argmax. The teacher's
    ``source`` (in the provenance, so in the key) records model, tag, file name, the file's sha256,
    readout and input short side.

    Raises
    ------
    ValueError
        Unknown role, or the architecture is not the tower the readout needs (a wiring error).
    FileNotFoundError
        ``weights_file`` does not exist.
    """
    if role not in REAL_TEACHERS:
        raise ValueError(f"unknown teacher role {role!r}; expected one of {sorted(REAL_TEACHERS)}")
    spec, path = REAL_TEACHERS[role], Path(weights_file)
    if not path.is_file():
        raise FileNotFoundError(f"weights file {path} for {spec.model} ({spec.tag}) does not exist")
    model, _, tokenizer = clip.load(spec.model, pretrained=path, tag=spec.tag)
    dense_kw, tower = REAL_READOUTS[spec.readout]
    if not (is_vit(model) if tower == "vit" else is_timm_convnet(model)):
        raise ValueError(f"{spec.model} is not a {tower} tower, so readout {spec.readout!r} does not apply to it")
    size = model.visual.image_size
    short_side = int(min(size) if isinstance(size, (tuple, list)) else size)
    multiple = tower_input_multiple(model)

    def dense_fn(m, images):
        input_size = short_side_size(images.shape[-2], images.shape[-1], short_side, multiple)
        return clip.dense_features(m, images, input_size=input_size, **dense_kw)

    source = {"model": spec.model, "tag": spec.tag, "file": path.name, "sha256": file_sha256(path),
              "readout": spec.readout, "input_short_side": short_side}
    return FrozenTeacher(spec.model, model, dense_fn, _prompt_text_fn(tokenizer), pseudo_fn=_scores_pseudo_fn({}),
                         readout=spec.readout, source=source)


def load_teacher_dir(teacher_dir, params: "CacheParams", *, image_size=(112, 160)) -> dict:
    """Both CLIP cache roles' teachers from a teacher dir (:func:`teacher_dir_files`): a real backbone
    (:func:`load_real_teacher`), or a bundled architecture's checkpoint at its ``params`` readout."""
    return {role: load_real_teacher(role, path) if kind == "real" else
            load_teacher(role, image_size=image_size, readout=params.readout(role), weights=path)
            for role, (kind, path) in teacher_dir_files(teacher_dir).items()}


def fetch_real_teacher(role: str, teacher_dir) -> Path:
    """On a machine with internet access: download a role's real backbone with open_clip and copy it into
    ``teacher_dir`` under the name :func:`teacher_dir_files` looks for. Returns the path written."""
    spec = REAL_TEACHERS[role]
    src = Path(open_clip.pretrained.download_pretrained(open_clip.get_pretrained_cfg(spec.model, spec.tag)))
    if src.suffix not in WEIGHT_SUFFIXES:
        raise ValueError(f"open_clip downloaded {src.name} for {spec.model} ({spec.tag}); expected a file ending in "
                         f"one of {WEIGHT_SUFFIXES}")
    dest = Path(teacher_dir) / spec.filename(src.suffix)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".partial")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dest)          # never a half-copied file under the real name
    return dest


def real_teacher_tag(teachers: dict) -> str | None:
    """A short name for the real backbones among ``teachers``, None when there are none: ``real-`` and 8
    hex digits of their files' sha256. Part of their caches' default file name, so a real-teacher cache
    never replaces a bundled-teacher one (their keys differ anyway)."""
    sources = sorted((role, t.source["sha256"]) for role, t in teachers.items() if getattr(t, "source", None))
    if not sources:
        return None
    return "real-" + hashlib.sha256(json.dumps(sources).encode()).hexdigest()[:8]


def with_teacher_readouts(params: "CacheParams", teachers: dict) -> "CacheParams":
    """``params`` with the readout of every teacher that brings its own (a real backbone's
    :data:`REAL_TEACHERS` readout replaces the bundled card's choice, which does not apply to it).

    Raises ValueError when ``params`` names a real backbone's readout for a teacher that is not one."""
    own = {}
    for role, field_name in READOUT_FIELDS.items():
        teacher = teachers.get(role)
        readout = getattr(teacher, "readout", None)
        if readout is not None:
            own[field_name] = readout
        elif getattr(params, field_name) in REAL_READOUTS:
            raise ValueError(f"{field_name} {getattr(params, field_name)!r} is a real backbone's readout, but the "
                             f"{role!r} teacher is {getattr(teacher, 'name', teacher)!r}")
    return replace(params, **own) if own else params


class FrozenFrameTeacher:
    """The self-supervised frame encoder as the cache sees a teacher: a name, a weights hash, dense features.

    ``dense_features(images (B, 3, H, W) in [0, 1]) -> (B, D, ceil(H / 4), ceil(W / 4))`` (stride 4,
    already the cache's feature stride).
    """

    def __init__(self, encoder: torch.nn.Module, name: str = "frame-teacher-ssl", standin: bool = False):
        self.name, self.model, self.standin = name, encoder.eval(), standin
        self.model.requires_grad_(False)
        self.weights_hash = state_dict_hash(self.model)

    @torch.no_grad()
    def dense_features(self, images: torch.Tensor) -> torch.Tensor:
        return self.model(images).float()

    def __repr__(self) -> str:
        return f"FrozenFrameTeacher({self.name!r}, weights={self.weights_hash}{', STAND-IN' if self.standin else ''})"


def load_frame_teacher_role(path=None, *, allow_standin: bool = True, seed: int = 0) -> FrozenFrameTeacher:
    """The bundled self-supervised frame teacher (:func:`openess_lite.models.frame_encoder.load_frame_teacher`).

    If ``data/synthetic/frame_teacher_ssl.pt`` (or ``path``) is missing: with ``allow_standin``
    (the default, as for the CLIP teachers in :func:`load_teacher`) a randomly initialised
    encoder of the default architecture with a loud warning (the provenance records
    ``standin``); otherwise the FileNotFoundError that names ``openess train-frame-teacher --export``.
    """
    try:
        return FrozenFrameTeacher(load_frame_teacher(path))
    except FileNotFoundError as err:
        if not allow_standin or path is not None:
            raise
        warnings.warn(f"frame teacher unavailable ({err}); using a randomly initialised STAND-IN "
                      "(F2E results are meaningless)", stacklevel=2)
        return FrozenFrameTeacher(build_frame_encoder(None, seed), name="frame-teacher-ssl-standin", standin=True)


def frame_teacher_available() -> bool:
    """True when the bundled self-supervised frame teacher exists in ``data/synthetic/``."""
    return (DATA_DIR / FRAME_TEACHER_FILE).exists()


# ---------------------------------------------------------------------------------------------
# Provenance
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CacheParams:
    """Everything that changes what the cache holds (part of its key).

    Attributes
    ----------
    n_superpixels : int
        SLIC target count M (the paper: 100 on DSEC, 25 on DDD17).
    slic_compactness : float
    dataset : str
        Class set whose prompts make the text embeddings / pseudo-labels (``'synthetic'`` = DSEC-11).
    frame_teacher : {'ssl', 'dense', 'vit'}
        Whose dense features are the F2E frame features (:data:`FRAME_TEACHERS`): the
        self-supervised frame encoder (default, as in the paper's experiments) or a CLIP
        teacher's stored features (the readout below). The names runs recorded before,
        ``'dense_teacher'`` and ``'maskclip'``, are read as ``'dense'`` and ``'vit'``.
    maskclip_readout, dense_readout : str
        How each CLIP teacher is densified for its pseudo-labels and stored features (see
        :func:`load_teacher`): ``'chosen'`` (default) = the readout that won on its held-out
        teacher frames (:func:`chosen_readout`), replaced by that readout's name when the params
        are made, so the key and ``run.json`` record the readout itself. A real backbone's teacher
        brings its own (a key of ``REAL_READOUTS``; :func:`with_teacher_readouts`, which
        :func:`build_cache` applies).
    feature_stride : int
        Stored features are average-pooled to at most ``(H / stride, W / stride)`` (a sliding-window
        readout gives full-resolution features, too big to keep for every sample); pseudo-labels
        are computed before pooling, at full resolution.
    """

    n_superpixels: int = 100
    slic_compactness: float = 10.0
    dataset: str = "synthetic"
    frame_teacher: str = "ssl"
    maskclip_readout: str = "chosen"
    dense_readout: str = "chosen"
    feature_stride: int = 4

    def __post_init__(self):
        frame = _LEGACY_FRAME_TEACHERS.get(self.frame_teacher, self.frame_teacher)
        if frame not in FRAME_TEACHERS:
            raise ValueError(f"unknown frame teacher {self.frame_teacher!r}; expected one of {sorted(FRAME_TEACHERS)}")
        object.__setattr__(self, "frame_teacher", frame)
        for role, field_name in READOUT_FIELDS.items():
            readout = getattr(self, field_name)
            if readout == "chosen":
                object.__setattr__(self, field_name, chosen_readout(role))
            elif readout != "default" and readout not in READOUTS and readout not in REAL_READOUTS:
                raise ValueError(f"unknown {field_name} {readout!r}; expected 'chosen', 'default' or one of "
                                 f"{sorted(READOUTS) + sorted(REAL_READOUTS)}")

    @property
    def frame_role(self) -> str:
        """The teachers-dict role whose features are the F2E frame features."""
        return FRAME_TEACHERS[self.frame_teacher]

    def readout(self, role: str) -> str:
        """The readout of a CLIP cache role (``'maskclip'`` or ``'dense_teacher'``)."""
        return getattr(self, READOUT_FIELDS[role])


READOUT_FIELDS = {"maskclip": "maskclip_readout", "dense_teacher": "dense_readout"}
"""CLIP cache role -> the :class:`CacheParams` field holding its readout."""


def with_frame_teacher(teachers: dict, params: CacheParams) -> dict:
    """``teachers`` plus the self-supervised frame teacher when ``params`` asks for it and it is absent;
    minus a frame teacher that ``params`` does not use (so it stays out of the provenance)."""
    teachers = dict(teachers)
    if params.frame_role == "frame_ssl" and "frame_ssl" not in teachers:
        teachers["frame_ssl"] = load_frame_teacher_role()
    if params.frame_role != "frame_ssl":
        teachers.pop("frame_ssl", None)
    return teachers


def teacher_set(image_size, params: CacheParams, teacher_dir=None) -> dict:
    """The frozen teachers of both CLIP cache roles, plus the self-supervised frame teacher when
    ``params.frame_teacher='ssl'``: the bundled teachers at their ``params`` readouts, or those of
    ``teacher_dir`` (:func:`load_teacher_dir`): per role, the paper's real backbone
    (``ViT-B-16.openai.<suffix>``, ``convnext_large_d_320.laion2b_s29b_b131k_ft_soup.<suffix>``, read out
    its own way) or a ``<bundled name>.pt`` checkpoint. ``image_size``: the split's ``(H, W)``."""
    if teacher_dir:
        teachers = load_teacher_dir(teacher_dir, params, image_size=image_size)
    else:
        teachers = {role: load_teacher(role, image_size=image_size, readout=params.readout(role))
                    for role in TEACHER_ROLES}
    return with_frame_teacher(teachers, params)


def split_fingerprint(path) -> dict:
    """Identity of a sample file: name, byte size and a sha256 of its frames and labels."""
    path = Path(path)
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        for key in ("frames", "labels", "events_offsets"):
            h.update(np.ascontiguousarray(f[key][:]).tobytes())
    return {"name": path.name, "bytes": path.stat().st_size, "sha256": h.hexdigest()[:16]}


def provenance(split_path, params: CacheParams, teachers: dict, indices=None) -> dict:
    """The dictionary whose hash is the cache key (``indices``: the cached subset, None = all)."""
    return {"format": CACHE_FORMAT, "split": split_fingerprint(split_path), "params": asdict(params),
            "indices": None if indices is None else [int(i) for i in indices],
            "teachers": {role: {"name": t.name, "weights": t.weights_hash, "standin": t.standin,
                                **(getattr(t, "source", None) or {})}   # a real backbone's file, tag, sha256
                         for role, t in sorted(teachers.items())}}


def provenance_key(prov: dict) -> str:
    return hashlib.sha256(json.dumps(prov, sort_keys=True).encode()).hexdigest()


def read_provenance(cache_path) -> dict | None:
    """The provenance of a complete cache file, or None if it is missing, partial or unreadable."""
    cache_path = Path(cache_path)
    if not cache_path.exists():
        return None
    try:
        with h5py.File(cache_path, "r") as f:
            if f.attrs.get("format") != CACHE_FORMAT or not bool(f.attrs.get("complete", False)):
                return None
            return json.loads(f.attrs["provenance"])
    except (OSError, KeyError, ValueError):
        return None


def cache_is_valid(cache_path, prov: dict) -> bool:
    """True iff ``cache_path`` is a complete cache made with exactly this provenance."""
    stored = read_provenance(cache_path)
    return stored is not None and provenance_key(stored) == provenance_key(prov)


# ---------------------------------------------------------------------------------------------
# Building and reading
# ---------------------------------------------------------------------------------------------


def default_cache_path(split_path, variant: str | None = None, key: str | None = None) -> Path:
    """``<cache dir>/<split>-<hash of its folder>[-<variant>][-<key>].teacher_cache.h5``.

    The cache dir is ``$OPENESS_CACHE_DIR`` or ``cache/`` at the repository root (git-ignored), not
    the split's own folder: a cache is rebuilt on demand and must not grow the bundled data. The
    folder hash keeps two splits of the same name (``train.h5`` here and there) apart; ``variant``
    (:func:`real_teacher_tag` for real backbones) keeps their caches beside the bundled teachers' one;
    ``key`` (the first 8 hex digits of :func:`provenance_key`, as :func:`build_cache` names its files)
    keeps caches of other parameters (frame teacher, readouts, M) beside each other instead of one
    replacing the other.
    """
    split_path = Path(split_path).resolve()
    root = Path(os.environ.get("OPENESS_CACHE_DIR", CACHE_DIR))
    folder = hashlib.sha1(str(split_path.parent).encode()).hexdigest()[:8]
    parts = [split_path.stem, folder] + [p for p in (variant, key[:8] if key else None) if p]
    return root / ("-".join(parts) + ".teacher_cache.h5")


def existing_caches(split_path) -> list:
    """The complete teacher caches of a split in the cache dir (any parameters), newest first."""
    stem = default_cache_path(split_path).name[:-len(".teacher_cache.h5")]
    found = [p for p in default_cache_path(split_path).parent.glob(f"{stem}*.teacher_cache.h5")
             if read_provenance(p) is not None]
    return sorted(found, key=lambda p: p.stat().st_mtime, reverse=True)


def build_cache(split_path, cache_path=None, params: CacheParams | None = None, *,
                teachers: dict | None = None, indices=None, batch_size: int = 16, progress: bool = True) -> Path:
    """Compute the teacher outputs for every sample of a split and store them (once).

    Parameters
    ----------
    split_path : path
        A sample file (:mod:`openess_lite.datasets.samples`).
    cache_path : path, optional
        Where to write; default :func:`default_cache_path` (with :func:`real_teacher_tag` as the variant).
    params : CacheParams, optional
        Default ``CacheParams()`` (made at call time: the chosen readouts are read then).
    teachers : dict, optional
        ``{'maskclip': FrozenTeacher, 'dense_teacher': FrozenTeacher}`` and, for
        ``params.frame_teacher='ssl'``, ``'frame_ssl': FrozenFrameTeacher``; default
        :func:`load_teacher` for both CLIP roles at their ``params`` readouts. A missing
        ``'frame_ssl'`` is loaded (:func:`load_frame_teacher_role`). A teacher that brings its own
        readout (a real backbone) has it recorded in the params (:func:`with_teacher_readouts`).
    indices : sequence of int, optional
        Cache only these samples (in this order), e.g. a notebook-sized subset; part of the key.
    batch_size : int
        Frames per teacher forward pass (memory only; not part of the key).

    Returns
    -------
    Path of the valid cache (reused unchanged if its provenance matches).
    """
    split_path = Path(split_path)
    params = CacheParams() if params is None else params
    with SampleFile(split_path) as samples:
        if teachers is None:
            size = (samples.height, samples.width)
            teachers = {role: load_teacher(role, image_size=size, readout=params.readout(role)) for role in TEACHER_ROLES}
        teachers = with_frame_teacher(teachers, params)
        missing = [r for r in ("maskclip", "dense_teacher") if r not in teachers]
        if missing:
            raise ValueError(f"teachers dict lacks role(s) {missing}; got {sorted(teachers)}")
        params = with_teacher_readouts(params, teachers)
        if indices is not None:
            indices = [int(i) for i in indices]
            if not indices or min(indices) < 0 or max(indices) >= len(samples):
                raise ValueError(f"indices must be a non-empty list of sample ids in [0, {len(samples)}), "
                                 f"got {len(indices)} ids" + (f" in [{min(indices)}, {max(indices)}]" if indices else ""))
        prov = provenance(split_path, params, teachers, indices)
        if cache_path is None:
            variant = real_teacher_tag(teachers)
            cache_path = default_cache_path(split_path, variant, key=provenance_key(prov))
            unkeyed = default_cache_path(split_path, variant)       # how caches were named before keys
            if not cache_path.exists() and cache_is_valid(unkeyed, prov):
                os.replace(unkeyed, cache_path)
        cache_path = Path(cache_path)
        if cache_is_valid(cache_path, prov):
            return cache_path
        if cache_path.exists() and read_provenance(cache_path) is None:
            warnings.warn(f"teacher cache {cache_path} is truncated, unfinished or unreadable: rebuilding it",
                          stacklevel=2)
        # one temp name per process: two runs building the same cache at once never share a file
        tmp = cache_path.with_name(f"{cache_path.name}.{os.getpid()}.partial")
        cache_path.parent.mkdir(parents=True, exist_ok=True)
        if tmp.exists():
            tmp.unlink()
        try:
            _write_cache(tmp, samples, params, teachers, prov, batch_size, progress, indices)
            os.replace(tmp, cache_path)
        finally:
            if tmp.exists():
                tmp.unlink()
    return cache_path


def _write_cache(tmp: Path, samples: SampleFile, params: CacheParams, teachers: dict, prov: dict,
                 batch_size: int, progress: bool, indices=None) -> None:

    H, W = samples.height, samples.width
    frames_all = samples.frames()
    if indices is not None:
        frames_all = frames_all[np.asarray(indices)]
    N = len(frames_all)
    roles = ("maskclip", "dense_teacher")
    with h5py.File(tmp, "w") as f:
        f.attrs.update(format=CACHE_FORMAT, provenance=json.dumps(prov, sort_keys=True),
                       key=provenance_key(prov), complete=False, num_samples=N)
        texts = {r: teachers[r].text_embeddings(params.dataset) for r in roles}
        for r in roles:
            f.create_dataset(f"text_embeddings/{r}", data=texts[r].numpy().astype(np.float32))
        f["text_embeddings"].attrs["class_names"] = list(dataset_class_names(params.dataset))
        sp = f.create_dataset("superpixels", (N, H, W), np.int16, chunks=(1, H, W), compression="gzip")
        bar = tqdm(range(0, N, batch_size), desc="teacher cache", disable=not progress)
        for i0 in bar:
            frames = frames_all[i0:i0 + batch_size]
            images = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
            for j, frame in enumerate(frames):
                sp[i0 + j] = slic(frame, params.n_superpixels, compactness=params.slic_compactness)
            outputs = {}
            for r in roles:
                feats = teachers[r].dense_features(images)
                outputs[f"pseudo_labels/{r}"] = teachers[r].pseudo_labels(feats, texts[r], (H, W))
                outputs[f"clip_features/{r}"] = _pool_features(feats, H, W, params.feature_stride)
            frame_role = params.frame_role
            outputs["frame_features"] = (outputs[f"clip_features/{frame_role}"] if frame_role in roles else
                                         _pool_features(teachers[frame_role].dense_features(images), H, W,
                                                        params.feature_stride))
            for key, value in outputs.items():
                _append(f, key, value, N)
        f.attrs["complete"] = True


def _pool_features(feats: torch.Tensor, H: int, W: int, stride: int) -> torch.Tensor:
    """Average-pool ``(B, D, h, w)`` features to at most ``(H // stride, W // stride)``."""
    gh, gw = max(1, H // stride), max(1, W // stride)
    if feats.shape[-2] > gh or feats.shape[-1] > gw:
        feats = F.adaptive_avg_pool2d(feats, (min(gh, feats.shape[-2]), min(gw, feats.shape[-1])))
    return feats


def _append(f: h5py.File, key: str, value: torch.Tensor, n_total: int) -> None:
    """Write a batch into dataset ``key`` (created on the first batch), labels as uint8."""
    arr = value.cpu().numpy()
    arr = arr.astype(np.uint8) if key.startswith("pseudo_labels") else arr.astype(np.float16)
    if key not in f:
        f.create_dataset(key, (n_total,) + arr.shape[1:], arr.dtype, chunks=(1,) + arr.shape[1:],
                         compression="gzip" if arr.dtype == np.uint8 else None)
        f[key].attrs["filled"] = 0
    d = f[key]
    i0 = int(d.attrs["filled"])
    d[i0:i0 + len(arr)] = arr
    d.attrs["filled"] = i0 + len(arr)


class TeacherCache:
    """Read access to a complete cache; every array is loaded whole (the splits are small).

    Attributes: ``superpixels`` (N, H, W) int64, ``pseudo_labels[role]`` (N, H, W) int64,
    ``clip_features[role]`` (N, D, h, w) float32, ``text_embeddings[role]`` (C, D) float32,
    ``frame_features`` (N, Df, h', w') float32 (all torch tensors), ``provenance`` (dict).
    """

    def __init__(self, cache_path):
        cache_path = Path(cache_path)
        prov = read_provenance(cache_path)
        if prov is None:
            raise ValueError(f"{cache_path} is not a complete teacher cache (missing, unfinished, truncated or another format); "
                             "build it with openess_lite.cache.build_cache")
        self.path, self.provenance = cache_path, prov
        try:   # a damaged chunk fails the whole load: a cache is never half-used
            with h5py.File(cache_path, "r") as f:
                self.superpixels = torch.from_numpy(f["superpixels"][:].astype(np.int64))
                self.pseudo_labels = {r: torch.from_numpy(f[f"pseudo_labels/{r}"][:].astype(np.int64))
                                      for r in f["pseudo_labels"]}
                self.clip_features = {r: torch.from_numpy(f[f"clip_features/{r}"][:].astype(np.float32))
                                      for r in f["clip_features"]}
                self.text_embeddings = {r: torch.from_numpy(f[f"text_embeddings/{r}"][:]) for r in f["text_embeddings"]}
                self.class_names = [str(n) for n in f["text_embeddings"].attrs["class_names"]]
                self.frame_features = torch.from_numpy(f["frame_features"][:].astype(np.float32))
        except (OSError, KeyError) as err:
            raise CorruptFileError(f"teacher cache {cache_path} is damaged ({err}); delete it: the next "
                                   "build_cache (or openess reproduce) rebuilds it") from err

    def __len__(self) -> int:
        return len(self.superpixels)

    @property
    def indices(self) -> list:
        """Sample ids of the split that this cache covers, in cache order."""
        idx = self.provenance.get("indices")
        return list(range(len(self))) if idx is None else list(idx)

    def summary(self) -> dict:
        """Shapes and provenance in one dict (what notebook 06 shows)."""
        return {"samples": len(self), "superpixels": tuple(self.superpixels.shape),
                "pseudo_labels": {r: tuple(v.shape) for r, v in self.pseudo_labels.items()},
                "clip_features": {r: tuple(v.shape) for r, v in self.clip_features.items()},
                "text_embeddings": {r: tuple(v.shape) for r, v in self.text_embeddings.items()},
                "frame_features": tuple(self.frame_features.shape),
                "teachers": self.provenance["teachers"], "params": self.provenance["params"]}


__all__ = ["CACHE_FORMAT", "TEACHER_ROLES", "FRAME_TEACHERS", "TEACHER_CARD_JSON", "FALLBACK_READOUTS",
           "chosen_readout", "REAL_TEACHERS", "RealTeacher", "WEIGHT_SUFFIXES", "teacher_dir_files",
           "load_real_teacher", "load_teacher_dir", "teacher_set", "fetch_real_teacher", "real_teacher_tag", "with_teacher_readouts",
           "READOUT_FIELDS", "FrozenFrameTeacher", "load_frame_teacher_role", "frame_teacher_available",
           "with_frame_teacher", "FrozenTeacher", "load_teacher", "standin_teacher", "teachers_available", "CacheParams",
           "provenance", "provenance_key", "read_provenance", "cache_is_valid", "build_cache",
           "default_cache_path", "existing_caches", "TeacherCache", "state_dict_hash", "split_fingerprint", "default_pseudo_labels"]
