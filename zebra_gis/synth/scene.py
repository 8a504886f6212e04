"""Scene geometry: every drawable object of a synthetic orthophoto, in the road model's metric CRS.

:func:`build_scene` turns :class:`~zebra_gis.synth.inputs.SceneInputs` (roads, crossings, blocks,
buildings …) into a :class:`SceneGeometry`: layers of polygons with their colours and attributes,
the zebra crossings (:class:`CrossingSpec`, exact stripe geometry) and the hard negatives. Nothing
here touches pixels; :mod:`zebra_gis.synth.paint` rasterises any window of it.

Randomness: each component draws from its own generator seeded by ``(seed, component, index)``,
so switching one degradation off leaves every other object exactly where it was.
"""

from __future__ import annotations

import logging
import math
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import substring

from zebra_gis.errors import InputTypeError
from zebra_gis.synth.inputs import DRIVABLE, SceneInputs
from zebra_gis.synth.options import SynthOptions

if TYPE_CHECKING:
    from pyproj import CRS

__all__ = ["SceneGeometry", "CrossingSpec", "Layer", "build_scene", "rng_for"]

log = logging.getLogger(__name__)


def rng_for(seed: int, component: str, index: int = 0) -> np.random.Generator:
    """Independent generator for one component/object (stable across option changes).

    Parameters
    ----------
    seed : int
        Seed of the scene; its low 32 bits are used.
    component : str
        Name of the component (``"scene"``, ``"crossing"``, ``"camera"``...), hashed with CRC-32.
    index : int
        Number of the object within the component (default 0).

    Returns
    -------
    numpy.random.Generator
        The same stream for the same ``(seed, component, index)``.
    """
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(component.encode()), int(index)])


# ------------------------------------------------------------------ containers


@dataclass
class Layer:
    """Drawable polygons of one kind. Item ``i`` is a list of *parts*; each part is a list of rings
    (``(N, 2)`` world arrays, exterior first, holes after). Parts are unioned when drawn."""

    name: str
    items: list[list[list[np.ndarray]]] = field(default_factory=list)
    attrs: list[dict] = field(default_factory=list)
    _bb: list[tuple[float, float, float, float]] = field(default_factory=list)
    _bbox_arr: np.ndarray | None = None

    def add(self, geom, **attrs) -> int:
        """Add a shapely (multi)polygon, or a list of ring arrays, as one item; return its index."""
        parts = _parts(geom)
        if not parts:
            return -1
        allpts = np.concatenate([r for p in parts for r in p])
        self.items.append(parts)
        self.attrs.append(attrs)
        self._bb.append((float(allpts[:, 0].min()), float(allpts[:, 1].min()),
                         float(allpts[:, 0].max()), float(allpts[:, 1].max())))
        self._bbox_arr = None
        return len(self.items) - 1

    def __len__(self) -> int:
        return len(self.items)

    @property
    def bboxes(self) -> np.ndarray:
        if self._bbox_arr is None:
            self._bbox_arr = np.asarray(self._bb, float).reshape(-1, 4)
        return self._bbox_arr

    def query(self, bounds: tuple[float, float, float, float]) -> np.ndarray:
        """Indices of items whose bounding box overlaps ``bounds``."""
        if not self.items:
            return np.zeros(0, int)
        b = self.bboxes
        x0, y0, x1, y1 = bounds
        m = (b[:, 0] <= x1) & (b[:, 2] >= x0) & (b[:, 1] <= y1) & (b[:, 3] >= y0)
        return np.nonzero(m)[0]


def _parts(geom) -> list[list[np.ndarray]]:
    if geom is None:
        return []
    if isinstance(geom, np.ndarray):
        return [[np.asarray(geom, float)]]
    if isinstance(geom, list):
        if geom and isinstance(geom[0], np.ndarray):
            return [[np.asarray(g, float)] for g in geom]
        out = []
        for g in geom:
            out.extend(_parts(g))
        return out
    if isinstance(geom, BaseGeometry):
        if geom.is_empty:
            return []
        out = []
        for p in shapely.get_parts(geom):
            if p.geom_type != "Polygon" or p.area <= 0:
                continue
            rings = [np.asarray(p.exterior.coords, float)[:-1]]
            rings += [np.asarray(r.coords, float)[:-1] for r in p.interiors]
            out.append(rings)
        return out
    raise InputTypeError(f"cannot draw a {type(geom).__name__}; give a Polygon or MultiPolygon")


@dataclass
class CrossingSpec:
    """One painted zebra crossing with its exact geometry (world coordinates, metres).

    ``u`` is the unit road-axis vector (stripes run along it), ``n`` the unit road normal, ``d`` the
    unit walking direction (``n`` rotated by ``skew_deg`` towards ``u``). Stripe ``k`` is the
    parallelogram ``{C + a·(n + tan(skew)·u) + b·u : |a − a_k| ≤ w/2, |b| ≤ L/2}``.
    """

    crossing_id: int
    osm_id: int
    source: str  # "osm_node", "osm_way", "arm"
    center: tuple[float, float]
    u: tuple[float, float]
    n: tuple[float, float]
    d: tuple[float, float]
    road_width_m: float
    stripe_width_m: float
    gap_m: float
    stripe_length_m: float
    skew_deg: float
    offsets: list[float]  # stripe centres along n (metres from C)
    style: str
    paint_rgb: tuple[float, float, float]
    wear: float = 0.0
    wheel_tracks: bool = False
    degradations: list[str] = field(default_factory=list)

    @property
    def stripe_count(self) -> int:
        return len(self.offsets)

    def _pt(self, a: float, b: float) -> np.ndarray:
        t = math.tan(math.radians(self.skew_deg))
        cx, cy = self.center
        ux, uy = self.u
        nx, ny = self.n
        return np.array([cx + a * nx + (a * t + b) * ux, cy + a * ny + (a * t + b) * uy])

    def stripe_polygons(self) -> list[np.ndarray]:
        """The painted stripes as ``(4, 2)`` world arrays."""
        w2, l2 = self.stripe_width_m / 2, self.stripe_length_m / 2
        return [np.array([self._pt(a - w2, -l2), self._pt(a + w2, -l2),
                          self._pt(a + w2, l2), self._pt(a - w2, l2)]) for a in self.offsets]

    def footprint(self) -> np.ndarray:
        """The painted footprint (parallelogram around all stripes) as a ``(4, 2)`` world array."""
        w2, l2 = self.stripe_width_m / 2, self.stripe_length_m / 2
        a0, a1 = self.offsets[0] - w2, self.offsets[-1] + w2
        return np.array([self._pt(a0, -l2), self._pt(a1, -l2), self._pt(a1, l2), self._pt(a0, l2)])


@dataclass
class SceneGeometry:
    """All objects of a synthetic scene; see :func:`build_scene`."""

    crs: CRS
    extent: tuple[float, float, float, float]
    seed: int
    options: SynthOptions
    sun_azimuth_deg: float
    sun_elevation_deg: float
    layers: dict[str, Layer]
    crossings: list[CrossingSpec]
    negatives: list[dict]  # {"kind", "geometry" (shapely), "yolo_class" (optional)}
    intersections: np.ndarray  # (N, 2)
    road_points: np.ndarray  # (M, 2) sample points on carriageways (for patch sampling)
    palette: dict
    source: str = ""

    def layer(self, name: str) -> Layer:
        return self.layers.setdefault(name, Layer(name))


# ------------------------------------------------------------------ helpers


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 0 else np.array([1.0, 0.0])


def _tangent(line: LineString, s: float) -> np.ndarray:
    L = line.length
    a = line.interpolate(max(0.0, s - 1.0))
    b = line.interpolate(min(L, s + 1.0))
    return _unit([b.x - a.x, b.y - a.y])


def _rect(c, u, hu: float, hn: float) -> np.ndarray:
    c = np.asarray(c, float)
    u = _unit(u)
    n = np.array([-u[1], u[0]])
    return np.array([c - hu * u - hn * n, c + hu * u - hn * n, c + hu * u + hn * n, c - hu * u + hn * n])


