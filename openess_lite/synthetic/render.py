"""Rendering a laid-out synthetic scene: which material is nearest at each pixel, and how bright it is.

Rendering is "which material is nearest at this pixel, and how bright is it": three small arrays
(material id, brightness, depth) are filled layer by layer (sky, ground, side planes, billboards)
with a depth test, and the four output maps are one table lookup each at the end. It is all
vectorised numpy: a 160 x 112 frame takes a few milliseconds. Nothing here draws a random number:
the scene's randomness is all in its layout (:mod:`~openess_lite.synthetic.layout`).

Geometry (units: metres, pixels, seconds). The camera sits ``cam_height`` above the ground,
looking along the road, rolled by ``roll`` and pitched so the horizon is at row ``horizon``.
In the *level* frame (roll removed) a pixel has horizontal offset ``a`` and vertical offset
``b`` below the horizon; a ground point at depth ``Z`` appears at ``b = f * cam_height / Z``,
and a point ``X`` metres to the right at ``a = f * X / Z``. The road centre at depth ``Z`` is
``X = -x_cam + yaw * Z + curvature * Z**2 / 2`` (a parabola: a curve seen from the car).

:class:`SceneRenderer` holds the drawing methods of :class:`openess_lite.synthetic.world.Scene`
(it reads the attributes a :class:`~openess_lite.synthetic.layout.SceneLayout` sets); the billboard
shapes at the bottom map a billboard's normalised coordinates to materials.
"""
from __future__ import annotations

import math

import numpy as np

from .layout import _NOISE


class SceneRenderer:
    """How a scene's layout is drawn at time ``t_s``: :meth:`render` (and :meth:`render_canvas`).

    Used as the second base of :class:`~openess_lite.synthetic.world.Scene`, after
    :class:`~openess_lite.synthetic.layout.SceneLayout`, whose attributes (``params``, ``planes``,
    ``billboards``, the material table) it reads; :meth:`_prepare_rendering` runs once, after the layout.
    """

    def _prepare_rendering(self):
        """The layout's material lists as lookup tables, the lighting, the canvas, the packed billboards."""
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


__all__ = ["SceneRenderer"]
