"""Room types and furniture: what stands where in a room, built from boxes and cylinders.

A room is an axis-aligned box (x in [0, W], y in [0, D], z in [0, H], z up). Walls are numbered
0..3 (y = 0, x = W, y = D, x = 0); a position on wall w is (a along the wall, d out of it). Objects
are built in their local frame (x right, +y to the front, z up, origin at the floor centre of the
footprint) and placed against walls with their back to the wall, turned by a multiple of 90 degrees,
so footprints are axis-aligned rectangles and overlap tests are exact. Doors keep a free zone in
front of them; furniture never covers windows above its height; wall-mounted items (pictures,
mirrors, whiteboards, upper cabinets, towels) never overlap each other or what stands below them.

The layout depends on the seed only; `proportions` (per domain, uda_ros.sim.appearance.STYLES)
scale sizes, so both domains share the same generative rules with other proportions.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import numpy as np

from uda_ros.constants import NYU40_ID as C
from uda_ros.sim.primitives import Part, SceneObject, box, cyl
from uda_ros.sim.seeds import STREAM_LAYOUT, stream_rng

ROOM_TYPES: tuple[str, ...] = ("bedroom", "living_room", "kitchen", "bathroom", "office")


def room_type_of(seed: int) -> str:
    return ROOM_TYPES[seed % len(ROOM_TYPES)]


def front(sx, sz, y, z0, panels=(1, 1), role="front", thick=0.012, x=0.0) -> Part:
    """A furniture front (doors / drawers, seams drawn by the texture) whose back is at local y."""
    return Part("box", (sx, thick, sz), (x, y + thick / 2, z0 + sz / 2), role, 0.0, panels)


@dataclass
class Furniture:
    """Objects of one placeable unit in its local frame, with its footprint and prop surfaces."""

    objects: list[SceneObject]
    width: float  # footprint along local x
    depth: float  # footprint along local y
    height: float
    surfaces: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # x0, y0, x1, y1, z


@dataclass
class Room:
    room_type: str
    width: float
    depth: float
    height: float
    objects: list[SceneObject]
    lights: np.ndarray  # (K, 3) ceiling fixture positions (the light sits just below each)
    fixture_index: list[int]  # object index of each ceiling fixture, same order as lights


class Props:
    """Proportion multipliers of one domain (missing keys = 1)."""

    def __init__(self, p: dict[str, float]):
        self.p = p

    def __getattr__(self, k: str) -> float:
        return self.p.get(k, 1.0)


def U(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


# ------------------------------------------------------------------------------------------------
# Furniture builders: (rng, proportions) -> Furniture in the local frame, back at y = -depth / 2.


def _legs(w, d, h, t, inset, role="leg", round_legs=False) -> list[Part]:
    xs, ys = w / 2 - inset - t / 2, d / 2 - inset - t / 2
    if round_legs:
        return [cyl(t / 2, t / 2 * 0.8, h, sx * xs, sy * ys, 0.0, role) for sx in (-1, 1) for sy in (-1, 1)]
    return [box(t, t, h, sx * xs, sy * ys, 0.0, role) for sx in (-1, 1) for sy in (-1, 1)]


def chair(rng, P: Props, office: bool = False) -> Furniture:
    if office:
        sh = U(rng, 0.44, 0.5) * P.seat
        w, d = U(rng, 0.46, 0.52), U(rng, 0.46, 0.52)
        parts = [box(0.62, 0.05, 0.035, 0, 0, 0.03, "plastic", yaw=a) for a in (0.0, np.pi / 2.5, -np.pi / 2.5)]
        parts += [cyl(0.025, 0.025, sh - 0.1, 0, 0, 0.06, "metal"),
                  box(w, d, 0.08, 0, 0, sh - 0.06, "cushion"),
                  box(w * 0.92, 0.07, U(rng, 0.45, 0.6), 0, -d / 2 + 0.02, sh + 0.1, "cushion"),
                  box(0.05, 0.05, 0.22, 0, -d / 2 + 0.02, sh, "plastic")]
        if rng.random() < 0.6:
            parts += [box(0.05, d * 0.6, 0.03, sx * (w / 2 + 0.03), 0, sh + 0.2, "plastic") for sx in (-1, 1)]
            parts += [box(0.03, 0.04, 0.2, sx * (w / 2 + 0.03), 0, sh, "plastic") for sx in (-1, 1)]
        return Furniture([SceneObject(C["chair"], "office chair", parts)], 0.62, 0.62, sh + 0.7)
    sh = U(rng, 0.43, 0.47) * P.seat
    w, d = U(rng, 0.42, 0.5), U(rng, 0.42, 0.5)
    t = 0.035 * P.leg
    bh = U(rng, 0.38, 0.5)
    round_legs = rng.random() < 0.4
    parts = [box(w, d, 0.04, 0, 0, sh - 0.04, "seat")]
    parts += _legs(w, d, sh - 0.04, t, 0.0, round_legs=round_legs)
    parts += [box(t, t, bh, sx * (w / 2 - t / 2), -d / 2 + t / 2, sh, "frame") for sx in (-1, 1)]
    if rng.random() < 0.5:
        parts.append(box(w, 0.025, bh * 0.45, 0, -d / 2 + 0.0125, sh + bh * 0.5, "back"))
    else:
        parts += [box(w - 2 * t, 0.02, 0.06, 0, -d / 2 + 0.01, sh + bh * f, "back") for f in (0.4, 0.65, 0.88)]
    return Furniture([SceneObject(C["chair"], "chair", parts)], w, d, sh + bh)


def table(rng, P: Props, kind: str = "dining") -> Furniture:
    if kind == "coffee":
        w, d, h = U(rng, 0.8, 1.2) * P.width, U(rng, 0.45, 0.65) * P.depth, U(rng, 0.38, 0.46) * P.table
    elif kind == "side":
        w = d = U(rng, 0.4, 0.55)
        h = U(rng, 0.5, 0.6) * P.table
    else:
        w, d, h = U(rng, 1.0, 1.6) * P.width, U(rng, 0.7, 0.9) * P.depth, U(rng, 0.72, 0.76) * P.table
    tt = U(rng, 0.025, 0.045)
    leg = U(rng, 0.04, 0.06) * P.leg
    parts = [box(w, d, tt, 0, 0, h - tt, "top")] + _legs(w, d, h - tt, leg, 0.04, round_legs=rng.random() < 0.4)
    if kind != "side" and rng.random() < 0.5:  # apron
        parts += [box(w - 0.1, 0.02, 0.08, 0, sy * (d / 2 - 0.05), h - tt - 0.08, "top") for sy in (-1, 1)]
    if kind == "coffee" and rng.random() < 0.5:  # lower shelf
        parts.append(box(w - 0.1, d - 0.1, 0.02, 0, 0, 0.12, "top"))
    return Furniture([SceneObject(C["table"], f"{kind} table", parts)], w, d, h,
                     [(-w / 2 + 0.05, -d / 2 + 0.05, w / 2 - 0.05, d / 2 - 0.05, h)])


def desk(rng, P: Props) -> Furniture:
    w, d, h = U(rng, 1.1, 1.6) * P.width, U(rng, 0.6, 0.75) * P.depth, U(rng, 0.72, 0.76) * P.table
    tt = 0.03
    parts = [box(w, d, tt, 0, 0, h - tt, "top")]
    side = 1 if rng.random() < 0.5 else -1
    pw = U(rng, 0.38, 0.45)
    px = side * (w / 2 - pw / 2)
    parts.append(box(pw, d - 0.04, h - tt, px, 0, 0, "body"))
    parts.append(front(pw - 0.02, h - tt - 0.06, d / 2 - 0.02, 0.04, panels=(1, 3), x=px))
    for k in range(3):
        parts.append(box(0.1, 0.02, 0.015, px, d / 2 - 0.008 + 0.01, 0.04 + (h - tt - 0.06) * (k + 0.6) / 3, "handle"))
    parts.append(box(0.03, d - 0.04, h - tt, -side * (w / 2 - 0.015), 0, 0, "body"))  # side panel
    parts.append(box(w - pw - 0.03, 0.02, 0.35, side * (0.03 - pw) / 2, -d / 2 + 0.05, h - tt - 0.35,
                     "body"))  # modesty panel
    return Furniture([SceneObject(C["desk"], "desk", parts)], w, d, h, [(-w / 2 + 0.05, -d / 2 + 0.05, w / 2 - 0.05,
                                                                       d / 2 - 0.05, h)])


def bed(rng, P: Props) -> Furniture:
    double = rng.random() < 0.65
    w = (U(rng, 1.4, 1.8) if double else U(rng, 0.9, 1.1)) * P.width
    length = U(rng, 1.95, 2.1)
    fh = U(rng, 0.22, 0.32) * P.seat
    mh = U(rng, 0.18, 0.24)
    hb = U(rng, 0.85, 1.2) * P.tall
    y0 = -length / 2
    parts = [box(w, length - 0.06, fh - 0.08, 0, 0.03, 0.08, "frame"),
             box(w - 0.04, length - 0.1, mh, 0, 0.04, fh, "mattress"),
             box(w + 0.02, length * 0.68, 0.06, 0, length / 2 - length * 0.34 + 0.01, fh + mh - 0.03, "sheet"),
             box(w + 0.06, 0.06, hb, 0, y0 + 0.03, 0.0, "frame")]
    parts += _legs(w, length - 0.06, 0.08, 0.06, 0.02)
    objs = [SceneObject(C["bed"], "bed", parts)]
    top = fh + mh
    n_pillows = 2 if double else 1
    for k in range(n_pillows):
        px = 0.0 if n_pillows == 1 else (k - 0.5) * w * 0.5
        pw = min(U(rng, 0.5, 0.65), w / n_pillows - 0.08)
        objs.append(SceneObject(C["pillow"], "pillow", [box(pw, U(rng, 0.32, 0.4), U(rng, 0.1, 0.15), px,
                                                             y0 + 0.3, top, "fabric")]))
    if rng.random() < 0.4:
        objs.append(SceneObject(C["clothes"], "clothes", [
            box(U(rng, 0.35, 0.55), U(rng, 0.3, 0.45), 0.04, U(rng, -w / 4, w / 4), U(rng, 0.2, 0.6), top + 0.02,
                "fabric", yaw=U(rng, -0.6, 0.6))]))
    return Furniture(objs, w + 0.06, length, hb)


def night_stand(rng, P: Props) -> Furniture:
    w, d, h = U(rng, 0.4, 0.5), U(rng, 0.35, 0.42), U(rng, 0.5, 0.6) * P.seat / 0.95
    rows = int(rng.integers(1, 3))
    parts = [box(w, d, h - 0.05, 0, 0, 0.05, "body"), box(w, d, 0.025, 0, 0, h - 0.025, "body"),
             front(w - 0.02, h - 0.1, d / 2, 0.06, panels=(1, rows))]
    parts += _legs(w, d, 0.05, 0.04, 0.01, role="body")
    for k in range(rows):
        parts.append(box(0.08, 0.02, 0.015, 0, d / 2 + 0.015, 0.06 + (h - 0.1) * (k + 0.5) / rows, "handle"))
    return Furniture([SceneObject(C["night stand"], "night stand", parts)], w, d, h,
                     [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03, h)])


def _drawer_unit(rng, cls: int, kind: str, w, d, h, cols, rows, plinth=0.08, handles="bar") -> Furniture:
    parts: list[Part] = [box(w, d, h - plinth, 0, 0, plinth, "body"),
                         box(w - 0.06, d - 0.05, plinth, 0, -0.02, 0.0, "leg"),
                         front(w - 0.01, h - plinth - 0.01, d / 2, plinth + 0.005, panels=(cols, rows))]
    fh = (h - plinth) / rows
    fw = w / cols
    for r in range(rows):
        for c in range(cols):
            cx = -w / 2 + fw * (c + 0.5)
            if handles == "vertical":  # doors: vertical bars next to the seam between the columns
                cx = -w / 2 + fw * (c + (0.85 if c % 2 == 0 else 0.15))
                parts.append(box(0.02, 0.025, min(0.3, fh * 0.3), cx, d / 2 + 0.024, plinth + fh * (r + 0.45), "handle"))
            else:
                parts.append(box(min(0.14, fw * 0.4), 0.025, 0.018, cx, d / 2 + 0.024, plinth + fh * (r + 0.7), "handle"))
    return Furniture([SceneObject(cls, kind, parts)], w, d + 0.04, h,
                     [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03, h)])


def dresser(rng, P: Props) -> Furniture:
    w, d, h = U(rng, 0.9, 1.4) * P.width, U(rng, 0.45, 0.5), U(rng, 0.8, 1.0) * P.tall
    return _drawer_unit(rng, C["dresser"], "dresser", w, d, h, int(rng.integers(1, 3)), int(rng.integers(3, 5)))


def wardrobe(rng, P: Props, ceiling: float) -> Furniture:
    w, d = U(rng, 0.8, 1.2) * P.width, U(rng, 0.55, 0.6)
    h = min(U(rng, 1.8, 2.05) * P.tall, ceiling - 0.15)
    return _drawer_unit(rng, C["cabinet"], "wardrobe", w, d, h, 2, 1, handles="vertical")


def filing_cabinet(rng, P: Props) -> Furniture:
    w, d, h = U(rng, 0.4, 0.5), U(rng, 0.5, 0.6), U(rng, 0.7, 1.3) * P.tall
    return _drawer_unit(rng, C["cabinet"], "filing cabinet", w, d, h, 1, int(rng.integers(2, 5)), plinth=0.03)


def low_cabinet(rng, P: Props) -> Furniture:
    """TV stand / sideboard."""
    w, d, h = U(rng, 1.1, 1.8) * P.width, U(rng, 0.38, 0.45), U(rng, 0.45, 0.6) * P.tall
    return _drawer_unit(rng, C["cabinet"], "sideboard", w, d, h, int(rng.integers(2, 4)), 1, plinth=0.05,
                        handles="vertical")


def fridge(rng, P: Props, ceiling: float) -> Furniture:
    w, d = U(rng, 0.6, 0.75), 0.66
    h = min(U(rng, 1.7, 1.9) * P.tall, ceiling - 0.1)
    parts: list[Part] = [box(w, d - 0.03, h - 0.02, 0, -0.015, 0.02, "body"),
                         front(w, h - 0.03, d / 2 - 0.03, 0.025, panels=(1, 2), role="body", thick=0.03)]
    parts += [box(0.025, 0.04, 0.35, w / 2 - 0.06, d / 2 + 0.02, z, "handle") for z in (h * 0.58, h * 0.25)]
    return Furniture([SceneObject(C["refrigerator"], "refrigerator", parts)], w, d + 0.04, h)


def sofa(rng, P: Props) -> Furniture:
    w, d = U(rng, 1.6, 2.2) * P.width, U(rng, 0.85, 0.95) * P.depth
    sh = U(rng, 0.4, 0.45) * P.seat
    bh = U(rng, 0.78, 0.9)
    aw = U(rng, 0.14, 0.22)
    ah = U(rng, 0.55, 0.65)
    bt = 0.2
    parts = [box(w, d, sh - 0.12 - 0.08, 0, 0, 0.08, "body"),
             box(w, bt, bh - 0.08, 0, -d / 2 + bt / 2, 0.08, "body")]
    parts += [box(aw, d, ah - 0.08, sx * (w / 2 - aw / 2), 0, 0.08, "body") for sx in (-1, 1)]
    n = int(rng.integers(2, 4))
    cw = (w - 2 * aw) / n
    for k in range(n):
        parts.append(box(cw - 0.01, d - bt - 0.02, 0.12, -w / 2 + aw + cw * (k + 0.5), bt / 2, sh - 0.12, "cushion"))
    parts += [cyl(0.025, 0.02, 0.08, sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), 0.0, "leg")
              for sx in (-1, 1) for sy in (-1, 1)]
    objs = [SceneObject(C["sofa"], "sofa", parts)]
    for k in range(int(rng.integers(0, 3))):
        x = (-1 if k == 0 else 1) * (w / 2 - aw - 0.28)
        objs.append(SceneObject(C["pillow"], "pillow", [
            box(U(rng, 0.38, 0.45), 0.12, U(rng, 0.36, 0.42), x, -d / 2 + bt + 0.07, sh, "fabric",
                yaw=U(rng, -0.25, 0.25))]))
    return Furniture(objs, w, d, bh)


def television(rng, P: Props, monitor: bool = False) -> Furniture:
    w = U(rng, 0.48, 0.62) if monitor else U(rng, 0.8, 1.3)
    h = w * (0.6 if monitor else 9 / 16)
    sz = 0.12 if monitor else 0.06
    parts = [box(0.28 if not monitor else 0.22, 0.2, 0.02, 0, 0, 0.0, "bezel"),
             box(0.05, 0.04, sz + 0.03, 0, -0.04, 0.02, "bezel"),
             box(w, 0.05, h, 0, -0.02, sz, "bezel"),
             box(w - 0.03, 0.01, h - 0.03, 0, 0.01, sz + 0.015, "screen")]
    return Furniture([SceneObject(C["television"], "monitor" if monitor else "tv", parts)], w, 0.2, sz + h)


def bookshelf(rng, P: Props, ceiling: float, cls: int = C["bookshelf"]) -> Furniture:
    w, d = U(rng, 0.7, 1.0) * P.width, U(rng, 0.28, 0.36)
    h = min(U(rng, 1.5, 2.0) * P.tall, ceiling - 0.2)
    t = 0.02
    n = int(rng.integers(4, 6))
    parts = [box(t, d, h, sx * (w / 2 - t / 2), 0, 0, "body") for sx in (-1, 1)]
    parts += [box(w, d, t, 0, 0, h - t, "body"), box(w - 2 * t, d - 0.02, 0.07, 0, 0.01, 0, "body"),
              box(w - 2 * t, 0.01, h - 0.07, 0, -d / 2 + 0.005, 0.07, "body")]
    levels = [0.07 + (h - 0.07 - t) * k / n for k in range(n)]
    parts += [box(w - 2 * t, d - 0.01, t, 0, 0.005, z - t, "body") for z in levels[1:]]
    objs = [SceneObject(cls, "bookshelf", parts)]
    for k, z in enumerate(levels):
        space = (levels[k + 1] - t if k + 1 < n else h - t) - z
        objs += _shelf_contents(rng, -w / 2 + t, w / 2 - t, -d / 2 + 0.02, d / 2, z, space)
    return Furniture(objs, w, d, h)


def _shelf_contents(rng, x0, x1, y0, y1, z, space, fill=None) -> list[SceneObject]:
    """Rows of books (each its own instance), the odd box or prop, on one shelf board."""
    objs: list[SceneObject] = []
    fill = U(rng, 0.35, 0.95) if fill is None else fill
    x = x0 + U(rng, 0.0, 0.1)
    depth = y1 - y0
    while x < x1 - 0.03:
        r = rng.random()
        if r < 0.12 and x1 - x > 0.3:  # a box
            bw = U(rng, 0.15, min(0.35, x1 - x - 0.01))
            bh = min(U(rng, 0.1, 0.3), space - 0.03)
            if bh > 0.05:
                objs.append(SceneObject(C["box"], "box", [box(bw, depth * U(rng, 0.6, 0.9), bh, x + bw / 2,
                                                              (y0 + y1) / 2, z, "body")]))
            x += bw + 0.02
        elif r < 0.12 + (1 - fill) * 0.4:  # a gap
            x += U(rng, 0.05, 0.2)
        elif r < 0.17 + (1 - fill) * 0.4:  # a prop (vase, figure)
            rr = U(rng, 0.03, 0.06)
            ph = min(U(rng, 0.08, 0.25), space - 0.03)
            if ph > 0.04 and x + 2 * rr < x1:
                objs.append(SceneObject(C["otherprop"], "vase", [cyl(rr, rr * U(rng, 0.5, 1.2), ph, x + rr,
                                                                     (y0 + y1) / 2, z, "body")]))
            x += 2 * rr + 0.03
        else:  # a run of books
            for _ in range(int(rng.integers(3, 12))):
                bw = U(rng, 0.018, 0.05)
                if x + bw > x1:
                    break
                bh = min(U(rng, 0.15, 0.3), space - 0.02)
                if bh < 0.06:
                    break
                bd = depth * U(rng, 0.65, 0.95)
                objs.append(SceneObject(C["books"], "book", [box(bw, bd, bh, x + bw / 2, y1 - bd / 2 - 0.01, z,
                                                                 "body")]))
                x += bw + 0.002
    return objs


def shelf_unit(rng, P: Props) -> Furniture:
    """Open metal shelves (class shelves), loaded with boxes, books and props."""
    w, d, h = U(rng, 0.7, 1.2) * P.width, U(rng, 0.3, 0.45), U(rng, 0.9, 1.8) * P.tall
    n = int(rng.integers(3, 5))
    parts = [box(0.025, 0.025, h, sx * (w / 2 - 0.0125), sy * (d / 2 - 0.0125), 0, "metal")
             for sx in (-1, 1) for sy in (-1, 1)]
    levels = [0.08 + (h - 0.1) * k / (n - 1) for k in range(n)]
    parts += [box(w, d, 0.02, 0, 0, z - 0.02, "body") for z in levels]
    objs = [SceneObject(C["shelves"], "shelves", parts)]
    for k, z in enumerate(levels[:-1]):
        objs += _shelf_contents(rng, -w / 2 + 0.03, w / 2 - 0.03, -d / 2 + 0.02, d / 2 - 0.01, z,
                                levels[k + 1] - z - 0.02, fill=U(rng, 0.3, 0.8))
    return Furniture(objs, w, d, h, [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03, h)])


def wall_shelf(rng, P: Props) -> Furniture:
    """A board on two brackets (class shelves), mounted on a wall, with items."""
    w, d = U(rng, 0.6, 1.2), U(rng, 0.2, 0.28)
    parts = [box(w, d, 0.025, 0, d / 2, 0.0, "body")]
    parts += [box(0.02, d * 0.8, 0.12, sx * (w / 2 - 0.1), d * 0.4, -0.12, "metal") for sx in (-1, 1)]
    objs = [SceneObject(C["shelves"], "wall shelf", parts)]
    objs += _shelf_contents(rng, -w / 2 + 0.02, w / 2 - 0.02, 0.01, d - 0.01, 0.025, 0.3, fill=U(rng, 0.3, 0.7))
    return Furniture(objs, w, d, 0.35)


def toilet(rng, P: Props) -> Furniture:
    parts = [box(U(rng, 0.36, 0.42), 0.18, 0.36, 0, -0.26, 0.42 * P.seat, "ceramic"),
             cyl(0.14, 0.19, 0.38 * P.seat, 0, 0.02, 0.0, "ceramic"),
             cyl(0.2, 0.2, 0.03, 0, 0.04, 0.38 * P.seat, "ceramic"),
             box(0.2, 0.16, 0.42 * P.seat, 0, -0.2, 0.0, "ceramic")]
    return Furniture([SceneObject(C["toilet"], "toilet", parts)], 0.42, 0.7, 0.42 * P.seat + 0.36)


def bathtub(rng, P: Props) -> Furniture:
    length, w, h = U(rng, 1.5, 1.7), U(rng, 0.7, 0.8) * P.depth, U(rng, 0.5, 0.58)
    t = 0.08
    parts = [box(length, w, 0.1, 0, 0, 0, "ceramic"),
             box(length, t, h, 0, -w / 2 + t / 2, 0, "ceramic"), box(length, t, h, 0, w / 2 - t / 2, 0, "ceramic"),
             box(t, w, h, -length / 2 + t / 2, 0, 0, "ceramic"), box(t, w, h, length / 2 - t / 2, 0, 0, "ceramic")]
    objs = [SceneObject(C["bathtub"], "bathtub", parts)]
    if rng.random() < 0.8:
        cw = length * U(rng, 0.35, 0.7)
        side = 1 if rng.random() < 0.5 else -1
        objs.append(SceneObject(C["shower curtain"], "shower curtain", [
            box(length, 0.02, 0.02, 0, w / 2 - 0.02, 1.95, "metal"),
            box(cw, 0.03, 1.3, side * (length / 2 - cw / 2), w / 2 - 0.02, 0.62, "fabric")]))
    return Furniture(objs, length, w, h)


def vanity(rng, P: Props) -> Furniture:
    """Bathroom vanity: a cabinet, a counter top and a sink on it."""
    w, d, h = U(rng, 0.6, 1.1) * P.width, U(rng, 0.45, 0.55), U(rng, 0.78, 0.86) * P.table
    cab = _drawer_unit(rng, C["cabinet"], "vanity cabinet", w, d, h - 0.04, int(rng.integers(1, 3)), 1,
                       handles="vertical", plinth=0.06)
    counter = SceneObject(C["counter"], "counter", [box(w + 0.02, d + 0.04, 0.04, 0, 0.01, h - 0.04, "top")])
    sink = _sink(rng, 0.0, 0.0, h, min(0.5, w - 0.1), d - 0.1)
    return Furniture(cab.objects + [counter, sink], w + 0.02, d + 0.05, h + 0.25)


def _sink(rng, x, y, z, w, d) -> SceneObject:
    return SceneObject(C["sink"], "sink", [
        box(w, d, 0.02, x, y, z, "ceramic"), box(w - 0.06, d - 0.06, 0.021, x, y, z, "basin"),
        cyl(0.015, 0.015, 0.2, x, y - d / 2 - 0.03, z, "metal"),
        box(0.025, 0.12, 0.02, x, y - d / 2 + 0.03, z + 0.18, "metal")])


def kitchen_run(rng, P: Props, length: float, with_sink: bool) -> Furniture:
    """Base cabinets (one instance per unit) under one counter top, optionally with a sink."""
    h, d = U(rng, 0.86, 0.92) * P.table, U(rng, 0.58, 0.62)
    n = max(1, int(length / 0.6))
    uw = length / n
    objs: list[SceneObject] = []
    for k in range(n):
        drawers = rng.random() < 0.3
        unit = _drawer_unit(rng, C["cabinet"], "base cabinet", uw - 0.004, d - 0.02, h - 0.04, 1, 3 if drawers else 1,
                            plinth=0.1, handles="bar")
        objs += [o.placed(-length / 2 + uw * (k + 0.5), -0.01, 0.0) for o in unit.objects]
    objs.append(SceneObject(C["counter"], "counter", [box(length + 0.02, d + 0.03, 0.04, 0, 0.01, h - 0.04, "top")]))
    if with_sink and length > 1.0:
        sx = U(rng, -length / 2 + 0.45, length / 2 - 0.45)
        objs.append(_sink(rng, sx, 0.03, h, 0.55, 0.42))
    return Furniture(objs, length + 0.02, d + 0.04, h,
                     [(-length / 2, -d / 2 + 0.02, length / 2, d / 2 - 0.02, h)])


def upper_cabinets(rng, P: Props, length: float) -> Furniture:
    """Wall cabinets (mounted; local y = 0 is the wall)."""
    h, d = U(rng, 0.6, 0.75) * P.tall, 0.34
    n = max(1, int(length / 0.6))
    uw = length / n
    objs = []
    for k in range(n):
        x = -length / 2 + uw * (k + 0.5)
        parts = [box(uw - 0.004, d, h, x, d / 2, 0, "body"),
                 front(uw - 0.01, h - 0.01, d, 0.005, x=x),
                 box(0.02, 0.025, 0.14, x + (uw / 2 - 0.06) * (1 if k % 2 else -1), d + 0.024, 0.03, "handle")]
        objs.append(SceneObject(C["cabinet"], "wall cabinet", parts))
    return Furniture(objs, length, d, h)


def floor_lamp(rng, P: Props) -> Furniture:
    h = U(rng, 1.35, 1.65)
    parts = [cyl(0.15, 0.14, 0.03, 0, 0, 0, "body"), cyl(0.013, 0.013, h - 0.25, 0, 0, 0.03, "body"),
             cyl(0.22, 0.14, 0.28, 0, 0, h - 0.28, "shade")]
    return Furniture([SceneObject(C["lamp"], "floor lamp", parts)], 0.44, 0.44, h)


def table_lamp(rng) -> SceneObject:
    h = U(rng, 0.35, 0.5)
    return SceneObject(C["lamp"], "table lamp", [
        cyl(0.07, 0.06, 0.03, 0, 0, 0, "body"), cyl(0.012, 0.012, h - 0.2, 0, 0, 0.03, "body"),
        cyl(0.15, 0.1, 0.2, 0, 0, h - 0.2, "shade")])


def small_prop(rng) -> SceneObject:
    """Bottle, cup, vase or plant for a surface (class otherprop)."""
    r = rng.random()
    if r < 0.3:
        rr, h = U(rng, 0.03, 0.045), U(rng, 0.2, 0.32)
        return SceneObject(C["otherprop"], "bottle", [cyl(rr, rr, h * 0.7, 0, 0, 0, "body"),
                                                      cyl(rr, rr * 0.35, h * 0.3, 0, 0, h * 0.7, "body")])
    if r < 0.6:
        return SceneObject(C["otherprop"], "cup", [cyl(0.04, 0.045, 0.1, 0, 0, 0, "body")])
    if r < 0.8:
        return SceneObject(C["otherprop"], "plant", [cyl(0.06, 0.08, 0.12, 0, 0, 0, "pot"),
                                                     cyl(0.1, 0.05, 0.2, 0, 0, 0.12, "foliage")])
    return SceneObject(C["otherprop"], "kettle", [box(0.2, 0.14, 0.22, 0, 0, 0, "body"),
                                                  box(0.04, 0.1, 0.03, 0.06, 0, 0.22, "body")])


def plant(rng) -> Furniture:
    r, h = U(rng, 0.12, 0.2), U(rng, 0.6, 1.2)
    return Furniture([SceneObject(C["otherprop"], "plant", [
        cyl(r * 0.8, r, r * 1.6, 0, 0, 0, "pot"), cyl(r * 1.6, r * 0.7, h * 0.45, 0, 0, r * 1.6, "foliage"),
        cyl(r * 1.2, r * 0.3, h * 0.5, 0, 0, r * 1.6 + h * 0.4, "foliage")])], 3.2 * r, 3.2 * r, r * 1.6 + h)


def trash_can(rng) -> Furniture:
    r, h = U(rng, 0.12, 0.17), U(rng, 0.3, 0.45)
    return Furniture([SceneObject(C["otherfurniture"], "trash can", [cyl(r * 0.85, r, h, 0, 0, 0, "body")])],
                     2 * r, 2 * r, h)


def stool(rng, P: Props) -> Furniture:
    h = U(rng, 0.42, 0.5) * P.seat
    parts = [cyl(0.17, 0.17, 0.04, 0, 0, h - 0.04, "body")]
    parts += [box(0.03, 0.03, h - 0.04, 0.1 * np.cos(a), 0.1 * np.sin(a), 0, "body") for a in (0.3, 2.4, 4.5)]
    return Furniture([SceneObject(C["otherfurniture"], "stool", parts)], 0.36, 0.36, h)


def cardboard_box(rng) -> Furniture:
    w, d, h = U(rng, 0.25, 0.55), U(rng, 0.25, 0.45), U(rng, 0.2, 0.45)
    parts = [box(w, d, h, 0, 0, 0, "body")]
    objs = [SceneObject(C["box"], "box", parts)]
    if rng.random() < 0.35:
        w2, d2 = w * U(rng, 0.6, 0.9), d * U(rng, 0.6, 0.9)
        objs.append(SceneObject(C["box"], "box", [box(w2, d2, U(rng, 0.15, 0.3), 0, 0, h, "body",
                                                      yaw=U(rng, -0.3, 0.3))]))
    return Furniture(objs, w, d, h)


def bag(rng) -> Furniture:
    w, d, h = U(rng, 0.3, 0.42), U(rng, 0.15, 0.22), U(rng, 0.3, 0.45)
    return Furniture([SceneObject(C["bag"], "bag", [box(w, d, h, 0, 0, 0, "body"),
                                                    box(w * 0.5, 0.02, 0.12, 0, 0, h, "body")])], w, d, h + 0.1)


def clothes_pile(rng) -> Furniture:
    w, d = U(rng, 0.35, 0.6), U(rng, 0.3, 0.5)
    parts = [box(w, d, U(rng, 0.05, 0.12), 0, 0, 0, "fabric", yaw=U(rng, -0.4, 0.4)),
             box(w * 0.7, d * 0.7, 0.06, U(rng, -0.05, 0.05), 0, 0.05, "fabric", yaw=U(rng, -0.6, 0.6))]
    return Furniture([SceneObject(C["clothes"], "clothes", parts)], w * 1.2, d * 1.2, 0.15)


def floor_mat(rng, w, d) -> SceneObject:
    return SceneObject(C["floor mat"], "floor mat", [box(w, d, 0.008, 0, 0, 0.0, "fabric")])


# Wall-mounted items: local y = 0 is the wall plane, +y into the room, z absolute height.


def picture(rng, w=None, h=None) -> tuple[SceneObject, float, float]:
    w = U(rng, 0.3, 0.9) if w is None else w
    h = U(rng, 0.3, 0.7) if h is None else h
    f = U(rng, 0.015, 0.04)
    return SceneObject(C["picture"], "picture", [
        box(w, 0.025, h, 0, 0.0125, 0, "frame"), box(w - 2 * f, 0.01, h - 2 * f, 0, 0.03, f, "art")]), w, h


def mirror(rng, w, h) -> SceneObject:
    return SceneObject(C["mirror"], "mirror", [box(w, 0.02, h, 0, 0.01, 0, "frame"),
                                               box(w - 0.04, 0.008, h - 0.04, 0, 0.024, 0.02, "glass")])


def whiteboard(rng, w, h) -> SceneObject:
    return SceneObject(C["whiteboard"], "whiteboard", [
        box(w, 0.02, h, 0, 0.01, 0, "frame"), box(w - 0.03, 0.008, h - 0.03, 0, 0.024, 0.015, "board"),
        box(w * 0.6, 0.06, 0.02, 0, 0.03, -0.02, "frame")])


def towel(rng) -> tuple[SceneObject, float, float]:
    w, h = U(rng, 0.3, 0.5), U(rng, 0.4, 0.7)
    return SceneObject(C["towel"], "towel", [
        box(w + 0.12, 0.05, 0.02, 0, 0.025, h - 0.02, "metal"), box(w, 0.03, h, 0, 0.05, 0, "fabric")]), w + 0.12, h


def radiator(rng, w) -> SceneObject:
    return SceneObject(C["otherstructure"], "radiator", [box(w, 0.08, U(rng, 0.4, 0.55), 0, 0.06, 0, "body")])


# ------------------------------------------------------------------------------------------------
# Placement.


class _Placer:
    """Footprints on the floor and spans on the walls, with the overlap tests of the module doc."""

    def __init__(self, W: float, D: float, H: float, seed: int):
        self.W, self.D, self.H, self.seed = W, D, H, seed
        self.rng = self.step("placer")
        self.rects: list[tuple[float, float, float, float]] = []  # x0, y0, x1, y1 occupied floor
        self.spans: dict[int, list[tuple[float, float, float, float]]] = {w: [] for w in range(4)}  # a0, a1, z0, z1
        self.objects: list[SceneObject] = []
        self.surfaces: list[tuple[float, float, float, float, float]] = []

    def step(self, name: str, k: int = 0) -> np.random.Generator:
        """Switch to the random stream of one named layout step and return it.

        Each step (the bed, window 2, ...) draws from its own stream, so a placement that fails or
        succeeds differently (other proportions in the other domain) changes nothing else: both
        domains furnish a seed's room alike."""
        self.rng = stream_rng(self.seed, STREAM_LAYOUT, zlib.crc32(name.encode()), k)
        return self.rng

    def wall_len(self, w: int) -> float:
        return self.W if w % 2 == 0 else self.D

    def frame(self, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        origin = [(0.0, 0.0), (self.W, 0.0), (self.W, self.D), (0.0, self.D)][w]
        yaw = w * np.pi / 2
        t = np.array([np.cos(yaw), np.sin(yaw)])
        n = np.array([-np.sin(yaw), np.cos(yaw)])
        return np.array(origin), np.round(t, 12), np.round(n, 12), yaw

    def wall_interval(self, w: int, r) -> tuple[float, float, float]:
        """Extent (a0, a1) along wall w of a world rectangle and its distance to that wall."""
        x0, y0, x1, y1 = r
        return [(x0, x1, y0), (y0, y1, self.W - x1), (self.W - x1, self.W - x0, self.D - y1),
                (self.D - y1, self.D - y0, x0)][w]

    def _rect_free(self, r, margin: float) -> bool:
        x0, y0, x1, y1 = r
        if x0 < -1e-6 or y0 < -1e-6 or x1 > self.W + 1e-6 or y1 > self.D + 1e-6:
            return False
        return all(x0 >= b[2] + margin or x1 <= b[0] - margin or y0 >= b[3] + margin or y1 <= b[1] - margin
                   for b in self.rects)

    def _span_free(self, w: int, a0: float, a1: float, z0: float, z1: float, margin: float = 0.03) -> bool:
        return all(a0 >= s[1] + margin or a1 <= s[0] - margin or z0 >= s[3] or z1 <= s[2] for s in self.spans[w])

    def _world_rect(self, x, y, yaw_index, w, d):
        hw, hd = (w / 2, d / 2) if yaw_index % 2 == 0 else (d / 2, w / 2)
        return (x - hw, y - hd, x + hw, y + hd)

    def _touching_spans(self, r) -> list[tuple[int, float, float]]:
        """Walls a footprint stands against (within 12 cm), with its extent along each."""
        out = []
        for w in range(4):
            a0, a1, dist = self.wall_interval(w, r)
            if dist < 0.12:
                out.append((w, a0, a1))
        return out

    def try_floor(self, f: Furniture, x: float, y: float, yaw_index: int, margin: float = 0.04,
                  keep_free: bool = True) -> bool:
        """Place f with its centre at (x, y), turned by yaw_index * 90 deg, if the spot is free."""
        r = self._world_rect(x, y, yaw_index, f.width, f.depth)
        if not self._rect_free(r, margin):
            return False
        touching = self._touching_spans(r)
        if not all(self._span_free(w, a0, a1, 0.0, f.height, margin=0.0) for w, a0, a1 in touching):
            return False
        yaw = yaw_index * np.pi / 2
        self.objects += [o.placed(x, y, yaw) for o in f.objects]
        if keep_free:
            self.rects.append(r)
        for w, a0, a1 in touching:
            self.spans[w].append((a0, a1, 0.0, f.height))
        c, s = round(np.cos(yaw)), round(np.sin(yaw))
        for sx0, sy0, sx1, sy1, z in f.surfaces:
            xs = [x + c * px - s * py for px, py in ((sx0, sy0), (sx1, sy1))]
            ys = [y + s * px + c * py for px, py in ((sx0, sy0), (sx1, sy1))]
            self.surfaces.append((min(xs), min(ys), max(xs), max(ys), z))
        return True

    def wall_spot(self, w: int, a: float, d: float) -> tuple[float, float]:
        o, t, n, _ = self.frame(w)
        p = o + a * t + d * n
        return float(p[0]), float(p[1])

    def against_wall(self, f: Furniture, walls=None, a: float | None = None, tries: int = 40,
                     gap: float = 0.01) -> tuple[int, float] | None:
        """Place f with its back to a wall (random wall and position unless given)."""
        walls = list(range(4)) if walls is None else list(walls)
        for _ in range(tries):
            w = walls[int(self.rng.integers(len(walls)))]
            length = self.wall_len(w)
            if f.width > length - 0.04:
                continue
            aa = a if a is not None else U(self.rng, f.width / 2 + 0.02, length - f.width / 2 - 0.02)
            x, y = self.wall_spot(w, aa, f.depth / 2 + gap)
            if self.try_floor(f, x, y, w):
                return w, aa
            if a is not None:
                return None
        return None

    def mount(self, objs: list[SceneObject], w: int, a: float, z0: float, width: float, height: float,
              margin: float = 0.05, absolute_z: bool = False) -> bool:
        """Hang wall-mounted objects (local y = 0 on the wall, z from z0 unless absolute_z) at a on wall w."""
        length = self.wall_len(w)
        a0, a1 = a - width / 2, a + width / 2
        if a0 < 0.05 or a1 > length - 0.05 or z0 < 0 or z0 + height > self.H - 0.02:
            return False
        if not self._span_free(w, a0, a1, z0, z0 + height, margin):
            return False
        x, y = self.wall_spot(w, a, 0.0)
        self.objects += [o.placed(x, y, w * np.pi / 2, 0.0 if absolute_z else z0) for o in objs]
        self.spans[w].append((a0, a1, z0, z0 + height))
        return True

    def mount_random(self, objs, width, height, z_range, walls=None, tries=30) -> tuple[int, float] | None:
        walls = list(range(4)) if walls is None else list(walls)
        for _ in range(tries):
            w = walls[int(self.rng.integers(len(walls)))]
            length = self.wall_len(w)
            if width > length - 0.2:
                continue
            a = U(self.rng, width / 2 + 0.1, length - width / 2 - 0.1)
            if self.mount(objs, w, a, U(self.rng, *z_range), width, height):
                return w, a
        return None

    def keep_out(self, r) -> None:
        self.rects.append(r)

    def loose(self, f: Furniture, x: float, y: float, yaw: float) -> None:
        """Place f at any yaw without a free-spot test (a chair pulled up to a table) and reserve
        its bounding square, so later furniture keeps clear of it."""
        self.objects += [o.placed(x, y, yaw) for o in f.objects]
        r = max(f.width, f.depth) / 2
        self.rects.append((max(0.0, x - r), max(0.0, y - r), min(self.W, x + r), min(self.D, y + r)))

    def on_surfaces(self, make, n: int, tries: int = 20) -> int:
        """Put n small objects from make() -> (SceneObject, radius) on random free surface spots."""
        placed = 0
        used: list[tuple[float, float, float]] = []
        for _ in range(n * tries):
            if placed >= n or not self.surfaces:
                break
            x0, y0, x1, y1, z = self.surfaces[int(self.rng.integers(len(self.surfaces)))]
            obj, rad = make()
            if x1 - x0 < 2 * rad or y1 - y0 < 2 * rad:
                continue
            x, y = U(self.rng, x0 + rad, x1 - rad), U(self.rng, y0 + rad, y1 - rad)
            if any(abs(z - uz) < 0.01 and np.hypot(x - ux, y - uy) < rad + ur + 0.02 for ux, uy, uz, ur in used):
                continue
            used.append((x, y, z, rad))
            self.objects.append(obj.placed(x, y, U(self.rng, -0.5, 0.5) if obj.kind != "monitor" else 0.0, z))
            placed += 1
        return placed


# ------------------------------------------------------------------------------------------------
# Rooms.

_ROOM_SIZE = {  # (width range, depth range) in metres before the domain's room scale
    "bedroom": ((3.2, 4.6), (3.0, 4.2)),
    "living_room": ((4.0, 6.0), (3.5, 5.0)),
    "kitchen": ((3.0, 4.6), (2.8, 4.0)),
    "bathroom": ((2.5, 3.4), (2.2, 3.0)),
    "office": ((3.2, 5.0), (3.0, 4.5)),
}


def _structure(pl: _Placer, room_type: str, reference_height: float) -> None:
    """Walls, floor, ceiling, doors, windows (with curtains / blinds / radiators).

    Sized against the ceiling height at reference proportions, so that doors and windows are the
    same in both domains."""
    W, D, H = pl.W, pl.D, pl.H
    t = 0.1
    walls = [((W + 2 * t, t), (W / 2, -t / 2)), ((t, D + 2 * t), (W + t / 2, D / 2)),
             ((W + 2 * t, t), (W / 2, D + t / 2)), ((t, D + 2 * t), (-t / 2, D / 2))]
    for k, ((sx, sy), (cx, cy)) in enumerate(walls):
        # Skirting board along the inner face: part of the wall, as in ScanNet's labels.
        o, tt, n, yaw = pl.frame(k)
        length = pl.wall_len(k)
        mid = o + tt * length / 2 + n * 0.0075
        parts = [box(sx, sy, H + 0.2, cx, cy, -0.1, "paint"),
                 Part("box", (length, 0.015, 0.08), (float(mid[0]), float(mid[1]), 0.04), "trim", yaw)]
        pl.objects.append(SceneObject(C["wall"], "wall", parts))
    pl.objects.append(SceneObject(C["floor"], "floor", [box(W + 2 * t, D + 2 * t, t, W / 2, D / 2, -t, "floor")]))
    pl.objects.append(SceneObject(C["ceiling"], "ceiling", [box(W + 2 * t, D + 2 * t, t, W / 2, D / 2, H, "ceiling")]))

    rng = pl.step("doors")
    n_doors = 2 if room_type == "living_room" and rng.random() < 0.4 else 1
    for door in range(n_doors):
        rng = pl.step("door", door)
        for _try in range(30):
            w = int(rng.integers(4))
            dw, dh = U(rng, 0.8, 0.92), min(U(rng, 2.0, 2.1), reference_height - 0.15)
            length = pl.wall_len(w)
            if length < dw + 0.4:
                continue
            a = U(rng, dw / 2 + 0.15, length - dw / 2 - 0.15)
            if not pl._span_free(w, a - dw / 2 - 0.1, a + dw / 2 + 0.1, 0, dh + 0.1):
                continue
            hand = 1 if rng.random() < 0.5 else -1
            parts = [front(dw, dh, 0.005, 0.0, panels=(1, 2) if rng.random() < 0.5 else (1, 1), role="body",
                           thick=0.04),
                     box(0.07, 0.02, dh + 0.07, -dw / 2 - 0.035, 0.01, 0, "frame"),
                     box(0.07, 0.02, dh + 0.07, dw / 2 + 0.035, 0.01, 0, "frame"),
                     box(dw + 0.14, 0.02, 0.07, 0, 0.01, dh, "frame"),
                     box(0.13, 0.05, 0.025, hand * (dw / 2 - 0.1), 0.07, 1.0, "handle"),
                     box(0.05, 0.03, 0.08, hand * (dw / 2 - 0.07), 0.055, 0.98, "handle")]
            pl.mount([SceneObject(C["door"], "door", parts)], w, a, 0.0, dw + 0.14, dh + 0.07, margin=0.0)
            x0, y0 = pl.wall_spot(w, a - dw / 2 - 0.05, 0.0)
            x1, y1 = pl.wall_spot(w, a + dw / 2 + 0.05, 0.95)
            pl.keep_out((min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)))
            break

    rng = pl.step("windows")
    n_windows = {"bathroom": int(rng.integers(0, 2)), "living_room": int(rng.integers(1, 4))}.get(
        room_type, int(rng.integers(1, 3)))
    for window in range(n_windows):
        rng = pl.step("window", window)
        for _try in range(30):
            w = int(rng.integers(4))
            small = room_type == "bathroom"
            ww = U(rng, 0.5, 0.8) if small else U(rng, 0.8, 1.6)
            wh = U(rng, 0.5, 0.8) if small else U(rng, 1.0, 1.45)
            sill = U(rng, 1.2, 1.4) if small else U(rng, 0.75, 1.0)
            length = pl.wall_len(w)
            if ww + 1.2 > length or sill + wh > reference_height - 0.15:
                continue
            a = U(rng, ww / 2 + 0.5, length - ww / 2 - 0.5)
            dressing = rng.random()
            curtain = room_type in ("bedroom", "living_room") and dressing < 0.8 or dressing < 0.2
            span_w = ww + (1.0 if curtain else 0.2)
            span_z0 = 0.0 if curtain else sill - 0.1
            top = min(sill + wh + 0.25, reference_height - 0.05)  # curtain rod included
            if not pl._span_free(w, a - span_w / 2, a + span_w / 2, span_z0, top):
                continue
            fw = 0.05
            parts = [box(ww, 0.015, wh, 0, 0.0075, sill, "glass"),
                     box(ww + 0.16, 0.14, 0.03, 0, 0.07, sill - 0.03, "frame"),
                     box(fw, 0.06, wh, -ww / 2 + fw / 2, 0.03, sill, "frame"),
                     box(fw, 0.06, wh, ww / 2 - fw / 2, 0.03, sill, "frame"),
                     box(ww, 0.06, fw, 0, 0.03, sill + wh - fw, "frame")]
            if ww > 1.0:
                parts.append(box(0.04, 0.05, wh, 0, 0.025, sill, "frame"))
            objs = [SceneObject(C["window"], "window", parts)]
            if curtain:
                ch = top - 0.05
                bottom = 0.02 if rng.random() < 0.7 else sill - 0.15
                rod = box(ww + 0.9, 0.03, 0.03, 0, 0.09, ch, "metal")
                for k, side in enumerate((-1, 1)):
                    cw = U(rng, 0.3, 0.55)
                    cx = side * (ww / 2 + 0.45 - cw / 2) + side * -U(rng, 0.0, 0.15)
                    panel = box(cw, 0.05, ch - bottom, cx, 0.1, bottom, "fabric")
                    objs.append(SceneObject(C["curtain"], "curtain", [panel, rod] if k == 0 else [panel]))
            elif dressing < 0.75:
                bh = wh * U(rng, 0.25, 0.9)
                objs.append(SceneObject(C["blinds"], "blinds", [box(ww - 0.1, 0.03, bh, 0, 0.09, sill + wh - bh,
                                                                    "slats"),
                                                                box(ww, 0.06, 0.06, 0, 0.09, sill + wh - 0.06,
                                                                    "slats")]))
            pl.mount(objs, w, a, span_z0, span_w, top - span_z0, margin=0.0, absolute_z=True)
            if rng.random() < 0.35 and sill > 0.7:
                rw = min(ww, U(rng, 0.6, 1.0))
                rad = radiator(rng, rw)
                x, y = pl.wall_spot(w, a, 0.0)
                pl.objects.append(rad.placed(x, y, w * np.pi / 2, 0.12))
                xa, ya = pl.wall_spot(w, a - rw / 2, 0.0)
                xb, yb = pl.wall_spot(w, a + rw / 2, 0.12)
                pl.keep_out((min(xa, xb), min(ya, yb), max(xa, xb), max(ya, yb)))
            break