def _rounded_rect(c, u, hu: float, hn: float, r: float) -> np.ndarray:
    c = np.asarray(c, float)
    u = _unit(u)
    n = np.array([-u[1], u[0]])
    r = min(r, hu * 0.9, hn * 0.9)
    pts = []
    for su, sn in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        cc = c + su * (hu - r) * u + sn * (hn - r) * n
        a0 = math.atan2(sn, su)
        for t in np.linspace(a0 - math.pi / 4, a0 + math.pi / 4, 3):
            pts.append(cc + r * (math.cos(t) * u + math.sin(t) * n))
    return np.array(pts)


def _blob(c, r: float, rng: np.random.Generator, k: int = 18, rough: float = 0.18) -> np.ndarray:
    ang = np.linspace(0, 2 * math.pi, k, endpoint=False) + rng.uniform(0, 2 * math.pi)
    h = rng.normal(0, 1, 5)
    rad = r * (1 + rough * (h[0] * np.cos(2 * ang + h[1]) * 0.5 + h[2] * np.cos(3 * ang + h[3]) * 0.4
                            + 0.3 * rng.normal(0, 1, k)))
    rad = np.clip(rad, 0.5 * r, 1.5 * r)
    return np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang)], axis=1)


# ------------------------------------------------------------------ palette

_ROOF_COLOURS = [  # (rgb, weight)
    ((146, 84, 68), 2.0),   # terracotta
    ((160, 104, 84), 1.5),  # light tiles
    ((112, 112, 118), 3.0),  # dark grey
    ((140, 146, 152), 2.5),  # zinc blue-grey (Paris)
    ((175, 172, 165), 2.0),  # light flat roof
    ((96, 90, 86), 1.5),    # bitumen
    ((128, 116, 98), 1.0),  # brown
    ((190, 188, 182), 0.8),  # white membrane
    ((82, 96, 88), 0.4),    # green copper/moss
]
_CAR_COLOURS = [
    ((215, 215, 212), 4.0), ((30, 30, 32), 3.0), ((120, 122, 126), 2.5), ((170, 172, 175), 2.5),
    ((25, 40, 80), 1.2), ((140, 25, 25), 1.0), ((60, 70, 60), 0.5), ((210, 190, 60), 0.2),
    ((80, 50, 30), 0.4),
]


def _pick(rng: np.random.Generator, table):
    w = np.array([t[1] for t in table], float)
    i = rng.choice(len(table), p=w / w.sum())
    return tuple(float(c) for c in table[i][0])


def _jitter(rgb, rng, amount: float = 10.0):
    lum = rng.normal(0, amount)
    return tuple(float(np.clip(c + lum + rng.normal(0, amount * 0.25), 0, 255)) for c in rgb)


# ------------------------------------------------------------------ builder


def build_scene(inputs: SceneInputs, *, seed: int = 0, options: SynthOptions | None = None) -> SceneGeometry:
    """Lay out every object of a synthetic orthophoto from real road geometry.

    Parameters
    ----------
    inputs : SceneInputs
        Roads, crossings, blocks and context layers (metric CRS).
    seed : int
        Seed of every random choice.
    options : SynthOptions, optional
        What to draw.

    Returns
    -------
    SceneGeometry
    """
    opts = options or SynthOptions()
    b = _Builder(inputs, int(seed), opts)
    return b.run()


