"""Small synthetic zebra-crossing renderer for the orientation tests and benchmark.

Renders a top-down RGB chip of a zebra crossing with an exactly known stripe angle, on textured
asphalt, with the road's kerbs, sidewalks, edge lines and a dashed centre line, under one of the
conditions of the paper (faded, completely shaded, partly shaded, two artificial shading patterns)
plus vehicle occlusion and noise/blur/JPEG. Geometry is rendered with 4× (coarse GSD) or 2×
super-sampling and area-averaged, so stripe edges are anti-aliased.

Conventions: image-frame angles clockwise from image-up; ``stripe_angle_deg`` is the stripes' long
axis (= traffic direction); the walking direction is perpendicular to it, except on a diagonal
(skewed) crossing (``skew_deg != 0``, condition ``"diagonal"``): the stripes stay parallel to the
traffic but each is shifted along it, so the painted band, and the walking direction along it, is
``stripe_angle_deg + 90 + skew_deg`` (the same signed, clockwise convention as
``OrientationResult.skew_deg``).

This module is deliberately independent from ``zebra_gis.synth`` (the full scene renderer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from shapely.geometry import Polygon, box

CONDITIONS = (
    "clean",
    "faded",
    "shaded",
    "partly_shaded",
    "pattern_a",
    "pattern_b",
    "occluded",
    "noisy",
    "diagonal",
)

#: The paper's five conditions (1-5) plus occlusion (6), noise/blur/JPEG (7) and diagonal (8).
BENCH_CONDITIONS = CONDITIONS[1:]

#: Skew range (absolute degrees) of the "diagonal" condition.
DIAGONAL_SKEW_DEG = (10.0, 35.0)


@dataclass(frozen=True)
class CrossingSpec:
    """Geometry of one synthetic crossing (metres, degrees)."""

    stripe_angle_deg: float
    gsd: float
    n_stripes: int
    stripe_width_m: float
    gap_m: float
    stripe_length_m: float
    size_m: float
    skew_deg: float = 0.0

    @property
    def period_m(self) -> float:
        return self.stripe_width_m + self.gap_m

    @property
    def crossing_length_m(self) -> float:
        return self.n_stripes * self.stripe_width_m + (self.n_stripes - 1) * self.gap_m

    @property
    def crossing_angle_deg(self) -> float:
        """Walking direction (the band through the stripe centres)."""
        return (self.stripe_angle_deg + 90.0 + self.skew_deg) % 180.0


def with_skew(spec: CrossingSpec, skew_deg: float) -> CrossingSpec:
    """``spec`` as a diagonal crossing with the given skew; the chip grows to hold the band."""
    shift = spec.crossing_length_m * abs(math.tan(math.radians(skew_deg)))
    size = max(spec.crossing_length_m, spec.stripe_length_m + shift) + 5.0
    return CrossingSpec(spec.stripe_angle_deg, spec.gsd, spec.n_stripes, spec.stripe_width_m,
                        spec.gap_m, spec.stripe_length_m, max(size, spec.size_m), float(skew_deg))


def random_skew(rng: np.random.Generator) -> float:
    """A skew of ±10–35° (the "diagonal" condition)."""
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(*DIAGONAL_SKEW_DEG))


def random_spec(rng: np.random.Generator, *, angle: float | None = None,
                gsd: float | None = None) -> CrossingSpec:
    """Random crossing geometry within the issue's ranges."""
    angle = float(rng.uniform(0, 180)) if angle is None else float(angle)
    gsd = float(rng.uniform(0.05, 0.30)) if gsd is None else float(gsd)
    n = int(rng.integers(5, 13))
    w = float(rng.uniform(0.4, 0.6))
    g = float(rng.uniform(0.4, 0.8))
    length = float(rng.uniform(2.5, 6.0))
    cl = n * w + (n - 1) * g
    size = max(cl, length) + 5.0
    return CrossingSpec(angle, gsd, n, w, g, length, size)


def _dir(angle_deg: float) -> tuple[float, float]:
    t = math.radians(angle_deg)
    return math.sin(t), -math.cos(t)


def _smooth_noise(rng, shape, sigma_px, amp):
    n = rng.standard_normal(shape).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma_px)
    s = float(n.std()) or 1.0
    return n / s * amp


