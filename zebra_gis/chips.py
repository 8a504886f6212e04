"""Where to look: chip footprints around intersections (the paper) and along road corridors.

* :func:`intersection_chips` — one square chip centred on each intersection, sized in metres to
  cover its arms (72 m by default, the paper's 640-px close-ups at ~0.11 m/px).
* :func:`corridor_chips` — beyond the paper: a grid of overlapping chips covering every buffered
  carriageway, so mid-block crossings are found too. Adjacent chips overlap by ``overlap_m``
  (more than a crossing's length), so every crossing lies wholly inside at least one chip.

Both return a GeoDataFrame of chip footprints (``chip_id``, ``kind``, ``cx``, ``cy``,
``size_m``, ``intersection_id``) in the roads' metric CRS; the pipeline reads one chip at a time.
"""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import shapely
from shapely.geometry import box

from zebra_gis.errors import LINES, POINTS, OptionError, check_number
from zebra_gis.geo import carriageway_widths_m, require_metric

__all__ = ["intersection_chips", "corridor_chips"]


def _frame(rows: list[dict], crs) -> gpd.GeoDataFrame:
    cols = ["chip_id", "kind", "cx", "cy", "size_m", "intersection_id"]
    if not rows:
        return gpd.GeoDataFrame({c: [] for c in cols}, geometry=gpd.GeoSeries([], crs=crs), crs=crs)
    return gpd.GeoDataFrame(rows, geometry="geometry", crs=crs)


def intersection_chips(intersections: gpd.GeoDataFrame, *, size_m: float = 72.0) -> gpd.GeoDataFrame:
    """One chip centred on each intersection.

    Parameters
    ----------
    intersections : geopandas.GeoDataFrame
        Points with ``intersection_id`` in a metric CRS.
    size_m : float, keyword-only
        Side of the square chip in metres.

    Raises
    ------
    InputTypeError
        ``intersections`` is not a GeoDataFrame.
    CRSError
        Its CRS is not in ground metres (degrees, feet, Web Mercator away from the equator).
    OptionError
        ``size_m`` not a positive number.
    """
    require_metric(intersections, "the intersections", geom_types=POINTS)
    size_m = check_number("size_m", size_m, low=0, low_open=True, option="--chip-size")
    h = size_m / 2.0
    rows: list[dict] = []
    for r in intersections.itertuples(index=False):
        p = r.geometry
        iid = int(getattr(r, "intersection_id", len(rows)))
        rows.append(
            {
                "chip_id": f"i{iid}",
                "kind": "intersection",
                "cx": float(p.x),
                "cy": float(p.y),
                "size_m": float(size_m),
                "intersection_id": iid,
                "geometry": box(p.x - h, p.y - h, p.x + h, p.y + h),
            }
        )
    return _frame(rows, intersections.crs)


def corridor_chips(
    roads: gpd.GeoDataFrame,
    *,
    size_m: float = 64.0,
    overlap_m: float = 16.0,
    margin_m: float = 2.0,
    area=None,
) -> gpd.GeoDataFrame:
    """A grid of overlapping chips covering the carriageways.

    Parameters
    ----------
    roads : geopandas.GeoDataFrame
        Road centre lines with ``width_m`` in a metric CRS.
    size_m, overlap_m : float, keyword-only
        Chip side and overlap between neighbours (stride = size_m - overlap_m); the overlap may be
        at most half the side (a smaller stride reads every pixel more than four times: 20 m chips
        overlapping by 16 m made 77 times the chips of the default on a 1.6 km² scene).
    margin_m : float, keyword-only
        Extra buffer beyond half the road width (kerbs, mapping offsets).
    area : shapely geometry, optional
        Only chips intersecting it (e.g. the imagery footprint) are kept.

    Raises
    ------
    InputTypeError
        ``roads`` is not a GeoDataFrame.
    CRSError
        Its CRS is not in ground metres.
    OptionError
        ``size_m`` not positive, ``overlap_m`` or ``margin_m`` negative, or an overlap over half
        the chip side.
    """
    require_metric(roads, "the roads", geom_types=LINES)
    size_m = check_number("size_m", size_m, low=0, low_open=True, option="--chip-size")
    overlap_m = check_number("overlap_m", overlap_m, low=0)
    margin_m = check_number("margin_m", margin_m, low=0)
    if overlap_m > size_m / 2:
        raise OptionError(f"corridor chips of {size_m:g} m (size_m / --chip-size) cannot overlap by {overlap_m:g} m "
                          f"(overlap_m; at most half the chip side); use chips of {2 * overlap_m:g} m or more "
                          "(64 by default)")
    if len(roads) == 0:
        return _frame([], roads.crs)
    widths = carriageway_widths_m(roads, purpose="for the corridor chips")
    carriage = shapely.union_all(shapely.buffer(roads.geometry.to_numpy(), widths / 2.0 + margin_m))
    if area is not None:
        carriage = carriage.intersection(area)
    if carriage.is_empty:
        return _frame([], roads.crs)
    minx, miny, maxx, maxy = carriage.bounds
    stride = size_m - overlap_m
    nx_ = max(1, int(np.ceil((maxx - minx - overlap_m) / stride)))
    ny_ = max(1, int(np.ceil((maxy - miny - overlap_m) / stride)))
    # centre the grid on the corridor bounds
    x0 = (minx + maxx) / 2.0 - ((nx_ - 1) * stride) / 2.0
    y0 = (maxy + miny) / 2.0 + ((ny_ - 1) * stride) / 2.0
    h = size_m / 2.0
    cx, cy = np.meshgrid(x0 + stride * np.arange(nx_), y0 - stride * np.arange(ny_))
    cx, cy = cx.ravel(), cy.ravel()
    cells = shapely.box(cx - h, cy - h, cx + h, cy + h)
    shapely.prepare(carriage)
    keep = shapely.intersects(carriage, cells)
    rows = [
        {
            "chip_id": f"c{k}",
            "kind": "corridor",
            "cx": float(cx[k]),
            "cy": float(cy[k]),
            "size_m": float(size_m),
            "intersection_id": -1,
            "geometry": cells[k],
        }
        for k in np.flatnonzero(keep)
    ]
    return _frame(rows, roads.crs)
