"""A procedural driving world: perspective road scenes with the 11 DSEC-Semantic classes.

Why a synthetic world? The kit must run offline on a laptop, yet OpenESS needs aligned
frames, events and dense labels. This module draws them: a camera drives forward along a
(possibly curved) road past buildings, walls, fences, trees, poles, signs, people and vehicles.
A scene is built in two steps, each in its own module: its **layout** (:mod:`.layout`: every
random draw of the seed, the objects and their materials) and its **rendering** (:mod:`.render`:
the material, brightness and depth nearest at each pixel, at any time of the sequence).

Public names: :func:`make_scene`, :class:`Scene` (``render(t_s)``, ``objects``,
``duration_s``), :func:`describe` (what a frame or crop shows, for captions), :data:`COLOUR_NAMES`,
:data:`SUBTYPE_NAMES`, the disjoint seed ranges :data:`TRAIN_SEEDS`, :data:`TEST_SEEDS`,
:data:`TEACHER_SEEDS`, and the class ids (``ROAD``, ``CAR``, ...).
"""
from __future__ import annotations

import math

import numpy as np

from ..datasets.labels import DSEC11_NAMES
from .layout import (BACKGROUND, BUILDING, CANONICAL_HEIGHT, CANONICAL_WIDTH, CAR, COLOUR_NAMES,  # noqa: F401
                     COLOUR_RGB, FENCE, NONE, PERSON, POLE, ROAD, SIDEWALK, SIGN, SUBTYPE_NAMES, TEACHER_SEEDS,
                     TEST_SEEDS, TRAIN_SEEDS, VEGETATION, WALL, SceneLayout, SceneObject, SidePlane)
from .render import SceneRenderer


class Scene(SceneLayout, SceneRenderer):
    """One procedural driving sequence. Build it with :func:`make_scene`; draw with :meth:`render`.

    Attributes
    ----------
    height, width : int
        Image size in pixels.
    duration_s : float
        Length of the sequence; :meth:`render` accepts any ``0 <= t_s <= duration_s``.
    objects : list of SceneObject
        Everything the scene contains (billboards and side segments), with class, colour and
        sub-type names, e.g. to write captions.
    params : dict
        The layout drawn for this seed (horizon, roll, curvature, speed, ...).
    """

    def __init__(self, seed: int, height: int, width: int):
        super().__init__(seed, height, width)     # the layout: every random draw of the seed, in order
        self._prepare_rendering()                 # lookup tables, canvas and packed billboards (no draws)

    def __repr__(self) -> str:
        p = self.params
        return (f"Scene(seed={self.seed}, {self.width}x{self.height}, {len(self.billboards)} billboards, "
                f"horizon={p['horizon']:.0f}px, roll={math.degrees(p['roll']):.1f}deg, "
                f"curvature={p['curvature']:.4f}/m, speed={p['speed']:.1f} m/s)")


def describe(frame: dict, box=None, min_pixels: int = 1) -> list[tuple[str, str | None, str | None, int]]:
    """What a rendered frame (or a crop of it) shows: ``(class, colour, subtype, pixels)`` per kind.

    Parameters
    ----------
    frame : dict
        The output of :meth:`Scene.render` (needs ``labels``, ``colour``, ``subtype``).
    box : tuple (top, left, height, width), optional
        Only count pixels inside this crop.
    min_pixels : int
        Leave out kinds covering fewer pixels than this.

    Returns
    -------
    list of (class name, colour name or None, subtype name or None, pixel count), largest first.
    Useful to write captions such as "a red van next to a tree".
    """
    lab, col, sub = frame["labels"], frame["colour"], frame["subtype"]
    if box is not None:
        top, left, h, w = (int(v) for v in box)
        if h <= 0 or w <= 0 or top < 0 or left < 0 or top + h > lab.shape[0] or left + w > lab.shape[1]:
            raise ValueError(f"box (top, left, height, width) = {box} does not fit an image of {lab.shape}")
        lab, col, sub = (a[top:top + h, left:left + w] for a in (lab, col, sub))
    key = (lab.astype(np.int64) << 16) | (col.astype(np.int64) << 8) | sub.astype(np.int64)
    keys, counts = np.unique(key.ravel(), return_counts=True)
    out = []
    for k, n in zip(keys.tolist(), counts.tolist()):
        if n < min_pixels:
            continue
        c, co, su = k >> 16, (k >> 8) & 255, k & 255
        out.append((DSEC11_NAMES[c], None if co == NONE else COLOUR_NAMES[co],
                    None if su == NONE else SUBTYPE_NAMES[su], n))
    return sorted(out, key=lambda item: -item[3])


MIN_IMAGE_SIZE = 16
"""Smallest height and width (pixels) of a scene: below it the road, the side planes and the
objects have no room to be drawn."""


def make_scene(seed: int, height: int = CANONICAL_HEIGHT, width: int = CANONICAL_WIDTH) -> Scene:
    """Build the procedural driving scene number ``seed`` at ``height x width`` pixels.
    Taught in notebooks 01, 04 and 05.

    The same seed gives the same scene at any resolution (the layout does not depend on the
    pixel count), so a split can be regenerated larger or smaller.

    Raises
    ------
    ValueError
        If ``seed`` is negative or not an integer, or the size is below 16 x 16 pixels.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if int(height) < MIN_IMAGE_SIZE or int(width) < MIN_IMAGE_SIZE:
        raise ValueError(f"image size must be at least {MIN_IMAGE_SIZE} x {MIN_IMAGE_SIZE} pixels, "
                         f"got {height} x {width}")
    return Scene(int(seed), int(height), int(width))


__all__ = ["CANONICAL_HEIGHT", "CANONICAL_WIDTH", "MIN_IMAGE_SIZE", "COLOUR_NAMES", "COLOUR_RGB", "SUBTYPE_NAMES",
           "TRAIN_SEEDS", "TEST_SEEDS", "TEACHER_SEEDS", "Scene", "SceneObject", "describe", "make_scene"]
