"""The kit's two bundled CLIP teachers, as the library uses them: names, files, configs, readouts.

Both are plain open_clip ``CLIP`` models (configs in ``configs/``) that the kit trained itself on
its synthetic world, from captions only (the recipe: :mod:`openess_lite.recipes.teacher`,
``openess train-teacher``; model card ``data/synthetic/TEACHER_CARD.md``):

* ``openess-synthetic-vit``: class-token pooled ViT, like real CLIP. Its patch tokens are not
  trained to mean anything, so it needs MaskCLIP to become dense (the paper's MaskCLIP row).
* ``openess-synthetic-dense``: the same ViT, *average* pooled: the image embedding is the mean of
  the projected patch tokens, so every token is pushed into the joint space and can be read out
  directly. This is the kit's stand-in for FC-CLIP's frozen convolutional CLIP (a dense-friendly
  tower); it is not FC-CLIP.
"""
from __future__ import annotations

import json
from pathlib import Path

import open_clip
import torch

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
BUNDLED_TEACHERS = {
    "openess-synthetic-vit": {"file": "teacher_vit.pt", "readout": "maskclip",
                              "about": "CLS-pooled ViT like real CLIP; densify with MaskCLIP"},
    "openess-synthetic-dense": {"file": "teacher_dense.pt", "readout": "tokens",
                                "about": "average-pooled ViT; read patch tokens out directly "
                                         "(stand-in for FC-CLIP's frozen convolutional CLIP)"},
}
"""Bundled teacher name -> its weight file in ``data/synthetic/``, default readout, description."""


def teacher_config(name: str) -> dict:
    """The open_clip model config (``embed_dim``, ``vision_cfg``, ``text_cfg``) of a bundled teacher."""
    if name not in BUNDLED_TEACHERS:
        raise ValueError(f"unknown teacher {name!r}; expected one of {sorted(BUNDLED_TEACHERS)}")
    return json.loads((CONFIG_DIR / f"{name}.json").read_text())


def crop_size(name: str) -> int:
    """The tower's input size in pixels (``vision_cfg.image_size`` of the teacher's open_clip config):
    the size training crops are resized to and sliding windows are read at.

    Taught in notebook 03.
    """
    size = teacher_config(name)["vision_cfg"]["image_size"]
    return int(size if isinstance(size, int) else size[0])


def register_configs() -> None:
    """Make ``open_clip.create_model('openess-synthetic-vit')`` etc. work (idempotent)."""
    if "openess-synthetic-vit" not in open_clip.list_models():
        open_clip.add_model_config(CONFIG_DIR)


def build_teacher(name: str, seed: int = 0):
    """A randomly initialised teacher: ``(model, tokenizer)`` (open_clip CLIP, open_clip tokenizer)."""
    register_configs()
    teacher_config(name)  # validates the name
    torch.manual_seed(seed)
    model = open_clip.create_model(name)
    return model, open_clip.get_tokenizer(name)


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
own size (a 14 x 20 patch grid); ``winN``: N-pixel sliding windows, each resized to the tower's input size."""

REAL_READOUTS = {
    # name: (dense_features keyword arguments, the tower it needs)
    "maskclip-resized": (dict(mode="maskclip"), "vit"),
    "convnext-head-resized": (dict(mode="tokens"), "convnext"),
}
"""The readouts of the real backbones (``openess reproduce --teacher-dir``, :data:`openess_lite.cache.REAL_TEACHERS`),
each that backbone's own: MaskCLIP (official form) for the ViT, every location through the head for the
ConvNeXt (:func:`~openess_lite.clip.convnext.convnext_head_per_location`, FC-CLIP's). ``resized``: the whole
frame resized so that its short side is the tower's training size (224 px for ViT-B/16, 320 px for
``convnext_large_d_320``), the long side by the aspect ratio, both rounded to the patch size (16) or the
trunk's stride (32) (:func:`~openess_lite.clip.dense.short_side_size`); the class scores are upsampled
to the label size. The bundled card's held-out choice (:data:`READOUTS`) is for the bundled teachers only."""


__all__ = ["CONFIG_DIR", "BUNDLED_TEACHERS", "teacher_config", "crop_size", "register_configs", "build_teacher",
           "READOUTS", "REAL_READOUTS"]
