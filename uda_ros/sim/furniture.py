"""Furniture built from boxes and cylinders: (rng, proportions) -> one placeable unit.

Objects are built in their local frame (x right, +y to the front, z up, origin at the floor centre
of the footprint) with their back at y = -depth / 2, so a placer can stand them against a wall.
`Proportions` (per domain, uda_ros.sim.appearance.STYLES) scale sizes, so both domains share the
same generative rules with other proportions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uda_ros.constants import NYU40_ID
from uda_ros.sim.primitives import Part, SceneObject, box, cyl


@dataclass
class Furniture:
    """Objects of one placeable unit in its local frame, with its footprint and prop surfaces."""

    objects: list[SceneObject]
    width: float  # footprint along local x
    depth: float  # footprint along local y
    height: float
    surfaces: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # x0, y0, x1, y1, z


class Proportions:
    """Proportion multipliers of one domain (missing keys = 1)."""

    def __init__(self, p: dict[str, float]):
        self.p = p

    def __getattr__(self, k: str) -> float:
        return self.p.get(k, 1.0)


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def front(sx, sz, y, z0, panels=(1, 1), role="front", thick=0.012, x=0.0) -> Part:
    """A furniture front (doors / drawers, seams drawn by the texture) whose back is at local y."""
    return Part("box", (sx, thick, sz), (x, y + thick / 2, z0 + sz / 2), role, 0.0, panels)


def _legs(w, d, h, t, inset, role="leg", round_legs=False) -> list[Part]:
    xs, ys = w / 2 - inset - t / 2, d / 2 - inset - t / 2
    if round_legs:
        return [cyl(t / 2, t / 2 * 0.8, h, sx * xs, sy * ys, 0.0, role) for sx in (-1, 1) for sy in (-1, 1)]
    return [box(t, t, h, sx * xs, sy * ys, 0.0, role) for sx in (-1, 1) for sy in (-1, 1)]


def chair(rng, scale: Proportions, office: bool = False) -> Furniture:
    if office:
        sh = uniform(rng, 0.44, 0.5) * scale.seat
        w, d = uniform(rng, 0.46, 0.52), uniform(rng, 0.46, 0.52)
        parts = [box(0.62, 0.05, 0.035, 0, 0, 0.03, "plastic", yaw=a) for a in (0.0, np.pi / 2.5, -np.pi / 2.5)]
        parts += [cyl(0.025, 0.025, sh - 0.1, 0, 0, 0.06, "metal"),
                  box(w, d, 0.08, 0, 0, sh - 0.06, "cushion"),
                  box(w * 0.92, 0.07, uniform(rng, 0.45, 0.6), 0, -d / 2 + 0.02, sh + 0.1, "cushion"),
                  box(0.05, 0.05, 0.22, 0, -d / 2 + 0.02, sh, "plastic")]
        if rng.random() < 0.6:
            parts += [box(0.05, d * 0.6, 0.03, sx * (w / 2 + 0.03), 0, sh + 0.2, "plastic") for sx in (-1, 1)]
            parts += [box(0.03, 0.04, 0.2, sx * (w / 2 + 0.03), 0, sh, "plastic") for sx in (-1, 1)]
        return Furniture([SceneObject(NYU40_ID["chair"], "office chair", parts)], 0.62, 0.62, sh + 0.7)
    sh = uniform(rng, 0.43, 0.47) * scale.seat
    w, d = uniform(rng, 0.42, 0.5), uniform(rng, 0.42, 0.5)
    t = 0.035 * scale.leg
    bh = uniform(rng, 0.38, 0.5)
    round_legs = rng.random() < 0.4
    parts = [box(w, d, 0.04, 0, 0, sh - 0.04, "seat")]
    parts += _legs(w, d, sh - 0.04, t, 0.0, round_legs=round_legs)
    parts += [box(t, t, bh, sx * (w / 2 - t / 2), -d / 2 + t / 2, sh, "frame") for sx in (-1, 1)]
    if rng.random() < 0.5:
        parts.append(box(w, 0.025, bh * 0.45, 0, -d / 2 + 0.0125, sh + bh * 0.5, "back"))
    else:
        parts += [box(w - 2 * t, 0.02, 0.06, 0, -d / 2 + 0.01, sh + bh * f, "back") for f in (0.4, 0.65, 0.88)]
    return Furniture([SceneObject(NYU40_ID["chair"], "chair", parts)], w, d, sh + bh)


def table(rng, scale: Proportions, kind: str = "dining") -> Furniture:
    if kind == "coffee":
        w, d = uniform(rng, 0.8, 1.2) * scale.width, uniform(rng, 0.45, 0.65) * scale.depth
        h = uniform(rng, 0.38, 0.46) * scale.table
    elif kind == "side":
        w = d = uniform(rng, 0.4, 0.55)
        h = uniform(rng, 0.5, 0.6) * scale.table
    else:
        w, d = uniform(rng, 1.0, 1.6) * scale.width, uniform(rng, 0.7, 0.9) * scale.depth
        h = uniform(rng, 0.72, 0.76) * scale.table
    tt = uniform(rng, 0.025, 0.045)
    leg = uniform(rng, 0.04, 0.06) * scale.leg
    parts = [box(w, d, tt, 0, 0, h - tt, "top")] + _legs(w, d, h - tt, leg, 0.04, round_legs=rng.random() < 0.4)
    if kind != "side" and rng.random() < 0.5:  # apron
        parts += [box(w - 0.1, 0.02, 0.08, 0, sy * (d / 2 - 0.05), h - tt - 0.08, "top") for sy in (-1, 1)]
    if kind == "coffee" and rng.random() < 0.5:  # lower shelf
        parts.append(box(w - 0.1, d - 0.1, 0.02, 0, 0, 0.12, "top"))
    return Furniture([SceneObject(NYU40_ID["table"], f"{kind} table", parts)], w, d, h,
                     [(-w / 2 + 0.05, -d / 2 + 0.05, w / 2 - 0.05, d / 2 - 0.05, h)])


def desk(rng, scale: Proportions) -> Furniture:
    w, d = uniform(rng, 1.1, 1.6) * scale.width, uniform(rng, 0.6, 0.75) * scale.depth
    h = uniform(rng, 0.72, 0.76) * scale.table
    tt = 0.03
    parts = [box(w, d, tt, 0, 0, h - tt, "top")]
    side = 1 if rng.random() < 0.5 else -1
    pw = uniform(rng, 0.38, 0.45)
    px = side * (w / 2 - pw / 2)
    parts.append(box(pw, d - 0.04, h - tt, px, 0, 0, "body"))
    parts.append(front(pw - 0.02, h - tt - 0.06, d / 2 - 0.02, 0.04, panels=(1, 3), x=px))
    for k in range(3):
        parts.append(box(0.1, 0.02, 0.015, px, d / 2 - 0.008 + 0.01, 0.04 + (h - tt - 0.06) * (k + 0.6) / 3, "handle"))
    parts.append(box(0.03, d - 0.04, h - tt, -side * (w / 2 - 0.015), 0, 0, "body"))  # side panel
    parts.append(box(w - pw - 0.03, 0.02, 0.35, side * (0.03 - pw) / 2, -d / 2 + 0.05, h - tt - 0.35,
                     "body"))  # modesty panel
    return Furniture([SceneObject(NYU40_ID["desk"], "desk", parts)], w, d, h,
                     [(-w / 2 + 0.05, -d / 2 + 0.05, w / 2 - 0.05, d / 2 - 0.05, h)])


def bed(rng, scale: Proportions) -> Furniture:
    double = rng.random() < 0.65
    w = (uniform(rng, 1.4, 1.8) if double else uniform(rng, 0.9, 1.1)) * scale.width
    length = uniform(rng, 1.95, 2.1)
    fh = uniform(rng, 0.22, 0.32) * scale.seat
    mh = uniform(rng, 0.18, 0.24)
    hb = uniform(rng, 0.85, 1.2) * scale.tall
    y0 = -length / 2
    parts = [box(w, length - 0.06, fh - 0.08, 0, 0.03, 0.08, "frame"),
             box(w - 0.04, length - 0.1, mh, 0, 0.04, fh, "mattress"),
             box(w + 0.02, length * 0.68, 0.06, 0, length / 2 - length * 0.34 + 0.01, fh + mh - 0.03, "sheet"),
             box(w + 0.06, 0.06, hb, 0, y0 + 0.03, 0.0, "frame")]
    parts += _legs(w, length - 0.06, 0.08, 0.06, 0.02)
    objs = [SceneObject(NYU40_ID["bed"], "bed", parts)]
    top = fh + mh
    n_pillows = 2 if double else 1
    for k in range(n_pillows):
        px = 0.0 if n_pillows == 1 else (k - 0.5) * w * 0.5
        pw = min(uniform(rng, 0.5, 0.65), w / n_pillows - 0.08)
        objs.append(SceneObject(NYU40_ID["pillow"], "pillow", [
            box(pw, uniform(rng, 0.32, 0.4), uniform(rng, 0.1, 0.15), px, y0 + 0.3, top, "fabric")]))
    if rng.random() < 0.4:
        objs.append(SceneObject(NYU40_ID["clothes"], "clothes", [
            box(uniform(rng, 0.35, 0.55), uniform(rng, 0.3, 0.45), 0.04, uniform(rng, -w / 4, w / 4),
                uniform(rng, 0.2, 0.6), top + 0.02, "fabric", yaw=uniform(rng, -0.6, 0.6))]))
    return Furniture(objs, w + 0.06, length, hb)


def night_stand(rng, scale: Proportions) -> Furniture:
    w, d, h = uniform(rng, 0.4, 0.5), uniform(rng, 0.35, 0.42), uniform(rng, 0.5, 0.6) * scale.seat / 0.95
    rows = int(rng.integers(1, 3))
    parts = [box(w, d, h - 0.05, 0, 0, 0.05, "body"), box(w, d, 0.025, 0, 0, h - 0.025, "body"),
             front(w - 0.02, h - 0.1, d / 2, 0.06, panels=(1, rows))]
    parts += _legs(w, d, 0.05, 0.04, 0.01, role="body")
    for k in range(rows):
        parts.append(box(0.08, 0.02, 0.015, 0, d / 2 + 0.015, 0.06 + (h - 0.1) * (k + 0.5) / rows, "handle"))
    return Furniture([SceneObject(NYU40_ID["night stand"], "night stand", parts)], w, d, h,
                     [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03, h)])


@dataclass(frozen=True)
class _Fronts:
    """The front of a drawer unit: a grid of drawers or doors on a plinth."""

    cols: int
    rows: int
    plinth: float = 0.08
    #: "bar": a horizontal handle per drawer; "vertical": door bars next to the seam between the columns.
    handles: str = "bar"


def _drawer_unit(cls: int, kind: str, w, d, h, fronts: _Fronts) -> Furniture:
    cols, rows, plinth = fronts.cols, fronts.rows, fronts.plinth
    parts: list[Part] = [box(w, d, h - plinth, 0, 0, plinth, "body"),
                         box(w - 0.06, d - 0.05, plinth, 0, -0.02, 0.0, "leg"),
                         front(w - 0.01, h - plinth - 0.01, d / 2, plinth + 0.005, panels=(cols, rows))]
    fh = (h - plinth) / rows
    fw = w / cols
    for r in range(rows):
        for c in range(cols):
            cx = -w / 2 + fw * (c + 0.5)
            if fronts.handles == "vertical":
                cx = -w / 2 + fw * (c + (0.85 if c % 2 == 0 else 0.15))
                parts.append(box(0.02, 0.025, min(0.3, fh * 0.3), cx, d / 2 + 0.024, plinth + fh * (r + 0.45),
                                 "handle"))
            else:
                parts.append(box(min(0.14, fw * 0.4), 0.025, 0.018, cx, d / 2 + 0.024, plinth + fh * (r + 0.7),
                                 "handle"))
    return Furniture([SceneObject(cls, kind, parts)], w, d + 0.04, h,
                     [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03, h)])


def dresser(rng, scale: Proportions) -> Furniture:
    w, d, h = uniform(rng, 0.9, 1.4) * scale.width, uniform(rng, 0.45, 0.5), uniform(rng, 0.8, 1.0) * scale.tall
    return _drawer_unit(NYU40_ID["dresser"], "dresser", w, d, h,
                        _Fronts(int(rng.integers(1, 3)), int(rng.integers(3, 5))))


def wardrobe(rng, scale: Proportions, ceiling: float) -> Furniture:
    w, d = uniform(rng, 0.8, 1.2) * scale.width, uniform(rng, 0.55, 0.6)
    h = min(uniform(rng, 1.8, 2.05) * scale.tall, ceiling - 0.15)
    return _drawer_unit(NYU40_ID["cabinet"], "wardrobe", w, d, h, _Fronts(2, 1, handles="vertical"))


def filing_cabinet(rng, scale: Proportions) -> Furniture:
    w, d, h = uniform(rng, 0.4, 0.5), uniform(rng, 0.5, 0.6), uniform(rng, 0.7, 1.3) * scale.tall
    return _drawer_unit(NYU40_ID["cabinet"], "filing cabinet", w, d, h,
                        _Fronts(1, int(rng.integers(2, 5)), plinth=0.03))


def low_cabinet(rng, scale: Proportions) -> Furniture:
    """TV stand / sideboard."""
    w, d, h = uniform(rng, 1.1, 1.8) * scale.width, uniform(rng, 0.38, 0.45), uniform(rng, 0.45, 0.6) * scale.tall
    return _drawer_unit(NYU40_ID["cabinet"], "sideboard", w, d, h,
                        _Fronts(int(rng.integers(2, 4)), 1, plinth=0.05, handles="vertical"))


def fridge(rng, scale: Proportions, ceiling: float) -> Furniture:
    w, d = uniform(rng, 0.6, 0.75), 0.66
    h = min(uniform(rng, 1.7, 1.9) * scale.tall, ceiling - 0.1)
    parts: list[Part] = [box(w, d - 0.03, h - 0.02, 0, -0.015, 0.02, "body"),
                         front(w, h - 0.03, d / 2 - 0.03, 0.025, panels=(1, 2), role="body", thick=0.03)]
    parts += [box(0.025, 0.04, 0.35, w / 2 - 0.06, d / 2 + 0.02, z, "handle") for z in (h * 0.58, h * 0.25)]
    return Furniture([SceneObject(NYU40_ID["refrigerator"], "refrigerator", parts)], w, d + 0.04, h)


def sofa(rng, scale: Proportions) -> Furniture:
    w, d = uniform(rng, 1.6, 2.2) * scale.width, uniform(rng, 0.85, 0.95) * scale.depth
    sh = uniform(rng, 0.4, 0.45) * scale.seat
    bh = uniform(rng, 0.78, 0.9)
    aw = uniform(rng, 0.14, 0.22)
    ah = uniform(rng, 0.55, 0.65)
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
    objs = [SceneObject(NYU40_ID["sofa"], "sofa", parts)]
    for k in range(int(rng.integers(0, 3))):
        x = (-1 if k == 0 else 1) * (w / 2 - aw - 0.28)
        objs.append(SceneObject(NYU40_ID["pillow"], "pillow", [
            box(uniform(rng, 0.38, 0.45), 0.12, uniform(rng, 0.36, 0.42), x, -d / 2 + bt + 0.07, sh, "fabric",
                yaw=uniform(rng, -0.25, 0.25))]))
    return Furniture(objs, w, d, bh)


def television(rng, scale: Proportions, monitor: bool = False) -> Furniture:
    w = uniform(rng, 0.48, 0.62) if monitor else uniform(rng, 0.8, 1.3)
    h = w * (0.6 if monitor else 9 / 16)
    sz = 0.12 if monitor else 0.06
    parts = [box(0.28 if not monitor else 0.22, 0.2, 0.02, 0, 0, 0.0, "bezel"),
             box(0.05, 0.04, sz + 0.03, 0, -0.04, 0.02, "bezel"),
             box(w, 0.05, h, 0, -0.02, sz, "bezel"),
             box(w - 0.03, 0.01, h - 0.03, 0, 0.01, sz + 0.015, "screen")]
    return Furniture([SceneObject(NYU40_ID["television"], "monitor" if monitor else "tv", parts)], w, 0.2, sz + h)


def bookshelf(rng, scale: Proportions, ceiling: float, cls: int = NYU40_ID["bookshelf"]) -> Furniture:
    w, d = uniform(rng, 0.7, 1.0) * scale.width, uniform(rng, 0.28, 0.36)
    h = min(uniform(rng, 1.5, 2.0) * scale.tall, ceiling - 0.2)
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
    fill = uniform(rng, 0.35, 0.95) if fill is None else fill
    x = x0 + uniform(rng, 0.0, 0.1)
    depth = y1 - y0
    while x < x1 - 0.03:
        r = rng.random()
        if r < 0.12 and x1 - x > 0.3:  # a box
            bw = uniform(rng, 0.15, min(0.35, x1 - x - 0.01))
            bh = min(uniform(rng, 0.1, 0.3), space - 0.03)
            if bh > 0.05:
                objs.append(SceneObject(NYU40_ID["box"], "box", [box(bw, depth * uniform(rng, 0.6, 0.9), bh,
                                                                     x + bw / 2, (y0 + y1) / 2, z, "body")]))
            x += bw + 0.02
        elif r < 0.12 + (1 - fill) * 0.4:  # a gap
            x += uniform(rng, 0.05, 0.2)
        elif r < 0.17 + (1 - fill) * 0.4:  # a prop (vase, figure)
            rr = uniform(rng, 0.03, 0.06)
            ph = min(uniform(rng, 0.08, 0.25), space - 0.03)
            if ph > 0.04 and x + 2 * rr < x1:
                objs.append(SceneObject(NYU40_ID["otherprop"], "vase", [cyl(rr, rr * uniform(rng, 0.5, 1.2), ph,
                                                                            x + rr, (y0 + y1) / 2, z, "body")]))
            x += 2 * rr + 0.03
        else:  # a run of books
            for _ in range(int(rng.integers(3, 12))):
                bw = uniform(rng, 0.018, 0.05)
                if x + bw > x1:
                    break
                bh = min(uniform(rng, 0.15, 0.3), space - 0.02)
                if bh < 0.06:
                    break
                bd = depth * uniform(rng, 0.65, 0.95)
                objs.append(SceneObject(NYU40_ID["books"], "book",
                                        [box(bw, bd, bh, x + bw / 2, y1 - bd / 2 - 0.01, z, "body")]))
                x += bw + 0.002
    return objs


def shelf_unit(rng, scale: Proportions) -> Furniture:
    """Open metal shelves (class shelves), loaded with boxes, books and props."""
    w, d, h = uniform(rng, 0.7, 1.2) * scale.width, uniform(rng, 0.3, 0.45), uniform(rng, 0.9, 1.8) * scale.tall
    n = int(rng.integers(3, 5))
    parts = [box(0.025, 0.025, h, sx * (w / 2 - 0.0125), sy * (d / 2 - 0.0125), 0, "metal")
             for sx in (-1, 1) for sy in (-1, 1)]
    levels = [0.08 + (h - 0.1) * k / (n - 1) for k in range(n)]
    parts += [box(w, d, 0.02, 0, 0, z - 0.02, "body") for z in levels]
    objs = [SceneObject(NYU40_ID["shelves"], "shelves", parts)]
    for k, z in enumerate(levels[:-1]):
        objs += _shelf_contents(rng, -w / 2 + 0.03, w / 2 - 0.03, -d / 2 + 0.02, d / 2 - 0.01, z,
                                levels[k + 1] - z - 0.02, fill=uniform(rng, 0.3, 0.8))
    return Furniture(objs, w, d, h, [(-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03, h)])


def wall_shelf(rng, scale: Proportions) -> Furniture:
    """A board on two brackets (class shelves), mounted on a wall, with items."""
    w, d = uniform(rng, 0.6, 1.2), uniform(rng, 0.2, 0.28)
    parts = [box(w, d, 0.025, 0, d / 2, 0.0, "body")]
    parts += [box(0.02, d * 0.8, 0.12, sx * (w / 2 - 0.1), d * 0.4, -0.12, "metal") for sx in (-1, 1)]
    objs = [SceneObject(NYU40_ID["shelves"], "wall shelf", parts)]
    objs += _shelf_contents(rng, -w / 2 + 0.02, w / 2 - 0.02, 0.01, d - 0.01, 0.025, 0.3, fill=uniform(rng, 0.3, 0.7))
    return Furniture(objs, w, d, 0.35)


def toilet(rng, scale: Proportions) -> Furniture:
    parts = [box(uniform(rng, 0.36, 0.42), 0.18, 0.36, 0, -0.26, 0.42 * scale.seat, "ceramic"),
             cyl(0.14, 0.19, 0.38 * scale.seat, 0, 0.02, 0.0, "ceramic"),
             cyl(0.2, 0.2, 0.03, 0, 0.04, 0.38 * scale.seat, "ceramic"),
             box(0.2, 0.16, 0.42 * scale.seat, 0, -0.2, 0.0, "ceramic")]
    return Furniture([SceneObject(NYU40_ID["toilet"], "toilet", parts)], 0.42, 0.7, 0.42 * scale.seat + 0.36)


def bathtub(rng, scale: Proportions) -> Furniture:
    length, w, h = uniform(rng, 1.5, 1.7), uniform(rng, 0.7, 0.8) * scale.depth, uniform(rng, 0.5, 0.58)
    t = 0.08
    parts = [box(length, w, 0.1, 0, 0, 0, "ceramic"),
             box(length, t, h, 0, -w / 2 + t / 2, 0, "ceramic"), box(length, t, h, 0, w / 2 - t / 2, 0, "ceramic"),
             box(t, w, h, -length / 2 + t / 2, 0, 0, "ceramic"), box(t, w, h, length / 2 - t / 2, 0, 0, "ceramic")]
    objs = [SceneObject(NYU40_ID["bathtub"], "bathtub", parts)]
    if rng.random() < 0.8:
        cw = length * uniform(rng, 0.35, 0.7)
        side = 1 if rng.random() < 0.5 else -1
        objs.append(SceneObject(NYU40_ID["shower curtain"], "shower curtain", [
            box(length, 0.02, 0.02, 0, w / 2 - 0.02, 1.95, "metal"),
            box(cw, 0.03, 1.3, side * (length / 2 - cw / 2), w / 2 - 0.02, 0.62, "fabric")]))
    return Furniture(objs, length, w, h)


def vanity(rng, scale: Proportions) -> Furniture:
    """Bathroom vanity: a cabinet, a counter top and a sink on it."""
    w, d, h = uniform(rng, 0.6, 1.1) * scale.width, uniform(rng, 0.45, 0.55), uniform(rng, 0.78, 0.86) * scale.table
    cab = _drawer_unit(NYU40_ID["cabinet"], "vanity cabinet", w, d, h - 0.04,
                       _Fronts(int(rng.integers(1, 3)), 1, handles="vertical", plinth=0.06))
    counter = SceneObject(NYU40_ID["counter"], "counter", [box(w + 0.02, d + 0.04, 0.04, 0, 0.01, h - 0.04, "top")])
    sink = _sink(rng, 0.0, 0.0, h, min(0.5, w - 0.1), d - 0.1)
    return Furniture(cab.objects + [counter, sink], w + 0.02, d + 0.05, h + 0.25)


def _sink(rng, x, y, z, w, d) -> SceneObject:
    return SceneObject(NYU40_ID["sink"], "sink", [
        box(w, d, 0.02, x, y, z, "ceramic"), box(w - 0.06, d - 0.06, 0.021, x, y, z, "basin"),
        cyl(0.015, 0.015, 0.2, x, y - d / 2 - 0.03, z, "metal"),
        box(0.025, 0.12, 0.02, x, y - d / 2 + 0.03, z + 0.18, "metal")])


def kitchen_run(rng, scale: Proportions, length: float, with_sink: bool) -> Furniture:
    """Base cabinets (one instance per unit) under one counter top, optionally with a sink."""
    h, d = uniform(rng, 0.86, 0.92) * scale.table, uniform(rng, 0.58, 0.62)
    n = max(1, int(length / 0.6))
    uw = length / n
    objs: list[SceneObject] = []
    for k in range(n):
        drawers = rng.random() < 0.3
        unit = _drawer_unit(NYU40_ID["cabinet"], "base cabinet", uw - 0.004, d - 0.02, h - 0.04,
                            _Fronts(1, 3 if drawers else 1, plinth=0.1, handles="bar"))
        objs += [o.placed(-length / 2 + uw * (k + 0.5), -0.01, 0.0) for o in unit.objects]
    objs.append(SceneObject(NYU40_ID["counter"], "counter",
                            [box(length + 0.02, d + 0.03, 0.04, 0, 0.01, h - 0.04, "top")]))
    if with_sink and length > 1.0:
        sx = uniform(rng, -length / 2 + 0.45, length / 2 - 0.45)
        objs.append(_sink(rng, sx, 0.03, h, 0.55, 0.42))
    return Furniture(objs, length + 0.02, d + 0.04, h,
                     [(-length / 2, -d / 2 + 0.02, length / 2, d / 2 - 0.02, h)])


def upper_cabinets(rng, scale: Proportions, length: float) -> Furniture:
    """Wall cabinets (mounted; local y = 0 is the wall)."""
    h, d = uniform(rng, 0.6, 0.75) * scale.tall, 0.34
    n = max(1, int(length / 0.6))
    uw = length / n
    objs = []
    for k in range(n):
        x = -length / 2 + uw * (k + 0.5)
        parts = [box(uw - 0.004, d, h, x, d / 2, 0, "body"),
                 front(uw - 0.01, h - 0.01, d, 0.005, x=x),
                 box(0.02, 0.025, 0.14, x + (uw / 2 - 0.06) * (1 if k % 2 else -1), d + 0.024, 0.03, "handle")]
        objs.append(SceneObject(NYU40_ID["cabinet"], "wall cabinet", parts))
    return Furniture(objs, length, d, h)


def floor_lamp(rng, scale: Proportions) -> Furniture:
    h = uniform(rng, 1.35, 1.65)
    parts = [cyl(0.15, 0.14, 0.03, 0, 0, 0, "body"), cyl(0.013, 0.013, h - 0.25, 0, 0, 0.03, "body"),
             cyl(0.22, 0.14, 0.28, 0, 0, h - 0.28, "shade")]
    return Furniture([SceneObject(NYU40_ID["lamp"], "floor lamp", parts)], 0.44, 0.44, h)


def table_lamp(rng) -> SceneObject:
    h = uniform(rng, 0.35, 0.5)
    return SceneObject(NYU40_ID["lamp"], "table lamp", [
        cyl(0.07, 0.06, 0.03, 0, 0, 0, "body"), cyl(0.012, 0.012, h - 0.2, 0, 0, 0.03, "body"),
        cyl(0.15, 0.1, 0.2, 0, 0, h - 0.2, "shade")])


def small_prop(rng) -> SceneObject:
    """Bottle, cup, vase or plant for a surface (class otherprop)."""
    r = rng.random()
    if r < 0.3:
        rr, h = uniform(rng, 0.03, 0.045), uniform(rng, 0.2, 0.32)
        return SceneObject(NYU40_ID["otherprop"], "bottle", [cyl(rr, rr, h * 0.7, 0, 0, 0, "body"),
                                                             cyl(rr, rr * 0.35, h * 0.3, 0, 0, h * 0.7, "body")])
    if r < 0.6:
        return SceneObject(NYU40_ID["otherprop"], "cup", [cyl(0.04, 0.045, 0.1, 0, 0, 0, "body")])
    if r < 0.8:
        return SceneObject(NYU40_ID["otherprop"], "plant", [cyl(0.06, 0.08, 0.12, 0, 0, 0, "pot"),
                                                            cyl(0.1, 0.05, 0.2, 0, 0, 0.12, "foliage")])
    return SceneObject(NYU40_ID["otherprop"], "kettle", [box(0.2, 0.14, 0.22, 0, 0, 0, "body"),
                                                         box(0.04, 0.1, 0.03, 0.06, 0, 0.22, "body")])


def small_box(rng) -> SceneObject:
    return SceneObject(NYU40_ID["box"], "box", [box(uniform(rng, 0.15, 0.3), uniform(rng, 0.12, 0.25),
                                                    uniform(rng, 0.1, 0.3), 0, 0, 0, "body")])


def lying_book(rng) -> SceneObject:
    return SceneObject(NYU40_ID["books"], "book", [box(uniform(rng, 0.15, 0.25), uniform(rng, 0.2, 0.3),
                                                       uniform(rng, 0.02, 0.05), 0, 0, 0, "body")])


def paper() -> SceneObject:
    """An A4 sheet."""
    return SceneObject(NYU40_ID["paper"], "paper", [box(0.21, 0.297, 0.004, 0, 0, 0, "paper")])


def plant(rng) -> Furniture:
    r, h = uniform(rng, 0.12, 0.2), uniform(rng, 0.6, 1.2)
    return Furniture([SceneObject(NYU40_ID["otherprop"], "plant", [
        cyl(r * 0.8, r, r * 1.6, 0, 0, 0, "pot"), cyl(r * 1.6, r * 0.7, h * 0.45, 0, 0, r * 1.6, "foliage"),
        cyl(r * 1.2, r * 0.3, h * 0.5, 0, 0, r * 1.6 + h * 0.4, "foliage")])], 3.2 * r, 3.2 * r, r * 1.6 + h)


def trash_can(rng) -> Furniture:
    r, h = uniform(rng, 0.12, 0.17), uniform(rng, 0.3, 0.45)
    return Furniture([SceneObject(NYU40_ID["otherfurniture"], "trash can", [cyl(r * 0.85, r, h, 0, 0, 0, "body")])],
                     2 * r, 2 * r, h)


def stool(rng, scale: Proportions) -> Furniture:
    h = uniform(rng, 0.42, 0.5) * scale.seat
    parts = [cyl(0.17, 0.17, 0.04, 0, 0, h - 0.04, "body")]
    parts += [box(0.03, 0.03, h - 0.04, 0.1 * np.cos(a), 0.1 * np.sin(a), 0, "body") for a in (0.3, 2.4, 4.5)]
    return Furniture([SceneObject(NYU40_ID["otherfurniture"], "stool", parts)], 0.36, 0.36, h)


def cardboard_box(rng) -> Furniture:
    w, d, h = uniform(rng, 0.25, 0.55), uniform(rng, 0.25, 0.45), uniform(rng, 0.2, 0.45)
    parts = [box(w, d, h, 0, 0, 0, "body")]
    objs = [SceneObject(NYU40_ID["box"], "box", parts)]
    if rng.random() < 0.35:
        w2, d2 = w * uniform(rng, 0.6, 0.9), d * uniform(rng, 0.6, 0.9)
        objs.append(SceneObject(NYU40_ID["box"], "box", [box(w2, d2, uniform(rng, 0.15, 0.3), 0, 0, h, "body",
                                                             yaw=uniform(rng, -0.3, 0.3))]))
    return Furniture(objs, w, d, h)


def bag(rng) -> Furniture:
    w, d, h = uniform(rng, 0.3, 0.42), uniform(rng, 0.15, 0.22), uniform(rng, 0.3, 0.45)
    return Furniture([SceneObject(NYU40_ID["bag"], "bag", [box(w, d, h, 0, 0, 0, "body"),
                                                           box(w * 0.5, 0.02, 0.12, 0, 0, h, "body")])], w, d, h + 0.1)


def clothes_pile(rng) -> Furniture:
    w, d = uniform(rng, 0.35, 0.6), uniform(rng, 0.3, 0.5)
    parts = [box(w, d, uniform(rng, 0.05, 0.12), 0, 0, 0, "fabric", yaw=uniform(rng, -0.4, 0.4)),
             box(w * 0.7, d * 0.7, 0.06, uniform(rng, -0.05, 0.05), 0, 0.05, "fabric", yaw=uniform(rng, -0.6, 0.6))]
    return Furniture([SceneObject(NYU40_ID["clothes"], "clothes", parts)], w * 1.2, d * 1.2, 0.15)


def floor_mat(rng, w, d) -> SceneObject:
    return SceneObject(NYU40_ID["floor mat"], "floor mat", [box(w, d, 0.008, 0, 0, 0.0, "fabric")])


# Wall-mounted items: local y = 0 is the wall plane, +y into the room, z absolute height.


def picture(rng, w=None, h=None) -> tuple[SceneObject, float, float]:
    w = uniform(rng, 0.3, 0.9) if w is None else w
    h = uniform(rng, 0.3, 0.7) if h is None else h
    f = uniform(rng, 0.015, 0.04)
    return SceneObject(NYU40_ID["picture"], "picture", [
        box(w, 0.025, h, 0, 0.0125, 0, "frame"), box(w - 2 * f, 0.01, h - 2 * f, 0, 0.03, f, "art")]), w, h


def mirror(rng, w, h) -> SceneObject:
    return SceneObject(NYU40_ID["mirror"], "mirror", [box(w, 0.02, h, 0, 0.01, 0, "frame"),
                                                      box(w - 0.04, 0.008, h - 0.04, 0, 0.024, 0.02, "glass")])


def whiteboard(rng, w, h) -> SceneObject:
    return SceneObject(NYU40_ID["whiteboard"], "whiteboard", [
        box(w, 0.02, h, 0, 0.01, 0, "frame"), box(w - 0.03, 0.008, h - 0.03, 0, 0.024, 0.015, "board"),
        box(w * 0.6, 0.06, 0.02, 0, 0.03, -0.02, "frame")])


def towel(rng) -> tuple[SceneObject, float, float]:
    w, h = uniform(rng, 0.3, 0.5), uniform(rng, 0.4, 0.7)
    return SceneObject(NYU40_ID["towel"], "towel", [
        box(w + 0.12, 0.05, 0.02, 0, 0.025, h - 0.02, "metal"), box(w, 0.03, h, 0, 0.05, 0, "fabric")]), w + 0.12, h


def radiator(rng, w) -> SceneObject:
    return SceneObject(NYU40_ID["otherstructure"], "radiator",
                       [box(w, 0.08, uniform(rng, 0.4, 0.55), 0, 0.06, 0, "body")])


def door(rng, w, h) -> SceneObject:
    """A door leaf of w x h in its casing, its handle on a random side."""
    hand = 1 if rng.random() < 0.5 else -1
    return SceneObject(NYU40_ID["door"], "door", [
        front(w, h, 0.005, 0.0, panels=(1, 2) if rng.random() < 0.5 else (1, 1), role="body", thick=0.04),
        box(0.07, 0.02, h + 0.07, -w / 2 - 0.035, 0.01, 0, "frame"),
        box(0.07, 0.02, h + 0.07, w / 2 + 0.035, 0.01, 0, "frame"),
        box(w + 0.14, 0.02, 0.07, 0, 0.01, h, "frame"),
        box(0.13, 0.05, 0.025, hand * (w / 2 - 0.1), 0.07, 1.0, "handle"),
        box(0.05, 0.03, 0.08, hand * (w / 2 - 0.07), 0.055, 0.98, "handle")])


def window(w, h, sill) -> SceneObject:
    """A pane of w x h from height sill up, in a frame on a sill board; wide ones get a mullion."""
    fw = 0.05
    parts = [box(w, 0.015, h, 0, 0.0075, sill, "glass"),
             box(w + 0.16, 0.14, 0.03, 0, 0.07, sill - 0.03, "frame"),
             box(fw, 0.06, h, -w / 2 + fw / 2, 0.03, sill, "frame"),
             box(fw, 0.06, h, w / 2 - fw / 2, 0.03, sill, "frame"),
             box(w, 0.06, fw, 0, 0.03, sill + h - fw, "frame")]
    if w > 1.0:
        parts.append(box(0.04, 0.05, h, 0, 0.025, sill, "frame"))
    return SceneObject(NYU40_ID["window"], "window", parts)


def curtains(rng, w, sill, top) -> list[SceneObject]:
    """Two panels beside a window of width w on a rod just below top, down to the floor or the sill."""
    ch = top - 0.05
    bottom = 0.02 if rng.random() < 0.7 else sill - 0.15
    rod = box(w + 0.9, 0.03, 0.03, 0, 0.09, ch, "metal")
    objs = []
    for k, side in enumerate((-1, 1)):
        cw = uniform(rng, 0.3, 0.55)
        cx = side * (w / 2 + 0.45 - cw / 2) + side * -uniform(rng, 0.0, 0.15)
        panel = box(cw, 0.05, ch - bottom, cx, 0.1, bottom, "fabric")
        objs.append(SceneObject(NYU40_ID["curtain"], "curtain", [panel, rod] if k == 0 else [panel]))
    return objs


def blinds(rng, w, h, sill) -> SceneObject:
    """Blinds of a window of w x h at sill, let down part of the way."""
    bh = h * uniform(rng, 0.25, 0.9)
    return SceneObject(NYU40_ID["blinds"], "blinds", [box(w - 0.1, 0.03, bh, 0, 0.09, sill + h - bh, "slats"),
                                                      box(w, 0.06, 0.06, 0, 0.09, sill + h - 0.06, "slats")])
