"""Data either side of the antimeridian (Fiji, Chukotka): the projected CRS is the UTM zone there.

osmnx (and ``metric_crs_for`` before the forty-first session) took the zone of the middle of the
data's bounds: streets at lon 179.99 and -179.99 span -179.99..179.99, whose middle is lon 0, so a
street grid on Taveuni (Fiji, lat -16.8) was computed in UTM 30S, whose grid north there is 179.1°
from true north, and the edge of its data was a band round the world (a 26,577 km² block).
"""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from pyproj import Geod, Proj

from zebra_gis import geo
from zebra_gis.roads import road_model_from_file

LAT = -16.8
# a street grid 0.001° (107 m E-W, 111 m N-S) apart, its middle block across lon 180
LONS = [179.997, 179.998, -179.999, -179.998]
LATS = [LAT - 0.001, LAT, LAT + 0.001]


def _grid_osm(path: Path, lons=LONS, lats=LATS) -> Path:
    ids = {}
    xml = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="test">']
    for j, la in enumerate(lats):
        for i, lo in enumerate(lons):
            ids[i, j] = len(ids) + 1
            xml.append(f'<node id="{ids[i, j]}" version="1" lat="{la:.7f}" lon="{lo:.7f}"/>')
    rows = [[ids[i, j] for i in range(len(lons))] for j in range(len(lats))]
    cols = [[ids[i, j] for j in range(len(lats))] for i in range(len(lons))]
    for k, refs in enumerate(rows + cols):
        xml.append(f'<way id="{100 + k}" version="1">' + "".join(f'<nd ref="{r}"/>' for r in refs)
                   + f'<tag k="highway" v="residential"/><tag k="name" v="Street {k}"/></way>')
    xml.append("</osm>")
    path.write_text("\n".join(xml), encoding="utf-8")
    return path


def test_lon_range_and_mid_across_the_antimeridian():
    assert geo.lon_range([179.99, -179.99]) == (179.99, -179.99)
    assert geo.lon_range([2.3, 2.4, 2.35]) == (2.3, 2.4)
    assert geo.lon_range([-100.0, 100.0, 0.0]) == (-100.0, 100.0)  # the widest gap is at 180
    assert geo.lon_range([-170.0, 170.0, 0.0]) == (0.0, -170.0)  # 190° wide east from 0, not 340°
    assert geo.lon_range([190.0, 170.0]) == (170.0, -170.0)  # another turn: wrapped
    assert geo.crosses_antimeridian([179.5, -179.0]) and not geo.crosses_antimeridian([178.0, 179.5])
    assert geo.lon_mid(179.9, -179.7) == pytest.approx(-179.9)
    assert geo.lon_mid(179.7, -179.9) == pytest.approx(179.9)
    assert geo.lon_mid(2.0, 4.0) == 3.0
    with pytest.raises(geo.OptionError, match="finite longitudes"):
        geo.lon_range([])


@pytest.mark.parametrize(("lons", "lat", "epsg"), [
    ([179.95, -179.99], -16.8, 32760),   # Fiji: the middle lon 179.98 is in zone 60
    ([179.5, -179.0], 65.0, 32601),      # Chukotka: the middle lon -179.75 is in zone 1
    ([2.35, 2.37], 48.86, 32631),        # Paris: as before
])
def test_the_utm_zone_of_points_either_side_of_the_antimeridian(lons, lat, epsg):
    pts = gpd.GeoDataFrame(geometry=[shapely.Point(lo, lat) for lo in lons], crs=4326)
    assert geo.metric_crs_for(pts).to_epsg() == epsg  # (was 32730 / 32631: the zone of lon 0)
    assert geo.utm_crs_for_lonlat(lons, [lat] * len(lons)).to_epsg() == epsg
    # the distance between the two points is kept: UTM there scales by under 0.1 %
    d_geod = Geod(ellps="WGS84").inv(lons[0], lat, lons[1], lat)[2]
    xy = pts.to_crs(epsg).geometry
    assert xy.iloc[0].distance(xy.iloc[1]) == pytest.approx(d_geod, rel=1e-3)


def test_a_street_grid_across_the_antimeridian_is_built_in_the_zone_there(tmp_path):
    m = road_model_from_file(_grid_osm(tmp_path / "taveuni.osm"))
    assert m.crs.to_epsg() == 32760  # was 32730 (UTM 30S)
    f = Proj(m.crs).get_factors(179.999, LAT)
    assert abs(f.meridian_convergence) < 1.0  # grid north 0.87° from true north (179.13° in 30S)
    # the data's edge is the narrow box across 180, not the band round the world
    w, s, e, n = m.stats["data_extent"]
    assert (w, e) == (179.997, -179.998) and (s, n) == pytest.approx((LAT - 0.001, LAT + 0.001))
    # six blocks, the middle ones across 180 three times as wide, as the same grid west of 180 has
    # them; none closed by the data's edge (the old code: 5 blocks, one of 26,577 km² closed by
    # the band round the world, 3 at the data edge)
    areas = np.sort(m.blocks.geometry.area.to_numpy())
    assert len(areas) == 6 and not m.blocks["at_data_edge"].any()
    west = road_model_from_file(_grid_osm(tmp_path / "west.osm", lons=[lo - 1.0 if lo > 0 else lo + 359.0
                                                                         for lo in LONS]))
    assert west.crs.to_epsg() == 32760
    ref = np.sort(west.blocks.geometry.area.to_numpy())
    assert areas == pytest.approx(ref, rel=2e-3)  # (UTM's scale 1.0009 at 180, 1.0002 at 179)
    assert areas[4] / areas[0] == pytest.approx(ref[4] / ref[0], rel=1e-4) and areas[4] > 2.5 * areas[0]
    g = Geod(ellps="WGS84")
    # road lengths in the model CRS are ground metres (scale 1.0009 there)
    ll = m.roads.to_crs(4326)
    for geom, length in zip(ll.geometry, m.roads.geometry.length, strict=True):
        c = np.asarray(geom.coords)
        d = sum(g.inv(*c[k], *c[k + 1])[2] for k in range(len(c) - 1))
        assert length == pytest.approx(d, rel=1.5e-3)
    assert m.roads["length_m"].max() < 330  # the 0.003° street across 180: 319 m, not a turn of the Earth


def test_a_bbox_across_the_antimeridian_is_refused_with_the_fix():
    from zebra_gis.errors import EmptyAreaError
    from zebra_gis.osm import as_bbox

    with pytest.raises(EmptyAreaError, match=r"need W < E.*antimeridian.*each side"):
        as_bbox((179.99, -16.81, -179.99, -16.79))
