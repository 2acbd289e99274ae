"""Procedural generator of urban street scenes (:func:`generate_street_scene`).

Builds a :class:`~fogsim.scene.model.StreetScene` (the scene model, :mod:`fogsim.scene.model`):
road with lane markings, raised sidewalks, buildings with windows, trees, street lamps, signs,
traffic lights, parked and driving vehicles, pedestrians, a sun and a sky. All randomness comes
from one seed, so the same seed gives the same scene (``==``).

The scene-model names (``Box``, ``StreetScene``, ``MATERIALS``, ...) are re-exported here, where
they lived before 0.2; new code imports them from :mod:`fogsim.scene` or :mod:`fogsim.scene.model`.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from fogsim.physics.color import srgb_to_linear
from fogsim.scene.sky import luminance
from fogsim.scene import labels as L
from fogsim.scene.model import (
    EMISSIVE_LUMINANCE_CD_M2,
    LAMP_COLOURS,
    MATERIALS,
    RGB,
    TEXTURES,
    Box,
    CameraPose,
    Cylinder,
    Ground,
    GroundStrip,
    LaneMarking,
    PointLight,
    Sphere,
    SpotLight,
    StreetScene,
    Sun,
    _colour_times,
    _int,
    _real,
)

__all__ = [
    "MATERIALS", "MAX_COUNT", "MAX_FAR_M", "MAX_LENGTH_M", "TEXTURES", "Box", "CameraPose",
    "Cylinder", "Ground", "GroundStrip", "LaneMarking", "PointLight", "Sphere", "SpotLight",
    "StreetScene", "Sun", "generate_street_scene",
]

#: Longest street section (m) of :func:`generate_street_scene`: 10 km, ~26,000 primitives,
#: built in a few seconds (the generator's work grows with the length).
MAX_LENGTH_M: Final = 10_000.0
#: Farthest extent (m) of the buildings and trees of :func:`generate_street_scene`.
MAX_FAR_M: Final = 20_000.0
#: Largest ``n_pedestrians`` / ``n_driving_cars`` of :func:`generate_street_scene`.
MAX_COUNT: Final = 10_000

_FACADE_COLORS_SRGB: Final[tuple[tuple[int, int, int], ...]] = (
    (200, 190, 170), (180, 170, 155), (160, 155, 150), (215, 205, 185), (175, 110, 85),
    (150, 90, 70), (200, 200, 195), (130, 130, 135), (210, 190, 140), (190, 170, 140),
    (120, 115, 110), (225, 220, 210),
)
_CAR_COLORS_SRGB: Final[tuple[tuple[int, int, int], ...]] = (
    (230, 230, 230), (30, 30, 32), (140, 140, 145), (90, 95, 100), (160, 20, 25), (20, 45, 110),
    (200, 200, 205), (60, 60, 62), (15, 70, 45), (200, 170, 40),
)
_CLOTHES_SRGB: Final[tuple[tuple[int, int, int], ...]] = (
    (40, 40, 45), (30, 40, 80), (120, 30, 30), (90, 90, 95), (200, 200, 190), (60, 80, 50),
    (140, 110, 80),
)


def _emit(colour: Any, kind: str) -> RGB:
    """Emitted radiance of an emissive part: ``colour`` at the luminance (cd/m^2) of ``kind``
    (:data:`fogsim.scene.model.EMISSIVE_LUMINANCE_CD_M2`)."""
    return _colour_times(colour, EMISSIVE_LUMINANCE_CD_M2[kind], "emission")


#: Share of each generated lamp's catalogue light that its glowing part carries (the street
#: lamp's head, the head- and tail-lamp boxes: Lambertian emitters on every face, which the path
#: tracer lights the scene with); the lamp's spot carries the rest (:func:`_lamp_glow`). Lumen-
#: rated lamps (street lamp 12,000 lm, low beam 1,200 lm): a share of the flux, ``pi L A = s
#: Phi`` over the part's faces ``A`` out of what holds it, so each lamp sends its catalogue flux
#: (5 %: a street-lamp head of 189 cd/m^2, a headlamp of 362 cd/m^2). The candela-rated tail
#: lamp (8 cd on its axis, ECE R7 4-12 cd): half of it from the lens's rear face (167 cd/m^2),
#: half from the spot. The parts used to glow at ``EMISSIVE_LUMINANCE_CD_M2`` on top of the
#: full spots: 16,200 lm beside a street lamp's 12,000, 2,300 lm from a headlamp's front face
#: alone beside a 1,200 lm low beam, a tail lamp 17.6 cd on its axis.
LAMP_GLOW_SHARE: Final[dict[str, float]] = {"street_lamp": 0.05, "headlight": 0.05, "taillight": 0.5}


def _area_outside(lo: Any, hi: Any, holder_lo: Any, holder_hi: Any) -> float:
    """Surface area (m^2) of the box ``lo`` .. ``hi`` outside the box it is set into (``holder``):
    its faces whose plane lies inside the holder's slab lose their overlap with the holder."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    hlo, hhi = np.asarray(holder_lo, float), np.asarray(holder_hi, float)
    size = hi - lo
    area = 2.0 * (size[0] * size[1] + size[1] * size[2] + size[0] * size[2])
    for ax in range(3):
        a, b = [i for i in range(3) if i != ax]
        for v in (lo[ax], hi[ax]):
            if hlo[ax] < v < hhi[ax]:
                area -= (max(0.0, min(hi[a], hhi[a]) - max(lo[a], hlo[a]))
                         * max(0.0, min(hi[b], hhi[b]) - max(lo[b], hlo[b])))
    return area


