"""A crossroads of two-way streets written as an OSM file, at Singapore's Bayfront (103.85 E,
1.29 N): four 12 m wide secondary arms of about 100 m from node 1 (ways 10-13)."""

from __future__ import annotations

from pathlib import Path

LON0, LAT0, D = 103.8500, 1.2900, 0.0009  # ≈ 100 m arms


def write_crossroads_osm(path: Path) -> Path:
    """Write the crossroads to ``path`` (an ``.osm`` file) and return it."""
    nodes = {1: (LON0, LAT0), 2: (LON0, LAT0 + D), 3: (LON0 + D, LAT0), 4: (LON0, LAT0 - D), 5: (LON0 - D, LAT0)}
    xml = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="zebra_gis test">']
    xml += [f'<node id="{k}" version="1" lat="{la:.7f}" lon="{lo:.7f}"/>' for k, (lo, la) in nodes.items()]
    for w, n in zip(range(10, 14), (2, 3, 4, 5), strict=True):
        xml += [f'<way id="{w}" version="1"><nd ref="1"/><nd ref="{n}"/>',
                '<tag k="highway" v="secondary"/><tag k="width" v="12"/></way>']
    xml.append("</osm>")
    path.write_text("\n".join(xml), encoding="utf-8")
    return path