def _ceiling_lights(pl: _Placer) -> tuple[np.ndarray, list[int]]:
    rng = pl.step("ceiling lights")
    W, D, H = pl.W, pl.D, pl.H
    n = 1 if W * D < 7 else (2 if W * D < 16 else 3)
    long_x = W >= D
    pos = []
    for k in range(n):
        f = (k + 0.5) / n
        x, y = (W * f, D * U(rng, 0.4, 0.6)) if long_x else (W * U(rng, 0.4, 0.6), D * f)
        pos.append((x + U(rng, -0.2, 0.2), y + U(rng, -0.2, 0.2)))
    lights, index = [], []
    for x, y in pos:
        r = U(rng, 0.14, 0.25)
        index.append(len(pl.objects))
        pl.objects.append(SceneObject(C["lamp"], "ceiling lamp", [cyl(r, r * 0.9, 0.07, x, y, H - 0.07, "diffuser"),
                                                                  cyl(0.04, 0.04, 0.02, x, y, H - 0.02, "body")]))
        lights.append((x, y, H - 0.25))
    return np.array(lights, dtype=np.float64), index


def _free_spot(pl: _Placer, f: Furniture, near_wall: bool, tries: int = 40) -> bool:
    for _ in range(tries):
        if near_wall:
            if pl.against_wall(f, tries=1, gap=U(pl.rng, 0.02, 0.15)):
                return True
        else:
            x = U(pl.rng, f.width / 2 + 0.3, pl.W - f.width / 2 - 0.3)
            y = U(pl.rng, f.depth / 2 + 0.3, pl.D - f.depth / 2 - 0.3)
            if pl.try_floor(f, x, y, int(pl.rng.integers(4))):
                return True
    return False


