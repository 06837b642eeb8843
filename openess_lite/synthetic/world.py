"""A procedural driving world: perspective road scenes with the 11 DSEC-Semantic classes.

Why one file of ~950 lines: the world is one renderer whose parts (ground, side planes,
billboards, their colours and sub-types, the camera) share the same constants and scene state;
split, every part would import every other.

Why a synthetic world? The kit must run offline on a laptop, yet OpenESS needs aligned
frames, events and dense labels. This module draws them: a camera drives forward along a
(possibly curved) road; the scene is made of

* a **ground plane**: road (lane marks), curbs and sidewalks, grass beyond;
* **side planes** parallel to the road on each side, a front row (building, wall, fence,
  hedge, or nothing) and a back row (building, forest, or nothing) seen through the gaps;
* **billboards** standing on the ground, facing the camera: cars / vans / trucks / buses
  (parked, same-direction, oncoming), pedestrians (walking along or across, legs swinging),
  poles and street lamps, traffic signs on posts and on overhead gantries, trees;
* a **sky** (and sometimes a distant skyline of buildings at the horizon).

Every pixel gets a *material*; a material carries an RGB albedo, a class id, a colour
attribute and a sub-type. Rendering is therefore "which material is nearest at this pixel,
and how bright is it": three small arrays (material id, brightness, depth) are filled layer by
layer with a depth test, and the four output maps are one table lookup each at the end. It is
all vectorised numpy: a 160 x 112 frame takes a few milliseconds.

Geometry (units: metres, pixels, seconds). The camera sits ``cam_height`` above the ground,
looking along the road, rolled by ``roll`` and pitched so the horizon is at row ``horizon``.
In the *level* frame (roll removed) a pixel has horizontal offset ``a`` and vertical offset
``b`` below the horizon; a ground point at depth ``Z`` appears at ``b = f * cam_height / Z``,
and a point ``X`` metres to the right at ``a = f * X / Z``. The road centre at depth ``Z`` is
``X = -x_cam + yaw * Z + curvature * Z**2 / 2`` (a parabola: a curve seen from the car).

Public names: :func:`make_scene`, :class:`Scene` (``render(t_s)``, ``objects``,
``duration_s``), :func:`describe` (what a frame or crop shows, for captions), :data:`COLOUR_NAMES`, :data:`SUBTYPE_NAMES`, the disjoint seed ranges
:data:`TRAIN_SEEDS`, :data:`TEST_SEEDS`, :data:`TEACHER_SEEDS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..datasets.labels import DSEC11_NAMES

CANONICAL_HEIGHT, CANONICAL_WIDTH = 112, 160
"""Resolution of the bundled split (DSEC's 640 x 480 event camera at 1/4, less its 40 cropped rows' aspect)."""

# DSEC-Semantic 11-class ids (openess_lite.datasets.labels.DSEC11_NAMES)
BACKGROUND, BUILDING, FENCE, PERSON, POLE, ROAD, SIDEWALK, VEGETATION, CAR, WALL, SIGN = range(11)
assert DSEC11_NAMES[PERSON] == "person" and DSEC11_NAMES[SIGN] == "traffic-sign"

NONE = 255  # "no attribute" in the colour and subtype maps

COLOUR_NAMES = ("red", "blue", "white", "black", "silver", "yellow", "green", "orange", "grey", "brown")
"""Colour attributes (for adjective prompts such as "a red car"); ids index this tuple."""

# Albedos in linear RGB [0, 1]; each object jitters its own slightly.
COLOUR_RGB = np.array([
    [0.72, 0.07, 0.06], [0.07, 0.18, 0.68], [0.88, 0.88, 0.86], [0.05, 0.05, 0.06],
    [0.58, 0.60, 0.63], [0.90, 0.76, 0.08], [0.10, 0.50, 0.14], [0.93, 0.42, 0.05],
    [0.38, 0.38, 0.40], [0.42, 0.26, 0.12]], np.float32)

SUBTYPE_NAMES = ("car", "van", "truck", "bus", "tree", "hedge", "grass", "adult", "child",
                 "street lamp", "round sign", "warning sign", "stop sign", "direction sign")
"""Sub-types (for fine-grained prompts such as "a van" or "a hedge"); ids index this tuple."""

TRAIN_SEEDS = range(0, 100_000)
"""Scene seeds of the training split (the bundled train.h5 uses the first ones)."""
TEST_SEEDS = range(100_000, 200_000)
"""Scene seeds of the test split: never rendered for training anything, the teacher included."""
TEACHER_SEEDS = range(1_000_000, 2_000_000)
"""Scene seeds reserved for training the bundled CLIP teachers (disjoint from both splits)."""

_C = {name: i for i, name in enumerate(COLOUR_NAMES)}
_S = {name: i for i, name in enumerate(SUBTYPE_NAMES)}
_VEHICLE_SIZE = {"car": (1.8, 1.5), "van": (2.0, 2.3), "truck": (2.5, 3.4), "bus": (2.6, 3.2)}  # width, height (m)
_NOISE = 64  # side of the per-scene noise tile (a power of two: indices wrap with & (N-1))


@dataclass
class SceneObject:
    """One thing in the scene, for captions and for drawing.

    ``class_name`` is a DSEC-11 name; ``colour`` and ``subtype`` are names from
    :data:`COLOUR_NAMES` / :data:`SUBTYPE_NAMES` or ``None``. Billboards also carry their
    position: ``s0`` (m along the road at t = 0), ``x`` (m right of the road centre),
    speeds ``vs`` / ``vx`` (m/s), size ``width`` / ``height`` and ``elevation`` (m above ground).
    """
    class_name: str
    colour: str | None = None
    subtype: str | None = None
    shape: str = ""
    s0: float = 0.0
    x: float = 0.0
    vs: float = 0.0
    vx: float = 0.0
    width: float = 0.0
    height: float = 0.0
    elevation: float = 0.0
    phase: float = 0.0
    mats: dict = field(default_factory=dict, repr=False)

    def position(self, t_s: float) -> tuple[float, float]:
        """(along-road s, lateral x) in metres at time ``t_s``."""
        return self.s0 + self.vs * t_s, self.x + self.vx * t_s


@dataclass
class SidePlane:
    """A row of segments on a plane parallel to the road, ``offset`` m from its centre (signed)."""
    offset: float
    starts: np.ndarray      # (K,) segment start s (m), increasing; segment k covers [starts[k], starts[k+1])
    kinds: np.ndarray       # (K,) int: 0 none, 1 building, 2 wall, 3 fence, 4 hedge, 5 forest
    heights: np.ndarray     # (K,) m
    mat: np.ndarray         # (K,) base material id
    mat2: np.ndarray        # (K,) second material id (windows, slats, darker leaves)
    window: np.ndarray      # (K, 2) window pitch along s and floor height (m)
    bright: float           # lighting of this side


class Scene:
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
        self.seed, self.height, self.width = int(seed), int(height), int(width)
        self._rng = np.random.default_rng([self.seed, 20261213])
        self._mat_rgb, self._mat_cls, self._mat_col, self._mat_sub = [], [], [], []
        self._mat_index: dict = {}
        self.objects: list[SceneObject] = []
        self.billboards: list[SceneObject] = []
        self.planes: list[SidePlane] = []
        self._draw_layout()
        self._draw_appearance()
        self._draw_sides()
        self._draw_billboards()
        self._finish()

    # ------------------------------------------------------------------ construction
    def material(self, rgb, cls: int, colour: int = NONE, subtype: int = NONE) -> int:
        """Id of a material (albedo, class, colour id, subtype id), created on first use."""
        rgb = tuple(float(np.clip(c, 0.0, 1.0)) for c in rgb)
        key = (rgb, int(cls), int(colour), int(subtype))
        if key not in self._mat_index:
            self._mat_index[key] = len(self._mat_rgb)
            self._mat_rgb.append(rgb)
            self._mat_cls.append(cls)
            self._mat_col.append(colour)
            self._mat_sub.append(subtype)
        return self._mat_index[key]

    def _jitter(self, rgb, amount=0.06):
        rgb = np.asarray(rgb, np.float32)
        return np.clip(rgb * (1 + self._rng.uniform(-amount, amount, 3)), 0, 1)

    def _draw_layout(self):
        r, H, W = self._rng, self.height, self.width
        lanes = int(r.choice([2, 2, 3, 4]))
        lane_w = r.uniform(2.8, 3.6)
        p = dict(
            focal=W * r.uniform(0.55, 0.8),                 # px; horizontal FOV about 64-84 deg
            horizon=H * r.uniform(0.26, 0.58),              # row of the horizon at the image centre
            roll=math.radians(r.uniform(-7, 7)),
            cam_height=r.uniform(1.2, 1.9),
            speed=r.uniform(7.0, 16.0),                     # ego speed, m/s
            lanes=lanes, lane_w=lane_w, road_half=lanes * lane_w / 2,
            sidewalk=r.uniform(1.8, 4.5),
            yaw=r.uniform(-0.06, 0.06),
            curvature=float(r.choice([0.0, 1.0])) * r.uniform(-1 / 70, 1 / 70),
            bob_amp=r.uniform(0.2, 1.0), bob_hz=r.uniform(1.0, 2.2),   # pitch bobbing, px
            two_way=bool(r.random() < 0.7),
            duration_s=4.0,
        )
        # the camera drives in a lane of its own direction (the right half on a two-way road)
        lane_lo = lanes // 2 if p["two_way"] else 0
        lane = int(r.integers(lane_lo, lanes))
        p["x_cam"] = -p["road_half"] + (lane + 0.5) * lane_w + r.uniform(-0.4, 0.4)
        p["x_drift"] = r.uniform(-0.15, 0.15)                 # slow lateral drift, m/s
        p["length"] = p["speed"] * p["duration_s"] + 160.0  # road built ahead of the camera
        self.params = p
        self.duration_s = p["duration_s"]

    def _draw_appearance(self):
        r = self._rng
        p = self.params
        tint = r.uniform(0.9, 1.1, 3)
        p["exposure"] = r.uniform(0.65, 1.2)
        p["tint"] = tint / tint.mean()
        sunny = r.random() < 0.6
        p["side_bright"] = (r.uniform(0.55, 1.0), r.uniform(0.55, 1.0)) if sunny else (0.75, 0.75)
        # noise tile: a few octaves of smoothed uniform noise, mean 1
        tile = np.zeros((_NOISE, _NOISE), np.float32)
        for k, amp in ((4, 0.5), (8, 0.3), (16, 0.2), (64, 0.15)):
            coarse = r.uniform(-1, 1, (k, k)).astype(np.float32)
            rep = _NOISE // k
            tile += amp * np.kron(coarse, np.ones((rep, rep), np.float32))
        self._noise = 1.0 + 0.18 * tile / np.abs(tile).max()
        asphalt = r.uniform(0.16, 0.32)
        self.m_sky = self.material(self._jitter([0.45, 0.62, 0.9] if sunny else [0.7, 0.72, 0.75], 0.1), BACKGROUND)
        self.m_road = self.material(self._jitter([asphalt] * 3, 0.05), ROAD)
        self.m_mark = self.material([0.85, 0.85, 0.82] if r.random() < 0.8 else [0.9, 0.75, 0.15], ROAD)
        sw = r.uniform(0.45, 0.7)
        self.m_sidewalk = self.material(self._jitter([sw, sw * 0.97, sw * 0.93], 0.08), SIDEWALK)
        self.m_curb = self.material([min(1, sw * 1.25)] * 3, SIDEWALK)
        self.m_grass = self.material(self._jitter([0.18, 0.42, 0.1], 0.15), VEGETATION, _C["green"], _S["grass"])
        self.m_skyline = self.material(self._jitter([0.5, 0.52, 0.58], 0.1), BUILDING)
        p["skyline"] = bool(r.random() < 0.5)
        if p["skyline"]:
            # distant blocks along the horizon: column-wise heights in degrees of elevation
            n = 24
            self._skyline_edges = np.sort(r.uniform(-1.2, 1.2, n))
            self._skyline_h = r.uniform(0.0, 0.12, n + 1) * (r.random(n + 1) < 0.8)
        self.objects.append(SceneObject("road"))
        self.objects.append(SceneObject("sidewalk"))
        self.objects.append(SceneObject("background"))

    # side planes -----------------------------------------------------------
    def _building_mat(self):
        r = self._rng
        name = r.choice(["white", "red", "yellow", "grey", "brown", "orange", "grey", "white"])
        col = _C[name]
        rgb = self._jitter(COLOUR_RGB[col] * (0.8 if name == "white" else 1.0), 0.1)
        m = self.material(rgb, BUILDING, col)
        glass = self._jitter([0.12, 0.16, 0.22] if r.random() < 0.6 else [0.55, 0.62, 0.7], 0.1)
        return m, self.material(glass, BUILDING, col), name

    def _segments(self, side: int, row: str) -> SidePlane:
        """Segments of one side row: ``'back'`` (far), ``'front'`` (behind the sidewalk), ``'curb'`` (railings)."""
        r, p = self._rng, self.params
        edge = p["road_half"] + p["sidewalk"]
        offset = {"front": edge + r.uniform(0.0, 3.0), "back": edge + r.uniform(8.0, 25.0),
                  "curb": p["road_half"] + 0.15}[row]
        front = row == "front"
        style = r.choice(["city", "suburb", "park", "open"], p=[0.4, 0.3, 0.2, 0.1])
        if row == "curb":
            share = r.uniform(0.2, 0.7)
            choices = ([3, 0], [share, 1 - share])
        elif front:
            choices = {"city": ([1, 2, 3, 0], [0.55, 0.25, 0.12, 0.08]),
                       "suburb": ([1, 2, 3, 4, 0], [0.2, 0.35, 0.2, 0.15, 0.1]),
                       "park": ([3, 4, 0, 2], [0.3, 0.25, 0.2, 0.25]),
                       "open": ([0, 3, 4], [0.5, 0.3, 0.2])}[style]
        else:
            choices = {"city": ([1, 5, 0], [0.8, 0.1, 0.1]),
                       "suburb": ([1, 5, 0], [0.5, 0.35, 0.15]),
                       "park": ([5, 1, 0], [0.7, 0.15, 0.15]),
                       "open": ([5, 0, 1], [0.4, 0.5, 0.1])}[style]
        starts, kinds, heights, mats, mats2, windows = [], [], [], [], [], []
        s = -30.0
        while s < p["length"]:
            kind = int(r.choice(choices[0], p=choices[1]))
            starts.append(s)
            kinds.append(kind)
            win = (r.uniform(1.8, 3.5), r.uniform(2.8, 3.6))
            if kind == 1:
                h = r.uniform(5, 14) if front else r.uniform(8, 35)
                m, m2, name = self._building_mat()
                self.objects.append(SceneObject("building", name))
                length = r.uniform(8, 35)
            elif kind == 2:
                h = r.uniform(0.8, 3.0)
                name = r.choice(["grey", "white", "brown", "red"])
                m = self.material(self._jitter(COLOUR_RGB[_C[name]] * 0.85, 0.08), WALL, _C[name])
                m2 = self.material(self._jitter(COLOUR_RGB[_C[name]] * 0.6, 0.08), WALL, _C[name])
                self.objects.append(SceneObject("wall", name))
                length = r.uniform(6, 30)
            elif kind == 3:
                h = r.uniform(0.9, 1.3) if row == "curb" else r.uniform(1.0, 2.2)
                name = r.choice(["white", "green", "black", "brown", "silver"])
                m = self.material(self._jitter(COLOUR_RGB[_C[name]], 0.08), FENCE, _C[name])
                m2 = m
                self.objects.append(SceneObject("fence", name))
                length = r.uniform(6, 30)
            elif kind == 4:
                h = r.uniform(0.7, 2.0)
                m = self.material(self._jitter([0.12, 0.35, 0.08], 0.15), VEGETATION, _C["green"], _S["hedge"])
                m2 = self.material(self._jitter([0.07, 0.22, 0.05], 0.15), VEGETATION, _C["green"], _S["hedge"])
                self.objects.append(SceneObject("vegetation", "green", "hedge"))
                length = r.uniform(5, 25)
            elif kind == 5:
                h = r.uniform(6, 16)
                m = self.material(self._jitter([0.1, 0.3, 0.08], 0.2), VEGETATION, _C["green"], _S["tree"])
                m2 = self.material(self._jitter([0.05, 0.18, 0.04], 0.2), VEGETATION, _C["green"], _S["tree"])
                self.objects.append(SceneObject("vegetation", "green", "tree"))
                length = r.uniform(10, 40)
            else:
                h, m, m2 = 0.0, 0, 0
                length = r.uniform(4, 20)
            heights.append(h)
            mats.append(m)
            mats2.append(m2)
            windows.append(win)
            s += length
        return SidePlane(offset=side * offset, starts=np.asarray(starts, np.float32),
                         kinds=np.asarray(kinds, np.int8), heights=np.asarray(heights, np.float32),
                         mat=np.asarray(mats, np.int32), mat2=np.asarray(mats2, np.int32),
                         window=np.asarray(windows, np.float32),
                         bright=float(self.params["side_bright"][0 if side < 0 else 1]))

    def _draw_sides(self):
        for side in (-1, 1):
            self.planes += [self._segments(side, "back"), self._segments(side, "front")]
            if self._rng.random() < 0.3:  # railings along the curb on some streets
                self.planes.append(self._segments(side, "curb"))

    # billboards ------------------------------------------------------------
    def _add(self, obj: SceneObject):
        self.billboards.append(obj)
        self.objects.append(obj)

    def _vehicle(self, s0, x, vs, subtype=None):
        r = self._rng
        subtype = subtype or str(r.choice(["car", "car", "car", "van", "truck", "bus"]))
        colour = str(r.choice(COLOUR_NAMES[:8]))
        w, h = _VEHICLE_SIZE[subtype]
        col, sub = _C[colour], _S[subtype]
        body = self._jitter(COLOUR_RGB[col], 0.05)
        mats = {"body": self.material(body, CAR, col, sub),
                "glass": self.material(self._jitter([0.08, 0.1, 0.13], 0.2), CAR, col, sub),
                "wheel": self.material([0.03, 0.03, 0.03], CAR, col, sub),
                "light": self.material([0.85, 0.05, 0.03] if vs >= 0 else [0.95, 0.92, 0.75], CAR, col, sub),
                "plate": self.material([0.9, 0.9, 0.85], CAR, col, sub)}
        self._add(SceneObject("car", colour, subtype, shape=subtype, s0=s0, x=x, vs=vs,
                              width=w * r.uniform(0.95, 1.05), height=h * r.uniform(0.95, 1.05), mats=mats))

    def _person(self, s0, x, vs, vx):
        r = self._rng
        subtype = "child" if r.random() < 0.2 else "adult"
        colour = str(r.choice(COLOUR_NAMES))
        col, sub = _C[colour], _S[subtype]
        h = r.uniform(1.0, 1.3) if subtype == "child" else r.uniform(1.6, 1.95)
        skin = r.choice([[0.85, 0.65, 0.5], [0.6, 0.42, 0.3], [0.35, 0.22, 0.15]])
        mats = {"shirt": self.material(self._jitter(COLOUR_RGB[col], 0.06), PERSON, col, sub),
                "skin": self.material(self._jitter(skin, 0.05), PERSON, col, sub),
                "hair": self.material(self._jitter([0.1, 0.07, 0.04], 0.3), PERSON, col, sub),
                "pants": self.material(self._jitter(r.choice([[0.1, 0.12, 0.25], [0.15, 0.15, 0.15],
                                                              [0.45, 0.38, 0.28]]), 0.1), PERSON, col, sub)}
        moving = abs(vs) + abs(vx) > 0.1
        self._add(SceneObject("person", colour, subtype, shape="person", s0=s0, x=x, vs=vs, vx=vx,
                              width=h * 0.32, height=h, phase=r.uniform(0, 2 * np.pi) if moving else -1.0,
                              mats=mats))

    def _pole(self, s0, x, road_side):
        r = self._rng
        colour = str(r.choice(["grey", "black", "silver", "green"]))
        col = _C[colour]
        lamp = r.random() < 0.6
        h = r.uniform(5.0, 9.0)
        w = r.uniform(0.25, 0.45)
        m = self.material(self._jitter(COLOUR_RGB[col] * 0.9, 0.08), POLE, col, _S["street lamp"] if lamp else NONE)
        self._add(SceneObject("pole", colour, "street lamp" if lamp else None, shape="pole", s0=s0, x=x,
                              width=w, height=h, mats={"m": m}))
        if lamp:  # the arm reaching over the road, drawn as a second thin billboard
            arm = r.uniform(1.2, 2.5)
            self.billboards.append(SceneObject("pole", colour, "street lamp", shape="arm", s0=s0,
                                               x=x - road_side * arm / 2, width=arm, height=0.18,
                                               elevation=h - 0.35, mats={"m": m}))
        if r.random() < 0.3:  # a sign fixed to the pole
            self._sign(s0 - 0.05, x, elevation=r.uniform(2.4, 3.6), post=False)

    def _sign(self, s0, x, elevation=None, gantry=False, post=True):
        r = self._rng
        if gantry:
            kind, colour = "direction sign", str(r.choice(["blue", "green"]))
        else:
            kind = str(r.choice(["round sign", "warning sign", "stop sign", "direction sign"]))
            colour = {"round sign": str(r.choice(["red", "blue"])), "warning sign": str(r.choice(["red", "yellow"])),
                      "stop sign": "red", "direction sign": str(r.choice(["blue", "green", "yellow"]))}[kind]
        col, sub = _C[colour], _S[kind]
        mats = {"face": self.material(self._jitter(COLOUR_RGB[col], 0.05), SIGN, col, sub),
                "inner": self.material([0.92, 0.92, 0.9], SIGN, col, sub),
                "back": self.material([0.5, 0.5, 0.52], SIGN, col, sub)}
        if gantry:
            w, h = r.uniform(3.0, 6.0), r.uniform(1.4, 2.4)
            elevation = r.uniform(4.8, 6.0)
        else:
            size = r.uniform(0.9, 1.5)  # larger than real signs (0.6-0.9 m) so a small model can learn them
            w, h = (size * r.uniform(1.2, 1.8), size) if kind == "direction sign" else (size, size)
            elevation = r.uniform(1.8, 2.8) if elevation is None else elevation
        self._add(SceneObject("traffic-sign", colour, kind, shape=kind, s0=s0, x=x, width=w, height=h,
                              elevation=elevation, mats=mats))
        post_colour = "grey"
        post = self.material(self._jitter(COLOUR_RGB[_C[post_colour]], 0.1), POLE, _C[post_colour])
        rh = self.params["road_half"]
        posts = ([x] if post else []) if not gantry else [-rh - 0.4, rh + 0.4]  # gantry posts off the road
        for px in posts:
            self._add(SceneObject("pole", post_colour, None, shape="pole", s0=s0 + 0.05, x=px,
                                  width=r.uniform(0.12, 0.22) if not gantry else 0.3,
                                  height=elevation + (h if gantry else 0.1), mats={"m": post}))
        if gantry:  # the beam holding the sign
            self.billboards.append(SceneObject("pole", post_colour, None, shape="arm", s0=s0 + 0.05, x=0.0,
                                               width=2 * rh + 0.8, height=0.25, elevation=elevation + h * 0.75,
                                               mats={"m": post}))

    def _tree(self, s0, x):
        r = self._rng
        autumn = r.random() < 0.15
        colour = str(r.choice(["orange", "yellow"])) if autumn else "green"
        leaf = self._jitter(COLOUR_RGB[_C[colour]] * (0.5 if not autumn else 0.7), 0.2)
        mats = {"leaf": self.material(leaf, VEGETATION, _C[colour], _S["tree"]),
                "dark": self.material(leaf * 0.6, VEGETATION, _C[colour], _S["tree"]),
                "trunk": self.material(self._jitter([0.25, 0.17, 0.1], 0.2), VEGETATION, _C[colour], _S["tree"])}
        h = r.uniform(4.0, 9.0)
        self._add(SceneObject("vegetation", colour, "tree", shape="tree", s0=s0, x=x,
                              width=h * r.uniform(0.5, 0.8), height=h, phase=r.uniform(0, 2 * np.pi), mats=mats))

    def _draw_billboards(self):
        r, p = self._rng, self.params
        L, rh, sw = p["length"], p["road_half"], p["sidewalk"]
        lane_w, lanes = p["lane_w"], p["lanes"]
        # poles and street lamps: regular spacing along the road edges
        for side in (-1, 1):
            if r.random() < 0.85:
                spacing = r.uniform(8, 22)
                for s in np.arange(r.uniform(2, spacing), L, spacing):
                    self._pole(s + r.uniform(-1, 1), side * (rh + r.uniform(0.3, 0.9)), side)
        # traffic signs: frequent, close to the road, either side
        s = r.uniform(2, 10)
        while s < L:
            side = 1 if r.random() < 0.7 else -1
            self._sign(s, side * (rh + r.uniform(0.3, min(1.2, sw))))
            s += r.uniform(6, 18)
        if r.random() < 0.5:
            for s in r.uniform(15, L, int(r.integers(1, 4))):
                self._sign(s, r.uniform(-rh / 2, rh / 2), gantry=True)
        # trees along sidewalks
        for side in (-1, 1):
            if r.random() < 0.6:
                spacing = r.uniform(7, 16)
                for s in np.arange(r.uniform(0, spacing), L, spacing):
                    self._tree(s + r.uniform(-2, 2), side * (rh + sw * r.uniform(0.5, 1.0)))
        # pedestrians: along the sidewalks (walking or standing) and crossing the road
        for side in (-1, 1):
            spacing = r.uniform(3, 8)
            for s in np.arange(r.uniform(0, spacing), L, spacing):
                vs = r.choice([-1, 1]) * r.uniform(0.9, 1.8) if r.random() < 0.8 else 0.0
                for _ in range(1 if r.random() < 0.7 else int(r.integers(2, 4))):  # sometimes a group
                    self._person(s + r.uniform(-1, 1), side * (rh + sw * r.uniform(0.15, 0.9)), vs, 0.0)
        n_cross = int(r.integers(1, 6))
        for _ in range(n_cross):
            # timed so the crosser is on the road ahead of the camera when it passes
            # ... and out of the camera's path by the time the camera gets there
            t_cross = r.uniform(0.3, p["duration_s"])
            z_ahead = r.uniform(6, 20)
            vx = r.choice([-1, 1]) * r.uniform(1.0, 1.8)
            t_reach = t_cross + z_ahead / p["speed"]
            x_reach = p["x_cam"] + p["x_drift"] * t_reach + np.sign(vx) * r.uniform(2.0, 4.0)
            x0 = x_reach - vx * t_reach  # lateral position at t = 0
            self._person(p["speed"] * t_cross + z_ahead, x0, 0.0, vx)
        # vehicles: parked at the edges, driving along in the camera's direction, oncoming
        for side in (-1, 1):
            x_park = side * (rh - 0.2)  # parked along the curb
            clear = abs(x_park - p["x_cam"]) > 1.6 + abs(p["x_drift"]) * p["duration_s"]
            if clear and r.random() < 0.6:  # (never in the camera's own lane)
                spacing = r.uniform(6, 15)
                for s in np.arange(r.uniform(0, spacing), L, spacing):
                    if r.random() < 0.6:
                        self._vehicle(s, x_park, 0.0)
        lane_lo = lanes // 2 if p["two_way"] else 0
        if r.random() < 0.5:  # a vehicle the camera follows, close ahead in its own lane
            self._vehicle(r.uniform(7, 22), p["x_cam"] + r.uniform(-0.4, 0.4), p["speed"] + r.uniform(0.0, 1.0))
        for lane in range(lane_lo, lanes):
            for _ in range(int(r.integers(2, 6))):
                x = -rh + (lane + 0.5) * lane_w + r.uniform(-0.3, 0.3)
                if abs(x - p["x_cam"]) < lane_w:
                    # the camera's own lane: a car ahead that the camera never runs into
                    self._vehicle(r.uniform(9, 60), x, p["speed"] + r.uniform(-0.5, 3))
                else:  # neighbouring lanes: mostly close ahead, so they are seen large
                    self._vehicle(r.uniform(4, 50) if r.random() < 0.7 else r.uniform(4, L), x,
                                  p["speed"] + r.uniform(-5, 3))
        if p["two_way"]:
            for lane in range(0, lanes // 2):
                for _ in range(int(r.integers(2, 7))):
                    x = -rh + (lane + 0.5) * lane_w + r.uniform(-0.3, 0.3)
                    self._vehicle(r.uniform(20, L + 100), x, -r.uniform(6, 15))

    def _finish(self):
        self._mat_rgb = np.asarray(self._mat_rgb, np.float32)
        self._mat_cls = np.asarray(self._mat_cls, np.uint8)
        self._mat_col = np.asarray(self._mat_col, np.uint8)
        self._mat_sub = np.asarray(self._mat_sub, np.uint8)
        p = self.params
        self._light = (p["exposure"] * p["tint"]).astype(np.float32)
        self._build_canvas()
        self._pack_billboards()

    def _build_canvas(self):
        """The level-frame canvas (roll removed) and the map from image pixels into it.

        Rendering happens on an upright canvas where the horizon is a row and every vertical
        edge is a column, so most geometry is a row vector times a column vector. The image
        is then one nearest-neighbour gather from the canvas (``self._gather``): that is how
        camera roll costs nothing per frame.
        """
        p, H, W = self.params, self.height, self.width
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        cx, cy = (W - 1) / 2, (H - 1) / 2
        cr, sr = math.cos(p["roll"]), math.sin(p["roll"])
        du, dv = u - cx, v - cy
        a = cr * du + sr * dv                        # px right of the image centre, level frame
        b = -sr * du + cr * dv + (cy - p["horizon"])  # px below the horizon, level frame
        a0, b0 = a.min(), b.min()
        ai, bi = np.rint(a - a0).astype(np.int64), np.rint(b - b0).astype(np.int64)
        Wc, Hc = int(ai.max()) + 1, int(bi.max()) + 1
        self._canvas_a = (a0 + np.arange(Wc)).astype(np.float32)[None, :]   # (1, Wc)
        self._canvas_b = (b0 + np.arange(Hc)).astype(np.float32)[:, None]   # (Hc, 1)
        self._gather = (bi * Wc + ai).ravel()
        self._canvas_shape = (Hc, Wc)

    def _pack_billboards(self):
        bb = self.billboards
        self._bb = {k: np.array([getattr(o, k) for o in bb], np.float64)
                    for k in ("s0", "x", "vs", "vx", "width", "height", "elevation")}
        self._bb_plain = np.array([o.shape in ("pole", "arm") for o in bb], bool)
        self._bb_main = np.array([o.mats[_MAIN_PART[o.shape]] for o in bb], np.float64)

    # ------------------------------------------------------------------ rendering
    def _road_centre(self, Z, x_cam):
        p = self.params
        return -x_cam + p["yaw"] * Z + 0.5 * p["curvature"] * Z * Z

    def _tex(self, i, j):
        """Noise-tile lookup at integer-scaled world coordinates (wraps around)."""
        n = _NOISE - 1
        return self._noise[np.asarray(i).astype(np.int32) & n, np.asarray(j).astype(np.int32) & n]

    def _render_sky(self, a, b, c):
        p = self.params
        elev = np.clip(-b / self.height * 2, 0, 1)
        c["bright"][...] = 1.05 - 0.35 * elev
        if p["skyline"]:
            ang = a / p["focal"]
            hgt = self._skyline_h[np.searchsorted(self._skyline_edges, ang)]
            city = (b <= 0.05) & (-b / p["focal"] < hgt)
            c["mat"][city] = self.m_skyline
            c["bright"][city] = np.broadcast_to(0.85 + 0.1 * np.sin(ang * 40), city.shape)[city]
            c["depth"][city] = 2000.0

    def _render_ground(self, a, b, s_ego, x_cam, c):
        p = self.params
        f, h = p["focal"], p["cam_height"]
        r0 = int(np.searchsorted(b[:, 0], 0.05, side="right"))  # first row below the horizon
        if r0 >= b.shape[0]:
            return
        bz = b[r0:]
        Z = f * h / bz                                 # (R, 1) depth of each ground row
        s = s_ego + Z
        xr = a * (Z / f) - self._road_centre(Z, x_cam)  # (R, Wc) metres right of the road centre
        ax = np.abs(xr)
        rh, lane_w, sw = p["road_half"], p["lane_w"], p["sidewalk"]
        # lane marks: dashed between lanes, solid near the road edges; faded out far away
        m = (xr + rh) * (1.0 / lane_w)
        k = np.rint(m)
        dash_row = (np.mod(s, 9.0) < 3.5) & (Z < 45)
        dashed = (np.abs(m - k) < 0.08 / lane_w) & (k >= 1) & (k <= p["lanes"] - 1) & dash_row
        edge = (np.abs(ax - (rh - 0.3)) < 0.08) & (Z < 45)
        road = np.where(dashed | edge, self.m_mark, self.m_road)
        g = np.where(ax < rh, road, np.where(ax < rh + 0.25, self.m_curb,
                                             np.where(ax < rh + sw, self.m_sidewalk, self.m_grass)))
        tex = self._tex(s * 6, xr * 6)
        slab_row = np.mod(s, 1.2) < 0.06
        slabs = slab_row & (g == self.m_sidewalk)
        c["mat"][r0:] = g
        c["bright"][r0:] = np.where(slabs, 0.7, 0.95) * tex
        c["depth"][r0:] = Z

    def _plane_depth(self, plane, a, x_cam):
        """Depth (1, Wc) at which each canvas column's ray meets ``plane`` (inf: never)."""
        p = self.params
        f, k = p["focal"], 0.5 * p["curvature"]
        # the plane is where X = road_centre(Z) + offset, and the ray has X = a Z / f:
        #   k Z^2 + (yaw - a/f) Z + (offset - x_cam) = 0; take the nearest positive root
        B = (p["yaw"] - a / f).astype(np.float64)
        C = plane.offset - x_cam
        with np.errstate(divide="ignore", invalid="ignore"):
            if abs(k) < 1e-9:
                Z = -C / B
            else:
                disc = B * B - 4 * k * C
                sq = np.sqrt(np.maximum(disc, 0))
                q = -0.5 * (B + np.copysign(sq, B))
                r1, r2 = q / k, C / q
                r1 = np.where(r1 > 0, r1, np.inf)
                r2 = np.where(r2 > 0, r2, np.inf)
                Z = np.where(disc >= 0, np.minimum(r1, r2), np.inf)
        return np.where(np.isfinite(Z) & (Z > 0.3) & (Z < 400), Z, np.inf)

    def _render_plane(self, plane, a, b, s_ego, x_cam, c):
        p = self.params
        f, h = p["focal"], p["cam_height"]
        Z = self._plane_depth(plane, a, x_cam)[0]
        s = s_ego + np.where(np.isfinite(Z), Z, 0.0)
        seg = np.clip(np.searchsorted(plane.starts, s, side="right") - 1, 0, len(plane.starts) - 1)
        kind = plane.kinds[seg]
        top = plane.heights[seg].astype(np.float64)
        wavy = kind >= 4  # irregular tops for hedges and forests
        top = np.where(wavy, top * (1 + 0.08 * np.sin(s * 1.3) + 0.06 * np.sin(s * 3.1 + 1.0)), top)
        cols = np.flatnonzero(np.isfinite(Z) & (kind > 0))
        if len(cols) == 0:
            return
        c0, c1 = int(cols[0]), int(cols[-1]) + 1
        Zc, sc, kc, tc, segc = Z[c0:c1], s[c0:c1], kind[c0:c1], top[c0:c1], seg[c0:c1]
        Zf = np.where(np.isfinite(Zc), Zc, 1e4)
        # rows that can show the plane: between its top and the ground line
        bcol = b[:, 0]
        b_hi = np.max(f * h / Zf)
        b_lo = np.min(f * (h - tc) / Zf)
        r0, r1 = int(np.searchsorted(bcol, b_lo)), int(np.searchsorted(bcol, b_hi, side="right"))
        if r0 >= r1:
            return
        y = h - b[r0:r1] * (Zf / f)                   # (R, C) height of the hit point (m)
        depth = c["depth"][r0:r1, c0:c1]
        hit = (y >= 0) & (y < tc) & (Zc < depth) & (kc > 0)
        if not hit.any():
            return
        ds = sc - plane.starts[segc]
        m = np.broadcast_to(plane.mat[segc], hit.shape)
        if (kc == 1).any():  # buildings: a grid of windows, some lit
            pitch, floor_h = plane.window[segc, 0], plane.window[segc, 1]
            wx = np.mod(ds, pitch) / pitch
            wcol = (kc == 1) & (wx > 0.25) & (wx < 0.75)
            wy = np.mod(y, floor_h) / floor_h
            window = wcol & (wy > 0.3) & (wy < 0.8) & (y > 1.0) & (y < tc - 0.6)
            m = np.where(window, plane.mat2[segc], m)
        if (kc == 2).any():  # walls: brick courses
            course = np.mod(y, 0.5) < 0.06
            joint = np.mod(ds + 0.6 * (np.mod(y, 1.0) < 0.5), 1.2) < 0.07
            m = np.where((kc == 2) & (course | joint), plane.mat2[segc], m)
        if (kc == 3).any():  # fences are see-through: only slats and rails are fence
            slat = (np.mod(ds, 0.3) < 0.09) | (np.abs(y - tc * 0.85) < 0.06) | (np.abs(y - tc * 0.3) < 0.06)
            hit &= (kc != 3) | slat
        if (kc >= 4).any():  # leaves: darker noise blobs
            leaves = (kc >= 4) & (self._tex(sc * 5, y * 5) < 0.98)
            m = np.where(leaves, plane.mat2[segc], m)
        light = plane.bright * self._tex(sc * 3 + 17, y * 3)
        mat = c["mat"][r0:r1, c0:c1]
        mat[hit] = m[hit]
        c["bright"][r0:r1, c0:c1][hit] = light[hit]
        depth[hit] = np.broadcast_to(Zc, hit.shape)[hit]

    def _visible_billboards(self, s_ego, x_cam, t_s, a, b):
        """Project every billboard at once (vectorised).

        Returns ``(boxes, shaped)``: ``boxes`` an (n, 6) array ``v0, v1, u0, u1, Z, material``
        of billboards drawn as plain rectangles (poles, and anything of a few pixels), and
        ``shaped`` a far-to-near list ``(Z, a_c, hw, b_top, b_bot, v0, v1, u0, u1, obj)`` of
        those drawn with their shape function.
        """
        p, q = self.params, self._bb
        f, h = p["focal"], p["cam_height"]
        if len(self.billboards) == 0:
            return np.zeros((0, 6)), []
        Z = q["s0"] + q["vs"] * t_s - s_ego
        ok = (Z > 0.8) & (Z < 100)
        Zs = np.where(ok, Z, 1.0)
        a_c = f * (self._road_centre(Zs, x_cam) + q["x"] + q["vx"] * t_s) / Zs
        hw = 0.5 * f * q["width"] / Zs
        b_bot = f * (h - q["elevation"]) / Zs
        b_top = f * (h - q["elevation"] - q["height"]) / Zs
        a0, b0 = float(a[0, 0]), float(b[0, 0])
        Hc, Wc = self._canvas_shape
        # canvas pixels whose centre lies inside the billboard
        u0 = np.maximum(0, np.ceil(a_c - hw - a0)).astype(np.int64)
        u1 = np.minimum(Wc, np.floor(a_c + hw - a0) + 1).astype(np.int64)
        v0 = np.maximum(0, np.ceil(b_top - b0)).astype(np.int64)
        v1 = np.minimum(Hc, np.floor(b_bot - b0) + 1).astype(np.int64)
        ok &= (u1 > u0) & (v1 > v0)
        plain = ok & (self._bb_plain | ((u1 - u0) * (v1 - v0) <= 12))
        boxes = np.stack([v0, v1, u0, u1, Z, self._bb_main], 1)[plain]
        idx = np.flatnonzero(ok & ~plain)
        idx = idx[np.argsort(-Z[idx], kind="stable")]  # far to near (the depth test decides too)
        shaped = [(Z[i], a_c[i], hw[i], b_top[i], b_bot[i], v0[i], v1[i], u0[i], u1[i], self.billboards[i])
                  for i in idx]
        return boxes, shaped

    def _render_billboards(self, a, b, s_ego, x_cam, t_s, c):
        boxes, shaped = self._visible_billboards(s_ego, x_cam, t_s, a, b)
        if len(boxes):
            self._splat_boxes(boxes, c)
        for Z, a_c, hw, b_top, b_bot, v0, v1, u0, u1, o in shaped:
            depth = c["depth"][v0:v1, u0:u1]
            ux = (a[:, u0:u1] - a_c) / hw                   # (1, w) -1 .. 1 across
            vy = (b[v0:v1] - b_top) / (b_bot - b_top)       # (h, 1) 0 top .. 1 bottom
            m, light = _SHAPES[o.shape](ux, vy, o, t_s)     # (h, w) material ids, -1 = none
            draw = (m >= 0) & (Z < depth)
            c["mat"][v0:v1, u0:u1][draw] = m[draw]
            c["bright"][v0:v1, u0:u1][draw] = light[draw] if np.ndim(light) else light
            depth[draw] = Z

    def _splat_boxes(self, boxes, c):
        """Draw rectangles ``(v0, v1, u0, u1, Z, material)`` with a depth test, vectorised.

        Every covered pixel becomes one candidate ``(pixel, Z, material)``; per pixel the
        nearest candidate wins if it is nearer than what the canvas already holds.
        """
        Wc = self._canvas_shape[1]
        v0, v1, u0, u1 = (boxes[:, k].astype(np.int64) for k in range(4))
        h, w = v1 - v0, u1 - u0
        n = h * w
        owner = np.repeat(np.arange(len(boxes)), n)
        k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)   # index inside its box
        rows = v0[owner] + k // w[owner]
        cols = u0[owner] + k % w[owner]
        pix = rows * Wc + cols
        Z = boxes[owner, 4]
        order = np.lexsort((Z, pix))                              # by pixel, nearest first
        pix, Z, owner = pix[order], Z[order], owner[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, Z, owner = pix[first], Z[first], owner[first]
        depth = c["depth"].reshape(-1)
        win = Z < depth[pix]
        pix, Z, owner = pix[win], Z[win], owner[win]
        depth[pix] = Z
        c["mat"].reshape(-1)[pix] = boxes[owner, 5].astype(np.int32)
        c["bright"].reshape(-1)[pix] = 1.0

    def render_canvas(self, t_s: float) -> dict:
        """Material id, brightness and depth on the level-frame canvas at ``t_s`` (see :meth:`render`)."""
        t_s = float(t_s)
        if math.isnan(t_s) or not (0.0 <= t_s <= self.duration_s + 1e-9):
            raise ValueError(f"t_s must lie in [0, duration_s={self.duration_s}] seconds, got {t_s}")
        p = self.params
        s_ego = p["speed"] * t_s
        x_cam = p["x_cam"] + p["x_drift"] * t_s
        bob = p["bob_amp"] * math.sin(2 * math.pi * p["bob_hz"] * t_s)
        a, b = self._canvas_a, self._canvas_b - np.float32(bob)
        c = {"mat": np.full(self._canvas_shape, self.m_sky, np.int32),
             "bright": np.ones(self._canvas_shape, np.float32),
             "depth": np.full(self._canvas_shape, np.inf, np.float32)}
        self._render_sky(a, b, c)
        self._render_ground(a, b, s_ego, x_cam, c)
        for plane in self.planes:
            self._render_plane(plane, a, b, s_ego, x_cam, c)
        self._render_billboards(a, b, s_ego, x_cam, t_s, c)
        return c

    def render(self, t_s: float, *, maps: bool = True) -> dict:
        """Draw the scene at time ``t_s`` (seconds from the start of the sequence).

        Parameters
        ----------
        t_s : float
            Time in seconds, ``0 <= t_s <= duration_s``.
        maps : bool
            ``False`` returns only ``intensity`` and ``rgb`` (what an event simulator needs
            between labelled frames), which is a little faster.

        Returns
        -------
        dict with
            ``rgb`` (H, W, 3) uint8, ``intensity`` (H, W) float32 linear luma in [0, 1] of the
            RGB before quantisation, ``labels`` (H, W) uint8 DSEC-11 class ids,
            ``colour`` (H, W) uint8 ids into :data:`COLOUR_NAMES` (255 = none),
            ``subtype`` (H, W) uint8 ids into :data:`SUBTYPE_NAMES` (255 = none),
            ``depth`` (H, W) float32 metres (sky: inf).
        """
        c = self.render_canvas(t_s)
        H, W = self.height, self.width
        mat = c["mat"].ravel()[self._gather].reshape(H, W)
        bright = c["bright"].ravel()[self._gather].reshape(H, W)
        rgb = self._mat_rgb[mat] * (bright[..., None] * self._light)
        np.clip(rgb, 0.0, 1.0, out=rgb)
        intensity = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
        out = {"rgb": (rgb * 255.0 + 0.5).astype(np.uint8), "intensity": intensity.astype(np.float32)}
        if maps:
            out.update(labels=self._mat_cls[mat], colour=self._mat_col[mat], subtype=self._mat_sub[mat],
                       depth=c["depth"].ravel()[self._gather].reshape(H, W))
        return out

    def __repr__(self) -> str:
        p = self.params
        return (f"Scene(seed={self.seed}, {self.width}x{self.height}, {len(self.billboards)} billboards, "
                f"horizon={p['horizon']:.0f}px, roll={math.degrees(p['roll']):.1f}deg, "
                f"curvature={p['curvature']:.4f}/m, speed={p['speed']:.1f} m/s)")


# ---------------------------------------------------------------------- billboard shapes
# Each shape maps normalised billboard coordinates (ux in [-1, 1] left to right, vy in [0, 1]
# top to bottom) to a material id per pixel (-1 = transparent) and a brightness.

def _shape_vehicle(ux, vy, o, t_s):
    M, ax = o.mats, np.abs(ux)
    if o.shape == "car":
        roof = 0.4
        cabin = (vy < roof) & (ax < 0.68 + 0.25 * vy / roof)
        body = (vy >= roof) & (vy < 0.85)
        glass = cabin & (vy > 0.08) & (ax < 0.6 + 0.25 * vy / roof - 0.06)
        lights = body & (vy > 0.45) & (vy < 0.56) & (ax > 0.74)
    else:
        cabin = np.zeros_like(ux, bool)
        body = vy < 0.87
        top = {"van": (0.08, 0.38), "truck": (0.55, 0.7), "bus": (0.1, 0.45)}[o.shape]
        glass = body & (vy > top[0]) & (vy < top[1]) & (ax < 0.86)
        if o.shape == "truck":
            glass &= (ax < 0.8)
        lights = body & (vy > 0.72) & (vy < 0.8) & (ax > 0.78)
    plate = body & (vy > 0.66) & (vy < 0.75) & (ax < 0.2)
    wheels = (vy >= 0.78) & (ax > 0.52) & (ax < 0.92)
    m = np.where(body | cabin, M["body"], -1)
    m = np.where(glass, M["glass"], m)
    m = np.where(lights, M["light"], m)
    m = np.where(plate, M["plate"], m)
    m = np.where(wheels, M["wheel"], m)
    return m, np.broadcast_to((1.05 - 0.3 * vy).astype(np.float32), m.shape)


def _shape_person(ux, vy, o, t_s):
    """Head, torso, swinging arms and legs (a stride of about 1.8 Hz); standing if phase < 0."""
    M = o.mats
    swing = 0.0 if o.phase < 0 else math.sin(o.phase + 2 * math.pi * 1.8 * t_s)
    head = (ux / 0.42) ** 2 + ((vy - 0.075) / 0.07) ** 2 < 1
    hair = head & (vy < 0.05)
    torso = (vy >= 0.14) & (vy < 0.52) & (np.abs(ux) < 0.6 - 0.15 * (vy - 0.14))
    arm_t = np.clip((vy - 0.15) / 0.33, 0, 1)
    arms = (vy >= 0.15) & (vy < 0.48) & (
        (np.abs(ux - 0.75 - 0.25 * swing * arm_t) < 0.15) | (np.abs(ux + 0.75 - 0.25 * swing * arm_t) < 0.15))
    leg_t = np.clip((vy - 0.5) / 0.5, 0, 1)
    left = np.abs(ux + 0.26 + 0.5 * swing * leg_t) < 0.2
    right = np.abs(ux - 0.26 - 0.5 * swing * leg_t) < 0.2
    legs = (vy >= 0.5) & (left | right)
    m = np.where(torso | arms, M["shirt"], -1)
    m = np.where(legs, M["pants"], m)
    m = np.where(head, np.where(hair, M["hair"], M["skin"]), m)
    return m, np.float32(0.95)


def _shape_pole(ux, vy, o, t_s):
    shape = (vy.shape[0], ux.shape[1])
    light = np.broadcast_to((1.0 - 0.25 * (ux > 0.2)).astype(np.float32), shape)
    return np.full(shape, o.mats["m"]), light


def _shape_sign(ux, vy, o, t_s):
    M = o.mats
    x, y = ux, 2 * vy - 1  # both -1 .. 1
    if o.shape == "round sign":
        r = np.hypot(x, y)
        inside = r <= 1
        inner = (r < 0.72) if o.colour == "red" else np.zeros_like(inside)
        bar = (r < 0.72) & (np.abs(y) < 0.18) & (o.colour == "blue") & (np.abs(x) < 0.55)
        m = np.where(inside, np.where(inner, M["inner"], M["face"]), -1)
        m = np.where(bar, M["inner"], m)
    elif o.shape == "warning sign":
        # upward triangle: apex at the top
        inside = (vy >= 0) & (np.abs(ux) <= vy)
        inner = (vy > 0.3) & (vy < 0.88) & (np.abs(ux) < vy - 0.28)
        m = np.where(inside, np.where(inner, M["inner"], M["face"]), -1)
    elif o.shape == "stop sign":
        inside = (np.abs(x) <= 1) & (np.abs(y) <= 1) & (np.abs(x) + np.abs(y) <= 1.45)
        text = (np.abs(y) < 0.2) & (np.abs(x) < 0.7) & (np.mod((x + 1) * 5, 1.0) < 0.6)
        m = np.where(inside, np.where(text, M["inner"], M["face"]), -1)
    else:  # direction sign: a rectangle with white stripes (text) and a border
        border = (np.abs(x) > 0.9) | (np.abs(y) > 0.85)
        stripes = (np.abs(x) < 0.7) & (np.mod((y + 1) * 2.5, 1.0) < 0.35) & (np.abs(y) < 0.7)
        m = np.where(border | stripes, M["inner"], M["face"])
    m = np.broadcast_to(m, (vy.shape[0], ux.shape[1]))
    return m, np.float32(1.05)


def _shape_tree(ux, vy, o, t_s):
    M = o.mats
    cy, ry = 0.36, 0.36
    dx, dy = ux, (vy - cy) / ry
    ang = np.arctan2(dy, dx)
    rad = 1.0 + 0.1 * np.sin(5 * ang + o.phase) + 0.07 * np.sin(9 * ang + 2 * o.phase)
    crown = dx * dx + dy * dy < rad * rad * 0.9
    trunk = (vy > 0.55) & (np.abs(ux) < 0.09)
    dark = crown & (np.sin(ux * 11 + o.phase) * np.sin(vy * 23) > 0.35)
    m = np.where(trunk, M["trunk"], -1)
    m = np.where(crown, np.where(dark, M["dark"], M["leaf"]), m)
    return m, np.float32(0.95)


_MAIN_PART = {"car": "body", "van": "body", "truck": "body", "bus": "body", "person": "shirt", "pole": "m",
              "arm": "m", "tree": "leaf", "round sign": "face", "warning sign": "face", "stop sign": "face",
              "direction sign": "face"}

_SHAPES = {"car": _shape_vehicle, "van": _shape_vehicle, "truck": _shape_vehicle, "bus": _shape_vehicle,
           "person": _shape_person, "pole": _shape_pole, "arm": _shape_pole, "tree": _shape_tree,
           "round sign": _shape_sign, "warning sign": _shape_sign, "stop sign": _shape_sign,
           "direction sign": _shape_sign}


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


def make_scene(seed: int, height: int = CANONICAL_HEIGHT, width: int = CANONICAL_WIDTH) -> Scene:
    """Build the procedural driving scene number ``seed`` at ``height x width`` pixels.

    The same seed gives the same scene at any resolution (the layout does not depend on the
    pixel count), so a split can be regenerated larger or smaller.

    Raises
    ------
    ValueError
        If ``seed`` is negative or not an integer, or the size is below 16 x 16 pixels.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if int(height) < 16 or int(width) < 16:
        raise ValueError(f"image size must be at least 16 x 16 pixels, got {height} x {width}")
    return Scene(int(seed), int(height), int(width))


__all__ = ["CANONICAL_HEIGHT", "CANONICAL_WIDTH", "COLOUR_NAMES", "COLOUR_RGB", "SUBTYPE_NAMES",
           "TRAIN_SEEDS", "TEST_SEEDS", "TEACHER_SEEDS", "Scene", "SceneObject", "describe", "make_scene"]