def _rect_mask(x, y, cx, cy, angle_deg, half_len, half_wid, soft):
    """Coverage of a rotated rectangle: long axis along angle_deg; soft = edge ramp (m)."""
    ux, uy = _dir(angle_deg)
    vx, vy = _dir(angle_deg + 90)
    u = (x - cx) * ux + (y - cy) * uy
    v = (x - cx) * vx + (y - cy) * vy
    if soft <= 0:
        return ((np.abs(u) <= half_len) & (np.abs(v) <= half_wid)).astype(np.float32)
    a = np.clip((half_len - np.abs(u)) / soft + 0.5, 0, 1)
    b = np.clip((half_wid - np.abs(v)) / soft + 0.5, 0, 1)
    return (a * b).astype(np.float32)


def render_crossing(spec: CrossingSpec, condition: str = "clean", *, seed: int = 0,
                    center_offset_m: tuple[float, float] = (0.0, 0.0)):
    """Render a crossing chip.

    Parameters
    ----------
    spec : CrossingSpec
        Geometry.
    condition : str
        One of :data:`CONDITIONS`.
    seed : int
        Seed for textures and the condition's randomness.
    center_offset_m : (float, float)
        Shift of the crossing centre from the image centre (east, down), metres.

    Returns
    -------
    image : numpy.ndarray
        ``uint8`` ``(H, W, 3)`` RGB.
    info : dict
        ``center_px`` (col, row) of the crossing centre, ``footprint_px`` (the crossing's
        rotated rectangle, a shapely polygon in pixels), ``bbox_px`` (its axis-aligned box +
        0.5 m, a detector-like footprint), ``spec``.
    """
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}")
    rng = np.random.default_rng(seed)
    gsd = spec.gsd
    N = int(round(spec.size_m / gsd))
    ss = 4 if gsd >= 0.15 else 2
    Nh = N * ss
    gh = gsd / ss
    coords = (np.arange(Nh, dtype=np.float32) + 0.5) * gh - spec.size_m / 2
    x, y = np.meshgrid(coords, coords)  # metres, x east (col), y down (row)
    cx, cy = center_offset_m
    phi = spec.stripe_angle_deg
    ux, uy = _dir(phi)
    vx, vy = _dir(phi + 90)
    u = (x - cx) * ux + (y - cy) * uy  # along stripes (traffic)
    t = (x - cx) * vx + (y - cy) * vy  # across the stripes
    # a diagonal crossing's stripe centres lie at u = -tan(skew)·t: the walking direction
    # cos(skew)·d(phi+90) - sin(skew)·d(phi) = d(phi + 90 + skew)
    tan_s = math.tan(math.radians(spec.skew_deg))
    ub = u + tan_s * t  # along the stripes, relative to the band's centre line

    # --- ground: asphalt, sidewalks, kerbs
    base = float(rng.uniform(80, 110))
    grey = base + _smooth_noise(rng, (Nh, Nh), 1.0 / gh, 6.0) + rng.normal(0, 6, (Nh, Nh)).astype(np.float32)
    road_half = spec.crossing_length_m / 2 + float(rng.uniform(0.4, 1.0))
    side = np.abs(t) > road_half
    pav = float(rng.uniform(120, 160))
    # paving with joints at 0.3 m, aligned with the road
    joints = ((np.mod(u, 0.3) < 0.02) | (np.mod(t, 0.3) < 0.02)).astype(np.float32)
    pav_img = pav + _smooth_noise(rng, (Nh, Nh), 0.5 / gh, 8.0) - 25 * joints
    grey = np.where(side, pav_img, grey)
    kerb = (np.abs(np.abs(t) - road_half) < 0.08).astype(np.float32)
    grey = grey * (1 - kerb) + 175 * kerb
    # --- road markings other than the crossing (white, along the traffic direction)
    marks = np.zeros((Nh, Nh), np.float32)
    beyond = np.abs(ub) > spec.stripe_length_m / 2 + 1.0
    edge = (np.abs(np.abs(t) - (road_half - 0.3)) < 0.06) & beyond
    marks = np.maximum(marks, edge.astype(np.float32))
    dash = (np.abs(t) < 0.06) & beyond & (np.mod(u, 6.0) < 3.0)
    marks = np.maximum(marks, dash.astype(np.float32))
    # --- the stripes
    cl = spec.crossing_length_m
    k = np.floor((t + cl / 2) / spec.period_m)
    tk = (t + cl / 2) - k * spec.period_m
    stripes = ((k >= 0) & (k < spec.n_stripes) & (tk < spec.stripe_width_m)
               & (np.abs(ub) <= spec.stripe_length_m / 2)).astype(np.float32)
    paint = float(rng.uniform(200, 240))
    fade = np.ones((Nh, Nh), np.float32)
    if condition == "faded":
        per = rng.uniform(0.35, 1.0, spec.n_stripes + 1).astype(np.float32)
        fade = per[np.clip(k, 0, spec.n_stripes).astype(int)]
        fade = fade * np.clip(0.6 + _smooth_noise(rng, (Nh, Nh), 0.6 / gh, 0.35), 0.15, 1.0)
    alpha = stripes * fade
    paint_img = paint + rng.normal(0, 5, (Nh, Nh)).astype(np.float32)
    grey = grey * (1 - alpha) + paint_img * alpha
    grey = grey * (1 - marks) + (paint - 10) * marks
    rgb = np.stack([grey * 1.0, grey * 1.0, grey * 1.02], axis=-1)

    # --- vehicles (occlusion): coloured box with windows and a shadow, along traffic
    if condition == "occluded":  # (vehicles placed on the unskewed rectangle)
        for _ in range(int(rng.integers(1, 3))):
            va = phi + float(rng.uniform(-8, 8))
            vcx_t = float(rng.uniform(-cl / 2, cl / 2))
            vcx_u = float(rng.uniform(-spec.stripe_length_m / 2, spec.stripe_length_m / 2))
            vcx = cx + vcx_u * ux + vcx_t * vx
            vcy = cy + vcx_u * uy + vcx_t * vy
            shadow = _rect_mask(x, y, vcx + 0.4, vcy + 0.3, va, 2.3, 0.95, 0.3)
            rgb *= (1 - 0.55 * shadow)[..., None]
            body = _rect_mask(x, y, vcx, vcy, va, 2.2, 0.9, gh)
            colour = rng.choice(np.array([[30, 30, 35], [200, 200, 205], [150, 20, 25],
                                          [20, 40, 120], [90, 95, 100]], np.float32))
            rgb = rgb * (1 - body[..., None]) + colour * body[..., None]
            wind = _rect_mask(x, y, vcx + 0.6 * _dir(va)[0], vcy + 0.6 * _dir(va)[1], va, 0.5, 0.75, gh)
            rgb = rgb * (1 - wind[..., None]) + np.array([25, 28, 35], np.float32) * wind[..., None]

    # --- shading
    shade = np.ones((Nh, Nh), np.float32)
    if condition == "shaded":
        shade[:] = float(rng.uniform(0.3, 0.45))
    elif condition == "partly_shaded":
        a = float(rng.uniform(0, 180))
        dx, dy = _dir(a)
        off = float(rng.uniform(-0.3, 0.3)) * cl
        s = (x - cx) * dy - (y - cy) * dx - off
        ramp = np.clip(s / 0.15 + 0.5, 0, 1)
        f = float(rng.uniform(0.35, 0.5))
        shade = 1 - (1 - f) * ramp
    elif condition == "pattern_a":
        a = float(rng.uniform(0, 180))
        dx, dy = _dir(a)
        s = (x * dx + y * dy) / (spec.size_m / 2)
        shade = (0.65 - 0.35 * s).astype(np.float32)
        b = float(rng.uniform(0, 180))
        bx, by = _dir(b)
        bw = float(rng.uniform(1.5, 3.0))
        band = np.abs((x - cx) * by - (y - cy) * bx - float(rng.uniform(-2, 2))) < bw / 2
        shade = np.clip(shade * np.where(band, 0.5, 1.0), 0.12, 1.0).astype(np.float32)
    elif condition == "pattern_b":
        a = math.radians(float(rng.uniform(0, 90)))
        cell = float(rng.uniform(2.0, 4.0))
        xr = x * math.cos(a) + y * math.sin(a)
        yr = -x * math.sin(a) + y * math.cos(a)
        check = ((np.floor(xr / cell) + np.floor(yr / cell)) % 2).astype(np.float32)
        check = cv2.GaussianBlur(check, (0, 0), 0.15 / gh)
        blot = (_smooth_noise(rng, (Nh, Nh), 0.8 / gh, 1.0) > 0.6).astype(np.float32)
        blot = cv2.GaussianBlur(blot, (0, 0), 0.1 / gh)
        shade = (1 - 0.5 * check) * (1 - 0.45 * blot)
    rgb = rgb * shade[..., None]
    if condition in ("shaded", "partly_shaded"):
        tint = np.array([0.92, 0.97, 1.08], np.float32)
        rgb = rgb * (1 + (tint - 1) * (1 - shade)[..., None] / 0.7)

    # --- down-sample (area average), sensor noise, blur, JPEG
    img = cv2.resize(rgb, (N, N), interpolation=cv2.INTER_AREA)
    noise = 3.0
    if condition == "noisy":
        noise = float(rng.uniform(10, 15))
        img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.5, 1.0)))
    img = img + rng.normal(0, noise, img.shape).astype(np.float32)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    q = int(rng.integers(35, 61)) if condition == "noisy" else 90
    ok, enc = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, q])
    img = cv2.imdecode(enc, cv2.IMREAD_COLOR)[..., ::-1].copy()

    # --- footprints in pixels
    c_px = (N / 2 + cx / gsd, N / 2 + cy / gsd)
    hl, hw = spec.stripe_length_m / 2 / gsd, cl / 2 / gsd
    corners = []
    for su, st in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        a = su * hl - tan_s * st * hw  # along the stripes (a parallelogram when skewed)
        corners.append((c_px[0] + a * ux + st * hw * vx, c_px[1] + a * uy + st * hw * vy))
    fp = Polygon(corners)
    m = 0.5 / gsd
    x0, y0, x1, y1 = fp.bounds
    bbox = box(max(0, x0 - m), max(0, y0 - m), min(N, x1 + m), min(N, y1 + m))
    return img, {"center_px": c_px, "footprint_px": fp, "bbox_px": bbox, "spec": spec}


