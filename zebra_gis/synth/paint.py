"""Rasteriser: paints any window (any affine pixel grid, rotations included) of a :class:`SceneGeometry`.

Polygons are filled with :func:`cv2.fillPoly` on a supersampled grid (fixed-point sub-pixel
vertices, an unbiased half-sub-pixel inset that cancels OpenCV's inclusive span ends) and
box-filtered down, so every coverage value is the area fraction of the pixel to ``1/ss²``.
Textures come from world-anchored value noise (:func:`world_noise`), so adjacent windows join
without seams and the same object looks the same in every window that shows it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from affine import Affine

from zebra_gis.synth.scene import CrossingSpec, SceneGeometry

__all__ = ["Canvas", "render_window", "world_noise", "WindowRender"]

_SHIFT = 8
_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xBF58476D1CE4E5B9)
_M3 = np.uint64(0x94D049BB133111EB)


def _hash(ix: np.ndarray, iy: np.ndarray, key: int) -> np.ndarray:
    """SplitMix64 of integer lattice coordinates → float32 in [-1, 1)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.int64).astype(np.uint64) * _M1) ^ (iy.astype(np.int64).astype(np.uint64) * _M3)
        h ^= np.uint64(key & 0xFFFFFFFFFFFF) * _M2
        h ^= h >> np.uint64(30)
        h *= _M2
        h ^= h >> np.uint64(27)
        h *= _M3
        h ^= h >> np.uint64(31)
    return ((h >> np.uint64(40)).astype(np.float32) / np.float32(1 << 23)) - np.float32(1.0)


def world_noise(transform: Affine, width: int, height: int, cell_m: float, key: int) -> np.ndarray:
    """Smooth value noise in [-1, 1] anchored to world coordinates (cell size ``cell_m`` metres).

    Parameters
    ----------
    transform : Affine
        Pixel → world of the window.
    width, height : int
        Window size in pixels.
    cell_m : float
        Lattice spacing in metres (feature size of the noise).
    key : int
        Noise identity; equal keys give equal noise wherever windows overlap.
    """
    T = transform
    cs = np.array([0, width, width, 0], float)
    rs = np.array([0, 0, height, height], float)
    xs = T.a * cs + T.b * rs + T.c
    ys = T.d * cs + T.e * rs + T.f
    i0 = int(math.floor(xs.min() / cell_m)) - 2
    i1 = int(math.ceil(xs.max() / cell_m)) + 3
    j0 = int(math.floor(ys.min() / cell_m)) - 2
    j1 = int(math.ceil(ys.max() / cell_m)) + 3
    ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1))
    grid = _hash(ii, jj, key)
    k = 1.0 / cell_m
    # dst pixel (c, r) in OpenCV's integer-centre convention is our (c + .5, r + .5)
    ox = T.a * 0.5 + T.b * 0.5 + T.c
    oy = T.d * 0.5 + T.e * 0.5 + T.f
    M = np.array([[T.a * k, T.b * k, ox * k - i0], [T.d * k, T.e * k, oy * k - j0]], np.float64)
    return cv2.warpAffine(grid, M, (width, height), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def _inset(ring: np.ndarray, delta: float, hole: bool) -> np.ndarray:
    """Move every edge of a ring ``delta`` towards the filled side (mitred)."""
    if len(ring) < 3 or delta == 0:
        return ring
    nxt = np.empty_like(ring)
    nxt[:-1] = ring[1:]
    nxt[-1] = ring[0]
    e = nxt - ring
    area2 = float(np.sum(ring[:, 0] * nxt[:, 1] - nxt[:, 0] * ring[:, 1]))
    sgn = (1.0 if area2 > 0 else -1.0) * (-1.0 if hole else 1.0)
    ln = np.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)
    ln[ln == 0] = 1.0
    k = sgn / ln
    nrm = np.empty_like(e)
    nrm[:, 0] = -e[:, 1] * k  # inward normal of edge i
    nrm[:, 1] = e[:, 0] * k
    # OpenCV's spans are inclusive at both ends: an edge is pushed out by about half a (sub)pixel along
    # the axis closest to its normal, i.e. by 0.5·max(|nx|, |ny|) along the normal
    d = delta * np.maximum(np.abs(nrm[:, 0]), np.abs(nrm[:, 1]))
    n_prev = np.empty_like(nrm)
    n_prev[1:] = nrm[:-1]
    n_prev[0] = nrm[-1]
    d_prev = np.empty_like(d)
    d_prev[1:] = d[:-1]
    d_prev[0] = d[-1]
    det = n_prev[:, 0] * nrm[:, 1] - n_prev[:, 1] * nrm[:, 0]
    ok = np.abs(det) > 0.2
    safe = np.where(ok, det, 1.0)
    ox = (d_prev * nrm[:, 1] - d * n_prev[:, 1]) / safe
    oy = (n_prev[:, 0] * d - nrm[:, 0] * d_prev) / safe
    dot = np.clip(n_prev[:, 0] * nrm[:, 0] + n_prev[:, 1] * nrm[:, 1], -0.75, 1.0)
    fb = (0.5 * (d + d_prev) / (1.0 + dot))[:, None] * (n_prev + nrm)
    off = np.where(ok[:, None], np.stack([ox, oy], axis=1), fb)
    return ring + off