def _corner(pl: _Placer, f: Furniture, tries: int = 12) -> bool:
    for _ in range(tries):
        w = int(pl.rng.integers(4))
        length = pl.wall_len(w)
        a = f.width / 2 + 0.03 if pl.rng.random() < 0.5 else length - f.width / 2 - 0.03
        if pl.against_wall(f, walls=[w], a=a, tries=1):
            return True
    return False


def _dining_group(pl: _Placer, P: Props, n_chairs: int, office: bool = False) -> None:
    rng = pl.step("dining table")
    t = table(rng, P, "dining")
    for _ in range(20):
        x = U(rng, t.width / 2 + 0.7, max(t.width / 2 + 0.71, pl.W - t.width / 2 - 0.7))
        y = U(rng, t.depth / 2 + 0.7, max(t.depth / 2 + 0.71, pl.D - t.depth / 2 - 0.7))
        if pl.try_floor(t, x, y, 0, margin=0.5):
            break
    else:
        return
    spots = [(x - t.width / 4, y - t.depth / 2 - 0.05, 0), (x + t.width / 4, y - t.depth / 2 - 0.05, 0),
             (x - t.width / 4, y + t.depth / 2 + 0.05, 2), (x + t.width / 4, y + t.depth / 2 + 0.05, 2),
             (x - t.width / 2 - 0.05, y, 3), (x + t.width / 2 + 0.05, y, 1)]
    order = rng.permutation(len(spots))
    for j in order[:n_chairs]:
        cx, cy, k = spots[j]
        rng = pl.step("dining chair", int(j))
        c = chair(rng, P, office=office)
        # The chair's front (+y local) faces the table; pulled out a little, slightly turned.
        yaw_index = (k + 2) % 4
        off = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]][k]) * (c.depth / 2 * U(rng, 0.3, 0.9))
        pl.loose(c, cx + off[0], cy + off[1], yaw_index * np.pi / 2 + U(rng, -0.2, 0.2))
    rng = pl.step("dining props")
    if rng.random() < 0.5:
        pl.on_surfaces(lambda: (small_prop(rng), 0.06), int(rng.integers(1, 4)))