def _lamp_glow(kind: str, lo: Any, hi: Any, holder_lo: Any, holder_hi: Any, catalogue: float,
               axis: int = 0) -> tuple[RGB, float]:
    """Emission of a lamp's glowing box ``lo`` .. ``hi`` (set into ``holder``) and what its spot
    keeps of the lamp's ``catalogue`` value, with :data:`LAMP_GLOW_SHARE` ``s``: lumen-rated
    lamps ``L = s Phi / (pi A)`` (``A`` :func:`_area_outside`), the spot ``(1 - s) Phi`` lm; the tail
    lamp ``L = s I / A_face`` (its face across ``axis``), the spot ``(1 - s) I`` cd."""
    share = LAMP_GLOW_SHARE[kind]
    if kind == "taillight":
        size = np.asarray(hi, float) - np.asarray(lo, float)
        face = float(np.prod(np.delete(size, axis)))
        lum = share * catalogue / face
    else:
        lum = share * catalogue / (math.pi * _area_outside(lo, hi, holder_lo, holder_hi))
    return _colour_times(LAMP_COLOURS[kind], lum, "emission"), (1.0 - share) * catalogue


def _lin(srgb: Any, jitter: float = 0.0, rng: np.random.Generator | None = None) -> RGB:
    lin = srgb_to_linear(np.asarray(srgb, dtype=np.float64) / 255.0)
    if rng is not None and jitter > 0:
        lin = lin * (1.0 + jitter * rng.uniform(-1, 1, 3))
    lin = np.clip(lin, 0.0, 0.9)
    return (float(lin[0]), float(lin[1]), float(lin[2]))


class _Builder:
    def __init__(self) -> None:
        self.boxes: list[Box] = []
        self.spheres: list[Sphere] = []
        self.cylinders: list[Cylinder] = []
        self.spots: list[SpotLight] = []
        self.points: list[PointLight] = []
        self._next_instance = 1

    def new_instance(self) -> int:
        i = self._next_instance
        self._next_instance += 1
        return i

    def box(self, lo: Any, hi: Any, label: int, *args: Any, **kw: Any) -> None:
        self.boxes.append(Box(tuple(map(float, lo)), tuple(map(float, hi)), label, *args, **kw))


def _overlaps(intervals: list[tuple[float, float]], a: float, b: float) -> bool:
    return any(a < y and x < b for x, y in intervals)


