"""The layout of a synthetic driving scene: everything a seed draws, before any pixel is rendered.

A camera drives forward along a (possibly curved) road; the scene is made of

* a **ground plane**: road (lane marks), curbs and sidewalks, grass beyond;
* **side planes** parallel to the road on each side, a front row (building, wall, fence,
  hedge, or nothing) and a back row (building, forest, or nothing) seen through the gaps;
* **billboards** standing on the ground, facing the camera: cars / vans / trucks / buses
  (parked, same-direction, oncoming), pedestrians (walking along or across, legs swinging),
  poles and street lamps, traffic signs on posts and on overhead gantries, trees;
* a **sky** (and sometimes a distant skyline of buildings at the horizon).

Every pixel will get a *material*; a material carries an RGB albedo, a class id, a colour
attribute and a sub-type (:meth:`SceneLayout.material`). :class:`SceneLayout` draws, from the
seed's one random generator and in a fixed order, the camera and road (``params``), the
appearance (lighting, noise tile, ground materials, skyline), the side planes and the billboards.
How the layout becomes pixels is :mod:`~openess_lite.synthetic.render`'s; the two meet in
:class:`openess_lite.synthetic.world.Scene`.

Units: metres and seconds; ``s`` is the distance along the road, ``x`` the offset right of its centre.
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


class SceneLayout:
    """The random layout of one scene: camera, road, appearance, side planes, billboards, materials.

    ``SceneLayout(seed, height, width)`` makes every random draw of the scene (the generator is
    seeded by ``seed`` alone, so the layout does not depend on the pixel count). Attributes:
    ``params`` (dict: horizon, roll, curvature, speed, ...), ``duration_s``, ``objects`` and
    ``billboards`` (lists of :class:`SceneObject`), ``planes`` (list of :class:`SidePlane`) and
    the material table (``_mat_rgb``, ``_mat_cls``, ``_mat_col``, ``_mat_sub``, lists).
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


__all__ = ["CANONICAL_HEIGHT", "CANONICAL_WIDTH", "BACKGROUND", "BUILDING", "FENCE", "PERSON", "POLE", "ROAD",
           "SIDEWALK", "VEGETATION", "CAR", "WALL", "SIGN", "NONE", "COLOUR_NAMES", "COLOUR_RGB", "SUBTYPE_NAMES",
           "TRAIN_SEEDS", "TEST_SEEDS", "TEACHER_SEEDS", "SceneObject", "SidePlane", "SceneLayout"]