def _decor(pl: _Placer, n_pictures: int) -> None:
    for k in range(n_pictures):
        rng = pl.step("picture", k)
        obj, w, h = picture(rng)
        pl.mount_random([obj], w, h, (1.25, max(1.26, min(1.75, pl.H - h - 0.3))))


def _maybe(pl: _Placer, items, corner_first: bool = False) -> None:
    """Each (name, make(rng), probability): with that probability, put make's furniture by a wall."""
    for k, (name, make, p) in enumerate(items):
        rng = pl.step(name, k)
        if rng.random() < p:
            f = make(rng)
            if not (corner_first and _corner(pl, f)):
                _free_spot(pl, f, True)


def _maybe_wall_shelf(pl: _Placer, P: Props, p: float, heights: tuple[float, float]) -> None:
    """With probability p, a wall shelf mounted at a height drawn from `heights` (metres)."""
    rng = pl.step("wall shelf")
    if rng.random() < p:
        ws = wall_shelf(rng, P)
        pl.mount_random(ws.objects, ws.width, 0.45, heights)


def _key_piece(pl: _Placer, make) -> tuple[Furniture, tuple[int, float] | None]:
    """The room's main piece against a wall; if it does not fit, retry with other sizes, and at last
    stand it free in the room (then no wall position is returned)."""
    for _ in range(4):
        f = make()
        placed = pl.against_wall(f, tries=40)
        if placed:
            return f, placed
    _free_spot(pl, f, near_wall=False)
    return f, None