def generate_street_scene(seed: int | np.random.Generator, *, length_m: float = 120.0,
                          road_width_m: float = 7.0, far_m: float | None = None,
                          n_pedestrians: int | None = None, n_driving_cars: int | None = None,
                          parked_car_density: float = 0.5) -> StreetScene:
    """Build a varied, plausible urban street along +x.

    Parameters
    ----------
    seed : int or numpy.random.Generator
        All randomness comes from ``numpy.random.default_rng(seed)`` (or the Generator itself);
        the same int seed (>= 0) always gives the same scene.
    length_m : float
        Length of the street section with cars, pedestrians, lamps and signs (from the camera at
        x = 0), 20 to :data:`MAX_LENGTH_M` (10 km). Buildings and trees continue to ``far_m``.
    road_width_m : float
        Width of the two driving lanes together (5 to 20 m); a parking strip of 2.2 m lies on
        each side.
    far_m : float or None
        How far buildings and trees extend along +x, ``length_m`` to :data:`MAX_FAR_M` (20 km);
        default ``max(160, length_m + 80)`` so that depth spans hundreds of metres (fog at MOR
        50-600 m is visible).
    n_pedestrians, n_driving_cars : int or None
        Counts (ints from 0 to :data:`MAX_COUNT`; a crowded street may hold fewer: a person or a
        vehicle that finds no free place is left out); default random (4-10 pedestrians, 2-5
        driving vehicles).
    parked_car_density : float
        Probability in [0, 1] that a parking slot holds a car.

    Returns
    -------
    StreetScene
        With the default camera on the right lane at ``(0, -road_width_m/4, 1.5)`` looking +x.

    Examples
    --------
    >>> from fogsim.scene import generate_street_scene
    >>> scene = generate_street_scene(7)
    >>> scene == generate_street_scene(7), scene.seed  # the same seed, the same street
    (True, 7)
    >>> scene.camera.position_m
    (0.0, -1.75, 1.5)
    """
    length_m = _real(length_m, "length_m", f"a street length of 20 to {MAX_LENGTH_M:g} m",
                     lambda v: 20 <= v <= MAX_LENGTH_M)
    road_width_m = _real(road_width_m, "road_width_m", "5 to 20 m", lambda v: 5 <= v <= 20)
    parked_car_density = _real(parked_car_density, "parked_car_density", "0 to 1",
                               lambda v: 0 <= v <= 1)
    if far_m is None:
        far = max(160.0, length_m + 80.0)
    else:
        far = _real(far_m, "far_m", f"length_m ({length_m:g}) to {MAX_FAR_M:g} m",
                    lambda v: length_m <= v <= MAX_FAR_M)
    if n_pedestrians is not None:
        n_pedestrians = _int(n_pedestrians, "n_pedestrians", 0, MAX_COUNT,
                             f"None or an int from 0 to {MAX_COUNT}")
    if n_driving_cars is not None:
        n_driving_cars = _int(n_driving_cars, "n_driving_cars", 0, MAX_COUNT,
                              f"None or an int from 0 to {MAX_COUNT}")
    if isinstance(seed, np.random.Generator):
        rng, seed_rec = seed, None
    else:
        seed_rec = _int(seed, "seed", expected="an int >= 0 or a numpy.random.Generator")
        rng = np.random.default_rng(seed_rec)

    b = _Builder()
    x0 = -40.0  # objects behind the camera too (a LiDAR sees 360 degrees)
    half_lanes = road_width_m / 2.0
    park_w = 2.2
    road_half = half_lanes + park_w
    kerb_h = 0.15
    walk_w = {s: float(rng.uniform(2.5, 4.5)) for s in (1, -1)}
    front_w = {s: float(rng.choice([0.0, 0.0, rng.uniform(1.0, 4.0)])) for s in (1, -1)}
    asphalt = _lin((75, 75, 78), 0.05, rng)
    paving = _lin((150, 148, 142), 0.05, rng)

    strips = [GroundStrip(-road_half, road_half, L.ROAD, asphalt, "lanes")]
    line = {}
    for s in (1, -1):
        w0, w1 = road_half, road_half + walk_w[s]
        strips.append(GroundStrip(min(s * w0, s * w1), max(s * w0, s * w1), L.SIDEWALK, paving,
                                  "paving", height_m=kerb_h))
        f1 = w1 + front_w[s]
        if front_w[s] > 0:
            strips.append(GroundStrip(min(s * w1, s * f1), max(s * w1, s * f1), L.TERRAIN,
                                      _lin((70, 90, 45), 0.1, rng), "grass"))
        line[s] = f1  # building line |y|
    dash = float(rng.choice([3.0, 4.0, 6.0]))
    markings = (LaneMarking(0.0, 0.13, dash, dash * float(rng.choice([1.0, 2.0]))),
                LaneMarking(-half_lanes, 0.15), LaneMarking(half_lanes, 0.15))
    ground = Ground(strips=tuple(strips), markings=markings, x_min_m=x0 - 60.0, x_max_m=far + 60.0)

    # --- buildings, walls, fences, hedges -----------------------------------------------------
    for s in (1, -1):
        x = x0 - 20.0 + float(rng.uniform(0, 10))
        while x < far + 40.0:
            if rng.random() < 0.18:  # a gap: fence / wall / hedge and maybe a tree behind
                gw = float(rng.uniform(4, 14))
                kind = rng.choice(["fence", "wall", "hedge", "none"])
                y_in, y_out = line[s] + 0.2, line[s] + 0.45
                lo, hi = (x, min(s * y_in, s * y_out)), (x + gw, max(s * y_in, s * y_out))
                if kind == "fence":
                    b.box((lo[0], lo[1], 0), (hi[0], hi[1], float(rng.uniform(1.2, 2.0))), L.FENCE,
                          albedo=_lin((110, 100, 90), 0.1, rng), material="metal")
                elif kind == "wall":
                    b.box((lo[0], lo[1], 0), (hi[0], hi[1], float(rng.uniform(1.0, 2.5))), L.WALL,
                          albedo=_lin((160, 155, 145), 0.1, rng))
                elif kind == "hedge":
                    b.box((lo[0], lo[1] - 0.3, 0), (hi[0], hi[1] + 0.3, float(rng.uniform(1.0, 1.8))),
                          L.VEGETATION, albedo=_lin((45, 75, 30), 0.15, rng), texture="foliage")
                # a building set back behind the gap
                if rng.random() < 0.6:
                    yb = line[s] + float(rng.uniform(8, 20))
                    h = float(rng.uniform(8, 25))
                    b.box((x - 2, min(s * yb, s * (yb + 15)), 0), (x + gw + 2, max(s * yb, s * (yb + 15)), h),
                          L.BUILDING, albedo=_lin(_FACADE_COLORS_SRGB[rng.integers(len(_FACADE_COLORS_SRGB))],
                                                  0.1, rng), texture="windows")
                x += gw
                continue
            w = float(rng.uniform(8, 26))
            h = float(rng.choice([rng.uniform(7, 14), rng.uniform(12, 24), rng.uniform(18, 32)]))
            depth = float(rng.uniform(10, 20))
            setback = float(rng.choice([0.0, 0.0, 0.0, rng.uniform(0.3, 2.0)]))
            ya, yb = line[s] + setback, line[s] + setback + depth
            col = _lin(_FACADE_COLORS_SRGB[rng.integers(len(_FACADE_COLORS_SRGB))], 0.08, rng)
            b.box((x, min(s * ya, s * yb), 0), (x + w, max(s * ya, s * yb), h), L.BUILDING,
                  albedo=col, texture="windows")
            if rng.random() < 0.35:  # roof storey set back
                b.box((x + 1.0, min(s * (ya + 2), s * yb), h), (x + w - 1.0, max(s * (ya + 2), s * yb), h + 3.0),
                      L.BUILDING, albedo=col, texture="windows")
            x += w + (float(rng.uniform(0.0, 1.5)) if rng.random() < 0.3 else 0.0)

    # --- trees along the sidewalks (and far), street lamps, signs, traffic lights ----------
    for s in (1, -1):
        x = x0 + float(rng.uniform(0, 12))
        spacing = float(rng.uniform(9, 18))
        has_trees = rng.random() < 0.75
        while has_trees and x < far + 20.0:
            ty = s * (road_half + walk_w[s] - float(rng.uniform(0.6, 1.0)))
            if rng.random() < 0.85:
                th = float(rng.uniform(2.2, 3.5))
                tr = float(rng.uniform(0.12, 0.22))
                b.cylinders.append(Cylinder((x, ty), 0.0, th + 0.5, tr, L.VEGETATION,
                                            albedo=_lin((70, 55, 40), 0.1, rng), texture="bark"))
                cr = float(rng.uniform(1.5, 3.0))
                b.spheres.append(Sphere((x, ty, th + cr * 0.8), cr, L.VEGETATION,
                                        albedo=_lin((50, 80, 30), 0.2, rng), texture="foliage"))
            x += spacing * float(rng.uniform(0.8, 1.2))

    lamp_x = x0 + float(rng.uniform(0, 10))
    lamp_sp = float(rng.uniform(24, 36))
    side = 1 if rng.random() < 0.5 else -1
    while lamp_x < max(length_m, far - 30.0):
        iid = b.new_instance()
        py = side * (road_half + 0.5)
        ph = float(rng.uniform(7.0, 9.0))
        grey = _lin((110, 112, 115), 0.05, rng)
        b.cylinders.append(Cylinder((lamp_x, py), 0.0, ph, 0.09, L.POLE, iid, grey, "metal"))
        arm = 1.8
        arm_box = ((lamp_x - 0.05, min(py, py - side * arm), ph - 0.15), (lamp_x + 0.05, max(py, py - side * arm), ph - 0.05))
        b.box(*arm_box, L.POLE, instance_id=iid, albedo=grey, material="metal")
        hy = py - side * arm
        # the head (the arm set into its top) glows with a share of the lamp's flux, the spot
        # carries the rest
        head = ((lamp_x - 0.35, hy - 0.18, ph - 0.35), (lamp_x + 0.35, hy + 0.18, ph - 0.1))
        spot_pos = (lamp_x, hy, ph - 0.4)
        glow, spot_lm = _lamp_glow("street_lamp", *head, *arm_box, SpotLight.street_lamp(spot_pos).lumens)
        b.box(*head, L.POLE, instance_id=iid, albedo=(0.8, 0.75, 0.6), material="emissive", emission=glow)
        b.spots.append(SpotLight.street_lamp(spot_pos, iid, lumens=spot_lm))
        lamp_x += lamp_sp * float(rng.uniform(0.85, 1.15))
        if rng.random() < 0.5:
            side = -side

    taken_walk: dict[int, list[tuple[float, float]]] = {1: [], -1: []}
    for c in b.cylinders:
        if c.label_id == L.POLE:
            taken_walk[1 if c.center_xy_m[1] > 0 else -1].append((c.center_xy_m[0] - 1, c.center_xy_m[0] + 1))

    n_signs = int(rng.integers(2, 6))
    for _ in range(n_signs):
        s = 1 if rng.random() < 0.5 else -1
        sx = float(rng.uniform(8, length_m))
        if _overlaps(taken_walk[s], sx - 1, sx + 1):
            continue
        taken_walk[s].append((sx - 1, sx + 1))
        iid = b.new_instance()
        sy = s * (road_half + 0.4)
        b.cylinders.append(Cylinder((sx, sy), 0.0, 2.6, 0.035, L.POLE, iid, _lin((140, 140, 145)), "metal"))
        iid = b.new_instance()  # the sign is its own instance, as in Cityscapes
        sign_col = [(200, 30, 30), (30, 70, 170), (230, 230, 230), (230, 200, 30)][int(rng.integers(4))]
        b.box((sx - 0.04, sy - 0.32, 2.2), (sx + 0.02, sy + 0.32, 2.84), L.TRAFFIC_SIGN, iid,
              albedo=_lin(sign_col), material="metal")

    n_tl = int(rng.integers(1, 3))
    for k in range(n_tl):
        s = 1 if k % 2 == 0 else -1
        # from 30 m on; a street shorter than that gets them in its second half
        tx = float(rng.uniform(30.0 if length_m >= 30.0 else 0.5 * length_m, length_m))
        if _overlaps(taken_walk[s], tx - 1, tx + 1):
            continue
        taken_walk[s].append((tx - 1, tx + 1))
        iid = b.new_instance()
        ty = s * (road_half + 0.6)
        b.cylinders.append(Cylinder((tx, ty), 0.0, 3.0, 0.07, L.POLE, iid, _lin((50, 52, 55)), "metal"))
        iid = b.new_instance()
        b.box((tx - 0.2, ty - 0.18, 3.0), (tx + 0.1, ty + 0.18, 4.0), L.TRAFFIC_LIGHT, iid,
              albedo=_lin((35, 35, 30)))
        col = [(1.0, 0.05, 0.02), (0.05, 1.0, 0.3)][int(rng.integers(2))]
        b.box((tx - 0.22, ty - 0.09, 3.55), (tx - 0.19, ty + 0.09, 3.75), L.TRAFFIC_LIGHT, iid,
              albedo=col, material="emissive", emission=_emit(col, "traffic_light"))

    # --- vehicles ----------------------------------------------------------------------------
    def vehicle(xc: float, yc: float, heading: int, kind: str, parked: bool) -> None:
        iid = b.new_instance()
        if kind == "car":
            ln, wd, label = float(rng.uniform(3.9, 4.9)), float(rng.uniform(1.7, 1.9)), L.CAR
            body_lo, body_hi = 0.3, float(rng.uniform(0.9, 1.05))
            cab_h = float(rng.uniform(1.38, 1.6))
        elif kind == "truck":
            ln, wd, label = float(rng.uniform(6.5, 9.0)), 2.4, L.TRUCK
            body_lo, body_hi, cab_h = 0.5, float(rng.uniform(3.0, 3.6)), 0.0
        else:
            ln, wd, label = float(rng.uniform(11.0, 12.5)), 2.5, L.BUS
            body_lo, body_hi, cab_h = 0.35, float(rng.uniform(3.0, 3.3)), 0.0
        col = _lin(_CAR_COLORS_SRGB[rng.integers(len(_CAR_COLORS_SRGB))], 0.05, rng)
        x_lo, x_hi, y_lo, y_hi = xc - ln / 2, xc + ln / 2, yc - wd / 2, yc + wd / 2
        front = x_hi if heading > 0 else x_lo
        tex = "windows" if kind == "bus" else None
        b.box((x_lo, y_lo, body_lo), (x_hi, y_hi, body_hi), label, iid, col,
              "metal" if kind == "car" else "diffuse", tex)
        if kind == "car":
            cl = ln * float(rng.uniform(0.45, 0.6))
            cx0 = xc - heading * ln * 0.08 - cl / 2
            b.box((cx0, y_lo + 0.08, body_hi), (cx0 + cl, y_hi - 0.08, cab_h), label, iid,
                  (0.03, 0.035, 0.04), "glass")
        elif kind == "truck":
            # driver cab in front of the cargo box
            cab_len = 2.0
            cf = front - heading * cab_len
            b.box((min(front, cf), y_lo + 0.05, body_lo), (max(front, cf), y_hi - 0.05, body_hi * 0.8),
                  label, iid, col, "metal")
            b.box((x_lo if heading > 0 else x_lo + cab_len, y_lo, body_lo),
                  (x_hi - cab_len if heading > 0 else x_hi, y_hi, body_hi), label, iid,
                  _lin((215, 215, 210), 0.05, rng))
            b.boxes.pop(-3)  # drop the generic body: cab + cargo replace it
        wr = 0.33 if kind == "car" else 0.5
        for fx in (x_lo + 0.75 * wr * 2.4, x_hi - 0.75 * wr * 2.4):
            for wy in ((y_lo - 0.02, y_lo + 0.22), (y_hi - 0.22, y_hi + 0.02)):
                b.box((fx - wr, wy[0], 0.0), (fx + wr, wy[1], 2 * wr), label, iid, (0.02, 0.02, 0.02))
        # head- and taillights
        hz = body_lo + 0.35
        on = not parked
        body = ((x_lo, y_lo, body_lo), (x_hi, y_hi, body_hi))  # the lamps are set into it
        for ly in (y_lo + 0.25, y_hi - 0.25):
            # a lamp that is on glows with a share of its light, its spot carries the rest
            fo = front + heading * 0.02
            lamp = ((min(front - heading * 0.01, fo), ly - 0.15, hz - 0.06), (max(front - heading * 0.01, fo), ly + 0.15, hz + 0.06))
            beam_pos, beam_dir = (front + heading * 0.05, ly, hz), (float(heading), 0.0, -0.03)
            glow, beam_lm = _lamp_glow("headlight", *lamp, *body, SpotLight.low_beam(beam_pos, beam_dir).lumens)
            b.box(*lamp, label, iid, (0.8, 0.8, 0.8), "emissive" if on else "glass",
                  emission=glow if on else (0.0, 0.0, 0.0))
            back = x_lo if heading > 0 else x_hi
            bo = back - heading * 0.02
            tail = ((min(back + heading * 0.01, bo), ly - 0.12, hz - 0.05), (max(back + heading * 0.01, bo), ly + 0.12, hz + 0.05))
            tail_pos, tail_dir = (back - heading * 0.05, ly, hz), (-float(heading), 0.0, 0.0)
            tail_glow, tail_cd = _lamp_glow("taillight", *tail, *body,
                                            float(luminance(SpotLight.taillight(tail_pos, tail_dir).intensity_cd)))
            b.box(*tail, label, iid, (0.5, 0.02, 0.02), "emissive" if on else "glass",
                  emission=tail_glow if on else (0.0, 0.0, 0.0))
            if on:
                b.spots.append(SpotLight.low_beam(beam_pos, beam_dir, iid, lumens=beam_lm))
                b.spots.append(SpotLight.taillight(tail_pos, tail_dir, iid, intensity_cd=tail_cd))

    for s in (1, -1):
        yp = s * (half_lanes + park_w / 2)
        x = x0 + float(rng.uniform(0, 6))
        while x < length_m:
            ln = 5.5 + float(rng.uniform(0.0, 1.5))
            if rng.random() < parked_car_density and not (s < 0 and -8 < x < 6):
                kind = "car" if rng.random() < 0.93 else "truck"
                span = ln if kind == "car" else 9.5
                vehicle(x + span / 2, yp + float(rng.uniform(-0.15, 0.15)),
                        1 if rng.random() < 0.8 or s < 0 else -1, kind, True)
                x += span
            else:
                x += ln
    nd = int(rng.integers(2, 6)) if n_driving_cars is None else n_driving_cars
    lanes = {-1: [(-12.0, 8.0)], 1: []}  # keep the camera's own spot free
    for _ in range(nd):
        s = -1 if rng.random() < 0.5 else 1
        yl = s * half_lanes / 2
        kind = "car" if rng.random() < 0.8 else ("bus" if rng.random() < 0.5 else "truck")
        span = {"car": 5.0, "truck": 9.5, "bus": 13.0}[kind]
        for _try in range(10):
            xc = float(rng.uniform(10.0 if s < 0 else 6.0, length_m))
            if not _overlaps(lanes[s], xc - span / 2 - 4, xc + span / 2 + 4):
                lanes[s].append((xc - span / 2, xc + span / 2))
                vehicle(xc, yl + float(rng.uniform(-0.25, 0.25)), 1 if s < 0 else -1, kind, False)
                break

    # --- pedestrians ---------------------------------------------------------------------
    npd = int(rng.integers(4, 11)) if n_pedestrians is None else n_pedestrians
    for _ in range(npd):
        s = 1 if rng.random() < 0.5 else -1
        px = float(rng.uniform(6.0, length_m))
        py = s * (road_half + float(rng.uniform(0.8, walk_w[s] - 0.5)))
        if _overlaps(taken_walk[s], px - 0.5, px + 0.5):
            continue
        taken_walk[s].append((px - 0.4, px + 0.4))
        iid = b.new_instance()
        hgt = float(rng.uniform(1.55, 1.9))
        z0 = kerb_h
        legs = _lin(_CLOTHES_SRGB[rng.integers(len(_CLOTHES_SRGB))], 0.1, rng)
        torso = _lin(_CLOTHES_SRGB[rng.integers(len(_CLOTHES_SRGB))], 0.1, rng)
        skin = _lin([(230, 190, 160), (180, 130, 100), (110, 75, 55)][int(rng.integers(3))])
        leg_h = 0.47 * hgt
        for dy in (-0.1, 0.1):
            b.cylinders.append(Cylinder((px, py + dy), z0, z0 + leg_h, 0.075, L.PERSON, iid, legs))
        b.box((px - 0.13, py - 0.22, z0 + leg_h), (px + 0.13, py + 0.22, z0 + 0.83 * hgt), L.PERSON, iid, torso)
        b.spheres.append(Sphere((px, py, z0 + 0.92 * hgt), 0.11, L.PERSON, iid, skin))

    # --- sun and sky -----------------------------------------------------------------------
    elev = float(rng.uniform(math.radians(25), math.radians(55)))
    az = float(rng.uniform(-math.pi, math.pi))
    # clear-sky sun (IES, ~80-95 klx at these elevations), a little haze variation
    sun = Sun.clear_sky((math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)),
                        float(rng.uniform(0.85, 1.05)))
    return StreetScene(
        boxes=tuple(b.boxes), spheres=tuple(b.spheres), cylinders=tuple(b.cylinders),
        ground=ground, point_lights=tuple(b.points), spot_lights=tuple(b.spots), sun=sun,
        camera=CameraPose((0.0, -half_lanes / 2, 1.5), 0.0, 0.0, 0.0),
        length_m=float(length_m), seed=seed_rec)
