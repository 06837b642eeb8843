"""Loading CLIP models through open_clip, offline-first, and turning prompts into class embeddings.

Where a weight comes from, in the kit's order (DESIGN.md):

1. ``pretrained`` is a local file: open_clip loads that checkpoint into the named architecture.
2. ``pretrained`` is an open_clip tag (``"openai"``, ``"laion2b_s34b_b88k"``...): open_clip takes the
   file from its cache (``~/.cache/clip`` or the Hugging Face cache), downloading it when the
   machine is online. Offline with nothing cached, the error says what was looked for and how to
   fetch it on an online machine.
3. ``name`` is a bundled teacher (``"openess-synthetic-vit"``, ``"openess-synthetic-dense"``): its
   config is registered with open_clip and its fp16 weights are read from ``data/synthetic/``.

``pretrained=None`` with an open_clip name gives a randomly initialised model (useful in tests).
"""
from __future__ import annotations

import json
import os
import pickle
import warnings
from pathlib import Path

import open_clip
import torch
import torch.nn.functional as F

from .. import DATA_DIR
from ..safe_io import CorruptFileError, load_torch_file, torch_read_error
from .prompts import MASKCLIP_TEMPLATES, check_templates, normalize_vocabulary
from .teacher import BUNDLED_TEACHERS, CONFIG_DIR, register_configs, teacher_config

BUNDLED_TEACHER_NAMES = tuple(BUNDLED_TEACHERS)


def bundled_weight_path(name: str) -> Path:
    """Where the fp16 weights of a bundled teacher live (``data/synthetic/teacher_*.pt``)."""
    if name not in BUNDLED_TEACHERS:
        raise ValueError(f"{name!r} is not a bundled teacher; expected one of {BUNDLED_TEACHER_NAMES}")
    return Path(DATA_DIR) / BUNDLED_TEACHERS[name]["file"]


def _offline_hint(name: str, tag: str, err: Exception) -> str:
    return (f"could not get the open_clip weights {name!r} / pretrained={tag!r}: looked for a local file "
            f"named {tag!r} and in the open_clip cache (~/.cache/clip and the Hugging Face hub cache), "
            f"and a download failed ({type(err).__name__}: {err}). On a machine with internet access run\n"
            f"    python -c \"import open_clip; open_clip.create_model('{name}', pretrained='{tag}')\"\n"
            f"and copy the downloaded file (see ~/.cache/clip or ~/.cache/huggingface/hub) here, then call "
            f"clip.load('{name}', pretrained='/path/to/that/file'). "
            f"Offline, the bundled teachers {BUNDLED_TEACHER_NAMES} always load.")


def teacher_file_meta(path) -> dict:
    """The training record a kit teacher export stores beside its weights (steps, minutes, configs,
    history; :func:`openess_lite.recipes.teacher.export_teacher` writes it), ``{}`` for another checkpoint."""
    record = load_torch_file(path, "teacher weights", "restore the bundled file (git checkout data/synthetic/) "
                             "or export it again with `openess train-teacher --export`")
    meta = record.get("openess_teacher") if isinstance(record, dict) else None
    return json.loads(meta) if meta else {}


def check_teacher_config(name: str, path: Path) -> None:
    """Refuse a teacher file trained with another open_clip config than ``configs/<name>.json``.

    Why a check of our own: open_clip resizes mismatched position embeddings on load (it interpolates
    them to the configured grid), so 64-px weights loaded under the 48-px config would *load*, as a
    silently different model. Files without the kit's metadata (older exports, other checkpoints)
    are not checked.
    """
    try:
        meta = teacher_file_meta(path)
    except CorruptFileError:  # not a torch file (say .safetensors): open_clip reads it or says why
        return
    trained, configured = meta.get("open_clip_config"), teacher_config(name)
    if trained and trained != configured:
        raise ValueError(
            f"{path} was trained with the open_clip config {json.dumps(trained)}, but "
            f"{CONFIG_DIR / (name + '.json')} says {json.dumps(configured)}: write the file's config "
            f"there (a teacher's weights and its config change together) or load weights of that config")