def _bedroom(pl: _Placer, P: Props) -> None:
    rng = pl.step("bed")
    b, placed = _key_piece(pl, lambda: bed(rng, P))
    if placed:
        w, a = placed
        for side in (-1, 1):
            rng = pl.step("night stand", side + 1)
            ns = night_stand(rng, P)
            na = a + side * (b.width / 2 + ns.width / 2 + 0.04)
            if pl.against_wall(ns, walls=[w], a=na, tries=1) and rng.random() < 0.75:
                x, y = pl.wall_spot(w, na, ns.depth / 2 + 0.01)
                pl.objects.append(table_lamp(rng).placed(x, y, U(rng, 0, np.pi), ns.height))
                pl.surfaces.pop()  # the lamp takes the night stand's top
        rng = pl.step("bed picture")
        obj, pw, ph = picture(rng, U(rng, 0.6, 1.2), U(rng, 0.4, 0.7))
        pl.mount([obj], w, a, b.height + U(rng, 0.15, 0.35), pw, ph)
        rng = pl.step("bed mat")
        if rng.random() < 0.6:
            x, y = pl.wall_spot(w, a + U(rng, -0.3, 0.3), b.depth + 0.45)
            mat = floor_mat(rng, U(rng, 1.2, 1.8), U(rng, 0.6, 0.9))
            pl.objects.append(mat.placed(x, y, w * np.pi / 2))
    rng = pl.step("wardrobe")
    wardrobe_ = wardrobe(rng, P, pl.H)
    _corner(pl, wardrobe_) or _free_spot(pl, wardrobe_, True)
    _maybe(pl, [("dresser", lambda r: dresser(r, P), 0.7)])
    rng = pl.step("desk")
    if rng.random() < 0.5:
        d = desk(rng, P)
        res = pl.against_wall(d)
        if res:
            w, a = res
            c = chair(rng, P)
            x, y = pl.wall_spot(w, a + U(rng, -0.2, 0.2), d.depth * 0.75 + 0.1)
            pl.loose(c, x, y, (w + 2) * np.pi / 2 + U(rng, -0.3, 0.3))
    rng = pl.step("mirror")
    if rng.random() < 0.4:
        mw, mh = U(rng, 0.4, 0.6), U(rng, 0.9, 1.4)
        pl.mount_random([mirror(rng, mw, mh)], mw, mh, (0.5, 0.7))
    _maybe(pl, [("bookshelf", lambda r: bookshelf(r, P, pl.H), 0.3), ("bag", bag, 0.5),
                ("clothes", clothes_pile, 0.4), ("box", cardboard_box, 0.4), ("plant", plant, 0.35),
                ("trash can", trash_can, 0.3), ("stool", lambda r: stool(r, P), 0.2)])
    _decor(pl, int(pl.step("pictures").integers(0, 3)))


