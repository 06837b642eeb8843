"""Frame banks for the recipes: the one renderer of synthetic frames, and the frame teacher's RGB-only bank.

Both teachers train on frames of synthetic scenes that neither bundled split holds
(``world.TEACHER_SEEDS``). :func:`render_frames` renders them, scene by scene, at fractions of each
scene's duration; the CLIP teacher's bank (:func:`openess_lite.recipes.teacher_data.render_frame_bank`)
keeps the label and attribute maps its captions are written from, the frame teacher's
(:func:`render_rgb_bank`) asks for RGB only (``maps=False``), so no label map is ever produced for it.
The frame teacher can also train on the *train* split's frames (:func:`frames_from_sample_file`, which
refuses a file that holds test scenes).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..datasets.samples import SampleFile
from ..safe_io import atomic_save
from ..synthetic import world as synthetic_world


def render_frames(seeds, fractions, height: int = 112, width: int = 160, world=None, *, maps: bool = True,
                  desc: str = "rendering frames"):
    """Render scene ``seed`` at ``t = fraction * duration_s`` for every seed, then every fraction.

    Yields :meth:`openess_lite.synthetic.world.Scene.render`'s dict per frame (``len(seeds) *
    len(fractions)`` of them, seed-major); ``maps=False``: RGB only. ``world``: the module that makes
    the scenes (default :mod:`openess_lite.synthetic.world`; tests pass a small stand-in).
    """
    world = world or synthetic_world
    for seed in tqdm(list(seeds), desc=desc):
        scene = world.make_scene(int(seed), height=height, width=width)
        for fr in fractions:
            yield scene.render(float(fr) * scene.duration_s, maps=maps)


def render_rgb_bank(seeds, fractions, height: int = 112, width: int = 160, world=None) -> np.ndarray:
    """Render RGB frames of synthetic scenes: scene ``seed`` at ``t = fraction * duration_s``.

    Only RGB is rendered (``maps=False``): no label map exists at any point. Seeds of the test
    split (``world.TEST_SEEDS``) are refused.

    Returns
    -------
    np.ndarray, uint8, shape ``(len(seeds) * len(fractions), height, width, 3)``
    """
    world = world or synthetic_world
    seeds = [int(s) for s in seeds]
    bad = [s for s in seeds if s in world.TEST_SEEDS]
    if bad:
        raise ValueError(f"seeds {bad[:5]} belong to the test split (TEST_SEEDS); the frame teacher "
                         "never trains on test scenes")
    return np.stack([r["rgb"] for r in render_frames(seeds, fractions, height, width, world, maps=False,
                                                     desc="rendering frames (RGB only)")])


def frames_from_sample_file(path) -> np.ndarray:
    """The RGB frames ``(N, H, W, 3)`` uint8 of a sample file; only ``/frames`` is read.

    Refuses (``ValueError``) a file whose scene seeds overlap the test split's, or that is named
    like a test split, so the frame teacher cannot be trained on test frames by accident.
    """
    with SampleFile(path) as sf:
        seeds = np.asarray(sf.attrs.get("scene_seeds", []), dtype=np.int64).ravel()
        test = synthetic_world.TEST_SEEDS
        if Path(path).stem.lower().startswith("test") or ((seeds >= test.start) & (seeds < test.stop)).any():
            raise ValueError(f"{path} holds test-split frames; train the frame teacher on teacher seeds or "
                             "the train split only")
        return sf.file["frames"][:]


def load_or_render_rgb_bank(cache, scenes: int, frames_per_scene: int, world=None) -> np.ndarray:
    """RGB bank from ``world.TEACHER_SEEDS[:scenes]`` (``.npz`` cache, rendered if missing)."""
    cache = Path(cache)
    if cache.exists():
        z = np.load(cache, allow_pickle=False)
        if z["rgb"].shape[0] == scenes * frames_per_scene:
            return z["rgb"]
    world = world or synthetic_world
    fractions = (np.arange(frames_per_scene) + 0.5) / frames_per_scene  # evenly inside each scene
    rgb = render_rgb_bank(world.TEACHER_SEEDS[:scenes], fractions, world=world)
    with atomic_save(cache, suffix=".npz") as tmp:     # np.savez appends .npz to any other name
        np.savez(tmp, rgb=rgb)
    return rgb


__all__ = ["render_frames", "render_rgb_bank", "frames_from_sample_file", "load_or_render_rgb_bank"]
