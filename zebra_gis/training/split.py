"""Spatially separated train/validation split of an image-tile folder set (e.g. Poznań 2023).

The published split of the Poznań tiles is random, so tiles of one street may land in both train
and val. We look for tiles that *share ground*: overlapping content or a common border.

1. **Overlap**: every pair of tiles is compared by phase correlation of Hann-windowed, 4×
   downsampled grey images (0.4 m/px); pairs with a sharp correlation peak (peak-to-mean ratio
   > 13) are candidates, confirmed by a full-resolution phase correlation
   (``cv2.phaseCorrelate`` response ≥ 0.1 at a shift smaller than 90 % of the tile). Checked by
   eye: confirmed pairs show the same ground shifted; rejected candidates do not.
2. **Adjacency**: each tile's last column/row is compared with every other tile's first column/row
   (blurred); a border step no larger than the tile's own column-to-column step means the tiles
   continue each other.
3. Linked tiles form connected groups (union-find); the split assigns whole groups, so no
   ground is shared between train and validation.

Everything is deterministic (sorted file list, seeded group shuffle).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import cv2
import numpy as np

from zebra_gis.errors import CorruptFileError

__all__ = ["find_links", "verify_overlaps", "group_tiles", "spatial_split"]

log = logging.getLogger(__name__)

_METHOD = "phasecorr-v2"


def _load_grey(path: Path, size: int = 512) -> np.ndarray:
    g = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if g is None:
        raise CorruptFileError(f"cannot read the image {path}; is it a valid JPEG/PNG?")
    if g.shape != (size, size):
        g = cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA)
    return g.astype(np.float32)


def verify_overlaps(paths: list[Path], links: list, *, min_response: float = 0.1,
                    max_shift: float = 0.9) -> list[tuple[int, int, str, float]]:
    """Confirm coarse overlap candidates by full-resolution phase correlation.

    Parameters
    ----------
    paths : list of Path
        Tile images (read as grey, resampled to 512 × 512 px).
    links : list of tuple
        Candidate pairs ``(i, j, kind, strength)`` of indices into ``paths``, as
        :func:`find_links` finds them; only ``kind == "overlap"`` ones are checked, the others
        (adjacency) are kept as they are.
    min_response : float, keyword-only
        Smallest ``cv2.phaseCorrelate`` response that confirms an overlap.
    max_shift : float, keyword-only
        Largest shift (x or y) of a confirmed overlap, as a fraction of the tile side.

    Returns
    -------
    list of tuple
        The kept links, in order; a confirmed overlap's ``strength`` is its response.

    Raises
    ------
    CorruptFileError
        If a tile cannot be read as an image.
    """
    out = []
    cache: dict[int, np.ndarray] = {}

    def grey(i: int) -> np.ndarray:
        if i not in cache:
            cache[i] = _load_grey(paths[i])
        return cache[i]

    win = None
    for i, j, kind, strength in links:
        if kind != "overlap":
            out.append((i, j, kind, strength))
            continue
        a, b = grey(i), grey(j)
        if win is None:
            win = cv2.createHanningWindow(a.shape[::-1], cv2.CV_32F)
        (dx, dy), resp = cv2.phaseCorrelate(a, b, win)
        if resp >= min_response and max(abs(dx), abs(dy)) < max_shift * a.shape[0]:
            out.append((i, j, "overlap", float(resp)))
    return out


def find_links(paths: list[Path], *, peak_ratio: float = 13.0, edge_ratio: float = 1.3,
               down: int = 4) -> list[tuple[int, int, str, float]]:
    """Pairs of tiles that overlap or touch: ``(i, j, kind, strength)``.

    Parameters
    ----------
    paths : list of Path
        Tile images (all roughly the same size).
    peak_ratio : float
        Phase-correlation peak / mean needed to call two tiles overlapping.
    edge_ratio : float
        A border step at most this × the tile's own inner step calls two tiles adjacent.
    down : int
        Downsampling factor for the overlap test.
    """
    n = len(paths)
    greys = [_load_grey(p) for p in paths]
    s = 512 // down
    win = np.outer(np.hanning(s), np.hanning(s)).astype(np.float32)
    spec = np.empty((n, s, s), np.complex64)
    for i, g in enumerate(greys):
        small = cv2.resize(g, (s, s), interpolation=cv2.INTER_AREA)
        small = (small - small.mean()) * win
        spec[i] = np.fft.fft2(small)
    links: list[tuple[int, int, str, float]] = []
    for i in range(n - 1):
        cross = spec[i][None] * np.conj(spec[i + 1:])
        cross /= np.abs(cross) + 1e-6
        corr = np.fft.ifft2(cross).real
        flat = corr.reshape(len(corr), -1)
        peak = flat.max(1)
        ratio = peak / (np.abs(flat).mean(1) + 1e-9)
        for k in np.nonzero(ratio > peak_ratio)[0]:
            links.append((i, i + 1 + int(k), "overlap", float(ratio[k])))
    # adjacency by border continuity
    blur = [cv2.GaussianBlur(g, (0, 0), 2.0) for g in greys]
    right = np.stack([b[:, -1] for b in blur])
    right_in = np.stack([b[:, -2] for b in blur])
    left = np.stack([b[:, 0] for b in blur])
    left_in = np.stack([b[:, 1] for b in blur])
    bottom = np.stack([b[-1] for b in blur])
    bottom_in = np.stack([b[-2] for b in blur])
    top = np.stack([b[0] for b in blur])
    top_in = np.stack([b[1] for b in blur])
    for a, a_in, b, b_in, kind in ((right, right_in, left, left_in, "adjacent_x"),
                                    (bottom, bottom_in, top, top_in, "adjacent_y")):
        own = 0.5 * (np.abs(a - a_in).mean(1)[:, None] + np.abs(b - b_in).mean(1)[None])
        step = np.abs(a[:, None, :] - b[None, :, :]).mean(2)
        np.fill_diagonal(step, np.inf)
        r = step / np.maximum(own, 0.5)
        for i, j in zip(*np.nonzero(r < edge_ratio), strict=True):
            links.append((int(min(i, j)), int(max(i, j)), kind, float(r[i, j])))
    return verify_overlaps(paths, links)


def group_tiles(n: int, links: list[tuple[int, int, str, float]]) -> list[int]:
    """Connected groups (union-find) of ``n`` tiles given links; returns a group id per tile.

    Parameters
    ----------
    n : int
        Number of tiles.
    links : list of tuple
        ``(i, j, ...)`` pairs of tile indices (0 … n-1) that share ground; what follows the two
        indices is ignored.

    Returns
    -------
    list of int
        Group id of each tile: 0, 1, … numbered in the order of each group's lowest tile index.
    """
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for i, j, *_ in links:
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = [find(i) for i in range(n)]
    ids = {r: k for k, r in enumerate(sorted(set(roots)))}
    return [ids[r] for r in roots]


def spatial_split(paths: list[Path], *, val_fraction: float = 0.2, seed: int = 0,
                  cache: Path | None = None, links: list | None = None) -> dict:
    """Split tiles into train/val by spatial group.

    Returns a dict with ``train`` and ``val`` (lists of path strings), ``groups`` (per path),
    ``links`` (found pairs) and a summary. With ``cache`` the result is read from / written to
    that JSON file (recomputed when the file list differs).

    Parameters
    ----------
    paths : list of Path
        Tile images (sorted here, so their order does not matter).
    val_fraction : float, keyword-only
        Share of the tiles kept for validation: whole groups, in a seeded random order, are added
        until at least this share is reached (so it may be exceeded by up to one group).
    seed : int, keyword-only
        Seed of the group order.
    cache : Path, optional, keyword-only
        JSON file of an earlier split; used when its file list, ``seed``, ``val_fraction`` and
        method match, else recomputed and (re)written. None = no cache.
    links : list, optional, keyword-only
        Precomputed ``(i, j, kind, strength)`` links (indices into the *sorted* paths); None =
        found with :func:`find_links`.

    Returns
    -------
    dict
        ``method``, ``paths``, ``seed``, ``val_fraction``, ``groups``, ``links``, ``train``,
        ``val`` and ``summary`` (tiles, links, groups, multi-tile groups, largest group, train and
        val counts).

    Raises
    ------
    CorruptFileError
        If a tile cannot be read as an image.
    """
    paths = sorted(Path(p) for p in paths)
    names = [str(p) for p in paths]
    data: dict = {}
    if cache is not None and Path(cache).exists():
        try:
            data = json.loads(Path(cache).read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            log.warning("the split cache %s cannot be read (%s); computing the split again", cache, exc)
            data = {}
        if isinstance(data, dict) and (data.get("paths") == names and data.get("seed") == seed and data.get("val_fraction") == val_fraction
                and data.get("method") == _METHOD):
            return data
    links = find_links(paths) if links is None else links
    groups = group_tiles(len(paths), links)
    ng = max(groups) + 1 if groups else 0
    rng = np.random.default_rng(seed)
    order = rng.permutation(ng)
    sizes = np.bincount(groups, minlength=ng)
    val_groups: set[int] = set()
    target = val_fraction * len(paths)
    acc = 0
    for g in order:
        if acc >= target:
            break
        val_groups.add(int(g))
        acc += int(sizes[g])
    val = [names[i] for i in range(len(paths)) if groups[i] in val_groups]
    train = [names[i] for i in range(len(paths)) if groups[i] not in val_groups]
    data = {"method": _METHOD, "paths": names, "seed": seed, "val_fraction": val_fraction, "groups": groups,
            "links": links, "train": train, "val": val,
            "summary": {"tiles": len(paths), "links": len(links), "groups": ng,
                        "multi_tile_groups": int((sizes > 1).sum()), "largest_group": int(sizes.max()) if ng else 0,
                        "train": len(train), "val": len(val)}}
    if cache is not None:
        try:
            Path(cache).parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(cache).with_suffix(".tmp")
            tmp.write_text(json.dumps(data))
            tmp.replace(cache)
        except OSError as exc:  # only a cache: the split is made, training goes on
            log.warning("cannot write the split cache %s (%s)", cache, exc)
    log.info("spatial split: %s", data["summary"])
    return data