def _living_room(pl: _Placer, P: Props) -> None:
    rng = pl.step("sofa")
    s, placed = _key_piece(pl, lambda: sofa(rng, P))
    if placed:
        w, a = placed
        rng = pl.step("coffee table")
        ct = table(rng, P, "coffee")
        x, y = pl.wall_spot(w, a, s.depth + 0.45 + ct.depth / 2)
        if pl.try_floor(ct, x, y, w):
            pl.on_surfaces(lambda: (small_prop(rng), 0.06), int(rng.integers(0, 3)))
            if rng.random() < 0.7:
                mat = floor_mat(rng, ct.width + U(rng, 0.6, 1.2), ct.depth + U(rng, 0.6, 1.0))
                pl.objects.append(mat.placed(x, y, w * np.pi / 2))
        rng = pl.step("sofa picture")
        obj, pw, ph = picture(rng, U(rng, 0.6, 1.2), U(rng, 0.4, 0.8))
        pl.mount([obj], w, a, s.height + U(rng, 0.2, 0.4), pw, ph)
        # TV on a sideboard on the opposite wall.
        rng = pl.step("tv")
        sb = low_cabinet(rng, P)
        opp = (w + 2) % 4
        la = pl.wall_len(opp) - a + U(rng, -0.3, 0.3)
        la = float(np.clip(la, sb.width / 2 + 0.05, pl.wall_len(opp) - sb.width / 2 - 0.05))
        res = pl.against_wall(sb, walls=[opp], a=la, tries=1) or pl.against_wall(sb)
        if res:
            w2, a2 = res
            tv = television(rng, P)
            x, y = pl.wall_spot(w2, a2, sb.depth / 2)
            pl.objects += [o.placed(x, y, w2 * np.pi / 2, sb.height) for o in tv.objects]
            pl.surfaces.pop()  # the sideboard's top holds the TV
    _maybe(pl, [("bookshelf", lambda r: bookshelf(r, P, pl.H), 0.7), ("shelves", lambda r: shelf_unit(r, P), 0.4),
                ("floor lamp", lambda r: floor_lamp(r, P), 0.7), ("side table", lambda r: table(r, P, "side"), 0.5),
                ("plant", plant, 0.7), ("chair", lambda r: chair(r, P), 0.4), ("box", cardboard_box, 0.3),
                ("stool", lambda r: stool(r, P), 0.3)], corner_first=True)
    rng = pl.step("dining")
    if rng.random() < 0.3 and pl.W * pl.D > 20:
        _dining_group(pl, P, int(rng.integers(2, 5)))
    rng = pl.step("props")
    pl.on_surfaces(lambda: (small_prop(rng), 0.06), int(rng.integers(1, 4)))
    _decor(pl, int(pl.step("pictures").integers(1, 4)))