def _edge_profile(d: np.ndarray, a: float, b: float) -> np.ndarray:
    """Exact area of a unit pixel on the inner side of a line at signed distance ``d`` from its centre
    (``a ≥ b`` are the absolute normal components)."""
    t1, t2 = (a - b) / 2.0, (a + b) / 2.0
    if b < 1e-6:
        return np.clip(0.5 + d, 0.0, 1.0)
    out = np.clip(0.5 + d / a, 0.0, 1.0)
    k = 1.0 / (2.0 * a * b)
    hi = d > t1
    lo = d < -t1
    out = np.where(hi, 1.0 - np.square(np.clip(t2 - d, 0, None)) * k, out)
    out = np.where(lo, np.square(np.clip(t2 + d, 0, None)) * k, out)
    return out


def _is_convex(r: np.ndarray) -> bool:
    if len(r) < 3 or len(r) > 12:
        return False
    e = np.roll(r, -1, axis=0) - r
    cr = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return bool(np.all(cr >= -1e-12) or np.all(cr <= 1e-12))


@dataclass
class Canvas:
    """A window's pixel grid: maps world rings to pixels and computes coverage."""

    transform: Affine
    width: int
    height: int

    def __post_init__(self) -> None:
        self.inv = ~self.transform
        i = self.inv
        self._m = np.array([[i.a, i.d], [i.b, i.e]], float)
        self._o = np.array([i.c, i.f], float)
        T = self.transform
        cs = np.array([0, self.width, self.width, 0], float)
        rs = np.array([0, 0, self.height, self.height], float)
        xs = T.a * cs + T.b * rs + T.c
        ys = T.d * cs + T.e * rs + T.f
        self.world_bounds = (xs.min(), ys.min(), xs.max(), ys.max())
        self.gsd = math.sqrt(abs(T.a * T.e - T.b * T.d))

    def px(self, ring: np.ndarray) -> np.ndarray:
        return ring @ self._m + self._o

    def coverage(self, parts: list[list[np.ndarray]], ss: int = 2, pad: int = 1, exact: bool = True):
        """Coverage of the union of ``parts`` → ``(row0, col0, array)`` or ``None`` when off-window.

        Convex parts without holes (stripes, dashes, squares) get analytic per-edge pixel-area
        coverage (exact along edges, independent of ``ss``); other shapes are filled by OpenCV on an
        ``ss``-times supersampled grid.
        """
        pxparts = [[self.px(r) for r in p] for p in parts]
        if exact and all(len(p) == 1 and _is_convex(p[0]) for p in pxparts):
            return self._convex(pxparts, pad)
        allp = np.concatenate([r for p in pxparts for r in p])
        c0 = max(0, int(math.floor(allp[:, 0].min())) - pad)
        r0 = max(0, int(math.floor(allp[:, 1].min())) - pad)
        c1 = min(self.width, int(math.ceil(allp[:, 0].max())) + pad)
        r1 = min(self.height, int(math.ceil(allp[:, 1].max())) + pad)
        if c1 <= c0 or r1 <= r0:
            return None
        h, w = r1 - r0, c1 - c0
        m = np.zeros((h * ss, w * ss), np.uint8)
        off = np.array([c0, r0], float)
        scale = float(1 << _SHIFT)
        for p in pxparts:
            rings = []
            for k, r in enumerate(p):
                q = (r - off) * ss - 0.5
                q = np.clip(q, -4 * ss * (w + h) - 64, 4 * ss * (w + h) + 64)
                if exact:
                    q = _inset(q, 0.5, hole=k > 0)
                rings.append(np.round(q * scale).astype(np.int32))
            cv2.fillPoly(m, rings, 255, lineType=cv2.LINE_8, shift=_SHIFT)
        if ss > 1:
            cov = cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
            if ss > 4:  # INTER_AREA on uint8 rounds; recompute exactly for fine supersampling
                cov = m.reshape(h, ss, w, ss).mean(axis=(1, 3), dtype=np.float32) / 255.0
        else:
            cov = m.astype(np.float32) / 255.0
        return r0, c0, cov

    def _convex(self, pxparts, pad: int):
        allp = np.concatenate([p[0] for p in pxparts])
        c0 = max(0, int(math.floor(allp[:, 0].min())) - pad)
        r0 = max(0, int(math.floor(allp[:, 1].min())) - pad)
        c1 = min(self.width, int(math.ceil(allp[:, 0].max())) + pad)
        r1 = min(self.height, int(math.ceil(allp[:, 1].max())) + pad)
        if c1 <= c0 or r1 <= r0:
            return None
        out = np.zeros((r1 - r0, c1 - c0), np.float64)
        for p in pxparts:
            ring = p[0]
            pc0 = max(c0, int(math.floor(ring[:, 0].min())) - 1)
            pr0 = max(r0, int(math.floor(ring[:, 1].min())) - 1)
            pc1 = min(c1, int(math.ceil(ring[:, 0].max())) + 1)
            pr1 = min(r1, int(math.ceil(ring[:, 1].max())) + 1)
            if pc1 <= pc0 or pr1 <= pr0:
                continue
            ys = np.arange(pr0, pr1, dtype=np.float64)[:, None] + 0.5
            xs = np.arange(pc0, pc1, dtype=np.float64)[None, :] + 0.5
            nxt = np.roll(ring, -1, axis=0)
            area2 = float(np.sum(ring[:, 0] * nxt[:, 1] - nxt[:, 0] * ring[:, 1]))
            sgn = 1.0 if area2 > 0 else -1.0
            cov = None
            for a_, b_ in zip(ring, nxt, strict=True):
                e = b_ - a_
                ln = math.hypot(e[0], e[1])
                if ln < 1e-9:
                    continue
                nx, ny = -e[1] / ln * sgn, e[0] / ln * sgn  # inward normal
                d = (xs - a_[0]) * nx + (ys - a_[1]) * ny
                ax, ay = abs(nx), abs(ny)
                c = _edge_profile(d, max(ax, ay), min(ax, ay))
                cov = c if cov is None else cov * c
            if cov is None:
                continue
            sub = out[pr0 - r0:pr1 - r0, pc0 - c0:pc1 - c0]
            np.maximum(sub, cov, out=sub)
        return r0, c0, out.astype(np.float32)

    def union(self, layer, idx, ss: int = 2, exact: bool = True) -> np.ndarray:
        """Full-window coverage of the union of items ``idx`` of ``layer``."""
        out = np.zeros((self.height, self.width), np.float32)
        res = self.union_sub(layer, idx, ss, exact)
        if res is not None:
            r0, c0, cov = res
            out[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]] = cov
        return out

    def union_sub(self, layer, idx, ss: int = 2, exact: bool = True):
        """Coverage of the union of items ``idx`` on their joint bounding box → ``(r0, c0, cov)`` or None."""
        results = [r for r in (self.coverage(layer.items[i], ss, exact=exact) for i in idx) if r is not None]
        if not results:
            return None
        if len(results) == 1:
            return results[0]
        r0 = min(r[0] for r in results)
        c0 = min(r[1] for r in results)
        r1 = max(r[0] + r[2].shape[0] for r in results)
        c1 = max(r[1] + r[2].shape[1] for r in results)
        out = np.zeros((r1 - r0, c1 - c0), np.float32)
        for rr, cc, cov in results:
            sub = out[rr - r0:rr - r0 + cov.shape[0], cc - c0:cc - c0 + cov.shape[1]]
            np.maximum(sub, cov, out=sub)
        return r0, c0, out