def load(name: str, pretrained: str | os.PathLike | None = None, device: str = "cpu", *, tag: str | None = None):
    """Load a CLIP model: ``(model, preprocess, tokenizer)``.

    Taught in notebook 03.

    Parameters
    ----------
    name : str
        An open_clip architecture (``"ViT-B-16"``, ``"RN50"``...; see ``open_clip.list_models()``)
        or a bundled teacher, ``"openess-synthetic-vit"`` / ``"openess-synthetic-dense"``.
    pretrained : str or path, optional
        For an open_clip name: a tag (downloaded or taken from the cache) or a local checkpoint
        file; ``None`` gives random weights. For a bundled teacher: ``None`` (the bundled file in
        ``data/synthetic/``) or a local checkpoint of the same architecture.
    device : str
    tag : str, optional
        With ``pretrained`` a local file: the open_clip tag that file was downloaded as (e.g.
        ``'openai'``), so that the tag's settings apply to it as they would to the download (OpenAI's
        weights need QuickGELU). Default: none for a file, ``pretrained`` itself for a tag.

    Returns
    -------
    model : open_clip CLIP in eval mode, float32
    preprocess : callable, PIL image -> tensor (open_clip's validation transform)
    tokenizer : callable, list of str -> LongTensor (N, context_length)

    Raises
    ------
    FileNotFoundError
        A bundled teacher's weight file is missing, or ``pretrained`` names a path that does not exist.
    RuntimeError
        An open_clip tag could not be downloaded (offline): the message says how to get it.
    ValueError
        Unknown model name, or a bundled teacher's file trained with another open_clip config than
        ``configs/<name>.json`` (:func:`check_teacher_config`).
    """
    register_configs()
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be an open_clip model name or one of {BUNDLED_TEACHER_NAMES}, got {name!r}")
    if name in BUNDLED_TEACHERS and pretrained is None:
        path = bundled_weight_path(name)
        if not path.is_file():
            raise FileNotFoundError(
                f"bundled teacher weights for {name!r} not found: looked for {path}. They ship with the "
                f"repository (data/synthetic/); restore them with git, or train them with "
                f"'openess train-teacher --teacher {name} --export'.")
        pretrained = str(path)
    if name not in open_clip.list_models():
        raise ValueError(f"unknown model {name!r}: not an open_clip architecture "
                         f"(open_clip.list_models()) and not a bundled teacher {BUNDLED_TEACHER_NAMES}")
    if pretrained is not None:
        p = Path(pretrained).expanduser()
        looks_like_path = p.suffix in (".pt", ".pth", ".bin", ".safetensors", ".npz") or os.sep in str(pretrained)
        if looks_like_path and not p.is_file():
            raise FileNotFoundError(f"checkpoint file {str(p)!r} for model {name!r} does not exist")
        pretrained = str(p) if p.is_file() else str(pretrained)
    if name in BUNDLED_TEACHERS and pretrained is not None and Path(pretrained).is_file():
        check_teacher_config(name, Path(pretrained))
    # OpenAI's weights were trained with QuickGELU; open_clip's tag table says so, its plain configs do not.
    if tag is None and pretrained and not Path(pretrained).is_file():
        tag = pretrained
    tag_cfg = open_clip.get_pretrained_cfg(name, tag) if tag else {}
    quick_gelu = bool(tag_cfg and tag_cfg.get("quick_gelu", False))
    try:
        model, _, preprocess = open_clip.create_model_and_transforms(
            name, pretrained=pretrained, device=device, force_quick_gelu=quick_gelu)
    except RuntimeError as err:
        if pretrained is not None and not Path(pretrained).is_file():
            raise RuntimeError(_offline_hint(name, pretrained, err)) from err
        raise
    except pickle.UnpicklingError as err:         # open_clip reads with weights_only=True: nothing ran
        raise torch_read_error(pretrained, "CLIP weights", "use the file open_clip downloads, or one saved as a "
                               "plain state dict (torch.save(model.state_dict(), path))", err) from err
    model.eval()
    return model, preprocess, open_clip.get_tokenizer(name)