def render_area_integrated(angle_deg: float, gsd: float, *, n: int = 7, w: float = 0.5, g: float = 0.5,
                           length: float = 4.0, off: tuple[float, float] = (0.0, 0.0), seed: int = 0,
                           ss: int = 16) -> tuple[np.ndarray, Polygon]:
    """Clean stripes whose pixels hold their paint coverage averaged over an ``ss × ss`` sub-grid
    (what a camera integrates; ``render_crossing`` point-samples 2 × 2 or 4 × 4, so its edges move
    in steps of ½ or ¼ px): ``n`` stripes ``w`` m wide, gaps ``g`` m, ``length`` m long along
    ``angle_deg`` (degrees clockwise from image-up), centred ``off`` metres (x right, y down) from
    the image centre; asphalt 90, paint 220, sensor noise σ 3 (``seed``), no JPEG. Returns the RGB
    image and a detector-like footprint (the crossing's box + 0.5 m, within the image)."""
    cl = n * w + (n - 1) * g
    size = max(cl, length) + 5.0
    N = int(round(size / gsd))
    t0 = math.radians(angle_deg)
    ux, uy = math.sin(t0), -math.cos(t0)
    vx, vy = math.cos(t0), math.sin(t0)
    sub = (np.arange(ss) + 0.5) / ss
    cov = np.zeros((N, N), np.float64)
    for sy in sub:
        y = ((np.arange(N) + sy) * gsd - size / 2)[:, None] - off[1]
        for sx in sub:
            x = ((np.arange(N) + sx) * gsd - size / 2)[None, :] - off[0]
            u, t = x * ux + y * uy, x * vx + y * vy
            k = np.floor((t + cl / 2) / (w + g))
            cov += (k >= 0) & (k < n) & ((t + cl / 2) - k * (w + g) < w) & (np.abs(u) <= length / 2)
    cov /= ss * ss
    img = 90 + cov * (220 - 90) + np.random.default_rng(seed).normal(0, 3, (N, N))
    img = np.repeat(np.clip(np.round(img), 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    c = (N / 2 + off[0] / gsd, N / 2 + off[1] / gsd)
    hw = (abs(cl * vx) + abs(length * ux)) / 2 / gsd + 0.5 / gsd
    hh = (abs(cl * vy) + abs(length * uy)) / 2 / gsd + 0.5 / gsd
    return img, box(max(0, c[0] - hw), max(0, c[1] - hh), min(N, c[0] + hw), min(N, c[1] + hh))


def angle_error(a: float, b: float) -> float:
    """Absolute undirected difference of two angles in degrees, in [0, 90]."""
    d = abs((a - b) % 180.0)
    return min(d, 180.0 - d)