def _comp(img: np.ndarray, alpha: np.ndarray, colour: np.ndarray | tuple, r0: int = 0, c0: int = 0) -> None:
    """In place: ``img = img·(1−α) + colour·α`` on the sub-window at (r0, c0)."""
    h, w = alpha.shape
    sub = img[r0:r0 + h, c0:c0 + w]
    a = alpha[..., None]
    col = np.asarray(colour, np.float32)
    if col.ndim == 1:
        col = col.reshape(1, 1, 3)
    sub *= 1.0 - a
    sub += col * a


@dataclass
class WindowRender:
    """Result of :func:`render_window`: float RGB image (0–255) and the masks it was made from."""

    image: np.ndarray
    masks: dict
    crossing_masks: dict  # crossing_id -> dict(r0, c0, stripes, paint_alpha, wear)


def _tex(fields: dict, spec: list[tuple[str, float]]) -> np.ndarray:
    out = None
    for name, amp in spec:
        f = fields[name] * np.float32(amp)
        out = f if out is None else out + f
    assert out is not None  # every spec names at least one field
    return out


def render_window(geom: SceneGeometry, transform: Affine, width: int, height: int, *,
                  grain_seed: int = 0, want_masks: bool = False) -> WindowRender:
    """Paint a window of the scene (no camera degradations; see :mod:`zebra_gis.synth.degrade`).

    Parameters
    ----------
    geom : SceneGeometry
    transform : Affine
        Pixel → world of the window; any rotation is allowed.
    width, height : int
        Window size (pixels).
    grain_seed : int
        Seed of the per-pixel grain (texture that is not world-anchored).
    want_masks : bool
        Also return full-window masks (shadow, occlusion, canopy, vehicle, patch, markings).

    Returns
    -------
    WindowRender
    """
    cv = Canvas(transform, int(width), int(height))
    H, W = cv.height, cv.width
    ss_m = int(geom.options.supersample)
    b = cv.world_bounds
    pal = geom.palette
    key0 = int(geom.seed) * 1000
    gsd = cv.gsd
    fields = {
        "coarse": world_noise(transform, W, H, max(14.0, 3 * gsd), key0 + 1),
        "mid": world_noise(transform, W, H, max(2.5, 3 * gsd), key0 + 2),
        "fine": world_noise(transform, W, H, max(0.45, 2.5 * gsd), key0 + 3),
        "wear": world_noise(transform, W, H, max(0.3, 2.0 * gsd), key0 + 4),
        "blotch": world_noise(transform, W, H, max(5.0, 3 * gsd), key0 + 5),
    }
    g = np.random.default_rng([int(grain_seed) & 0xFFFFFFFF, 77])
    fields["grain"] = g.standard_normal((H, W), dtype=np.float32) * np.float32(0.5)
    fields["grain_s"] = cv2.GaussianBlur(g.standard_normal((H, W), dtype=np.float32), (0, 0), 0.7) * np.float32(1.2)

    def L(name):
        return geom.layers.get(name)

    def q(name):
        lay = L(name)
        return lay.query(b) if lay is not None else np.zeros(0, int)

    def field_rgb(rgb, spec, tint=True, win=None):
        if win is None:
            t = _tex(fields, spec)
        else:
            r0, c0, h, w = win
            t = _tex({k: v[r0:r0 + h, c0:c0 + w] for k, v in fields.items() if k in dict(spec)}, spec)
        base = np.asarray(rgb, np.float32)
        if tint:
            base = base * np.asarray(pal["tint"], np.float32)
        return base.reshape(1, 1, 3) * (1.0 + t[..., None])

    img = field_rgb(pal["ground"], [("coarse", 0.10), ("mid", 0.08), ("fine", 0.05), ("grain", 0.04)])
    mix = np.clip((0.7 * fields["blotch"] + 0.3 * fields["mid"] + 0.1) * 2.5, 0, 1)[..., None]
    img = img * (1 - mix) + field_rgb(pal["grass"], [("mid", 0.15), ("fine", 0.12), ("grain_s", 0.06)]) * mix
    masks: dict = {}

    def paint_union(name, rgb, spec, ss=2):
        idx = q(name)
        if len(idx) == 0:
            return None
        res = cv.union_sub(L(name), idx, ss)
        if res is None:
            return None
        r0, c0, cov = res
        _comp(img, cov, field_rgb(rgb, spec, win=(r0, c0, cov.shape[0], cov.shape[1])), r0, c0)
        return res

    paint_union("grass", pal["grass"], [("coarse", 0.12), ("mid", 0.15), ("fine", 0.12), ("grain_s", 0.06)])
    paint_union("path", pal["path"], [("coarse", 0.06), ("fine", 0.04), ("grain", 0.04)])
    paint_union("pavement", pal["pavement"], [("coarse", 0.07), ("mid", 0.05), ("fine", 0.04), ("grain", 0.05)])
    paint_union("kerb", pal["kerb"], [("fine", 0.04), ("grain", 0.04)])
    asphalt_spec = [("coarse", 0.07), ("blotch", 0.05), ("mid", 0.04), ("fine", 0.05), ("grain_s", 0.07),
                    ("grain", 0.09)]
    asph = paint_union("asphalt", pal["asphalt"], asphalt_spec)
    paint_union("parking", pal["parking"], asphalt_spec)
    patch_all = np.zeros((H, W), np.float32) if want_masks else None
    for name in ("patch_under", "cracks"):
        lay = L(name)
        for i in q(name):
            res = cv.coverage(lay.items[i], 2)
            if res is None:
                continue
            r0, c0, cov = res
            if patch_all is not None:
                sub = patch_all[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]]
                np.maximum(sub, cov, out=sub)
            f = np.float32(lay.attrs[i]["factor"])
            sub = img[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]]
            sub *= (1.0 + (f - 1.0) * cov)[..., None]
    paint_union("ballast", (120, 112, 100), [("fine", 0.2), ("grain", 0.15)])
    paint_union("sleepers", (92, 84, 76), [("fine", 0.08), ("grain", 0.06)], ss=ss_m)
    lay = L("rails")
    for i in q("rails"):
        res = cv.coverage(lay.items[i], ss_m)
        if res is None:
            continue
        r0, c0, cov = res
        _comp(img, cov * 0.85, (70, 70, 72), r0, c0)
        shine = cv.coverage([[r] for p in [lay.attrs[i]["shine"]] for r in _rings(p)], ss_m)
        if shine is not None:
            _comp(img, shine[2] * 0.8, (190, 190, 192), shine[0], shine[1])
    paint_union("redpaint", (165, 72, 64), [("mid", 0.06), ("fine", 0.06), ("grain", 0.04)])

    # ------------------------------------------------------------- markings (wear-aware)
    mk_cov = np.zeros((H, W), np.float32) if want_masks else None
    wear_field = 0.5 * fields["wear"] + 0.3 * fields["fine"] + 0.2 * fields["mid"]
    lay = L("markings")
    for i in q("markings"):
        res = cv.coverage(lay.items[i], ss_m)
        if res is None:
            continue
        r0, c0, cov = res
        a = lay.attrs[i]
        h, w = cov.shape
        wm = _wear_map(wear_field[r0:r0 + h, c0:c0 + w], a["wear"])
        _comp(img, cov * (1.0 - wm) * 0.95, _paint_rgb(a["rgb"], fields, r0, c0, h, w), r0, c0)
        if mk_cov is not None:
            sub = mk_cov[r0:r0 + h, c0:c0 + w]
            np.maximum(sub, cov, out=sub)
    cmasks: dict = {}
    lay = L("stripes")
    for i in q("stripes"):
        res = cv.coverage(lay.items[i], ss_m)
        if res is None:
            continue
        r0, c0, cov = res
        cid = lay.attrs[i]["crossing"]
        cs = geom.crossings[cid]
        h, w = cov.shape
        wm = _wear_map(wear_field[r0:r0 + h, c0:c0 + w], cs.wear)
        if cs.wheel_tracks and cs.wear > 0:
            wm = np.maximum(wm, _wheel_wear(cv, cs, r0, c0, h, w, wear_field[r0:r0 + h, c0:c0 + w]))
        alpha = cov * (1.0 - wm) * 0.97
        _comp(img, alpha, _paint_rgb(cs.paint_rgb, fields, r0, c0, h, w), r0, c0)
        cmasks[cid] = {"r0": r0, "c0": c0, "stripes": cov, "wear": wm}
        if mk_cov is not None:
            sub = mk_cov[r0:r0 + h, c0:c0 + w]
            np.maximum(sub, cov, out=sub)
    patch_cov = np.zeros((H, W), np.float32) if want_masks or cmasks else None
    for name in ("patch_over", "cracks_over"):
        lay = L(name)
        for i in q(name):
            res = cv.coverage(lay.items[i], ss_m)
            if res is None:
                continue
            r0, c0, cov = res
            f = np.float32(lay.attrs[i]["factor"])
            h, w = cov.shape
            col = field_rgb(pal["asphalt"], asphalt_spec, win=(r0, c0, h, w)) * f
            _comp(img, cov, col, r0, c0)
            if patch_cov is not None:
                sub = patch_cov[r0:r0 + h, c0:c0 + w]
                np.maximum(sub, cov, out=sub)

    # ------------------------------------------------------------- vehicles
    veh_cov = np.zeros((H, W), np.float32)
    lay = L("vehicles")
    for i in q("vehicles"):
        res = cv.coverage(lay.items[i], 2)
        if res is None:
            continue
        r0, c0, cov = res
        a = lay.attrs[i]
        h, w = cov.shape
        rgb = np.asarray(a["rgb"], np.float32)
        body = rgb.reshape(1, 1, 3) * (1.0 + 0.05 * fields["fine"][r0:r0 + h, c0:c0 + w, None])
        _comp(img, cov, body, r0, c0)
        roof = cv.coverage([[a["roof"]]], 2)
        if roof is not None:
            _comp(img, roof[2] * 0.6, np.clip(rgb * 1.12 + 8, 0, 255), roof[0], roof[1])
        for gl in a["glass"]:
            gr = cv.coverage([[gl]], 2)
            if gr is not None:
                _comp(img, gr[2] * 0.9, (34, 38, 44), gr[0], gr[1])
        sub = veh_cov[r0:r0 + h, c0:c0 + w]
        np.maximum(sub, cov, out=sub)

    # ------------------------------------------------------------- cast shadows
    sh: np.ndarray = np.zeros((H, W), np.float32)
    sh_parts = {}
    for name in ("shadow_building", "shadow_tree", "shadow_railing", "shadow_vehicle"):
        idx = q(name)
        if len(idx) == 0 or (name != "shadow_vehicle" and not geom.options.shadows):
            continue
        if name == "shadow_vehicle" and not geom.options.shadows:
            continue
        c = cv.union(L(name), idx, 1 if name == "shadow_building" else 2, exact=False)
        if name == "shadow_tree":
            c = c * np.clip(0.78 + 0.35 * fields["mid"], 0.4, 1.0)  # dappled crown shadow
        sh_parts[name] = c
        np.maximum(sh, c, out=sh)
    lay = L("shadow_branches")
    if geom.options.shadows and geom.options.trees and lay is not None:
        for i in q("shadow_branches"):
            res = cv.coverage(lay.items[i], 2, exact=False)
            if res is None:
                continue
            r0, c0, cov = res
            cov = cov * np.float32(lay.attrs[i]["alpha"])
            sub = sh[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]]
            np.maximum(sub, cov, out=sub)
            sbt = sh_parts.setdefault("shadow_tree", np.zeros((H, W), np.float32))
            sub = sbt[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]]
            np.maximum(sub, cov, out=sub)
    k = np.asarray(geom.options.extra.get("shadow_rgb", (0.42, 0.44, 0.50)), np.float32)
    if sh.any():
        sh = cv2.GaussianBlur(sh, (0, 0), max(0.5, 0.06 / gsd))
        k = np.asarray(geom.options.extra.get("shadow_rgb", (0.42, 0.44, 0.50)), np.float32)
        img *= 1.0 - sh[..., None] * (1.0 - k.reshape(1, 1, 3))

    # ------------------------------------------------------------- buildings
    lay = L("buildings")
    for i in q("buildings"):
        res = cv.coverage(lay.items[i], 2)
        if res is None:
            continue
        r0, c0, cov = res
        a = lay.attrs[i]
        h, w = cov.shape
        spec = [("blotch", 0.07), ("mid", 0.05), ("fine", 0.025), ("grain", 0.04)]
        tex = _tex({k: v[r0:r0 + h, c0:c0 + w] for k, v in fields.items()}, spec)
        if a["kind"] == "gable" and "u" in a:  # rows of tiles / seams parallel to the ridge
            rr, cc = np.mgrid[r0:r0 + h, c0:c0 + w].astype(np.float32) + 0.5
            T = transform
            wx = T.a * cc + T.b * rr + T.c
            wy = T.d * cc + T.e * rr + T.f
            nn = (-a["u"][1], a["u"][0])
            ph = (wx * nn[0] + wy * nn[1]) / a["row_m"]
            tex = tex + np.float32(a["row_amp"]) * (np.abs((ph % 1.0) - 0.5) * 4 - 1)
        col = np.asarray(a["rgb"], np.float32).reshape(1, 1, 3) * (1.0 + tex[..., None])
        _comp(img, cov, col, r0, c0)
    for name in ("roof_shade", "roof_lines"):
        lay = L(name)
        for i in q(name):
            res = cv.coverage(lay.items[i], 2)
            if res is None:
                continue
            r0, c0, cov = res
            f = np.float32(lay.attrs[i]["factor"])
            sub = img[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]]
            sub *= (1.0 + (f - 1.0) * cov)[..., None]
    idx = q("shadow_roof")
    if len(idx) and geom.options.shadows:
        srf = cv.union(L("shadow_roof"), idx, 2, exact=False)
        srf = cv2.GaussianBlur(srf, (0, 0), max(0.5, 0.06 / gsd))
        img *= 1.0 - srf[..., None] * (1.0 - k.reshape(1, 1, 3))
        np.maximum(sh, srf, out=sh)
    lay = L("roof_details")
    for i in q("roof_details"):
        res = cv.coverage(lay.items[i], 2)
        if res is not None:
            _comp(img, res[2], lay.attrs[i]["rgb"], res[0], res[1])
    lay = L("railings")
    for i in q("railings"):
        res = cv.coverage(lay.items[i], ss_m)
        if res is not None:
            _comp(img, res[2] * 0.8, (150, 150, 150), res[0], res[1])

    # ------------------------------------------------------------- trees
    can = np.zeros((H, W), np.float32)
    lay = L("trees")
    if geom.options.trees:
        light = -np.asarray([math.sin(math.radians(geom.sun_azimuth_deg)),
                             math.cos(math.radians(geom.sun_azimuth_deg))])
        for i in q("trees"):
            res = cv.coverage(lay.items[i], 2)
            if res is None:
                continue
            r0, c0, cov = res
            a = lay.attrs[i]
            h, w = cov.shape
            ring = lay.items[i][0][0]
            ctr = ring.mean(axis=0)
            rr, cc = np.mgrid[r0:r0 + h, c0:c0 + w].astype(np.float32) + 0.5
            T = transform
            wx = T.a * cc + T.b * rr + T.c - ctr[0]
            wy = T.d * cc + T.e * rr + T.f - ctr[1]
            grad = -(wx * light[0] + wy * light[1]) / max(a["r"], 0.5)  # +1 on the sun side
            clumps = fields["mid"][r0:r0 + h, c0:c0 + w] * 0.5 + fields["fine"][r0:r0 + h, c0:c0 + w] * 0.9
            shade = np.clip(0.85 + 0.28 * grad + 0.3 * clumps, 0.35, 1.5)
            col = np.asarray(a["rgb"], np.float32).reshape(1, 1, 3) * shade[..., None]
            edge = np.clip(cov * 1.3, 0, 1) * np.clip(0.85 + 0.5 * clumps, 0.3, 1.0)
            _comp(img, edge, col, r0, c0)
            sub = can[r0:r0 + h, c0:c0 + w]
            np.maximum(sub, edge, out=sub)

    lay = L("branches")
    if geom.options.trees and lay is not None:
        for i in q("branches"):
            res = cv.coverage(lay.items[i], 2, exact=False)
            if res is None:
                continue
            r0, c0, cov = res
            a = cov * np.float32(lay.attrs[i]["alpha"])
            _comp(img, a, lay.attrs[i]["rgb"], r0, c0)
            sub = can[r0:r0 + cov.shape[0], c0:c0 + cov.shape[1]]
            np.maximum(sub, a, out=sub)
    sat = np.float32(pal.get("saturation", 1.0))
    if sat != 1.0:  # aerial imagery is far less saturated than object colours
        lum = img @ np.array([0.299, 0.587, 0.114], np.float32)
        img = lum[..., None] + sat * (img - lum[..., None])
    np.clip(img, 0, 255, out=img)
    if cmasks:
        for m in cmasks.values():
            r0, c0 = m["r0"], m["c0"]
            h, w = m["stripes"].shape
            m["shadow"] = sh[r0:r0 + h, c0:c0 + w].copy()
            occ = np.maximum(can[r0:r0 + h, c0:c0 + w], veh_cov[r0:r0 + h, c0:c0 + w])
            if patch_cov is not None:
                occ = np.maximum(occ, patch_cov[r0:r0 + h, c0:c0 + w])
            m["occlusion"] = occ
    if want_masks:
        asph_full = np.zeros((H, W), np.float32)
        if asph is not None:
            asph_full[asph[0]:asph[0] + asph[2].shape[0], asph[1]:asph[1] + asph[2].shape[1]] = asph[2]
        assert patch_all is not None and patch_cov is not None  # (both made for want_masks)
        masks.update(shadow=sh, canopy=can, vehicle=veh_cov, patch=patch_cov, markings=mk_cov,
                     patch_all=np.maximum(patch_all, patch_cov),
                     asphalt=asph_full, **{f"{k}": v for k, v in sh_parts.items()})
    return WindowRender(image=img, masks=masks, crossing_masks=cmasks)