class _Builder:
    def __init__(self, inputs: SceneInputs, seed: int, opts: SynthOptions) -> None:
        self.inp = inputs
        self.seed = seed
        self.opts = opts
        g = rng_for(seed, "scene")
        self.sun_az = float(opts.sun_azimuth_deg if opts.sun_azimuth_deg is not None else g.uniform(110, 250))
        self.sun_el = float(opts.sun_elevation_deg if opts.sun_elevation_deg is not None else g.uniform(35, 62))
        az = math.radians(self.sun_az)
        self.shadow_dir = -np.array([math.sin(az), math.cos(az)])  # shadows fall away from the sun
        self.shadow_per_m = 1.0 / math.tan(math.radians(self.sun_el))
        gp = rng_for(seed, "palette")
        self.palette = {
            "asphalt": _jitter((132, 133, 132), gp, 10),
            "pavement": _jitter((140, 138, 133), gp, 9),
            "kerb": _jitter((178, 177, 172), gp, 6),
            "ground": _jitter((112, 111, 104), gp, 8),
            "grass": _jitter((94, 108, 66), gp, 8),
            "path": _jitter((162, 156, 146), gp, 8),
            "parking": _jitter((108, 109, 110), gp, 6),
            "tint": tuple(float(v) for v in gp.normal(1.0, 0.015, 3)),
            "saturation": float(gp.uniform(0.55, 0.8)),
        }
        self.bare_share = float(opts.extra.get("bare_tree_share", g.uniform(0.0, 0.5)))
        self.L: dict[str, Layer] = {}
        self.crossings: list[CrossingSpec] = []
        self.negatives: list[dict] = []
        ex = inputs.extent
        self.ext_poly = shapely.box(*ex)
        self.ext_big = self.ext_poly.buffer(40)

    def layer(self, name: str) -> Layer:
        return self.L.setdefault(name, Layer(name))

    def neg(self, kind: str, geom, yolo_class: int | None = None, **kw) -> None:
        if geom is None or geom.is_empty or not geom.intersects(self.ext_poly):
            return
        self.negatives.append({"kind": kind, "geometry": geom, "yolo_class": yolo_class, **kw})

    # ---------------------------------------------------------------- run
    def run(self) -> SceneGeometry:
        self._roads()
        self._crossings()
        self._markings()
        if self.opts.negatives:
            self._negatives()
        self._buildings()
        self._vegetation()
        if self.opts.vehicles:
            self._vehicles()
        if self.opts.patches:
            self._patches()
        self._shadows()
        return SceneGeometry(
            crs=self.inp.crs, extent=self.inp.extent, seed=self.seed, options=self.opts,
            sun_azimuth_deg=self.sun_az, sun_elevation_deg=self.sun_el, layers=self.L,
            crossings=self.crossings, negatives=self.negatives,
            intersections=np.array([[p.x, p.y] for p in self.inp.intersections.geometry]).reshape(-1, 2),
            road_points=self.road_points, palette=self.palette, source=self.inp.source,
        )

    # ---------------------------------------------------------------- roads
    def _roads(self) -> None:
        roads = self.inp.roads
        drv = roads[roads["highway"].isin(list(DRIVABLE))].reset_index(drop=True)
        paths = roads[~roads["highway"].isin(list(DRIVABLE))].reset_index(drop=True)
        self.drv = drv
        self.lines: list[LineString] = list(drv.geometry)
        self.widths = drv["width_m"].to_numpy(float)
        self.sidewalk = np.zeros(len(drv))
        carr, pave = [], []
        pts = []
        for i, (line, w, hw) in enumerate(zip(self.lines, self.widths, drv["highway"], strict=True)):
            g = rng_for(self.seed, "road", i)
            sw = g.uniform(2.5, 5.0) if hw in ("primary", "secondary", "trunk") else g.uniform(1.6, 3.5)
            if hw == "service":
                sw = g.uniform(0.0, 1.5)
            self.sidewalk[i] = sw
            c = line.buffer(w / 2, quad_segs=6)
            carr.append(c)
            self.layer("kerb").add(line.buffer(w / 2 + 0.18, quad_segs=6))
            if sw > 0.2:
                p = line.buffer(w / 2 + sw, quad_segs=6)
                pave.append(p)
                self.layer("pavement").add(p)
            self.layer("asphalt").add(c)
            L = line.length
            for s in np.arange(g.uniform(0, 5), L, 10.0):
                q = line.interpolate(s)
                if self.ext_poly.contains(q):
                    pts.append((q.x, q.y))
        for i, line in enumerate(paths.geometry):
            w = float(paths["width_m"].iloc[i])
            hw = paths["highway"].iloc[i]
            if not line.intersects(self.ext_big):
                continue
            self.layer("path").add(line.buffer(max(w, 1.2) / 2, quad_segs=4),
                                   cycle=hw == "cycleway")
        self.carriage = shapely.union_all(carr) if carr else Polygon()
        self.pavement_union = shapely.union_all(pave + carr) if pave or carr else Polygon()
        self.road_points = np.array(pts).reshape(-1, 2)
        self.tree = shapely.STRtree(self.lines) if self.lines else None
        # intersections: arms from road ends
        self.arms: list[tuple[np.ndarray, list[tuple[int, np.ndarray, bool]]]] = []
        ends: dict[tuple[float, float], list[tuple[int, bool]]] = {}
        for i, line in enumerate(self.lines):
            c = np.asarray(line.coords)
            for at_start, p in ((True, c[0]), (False, c[-1])):
                ends.setdefault((round(p[0], 1), round(p[1], 1)), []).append((i, at_start))
        for k, lst in ends.items():
            if len(lst) < 3:
                continue
            arms = []
            for i, at_start in lst:
                line = self.lines[i]
                s = min(8.0, line.length)
                q = line.interpolate(s if at_start else line.length - s)
                arms.append((i, _unit([q.x - k[0], q.y - k[1]]), at_start))
            self.arms.append((np.array(k), arms))

    def _nearest_road(self, pt: Point, maxd: float) -> int | None:
        if self.tree is None:
            return None
        idx = self.tree.query_nearest(pt, max_distance=maxd)
        if len(idx) == 0:
            return None
        return int(idx[0])

    # ---------------------------------------------------------------- crossings
    def _crossings(self) -> None:
        o = self.opts
        cr = self.inp.crossings
        # (road index, s along road, skew from OSM or None, osm_id, source, (x, y)[, arm length])
        cand: list[tuple[Any, ...]] = []
        ways = cr[(cr.geom_type == "LineString") & cr["zebra"].astype(bool)] if len(cr) else cr
        nodes = cr[(cr.geom_type == "Point") & cr["zebra"].astype(bool)] if len(cr) else cr
        way_hits = []
        for _, row in ways.iterrows():
            wl = row.geometry
            if self.tree is None:
                break
            for i in self.tree.query(wl, predicate="intersects"):
                inter = wl.intersection(self.lines[int(i)])
                if inter.is_empty:
                    continue
                p = inter if inter.geom_type == "Point" else shapely.get_parts(inter)[0]
                if p.geom_type != "Point":
                    p = p.centroid
                c = np.asarray(wl.coords)
                dvec = _unit(c[-1] - c[0])
                way_hits.append((int(i), p, dvec, int(row["osm_id"])))
        for i, p, dvec, oid in way_hits:
            line = self.lines[i]
            s = line.project(p)
            u = _tangent(line, s)
            n = np.array([-u[1], u[0]])
            if np.dot(dvec, n) < 0:
                dvec = -dvec
            skew = math.degrees(math.atan2(np.dot(dvec, u), np.dot(dvec, n)))
            cand.append((i, s, skew, oid, "osm_way", (p.x, p.y)))
        for _, row in nodes.sort_values("osm_id").iterrows():
            p = row.geometry
            if any(math.hypot(p.x - c[5][0], p.y - c[5][1]) < 4.0 for c in cand):
                continue
            i = self._nearest_road(p, 4.0)
            if i is None:
                continue
            s = self.lines[i].project(p)
            cand.append((i, s, None, int(row["osm_id"]), "osm_node", (p.x, p.y)))
        # arm crossings
        g_arm = rng_for(self.seed, "arms")
        for k, (_c, arms) in enumerate(self.arms):
            maxw = max(self.widths[i] for i, _, _ in arms)
            for j, (i, _a, at_start) in enumerate(arms):
                g = rng_for(self.seed, "arm", k * 16 + j)
                take = g.random() < o.arm_crossings
                line = self.lines[i]
                r = maxw / 2 + self.sidewalk[i] * 0.5 + g.uniform(1.0, 3.0)
                L = g.uniform(*o.stripe_length_m)
                s_c = r + L / 2
                if line.length < s_c + L / 2 + 2 or self.widths[i] < 4.5:
                    continue
                s = s_c if at_start else line.length - s_c
                self._arm_info = getattr(self, "_arm_info", [])
                self._arm_info.append((k, i, s, at_start, r, L, maxw))
                if not take:
                    continue
                q = line.interpolate(s)
                if any(math.hypot(q.x - cc[5][0], q.y - cc[5][1]) < 12.0 for cc in cand):
                    continue
                cand.append((i, s, None, -1, "arm", (q.x, q.y), L))
        del g_arm
        fps: list[Polygon] = []
        for ci, cnd in enumerate(cand):
            i, s, skew_osm, oid, src, pos = cnd[:6]
            g = rng_for(self.seed, "crossing", ci)
            line = self.lines[i]
            q = line.interpolate(s)
            if not self.ext_big.contains(q):
                continue
            u = _tangent(line, s)
            n = np.array([-u[1], u[0]])
            W = float(self.widths[i])
            if W < 3.5:
                continue
            sw = g.uniform(*o.stripe_width_m)
            gap = g.uniform(*o.gap_m)
            L = cnd[6] if len(cnd) > 6 else g.uniform(*o.stripe_length_m)
            if skew_osm is not None and 3.0 <= abs(skew_osm) <= o.max_skew_deg:
                skew = float(skew_osm)
            elif g.random() < o.diagonal_share:
                skew = float(g.choice([-1, 1]) * g.uniform(10.0, o.max_skew_deg))
            else:
                skew = 0.0
            margin = g.uniform(0.05, 0.45)
            avail = W - 2 * margin
            p = sw + gap
            nst = int(math.floor((avail + gap) / p))
            if nst < 3:
                continue
            total = nst * sw + (nst - 1) * gap
            offs = [-total / 2 + sw / 2 + k * p for k in range(nst)]
            yellow = g.random() < 0.08
            base = (220, 214, 176) if yellow else (220, 220, 215)
            paint = _jitter(base, g, 6)
            t = math.tan(math.radians(skew))
            dvec = _unit(n + t * u)
            spec = CrossingSpec(
                crossing_id=len(self.crossings), osm_id=int(oid), source=src, center=(q.x, q.y),
                u=(float(u[0]), float(u[1])), n=(float(n[0]), float(n[1])),
                d=(float(dvec[0]), float(dvec[1])), road_width_m=W, stripe_width_m=float(sw),
                gap_m=float(gap), stripe_length_m=float(L), skew_deg=skew, offsets=offs,
                style="diagonal" if skew != 0 else "zebra", paint_rgb=paint)
            fp = Polygon(spec.footprint())
            # painted crossings keep a few metres apart (real ones never touch end to end)
            if any(abs(f.centroid.x - q.x) < 40 and abs(f.centroid.y - q.y) < 40 and shapely.dwithin(fp, f, 3.0)
                   for f in fps):
                continue
            if o.wear:
                gw = rng_for(self.seed, "wear", ci)
                heavy = gw.random() < o.wear_share
                spec.wear = float(gw.uniform(0.3, 0.8) if heavy else gw.uniform(0.0, 0.15))
                spec.wheel_tracks = bool(gw.random() < 0.6)
                if heavy:
                    spec.degradations.append("wear")
            fps.append(fp)
            self.crossings.append(spec)
            self.layer("stripes").add(spec.stripe_polygons(), crossing=spec.crossing_id)
        self.crossing_fps = fps
        self.crossing_union = shapely.union_all([f.buffer(1.5, quad_segs=2) for f in fps]) if fps else Polygon()
        shapely.prepare(self.crossing_union)
        self.crossing_tree = shapely.STRtree(fps)

    # ---------------------------------------------------------------- markings
    def _paint(self, geom, kind: str, rgb=None, wear: float | None = None, g=None, neg=True,
               yolo_class=None) -> None:
        g = g or rng_for(self.seed, "paint", len(self.layer("markings")))
        rgb = rgb or _jitter((228, 228, 222), g, 6)
        w_draw = float(g.uniform(0.0, 0.5))  # drawn whether or not wear is on: keeps g's stream stable
        if wear is None:
            wear = w_draw if self.opts.wear else 0.0
        elif not self.opts.wear:
            wear = 0.0
        idx = self.layer("markings").add(geom, kind=kind, rgb=rgb, wear=wear, key=int(g.integers(1 << 30)))
        if idx >= 0 and neg:
            self.neg(kind, geom if isinstance(geom, BaseGeometry) else shapely.union_all(
                [Polygon(r) for r in geom]), yolo_class=yolo_class)

    def _dashes(self, line: LineString, width: float, dash: float, gap: float, phase: float) -> list:
        out = []
        L = line.length
        t = phase
        while t < L:
            seg = substring(line, t, min(L, t + dash))
            if seg.length > 0.3:
                out.append(seg.buffer(width / 2, cap_style="flat"))
            t += dash + gap
        return out

    def _markings(self) -> None:
        excl = [self.crossing_union]
        for c, arms in self.arms:
            maxw = max(self.widths[i] for i, _, _ in arms)
            excl.append(Point(c).buffer(maxw * 0.7 + 4.0))
        self.excl = shapely.union_all(excl)
        shapely.prepare(self.excl)
        for i, line in enumerate(self.lines):
            if not line.intersects(self.ext_big):
                continue
            w = self.widths[i]
            hw = self.drv["highway"].iloc[i]
            if w < 5.0 or hw in ("service", "living_street"):
                continue
            g = rng_for(self.seed, "marking", i)
            clipped = line.difference(self.excl)
            if clipped.is_empty:
                continue
            parts = [p for p in shapely.get_parts(shapely.line_merge(clipped)) if p.length > 2]
            lanes = int(self.drv["lanes"].iloc[i]) or (2 if w < 9 else 4)
            oneway = bool(self.drv["oneway"].iloc[i])
            dash, gap = (3.0, g.uniform(4.5, 9.0)) if g.random() < 0.7 else (4.0, 8.0)
            lw = g.uniform(0.11, 0.15)
            offsets: list[tuple[float, str]] = []
            if oneway:
                for k in range(1, max(1, lanes)):
                    offsets.append((-w / 2 + k * w / max(1, lanes), "dash"))
            else:
                offsets.append((0.0, "solid" if (hw in ("primary", "trunk") and g.random() < 0.5) else "dash"))
                if lanes >= 4 and w >= 11:
                    offsets += [(-w / 4, "dash"), (w / 4, "dash")]
            if hw in ("primary", "secondary", "trunk", "tertiary") and g.random() < 0.5:
                offsets += [(-w / 2 + 0.35, "solid"), (w / 2 - 0.35, "solid")]
            for part in parts:
                for off, style in offsets:
                    try:
                        ln = part.offset_curve(off) if off != 0 else part
                    except Exception:  # noqa: BLE001 - shapely offset can fail on odd geometry
                        continue
                    if ln.is_empty or ln.geom_type != "LineString":
                        continue
                    if style == "dash":
                        for dpoly in self._dashes(ln, lw, dash, gap, g.uniform(0, gap)):
                            self._paint(dpoly, "dashed_lane", g=g)
                    else:
                        self._paint(ln.buffer(lw / 2, cap_style="flat"), "lane_line", g=g, neg=False)

    # ---------------------------------------------------------------- negatives
    def _negatives(self) -> None:
        o = self.opts
        # stop lines + arrows at intersection arms
        for k, i, s, at_start, _r, L, _maxw in getattr(self, "_arm_info", []):
            g = rng_for(self.seed, "stop", k * 64 + i % 64)
            line = self.lines[i]
            w = self.widths[i]
            if g.random() > 0.55 or w < 5.5:
                continue
            s_stop = (s + L / 2 + g.uniform(0.8, 2.0)) if at_start else (s - L / 2 - g.uniform(0.8, 2.0))
            if not 0 < s_stop < line.length:
                continue
            q = np.array(line.interpolate(s_stop).coords[0])
            u = _tangent(line, s_stop)
            heading = -u if at_start else u  # vehicles drive towards the intersection
            right = np.array([heading[1], -heading[0]])
            if o.driving_side == "left":  # the incoming lane is on the heading's left
                right = -right
            width = g.uniform(0.3, 0.5)
            oneway = bool(self.drv["oneway"].iloc[i])
            if oneway:
                poly = Polygon(_rect(q, u, width / 2, w / 2 - 0.1))
            else:
                c = q + right * w / 4
                poly = Polygon(_rect(c, u, width / 2, w / 4 - 0.1))
            if poly.intersects(self.crossing_union):
                continue
            self._paint(poly, "stop_line", g=g)
            if g.random() < 0.5:  # arrow in the incoming lane
                ac = q + right * (w / 4 if not oneway else 0) - heading * g.uniform(4, 9)
                self._paint(Polygon(_arrow(ac, heading, g.uniform(4.0, 5.0))), "arrow", g=g)
        # bicycle crossings beside zebras
        for cs in self.crossings:
            g = rng_for(self.seed, "bike", cs.crossing_id)
            if g.random() >= o.bicycle_crossing_share:
                continue
            side = g.choice([-1, 1])
            sq = g.uniform(0.4, 0.55)
            band = g.uniform(1.5, 2.2)
            b_c = side * (cs.stripe_length_m / 2 + g.uniform(0.3, 0.8) + band / 2)
            a0, a1 = cs.offsets[0] - cs.stripe_width_m / 2, cs.offsets[-1] + cs.stripe_width_m / 2
            squares = []
            t = math.tan(math.radians(cs.skew_deg))
            for bb in (b_c - band / 2 + sq / 2, b_c + band / 2 - sq / 2):
                a = a0 + sq / 2
                while a <= a1 - sq / 2 + 1e-9:
                    squares.append(np.array([cs._pt(a - sq / 2, bb - sq / 2), cs._pt(a + sq / 2, bb - sq / 2),
                                             cs._pt(a + sq / 2, bb + sq / 2), cs._pt(a - sq / 2, bb + sq / 2)]))
                    a += 2 * sq
            fp = Polygon([cs._pt(a0, b_c - band / 2), cs._pt(a1, b_c - band / 2),
                          cs._pt(a1, b_c + band / 2), cs._pt(a0, b_c + band / 2)])
            del t
            if g.random() < 0.5:
                self.layer("redpaint").add(fp, rgb=_jitter((165, 70, 62), g, 8))
            self._paint(squares, "bicycle_crossing", g=g, neg=False)
            self.neg("bicycle_crossing", fp, yolo_class=1)
        # hatched areas, parking bays, synthetic tram tracks, railings
        for i, line in enumerate(self.lines):
            if not line.intersects(self.ext_big):
                continue
            w = self.widths[i]
            hw = self.drv["highway"].iloc[i]
            g = rng_for(self.seed, "negroad", i)
            L = line.length
            if w >= 8 and L > 45 and g.random() < 0.3:
                self._hatch(line, w, g)
            if hw in ("residential", "tertiary", "unclassified", "secondary") and w >= 6.5 and L > 20:
                for side in (-1, 1):
                    if g.random() < 0.35:
                        self._bays(line, w, side, g)
            tram = bool(self.drv["tram"].iloc[i]) or (hw in ("primary", "secondary") and w >= 10
                                                      and g.random() < 0.12)
            if tram:
                self._tram(line, g, offsets=(-1.5, 1.5) if w >= 9 else (0.0,))
        for _, row in self.inp.tram.iterrows():
            geom = row.geometry
            if geom is None or geom.geom_type != "LineString" or not geom.intersects(self.ext_big):
                continue
            g = rng_for(self.seed, "tramfeat", _ + 1)
            self._tram(geom, g, offsets=(0.0,), sleepers=str(row.get("railway", "")) == "rail"
                       or not geom.intersects(self.carriage))
        for cs in self.crossings:  # railings near crossings
            g = rng_for(self.seed, "railing", cs.crossing_id)
            if g.random() < 0.3:
                side = g.choice([-1, 1])
                c = np.array(cs.center) + side * np.array(cs.n) * (cs.road_width_m / 2 + 0.4)
                u = np.array(cs.u)
                off = g.choice([-1, 1]) * (cs.stripe_length_m / 2 + g.uniform(1, 2) + 4)
                a = c + u * (off - 4)
                bpt = c + u * (off + 4 + g.uniform(0, 6))
                self._railing(LineString([a, bpt]), g)

    def _hatch(self, line: LineString, w: float, g) -> None:
        L = line.length
        ln = g.uniform(12, 25)
        s0 = g.uniform(5, max(6, L - ln - 5))
        if s0 + ln > L:
            return
        half = g.uniform(0.8, min(1.6, w / 4))
        sub = substring(line, s0, s0 + ln)
        if sub.length < 5:
            return
        pts = []
        for t in np.linspace(0, 1, 12):
            q = sub.interpolate(t, normalized=True)
            u = _tangent(sub, t * sub.length)
            n = np.array([-u[1], u[0]])
            hh = half * math.sin(math.pi * t) ** 0.6
            pts.append((np.array(q.coords[0]), n, hh))
        left = [p + n * h for p, n, h in pts]
        right = [p - n * h for p, n, h in reversed(pts)]
        region = Polygon(left + right).buffer(0)
        if region.is_empty or region.intersects(self.excl):
            return
        u = _tangent(sub, sub.length / 2)
        ang = math.radians(g.choice([-1, 1]) * g.uniform(35, 60))
        dirv = np.array([u[0] * math.cos(ang) - u[1] * math.sin(ang), u[0] * math.sin(ang) + u[1] * math.cos(ang)])
        c = np.array(sub.interpolate(0.5, normalized=True).coords[0])
        sp = g.uniform(1.2, 2.5)
        sw = g.uniform(0.35, 0.5)
        stripes = []
        for k in np.arange(-ln / 2 - 3, ln / 2 + 3, sp):
            base = c + u * k
            seg = LineString([base - dirv * 6, base + dirv * 6]).intersection(region)
            if not seg.is_empty and seg.length > 0.3:
                stripes.append(seg.buffer(sw / 2, cap_style="flat").intersection(region))
        outline = region.exterior.buffer(0.07)
        self._paint(shapely.union_all(stripes + [outline]), "hatched", g=g, neg=False)
        self.neg("hatched", region)

    def _bays(self, line: LineString, w: float, side: int, g) -> None:
        depth = g.uniform(2.0, 2.4)
        off = side * (w / 2 - depth)
        try:
            ln = line.offset_curve(off)
        except Exception:  # noqa: BLE001
            return
        if ln.is_empty or ln.geom_type != "LineString":
            return
        ln = ln.difference(self.excl.buffer(3))
        for part in shapely.get_parts(ln):
            if part.length < 8:
                continue
            geoms = [part.buffer(0.06, cap_style="flat")]
            step = g.uniform(5.0, 6.0)
            for s in np.arange(0, part.length + 0.01, step):
                q = np.array(part.interpolate(s).coords[0])
                u = _tangent(part, s)
                n = np.array([-u[1], u[0]]) * (1 if side > 0 else -1)
                geoms.append(Polygon(_rect(q + n * depth / 2, n, depth / 2, 0.06)))
            self._paint(geoms, "parking_bay", g=g, neg=False)
            self.neg("parking_bay", part.buffer(depth, single_sided=True) if side > 0 else
                     part.buffer(-depth, single_sided=True))
            self._bay_lines = getattr(self, "_bay_lines", [])
            self._bay_lines.append((part, side, depth, step))

    def _tram(self, line: LineString, g, offsets=(0.0,), sleepers: bool = False) -> None:
        gauge = 1.435
        for off in offsets:
            try:
                ax = line.offset_curve(off) if off else line
            except Exception:  # noqa: BLE001
                continue
            if ax.is_empty or ax.geom_type != "LineString":
                continue
            if sleepers:
                self.layer("ballast").add(ax.buffer(1.6, cap_style="flat"))
                sl = []
                for s in np.arange(0.3, ax.length, 0.6):
                    q = np.array(ax.interpolate(s).coords[0])
                    u = _tangent(ax, s)
                    sl.append(_rect(q, u, 0.13, 1.3))
                self.layer("sleepers").add(sl)
            for r in (-gauge / 2, gauge / 2):
                try:
                    rail = ax.offset_curve(r)
                except Exception:  # noqa: BLE001
                    continue
                if rail.is_empty or rail.geom_type != "LineString":
                    continue
                self.layer("rails").add(rail.buffer(0.09, cap_style="flat"), shine=rail.buffer(0.03, cap_style="flat"))
            self.neg("railway" if sleepers else "tram_track", ax.buffer(1.0, cap_style="flat"))

    def _railing(self, line: LineString, g) -> None:
        h = g.uniform(0.9, 1.2)
        self.layer("railings").add(line.buffer(0.04, cap_style="flat"))
        sh = self.shadow_dir * h * self.shadow_per_m
        top = shapely.affinity.translate(line, sh[0], sh[1])
        parts = [top.buffer(0.05, cap_style="flat")]
        step = g.uniform(1.2, 2.2)
        for s in np.arange(0, line.length + 0.01, step):
            p = np.array(line.interpolate(s).coords[0])
            parts.append(LineString([p, p + sh]).buffer(0.04, cap_style="flat"))
        shadow = shapely.union_all(parts)
        self.layer("shadow_railing").add(shadow)
        self.neg("railing_shadow", shadow.envelope if shadow.area < 1 else shadow.minimum_rotated_rectangle)

    # ---------------------------------------------------------------- buildings
    def _buildings(self) -> None:
        bl = self.inp.buildings
        osm = [g for g in bl.geometry if g is not None and g.geom_type in ("Polygon", "MultiPolygon")] \
            if len(bl) else []
        osm_polys = []
        for k, (geom, (_, row)) in enumerate(zip(osm, bl.iterrows(), strict=False)):
            g = rng_for(self.seed, "bldg", k)
            h = _num_tag(row.get("height"), None)
            if h is None:
                lv = _num_tag(row.get("building:levels"), None)
                h = lv * 3.1 + 1.5 if lv else g.uniform(6, 18)
            for p in shapely.get_parts(geom):
                if p.area > 4:
                    self._roof(p, h, g, k)
                    osm_polys.append(p)
        osm_union = shapely.union_all(osm_polys) if osm_polys else Polygon()
        # procedural: perimeter blocks inside OSM blocks, minus roads and pavements
        pav = self.pavement_union.buffer(0.3)
        blocks = [b for b in self.inp.blocks.geometry if b is not None]
        try:  # land of the extent not covered by any block nor road (clipped data, map edges)
            rest = self.ext_big.difference(shapely.union_all(blocks + [self.pavement_union]))
            blocks += [p for p in shapely.get_parts(rest) if p.area > 200]
        except shapely.errors.GEOSException:
            pass
        for k, blk in enumerate(blocks):
            if blk is None or not blk.intersects(self.ext_big):
                continue
            g = rng_for(self.seed, "block", k)
            try:
                avail = blk.difference(pav)
            except shapely.errors.GEOSException:
                continue
            avail = avail.buffer(-0.2).buffer(0.2)
            if avail.is_empty or avail.area < 60:
                continue
            if not osm_union.is_empty and avail.intersects(osm_union):
                if avail.intersection(osm_union).area > 0.15 * avail.area:
                    continue  # mapped buildings: keep them as they are
                avail = avail.difference(osm_union.buffer(1.0))
            r = g.random()
            if r < 0.06:
                self.layer("grass").add(avail.buffer(-1.0))
                self._trees_in(avail.buffer(-2.0), g, density=1 / 80.0)
                continue
            if r < 0.13:
                self.layer("parking").add(avail.buffer(-0.5))
                self._parking_lot(avail.buffer(-0.5), g)
                continue
            if g.random() < 0.5:  # front gardens / set-back buildings
                setback = g.uniform(1.5, 7.0)
                front = avail.difference(avail.buffer(-setback))
                if not front.is_empty and g.random() < 0.6:
                    self.layer("grass").add(front.buffer(-0.3))
                avail = avail.buffer(-setback)
                if avail.is_empty or avail.area < 60:
                    continue
            self._perimeter(avail, g, k)

    def _perimeter(self, avail, g, k: int, level: int = 0, emit: bool = True) -> list:
        depth = g.uniform(9, 16)
        built = []
        for poly in shapely.get_parts(avail):
            if poly.geom_type != "Polygon" or poly.area < 60:
                continue
            ring = poly.exterior.simplify(1.0)
            c = np.asarray(ring.coords)
            inner = poly.buffer(-depth)
            court = poly.difference(inner.buffer(0.01)) if not inner.is_empty else poly
            occupied: list = []
            occ_bb: list = []
            for j in range(len(c) - 1):
                p0, p1 = c[j], c[j + 1]
                el = float(np.hypot(*(p1 - p0)))
                if el < 5:
                    continue
                u = (p1 - p0) / el
                t = 0.0
                while t < el - 2:
                    wdt = min(g.uniform(8, 22), el - t)
                    if el - t - wdt < 5:
                        wdt = el - t
                    a = p0 + u * t
                    bpt = p0 + u * (t + wdt)
                    n1 = np.array([-u[1], u[0]])
                    # inward side: the one where the block lies
                    mid = (a + bpt) / 2
                    if not poly.contains(Point(mid + n1 * 1.0)):
                        n1 = -n1
                    rect = Polygon([a - n1 * 0.5, bpt - n1 * 0.5, bpt + n1 * depth * 1.6, a + n1 * depth * 1.6])
                    rb = rect.bounds
                    near = [o for o, ob in zip(occupied, occ_bb, strict=True) if ob[0] <= rb[2] and ob[2] >= rb[0]
                            and ob[1] <= rb[3] and ob[3] >= rb[1]]
                    parcel = rect.intersection(court)
                    if near:
                        parcel = parcel.difference(shapely.union_all(near))
                    t += wdt
                    if parcel.is_empty or parcel.area < 25:
                        continue
                    parcel = max(shapely.get_parts(parcel), key=lambda q: q.area) \
                        if parcel.geom_type != "Polygon" else parcel
                    if parcel.area < 25:
                        continue
                    occupied.append(parcel)
                    occ_bb.append(parcel.bounds)
                    built.append(parcel)
            yard = poly.difference(shapely.union_all(occupied).buffer(0.05, quad_segs=1)) if occupied else poly
            if level < 2 and not yard.is_empty and yard.area > 1500:
                inner_area = yard.buffer(-g.uniform(6, 12))
                if not inner_area.is_empty and inner_area.area > 300:
                    built += self._perimeter(inner_area, g, k + 100000 * (level + 1), level + 1, emit=False)
                    yard = yard.difference(shapely.union_all(built).buffer(0.05))
            if not yard.is_empty and yard.area > 40:
                if g.random() < 0.5:
                    self.layer("grass").add(yard.buffer(-1.5))
                self._trees_in(yard.buffer(-2.5), g, density=1 / 150.0)
        if not emit:
            return built
        for j, parcel in enumerate(built):
            gh = rng_for(self.seed, "parcel", k * 4096 + j)
            self._roof(parcel, gh.uniform(5, 17), gh, k * 4096 + j)
        return built

    def _roof(self, poly: Polygon, h: float, g, k: int) -> None:
        poly = poly.buffer(0)
        if poly.is_empty:
            return
        rgb = _jitter(_pick(g, _ROOF_COLOURS), g, 7)
        r = g.random()
        striped = self.opts.negatives and r < 0.07
        kind = "striped" if striped else ("gable" if r < 0.5 else "flat")
        mrr = poly.minimum_rotated_rectangle
        cc = np.asarray(mrr.exterior.coords)[:4]
        e1, e2 = cc[1] - cc[0], cc[2] - cc[1]
        long_u = _unit(e1 if np.hypot(*e1) >= np.hypot(*e2) else e2)
        idx = self.layer("buildings").add(poly, rgb=rgb, height=float(h), kind=kind, key=int(g.integers(1 << 30)),
                                          u=(float(long_u[0]), float(long_u[1])), row_m=float(g.uniform(0.3, 0.6)),
                                          row_amp=float(g.uniform(0.02, 0.07)))
        if idx < 0:
            return
        self._casters = getattr(self, "_casters", [])
        self._casters.append((poly, float(h)))
        if kind == "gable":
            ctr = np.array(mrr.centroid.coords[0])
            n = np.array([-long_u[1], long_u[0]])
            big = 500.0
            side_a = Polygon([ctr - long_u * big, ctr + long_u * big, ctr + long_u * big + n * big,
                              ctr - long_u * big + n * big])
            pa = poly.intersection(side_a)
            pb = poly.difference(side_a)
            lit = float(np.dot(n, -self.shadow_dir))  # >0: side a faces the sun
            for part, sgn in ((pa, 1), (pb, -1)):
                f = 1.0 + 0.16 * sgn * np.sign(lit) * min(1, abs(lit) + 0.3)
                self.layer("roof_shade").add(part, factor=float(f))
            for _ in range(int(g.integers(0, 4))):
                q = ctr + long_u * g.uniform(-1, 1) * math.sqrt(poly.area) * 0.4 + n * g.uniform(-2.5, 2.5)
                if poly.buffer(-1.0).contains(Point(q)):
                    ch = Polygon(_rect(q, long_u, g.uniform(0.3, 0.7), g.uniform(0.3, 0.6)))
                    self.layer("roof_details").add(ch, rgb=_jitter((120, 95, 85), g, 15))
                    self._detail_casters = getattr(self, "_detail_casters", [])
                    self._detail_casters.append((ch, g.uniform(0.8, 1.5)))
            ridge = LineString([ctr - long_u * big, ctr + long_u * big]).intersection(poly)
            if not ridge.is_empty:
                self.layer("roof_lines").add(ridge.buffer(0.12, cap_style="flat"), factor=1.18)
        elif kind == "striped":
            ctr = np.array(poly.centroid.coords[0])
            sp = g.uniform(0.8, 1.6)
            sw = sp * g.uniform(0.35, 0.55)
            n = np.array([-long_u[1], long_u[0]])
            diag = math.sqrt(poly.area) * 2 + 20
            stripes = [Polygon(_rect(ctr + n * t, long_u, diag, sw / 2)) for t in np.arange(-diag, diag, sp)]
            st = shapely.union_all(stripes).intersection(poly.buffer(-0.4))
            self.layer("roof_lines").add(st, factor=1.35)
            self.neg("striped_roof", poly)
        else:
            inner_p = poly.buffer(-0.35, join_style="mitre")
            if inner_p.geom_type == "Polygon" and not inner_p.is_empty and poly.geom_type == "Polygon":
                parapet = Polygon(poly.exterior.coords, [inner_p.exterior.coords])
            else:
                parapet = poly.difference(inner_p)
            self.layer("roof_lines").add(parapet, factor=1.12)
            inner = poly.buffer(-1.5)
            ndet = int(min(8, inner.area / 60)) if not inner.is_empty else 0
            for _ in range(ndet):
                minx, miny, maxx, maxy = inner.bounds
                q = np.array([g.uniform(minx, maxx), g.uniform(miny, maxy)])
                if not inner.contains(Point(q)):
                    continue
                box_ = Polygon(_rect(q, long_u, g.uniform(0.3, 1.2), g.uniform(0.3, 0.9)))
                self.layer("roof_details").add(box_, rgb=_jitter(rgb, g, 25))
                self._detail_casters = getattr(self, "_detail_casters", [])
                self._detail_casters.append((box_, g.uniform(0.4, 1.2)))

    def _parking_lot(self, poly, g) -> None:
        if poly.is_empty:
            return
        mrr = poly.minimum_rotated_rectangle
        cc = np.asarray(mrr.exterior.coords)[:4]
        e1, e2 = cc[1] - cc[0], cc[2] - cc[1]
        u = _unit(e1)
        n = np.array([-u[1], u[0]])
        ctr = np.array(mrr.centroid.coords[0])
        hu, hn = np.hypot(*e1) / 2, np.hypot(*e2) / 2
        inner = poly.buffer(-0.8)
        shapely.prepare(inner)
        lines = []
        for row in np.arange(-hn + 1, hn - 4, 16.0):
            for t in np.arange(-hu + 1, hu - 1, 2.5):
                for side in (0.0, 11.0):
                    p = ctr + n * (row + side + 2.5) + u * t
                    if inner.contains(Point(p)):
                        lines.append(_rect(p, n, 2.5, 0.06))
        if lines:
            self._paint(lines, "parking_bay", g=g, neg=False)
            self.neg("parking_bay", poly)
        self._lots = getattr(self, "_lots", [])
        self._lots.append((poly, u, n, ctr, hu, hn))

    # ---------------------------------------------------------------- vegetation
    def _trees_in(self, area, g, density: float) -> None:
        if not self.opts.trees or area is None or area.is_empty:
            return
        c = area.centroid
        g = rng_for(self.seed, "trees_in", (int(c.x * 10) * 7919) ^ int(c.y * 10))  # own stream
        n = int(g.poisson(area.area * density))
        minx, miny, maxx, maxy = area.bounds
        for _ in range(min(n, 400)):
            q = Point(g.uniform(minx, maxx), g.uniform(miny, maxy))
            if area.contains(q):
                self._tree((q.x, q.y), g.uniform(2.0, 5.5), g)

    def _tree(self, c, r: float, g, tag: str = "") -> Polygon:
        poly = _blob(np.asarray(c, float), r, g)
        h = r * g.uniform(1.4, 2.4) + 2
        rgb = _jitter((62, 82, 44), g, 8)
        if g.random() < self.bare_share:  # leafless (early spring): branches only
            quads = _branches(np.asarray(c, float), r, g)
            idx = self.layer("branches").add(quads, rgb=_jitter((74, 68, 60), g, 6), height=float(h),
                                             alpha=float(g.uniform(0.55, 0.85)), tag=tag)
            if idx >= 0:
                off = self.shadow_dir * h * 0.75 * self.shadow_per_m
                self.layer("shadow_branches").add([q + off for q in quads], alpha=float(g.uniform(0.45, 0.7)))
            return Polygon(poly)
        idx = self.layer("trees").add(poly, rgb=rgb, height=float(h), r=float(r), key=int(g.integers(1 << 30)),
                                      tag=tag)
        if idx >= 0:
            self._tree_casters = getattr(self, "_tree_casters", [])
            self._tree_casters.append((poly, h, r))
        return Polygon(poly)

    def _vegetation(self) -> None:
        gr = self.inp.green
        for k, (_, row) in enumerate(gr.iterrows()):
            geom = row.geometry
            if geom is None:
                continue
            g = rng_for(self.seed, "green", k)
            if geom.geom_type == "Point":
                if self.opts.trees:
                    self._tree((geom.x, geom.y), g.uniform(2.5, 5.0), g)
                continue
            if geom.geom_type in ("Polygon", "MultiPolygon"):
                area = geom.difference(self.carriage)
                self.layer("grass").add(area)
                dens = 1 / 40.0 if row.get("natural") == "wood" or row.get("landuse") == "forest" else 1 / 110.0
                self._trees_in(area.buffer(-1.5), g, dens)
        for i, line in enumerate(self.lines):
            hw = self.drv["highway"].iloc[i]
            g = rng_for(self.seed, "streettrees", i)
            if not self.opts.trees or self.sidewalk[i] < 2.8 or g.random() > 0.45 or not line.intersects(self.ext_big):
                continue
            w = self.widths[i]
            sp = g.uniform(7, 12)
            for side in (-1, 1):
                if g.random() < 0.3:
                    continue
                try:
                    ln = line.offset_curve(side * (w / 2 + self.sidewalk[i] * 0.55))
                except Exception:  # noqa: BLE001
                    continue
                if ln.is_empty or ln.geom_type != "LineString":
                    continue
                for s in np.arange(g.uniform(2, sp), ln.length, sp):
                    q = ln.interpolate(s)
                    if self.excl.contains(q):
                        continue
                    self._tree((q.x, q.y), g.uniform(2.2, 4.2) if hw != "primary" else g.uniform(3, 5), g)
        # canopies over crossings (degradation)
        if self.opts.trees:
            for cs in self.crossings:
                g = rng_for(self.seed, "tree_on_crossing", cs.crossing_id)
                if g.random() >= self.opts.tree_on_crossing_share:
                    continue
                side = g.choice([-1, 1])
                r = g.uniform(3.0, 5.5)
                c = (np.array(cs.center) + side * np.array(cs.n) * (cs.road_width_m / 2 + g.uniform(-0.5, 2.0))
                     + np.array(cs.u) * g.uniform(-cs.stripe_length_m, cs.stripe_length_m))
                self._tree(c, r, g, tag=f"crossing:{cs.crossing_id}")
                cs.degradations.append("tree")

    # ---------------------------------------------------------------- vehicles
    def _vehicle(self, c, u, kind: str, g, tag: str = "") -> Polygon:
        dims = {"car": (g.uniform(4.0, 4.8), g.uniform(1.7, 1.9), 1.5),
                "van": (g.uniform(4.9, 6.0), g.uniform(1.9, 2.1), 2.2),
                "bus": (g.uniform(11.5, 18.0), 2.55, 3.1)}[kind]
        ln, wd, h = dims
        u = _unit(u) * (1 if g.random() < 0.5 else -1)
        body = _rounded_rect(c, u, ln / 2, wd / 2, 0.35 if kind == "car" else 0.2)
        rgb = _jitter(_pick(g, _CAR_COLOURS), g, 6) if kind != "bus" else _jitter((225, 225, 220), g, 10)
        nrm = np.array([-u[1], u[0]])
        cc = np.asarray(c, float)
        parts: dict[str, np.ndarray | list[np.ndarray]] = {}
        if kind == "car":
            parts["glass"] = [
                np.array([cc + u * ln * 0.12 + nrm * wd * 0.42, cc + u * ln * 0.3 + nrm * wd * 0.36,
                          cc + u * ln * 0.3 - nrm * wd * 0.36, cc + u * ln * 0.12 - nrm * wd * 0.42]),
                np.array([cc - u * ln * 0.22 + nrm * wd * 0.4, cc - u * ln * 0.34 + nrm * wd * 0.34,
                          cc - u * ln * 0.34 - nrm * wd * 0.34, cc - u * ln * 0.22 - nrm * wd * 0.4])]
            parts["roof"] = _rect(cc - u * ln * 0.05, u, ln * 0.17, wd * 0.38)
        elif kind == "van":
            parts["glass"] = [np.array([cc + u * ln * 0.32 + nrm * wd * 0.44, cc + u * ln * 0.4 + nrm * wd * 0.4,
                                        cc + u * ln * 0.4 - nrm * wd * 0.4, cc + u * ln * 0.32 - nrm * wd * 0.44])]
            parts["roof"] = _rect(cc - u * ln * 0.08, u, ln * 0.38, wd * 0.42)
        else:
            parts["glass"] = [_rect(cc + u * (ln / 2 - 0.25), u, 0.2, wd * 0.45)]
            parts["roof"] = _rect(cc + u * ln * 0.1, u, ln * 0.12, wd * 0.3)
        self.layer("vehicles").add(body, rgb=rgb, kind=kind, height=h, glass=parts["glass"], roof=parts["roof"],
                                   tag=tag)
        poly = Polygon(body)
        self._veh_casters = getattr(self, "_veh_casters", [])
        self._veh_casters.append((poly, h))
        return poly

    def _near_crossing(self, pt: Point, dist: float) -> bool:
        if not self.crossing_fps:
            return False
        return len(self.crossing_tree.query(pt, predicate="dwithin", distance=dist)) > 0

    def _vehicles(self) -> None:
        placed: list[Polygon] = []
        for i, line in enumerate(self.lines):
            if not line.intersects(self.ext_big):
                continue
            g = rng_for(self.seed, "veh", i)
            w = self.widths[i]
            hw = self.drv["highway"].iloc[i]
            L = line.length
            # parked along kerbs
            if hw in ("residential", "tertiary", "unclassified", "secondary", "living_street", "service") and w >= 6:
                for side in (-1, 1):
                    if g.random() < 0.45:
                        continue
                    s = g.uniform(0, 4)
                    while s < L:
                        kind = "car" if g.random() < 0.88 else "van"
                        ln_est = 4.6 if kind == "car" else 5.5
                        q = np.array(line.interpolate(s).coords[0])
                        u = _tangent(line, s)
                        n = np.array([-u[1], u[0]])
                        c = q + side * n * (w / 2 - 1.05 - g.uniform(0, 0.2))
                        s += ln_est + g.uniform(0.4, 2.0)
                        if g.random() < 0.25:
                            s += g.uniform(3, 15)
                            continue
                        pc = Point(c)
                        if self._near_crossing(pc, 4.0) or self.excl.contains(pc):
                            continue
                        placed.append(self._vehicle(c, u, kind, g))
            # moving traffic
            n_mov = int(g.poisson(L / 60.0)) if w >= 5 else 0
            for _ in range(n_mov):
                s = g.uniform(0, L)
                q = np.array(line.interpolate(s).coords[0])
                u = _tangent(line, s)
                n = np.array([-u[1], u[0]])
                lane_off = g.choice([-1, 1]) * w / 4 if w >= 6 else 0.0
                kind = g.choice(["car", "car", "car", "car", "van", "bus"]) if hw in ("primary", "secondary") \
                    else ("car" if g.random() < 0.9 else "van")
                c = q + n * lane_off
                pc = Point(c)
                rad = 3.0 if kind != "bus" else 8.0
                if self._near_crossing(pc, rad + 1.5) or any(
                        abs(p.centroid.x - c[0]) < 12 and abs(p.centroid.y - c[1]) < 12 and shapely.dwithin(p, pc, rad)
                        for p in placed[-40:]):
                    continue
                placed.append(self._vehicle(c, u, str(kind), g))
        for lot in getattr(self, "_lots", []):
            poly, u, n, ctr, hu, hn = lot
            g = rng_for(self.seed, "lotcars", int(ctr[0]) ^ int(ctr[1]))
            inner = poly.buffer(-1.5)
            shapely.prepare(inner)
            for row in np.arange(-hn + 1, hn - 4, 16.0):
                for lane in (0.0, 11.0):
                    for t in np.arange(-hu + 1, hu - 1, 2.5):
                        c = ctr + n * (row + lane + 2.5) + u * (t + 1.25)
                        if g.random() < 0.35 or not inner.contains(Point(c)):
                            continue
                        self._vehicle(c, n, "car", g)
        # vehicles on crossings (degradation)
        for cs in self.crossings:
            g = rng_for(self.seed, "veh_on_crossing", cs.crossing_id)
            if g.random() >= self.opts.vehicle_on_crossing_share:
                continue
            a = g.uniform(cs.offsets[0] + 1.0, cs.offsets[-1] - 1.0) if cs.road_width_m > 4 else 0.0
            b = g.choice([-1, 1]) * g.uniform(0.0, 2.5)
            c = cs._pt(a, b)
            kind = "car" if g.random() < 0.8 else ("van" if g.random() < 0.7 else "bus")
            self._vehicle(c, cs.u, kind, g, tag=f"crossing:{cs.crossing_id}")
            cs.degradations.append("vehicle")

    # ---------------------------------------------------------------- patches / cracks
    def _patches(self) -> None:
        for i, line in enumerate(self.lines):
            if not line.intersects(self.ext_big):
                continue
            g = rng_for(self.seed, "patch", i)
            w = self.widths[i]
            L = line.length
            for _ in range(int(g.poisson(L / 35.0))):
                s = g.uniform(0, L)
                q = np.array(line.interpolate(s).coords[0])
                u = _tangent(line, s)
                n = np.array([-u[1], u[0]])
                c = q + n * g.uniform(-w / 2 + 1, w / 2 - 1)
                poly = Polygon(_rect(c, u, g.uniform(0.8, 4.0), g.uniform(0.5, 2.0))).intersection(self.carriage)
                if poly.is_empty or poly.intersects(self.crossing_union):
                    continue
                self.layer("patch_under").add(poly, factor=float(g.choice([0.82, 0.9, 1.1, 1.15])))
            for _ in range(int(g.poisson(L / 25.0))):
                s = g.uniform(0, L)
                q = np.array(line.interpolate(s).coords[0])
                n = np.array([-1.0, 0.0])
                pts = [q + g.normal(0, w / 5, 2)]
                ang = g.uniform(0, 2 * math.pi)
                for _k in range(int(g.integers(3, 10))):
                    ang += g.normal(0, 0.5)
                    pts.append(pts[-1] + g.uniform(0.5, 1.5) * np.array([math.cos(ang), math.sin(ang)]))
                crack = LineString(pts).buffer(g.uniform(0.03, 0.07), cap_style="flat").intersection(self.carriage)
                if not crack.is_empty and not crack.intersects(self.crossing_union):
                    self.layer("cracks").add(crack, factor=float(g.uniform(0.55, 0.8)))
                del n
        for cs in self.crossings:
            g = rng_for(self.seed, "patch_on_crossing", cs.crossing_id)
            if g.random() >= self.opts.patch_on_crossing_share:
                continue
            if g.random() < 0.6:
                a = g.uniform(cs.offsets[0], cs.offsets[-1])
                c = cs._pt(a, g.uniform(-cs.stripe_length_m / 3, cs.stripe_length_m / 3))
                poly = Polygon(_rect(c, cs.u, g.uniform(0.6, 2.0), g.uniform(0.6, 2.5)))
                self.layer("patch_over").add(poly, factor=float(g.choice([0.78, 0.88, 1.08])),
                                             tag=f"crossing:{cs.crossing_id}")
            else:
                a0 = cs.offsets[0] - 1
                pts = [cs._pt(a0, g.uniform(-1, 1))]
                for a in np.linspace(a0, cs.offsets[-1] + 1, 8)[1:]:
                    pts.append(cs._pt(a, g.uniform(-cs.stripe_length_m / 2, cs.stripe_length_m / 2) * 0.5))
                crack = LineString(pts).buffer(g.uniform(0.04, 0.08), cap_style="flat")
                self.layer("cracks_over").add(crack, factor=float(g.uniform(0.45, 0.65)),
                                              tag=f"crossing:{cs.crossing_id}")
            cs.degradations.append("patch")

    # ---------------------------------------------------------------- shadows
    def _shadows(self) -> None:
        sd = self.shadow_dir
        k = self.shadow_per_m
        for poly, h in getattr(self, "_casters", []):
            self.layer("shadow_building").add(_sweep(poly, sd * h * k))
        for poly, h, r in getattr(self, "_tree_casters", []):
            c = np.asarray(poly, float)
            ctr = c.mean(axis=0)
            off = sd * (h - r) * k
            # crown projects to an ellipse stretched along the shadow direction
            rel = c - ctr
            along = rel @ sd
            stretch = 1.0 / max(0.35, math.sin(math.radians(self.sun_el)))
            rel2 = rel + np.outer(along * (stretch - 1), sd)
            crown = ctr + off + rel2
            trunk = LineString([ctr, ctr + off]).buffer(0.15)
            self.layer("shadow_tree").add([crown, np.asarray(trunk.exterior.coords)[:-1]])
        for poly, h in getattr(self, "_detail_casters", []):
            self.layer("shadow_roof").add(_sweep(poly, sd * h * k))
        for poly, h in getattr(self, "_veh_casters", []):
            self.layer("shadow_vehicle").add(_sweep(poly, sd * h * k * 0.8))