@torch.no_grad()
def text_embeddings(model, tokenizer, vocabulary, templates=MASKCLIP_TEMPLATES, batch_size: int = 512):
    """Class embeddings from prompts: ``(C, D)`` float32, unit length.

    Taught in notebook 03.

    For each class: every name of its vocabulary in every template, each sentence embedded and
    L2-normalised, the mean over all of them, normalised again (MaskCLIP / OpenESS).

    Parameters
    ----------
    model : open_clip CLIP (has ``encode_text``)
    tokenizer : open_clip tokenizer
    vocabulary : dataset name, list of class names, or mapping class -> names
        See :func:`openess_lite.clip.prompts.normalize_vocabulary`.
    templates : sequence of str with one ``{}`` each (default: MaskCLIP's 85)

    Returns
    -------
    Tensor (C, D)

    A sentence longer than the text tower's context (32 tokens for the bundled teachers, 77 for
    OpenAI's CLIP) is cut by the tokenizer to its first ``context - 2`` tokens (plus the start and
    end tokens): it is embedded as cut, with a ``UserWarning`` that names the prompt and says how
    many tokens were kept (checked when the tokenizer has open_clip's ``encode``). Embeddings that
    come out NaN or infinite (a broken text tower) raise ``ValueError`` naming the classes.
    """
    vocab = normalize_vocabulary(vocabulary)
    templates = check_templates(templates)
    sentences, owner, prompt = [], [], []
    for c, names in enumerate(vocab.values()):
        for n in names:
            for t in templates:
                sentences.append(t.format(n))
                owner.append(c)
                prompt.append(n)
    was_training = model.training
    model.eval()
    embs, cut = [], {}
    for i in range(0, len(sentences), batch_size):
        tokens = tokenizer(sentences[i:i + batch_size])
        for j, n_tokens in _cut_sentences(tokenizer, sentences[i:i + batch_size], tokens):
            cut[prompt[i + j]] = max(n_tokens, cut.get(prompt[i + j], 0))
        embs.append(F.normalize(model.encode_text(tokens).float(), dim=-1))
    model.train(was_training)
    context = tokens.shape[-1]
    for name, n_tokens in cut.items():
        short = name if len(name) <= 60 else name[:57] + "..."
        warnings.warn(f"the prompt {short!r} makes sentences of up to {n_tokens} tokens but the text tower reads "
                      f"{context} (with its start and end tokens): kept the first {context - 2} tokens", stacklevel=3)
    embs = torch.cat(embs)
    owner = torch.tensor(owner)
    out = torch.zeros(len(vocab), embs.shape[1]).index_add_(0, owner, embs)
    out = out / torch.bincount(owner, minlength=len(vocab)).unsqueeze(1)
    broken = ~torch.isfinite(out).all(dim=1)
    if broken.any():
        names = [c for c, bad in zip(vocab, broken.tolist()) if bad]
        raise ValueError(f"the text embeddings of {names} are not finite (NaN or inf): the text tower's "
                         "weights are broken; reload the teacher")
    return F.normalize(out, dim=-1)


def _cut_sentences(tokenizer, sentences, tokens: torch.Tensor) -> list[tuple[int, int]]:
    """``(index, length in tokens)`` of the sentences the tokenizer cut to ``tokens``' context length.

    Only a row that fills the context (``tokens``: (N, context)) can have been cut, so only those
    are counted again, with the tokenizer's own ``encode`` (open_clip's BPE, without the start and
    end tokens); a tokenizer without ``encode`` is not checked.
    """
    encode = getattr(tokenizer, "encode", None)
    if encode is None or tokens.ndim != 2:
        return []
    lengths = [(i, len(encode(sentences[i]))) for i in (tokens[:, -1] != 0).nonzero().flatten().tolist()]
    return [(i, n) for i, n in lengths if n + 2 > tokens.shape[-1]]