def _rings(geom) -> list[np.ndarray]:
    import shapely

    out = []
    for p in shapely.get_parts(geom):
        if p.geom_type == "Polygon" and not p.is_empty:
            out.append(np.asarray(p.exterior.coords, float)[:-1])
    return out


def _wear_map(wf: np.ndarray, wear: float) -> np.ndarray:
    if wear <= 0:
        return np.zeros_like(wf)
    thr = 1.0 - 2.2 * wear
    return np.clip((wf - thr) / 0.25 + 0.5, 0.0, 1.0) * np.float32(min(1.0, 0.4 + wear))


def _wheel_wear(cv: Canvas, cs: CrossingSpec, r0, c0, h, w, wf) -> np.ndarray:
    rr, cc = np.mgrid[r0:r0 + h, c0:c0 + w].astype(np.float32) + 0.5
    T = cv.transform
    wx = T.a * cc + T.b * rr + T.c - cs.center[0]
    wy = T.d * cc + T.e * rr + T.f - cs.center[1]
    a = wx * cs.n[0] + wy * cs.n[1]
    W = cs.road_width_m
    tracks = []
    for lane in (-W / 4, W / 4):
        tracks += [lane - 0.85, lane + 0.85]
    band = np.zeros_like(a)
    for t in tracks:
        band = np.maximum(band, np.exp(-((a - t) / 0.45) ** 2))
    return np.clip(band * (0.5 + cs.wear) + 0.25 * wf, 0, 1) * np.float32(min(1.0, 0.3 + cs.wear))


def _paint_rgb(rgb, fields, r0, c0, h, w) -> np.ndarray:
    t = 0.03 * fields["fine"][r0:r0 + h, c0:c0 + w] + 0.03 * fields["grain"][r0:r0 + h, c0:c0 + w]
    return np.asarray(rgb, np.float32).reshape(1, 1, 3) * (1.0 + t[..., None])