def _kitchen(pl: _Placer, P: Props) -> None:
    rng = pl.step("kitchen run")
    w = int(rng.integers(4))
    length = pl.wall_len(w)
    fr = fridge(rng, P, pl.H)
    run_len = min(length - fr.width - 0.1, U(rng, 1.8, 3.2))
    run = kitchen_run(rng, P, max(0.6, run_len), with_sink=True)
    left = rng.random() < 0.5
    fa = fr.width / 2 + 0.02 if left else length - fr.width / 2 - 0.02
    ra = (fr.width + 0.04 + run.width / 2) if left else (length - fr.width - 0.04 - run.width / 2)
    got_run = pl.against_wall(run, walls=[w], a=ra, tries=1) or pl.against_wall(run, tries=60)
    if got_run:
        rw, raa = got_run
        rng = pl.step("upper cabinets")
        up = upper_cabinets(rng, P, run.width - 0.02)
        if rng.random() < 0.8:
            pl.mount(up.objects, rw, raa, U(rng, 1.42, 1.52), up.width, up.height, margin=0.0)
        rng = pl.step("second run")
        if rng.random() < 0.5:  # a second, shorter run around the corner
            w2 = (rw + (1 if rng.random() < 0.5 else 3)) % 4
            run2 = kitchen_run(rng, P, U(rng, 0.6, 1.6), with_sink=False)
            pl.against_wall(run2, walls=[w2], tries=10)
    pl.step("fridge")
    if not pl.against_wall(fr, walls=[w], a=fa, tries=1):
        _corner(pl, fr) or _free_spot(pl, fr, True)
    rng = pl.step("counter props")
    pl.on_surfaces(lambda: (small_prop(rng), 0.1), int(rng.integers(2, 6)))
    pl.on_surfaces(lambda: (SceneObject(C["box"], "box", [box(U(rng, 0.15, 0.3), U(rng, 0.12, 0.25),
                                                                U(rng, 0.1, 0.3), 0, 0, 0, "body")]), 0.18),
                   int(rng.integers(0, 3)))
    _dining_group(pl, P, int(pl.step("dining").integers(2, 5)))
    rng = pl.step("towel")
    if rng.random() < 0.6:
        obj, tw, th = towel(rng)
        pl.mount_random([obj], tw, th, (0.9, 1.3))
    _maybe_wall_shelf(pl, P, 0.4, (1.4, 1.7))
    _maybe(pl, [("trash can", trash_can, 0.6), ("box", cardboard_box, 0.3), ("stool", lambda r: stool(r, P), 0.3)])
    rng = pl.step("mat")
    if rng.random() < 0.4 and got_run:
        rw, raa = got_run
        x, y = pl.wall_spot(rw, raa, run.depth + 0.4)
        pl.objects.append(floor_mat(rng, U(rng, 0.8, 1.2), U(rng, 0.5, 0.7)).placed(x, y, rw * np.pi / 2))
    _decor(pl, int(pl.step("pictures").integers(0, 2)))