def _branches(c: np.ndarray, r: float, g) -> list[np.ndarray]:
    """Thin quads of a leafless crown: main limbs radiating from the trunk, with twigs."""
    quads = []

    def seg(a, b, w):
        d = b - a
        ln = float(np.hypot(*d))
        if ln < 1e-6:
            return
        n = np.array([-d[1], d[0]]) / ln * (w / 2)
        quads.append(np.array([a - n, b - n, b + n, a + n]))

    n_main = int(g.integers(6, 11))
    for k in range(n_main):
        ang = 2 * math.pi * k / n_main + g.normal(0, 0.25)
        p = c.copy()
        length = r * g.uniform(0.75, 1.05)
        w = g.uniform(0.14, 0.22)
        steps = 4
        for st in range(steps):
            ang += g.normal(0, 0.18)
            q = p + length / steps * np.array([math.cos(ang), math.sin(ang)])
            seg(p, q, w * (1 - 0.2 * st))
            if st >= 1:
                for _ in range(int(g.integers(1, 3))):
                    a2 = ang + g.choice([-1, 1]) * g.uniform(0.4, 0.9)
                    t = q + r * g.uniform(0.2, 0.45) * np.array([math.cos(a2), math.sin(a2)])
                    seg(q, t, w * 0.45)
            p = q
    return quads


def _sweep(poly, off) -> list[np.ndarray]:
    """Raster-union parts of a prism's shadow: footprint, translated footprint, swept edges."""
    if isinstance(poly, np.ndarray):
        rings = [poly]
    else:
        rings = [np.asarray(poly.exterior.coords)[:-1]]
    out = []
    for r in rings:
        out.append(r)
        out.append(r + off)
        nxt = np.roll(r, -1, axis=0)
        for a, b in zip(r, nxt, strict=True):
            out.append(np.array([a, b, b + off, a + off]))
    return out


def _arrow(c, heading, length: float) -> np.ndarray:
    h = _unit(heading)
    n = np.array([-h[1], h[0]])
    c = np.asarray(c, float)
    sw, hw, hl = 0.15, 0.45, 1.3
    tail = c - h * length / 2
    head_base = c + h * (length / 2 - hl)
    tip = c + h * length / 2
    return np.array([tail - n * sw, head_base - n * sw, head_base - n * hw, tip, head_base + n * hw,
                     head_base + n * sw, tail + n * sw])


def _num_tag(v, default):
    try:
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return default
        return float(str(v).split()[0].replace(",", "."))
    except (TypeError, ValueError):
        return default