def _bathroom(pl: _Placer, P: Props) -> None:
    rng = pl.step("bathtub")
    tub = bathtub(rng, P)
    _corner(pl, tub, tries=20) or _free_spot(pl, tub, True)
    rng = pl.step("vanity")
    v, res = _key_piece(pl, lambda: vanity(rng, P))
    if res:
        w, a = res
        mw, mh = min(v.width, U(rng, 0.5, 0.9)), U(rng, 0.6, 0.9)
        pl.mount([mirror(rng, mw, mh)], w, a, v.height + 0.05, mw, mh)
        pl.on_surfaces(lambda: (small_prop(rng), 0.05), int(rng.integers(0, 3)))
    rng = pl.step("toilet")
    _free_spot(pl, toilet(rng, P), True)
    for k in range(int(pl.step("towels").integers(1, 3))):
        rng = pl.step("towel", k)
        obj, tw, th = towel(rng)
        pl.mount_random([obj], tw, th, (0.8, 1.2))
    _maybe_wall_shelf(pl, P, 0.5, (1.3, 1.6))
    rng = pl.step("mat")
    if rng.random() < 0.7:
        x, y = (pl.W / 2 + U(rng, -0.3, 0.3), pl.D / 2 + U(rng, -0.3, 0.3))
        mat = floor_mat(rng, U(rng, 0.6, 0.9), U(rng, 0.4, 0.6))
        pl.objects.append(mat.placed(x, y, float(rng.integers(2)) * np.pi / 2))
    _maybe(pl, [("trash can", trash_can, 0.5), ("clothes", clothes_pile, 0.3)])


def _office(pl: _Placer, P: Props) -> None:
    for k in range(int(pl.step("desks").integers(1, 4))):
        rng = pl.step("desk", k)
        d = desk(rng, P)
        res = pl.against_wall(d, tries=30)
        if not res:
            continue
        w, a = res
        x, y = pl.wall_spot(w, a, d.depth / 2 - 0.1)
        if rng.random() < 0.8:
            tv = television(rng, P, monitor=True)
            pl.objects += [o.placed(x, y, w * np.pi / 2, d.height) for o in tv.objects]
        c = chair(rng, P, office=True)
        cx, cy = pl.wall_spot(w, a + U(rng, -0.25, 0.25), d.depth + U(rng, 0.1, 0.35))
        pl.loose(c, cx, cy, (w + 2) * np.pi / 2 + U(rng, -0.5, 0.5))
    rng = pl.step("desk props")
    pl.on_surfaces(lambda: (SceneObject(C["paper"], "paper", [box(0.21, 0.297, 0.004, 0, 0, 0, "paper")]), 0.19),
                   int(rng.integers(1, 5)))
    pl.on_surfaces(lambda: (table_lamp(rng), 0.15), int(rng.random() < 0.4))
    pl.on_surfaces(lambda: (small_prop(rng), 0.06), int(rng.integers(0, 3)))
    pl.on_surfaces(lambda: (SceneObject(C["books"], "book", [box(U(rng, 0.15, 0.25), U(rng, 0.2, 0.3),
                                                                   U(rng, 0.02, 0.05), 0, 0, 0, "body")]), 0.2),
                   int(rng.integers(0, 3)))
    for k in range(int(pl.step("bookshelves").integers(1, 3))):
        rng = pl.step("bookshelf", k)
        _free_spot(pl, bookshelf(rng, P, pl.H), True)
    for k in range(int(pl.step("filing cabinets").integers(1, 3))):
        rng = pl.step("filing cabinet", k)
        fc = filing_cabinet(rng, P)
        _corner(pl, fc) or _free_spot(pl, fc, True)
    rng = pl.step("whiteboard")
    if rng.random() < 0.85:
        ww, wh = U(rng, 1.2, 1.8), U(rng, 0.9, 1.2)
        pl.mount_random([whiteboard(rng, ww, wh)], ww, wh, (0.85, 1.0))
    rng = pl.step("meeting table")
    if rng.random() < 0.4 and pl.W * pl.D > 15:
        _dining_group(pl, P, int(rng.integers(2, 5)), office=True)
    _maybe(pl, [("box", cardboard_box, 0.7), ("box 2", cardboard_box, 0.4), ("trash can", trash_can, 0.6),
                ("plant", plant, 0.5), ("shelves", lambda r: shelf_unit(r, P), 0.3), ("bag", bag, 0.3)])
    _decor(pl, int(pl.step("pictures").integers(0, 2)))


_PROGRAMS = {"bedroom": _bedroom, "living_room": _living_room, "kitchen": _kitchen, "bathroom": _bathroom,
             "office": _office}


def build_room(seed: int, room_type: str, proportions: dict[str, float]) -> Room:
    """The furnished room of a seed: the seed fixes every choice, proportions scale sizes."""
    P = Props(proportions)
    rng = stream_rng(seed, STREAM_LAYOUT)
    (w0, w1), (d0, d1) = _ROOM_SIZE[room_type]
    W, D = U(rng, w0, w1) * P.room, U(rng, d0, d1) * P.room
    reference_height = U(rng, 2.45, 2.7)
    H = reference_height * P.ceiling
    pl = _Placer(W, D, H, seed)
    _structure(pl, room_type, reference_height)
    lights, index = _ceiling_lights(pl)
    _PROGRAMS[room_type](pl, P)
    return Room(room_type, W, D, H, pl.objects, lights, index)
