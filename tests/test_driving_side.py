"""Left- and right-hand traffic in the synthetic scenes (``SynthOptions.driving_side``).

Data: a crossroads of two-way streets written by the test, at Singapore's Bayfront (103.85 E,
1.29 N; Singapore, like Japan and the UK, drives on the left).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from zebra_gis.errors import OptionError
from zebra_gis.roads import road_model_from_file
from zebra_gis.synth import SynthOptions, build_scene
from zebra_gis.synth.inputs import scene_inputs

LON0, LAT0, D = 103.8500, 1.2900, 0.0009  # ≈ 100 m arms


@pytest.fixture(scope="module")
def crossroads(tmp_path_factory):
    nodes = {1: (LON0, LAT0), 2: (LON0, LAT0 + D), 3: (LON0 + D, LAT0), 4: (LON0, LAT0 - D), 5: (LON0 - D, LAT0)}
    xml = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="zebra_gis test">']
    xml += [f'<node id="{k}" version="1" lat="{la:.7f}" lon="{lo:.7f}"/>' for k, (lo, la) in nodes.items()]
    for w, n in zip(range(10, 14), (2, 3, 4, 5), strict=True):
        xml += [f'<way id="{w}" version="1"><nd ref="1"/><nd ref="{n}"/>',
                '<tag k="highway" v="secondary"/><tag k="width" v="12"/></way>']
    xml.append("</osm>")
    path = tmp_path_factory.mktemp("ds") / "crossroads.osm"
    path.write_text("\n".join(xml), encoding="utf-8")
    model = road_model_from_file(path)
    return model, scene_inputs(model, bbox=(LON0 - D, LAT0 - D, LON0 + D, LAT0 + D))


def _sides(model, scene, kind):
    """+1 where a marking of ``kind`` lies left of the traffic heading to the junction, -1 right."""
    centre = np.asarray(model.intersections.geometry.iloc[0].coords[0])
    lines = model.roads.geometry.to_numpy()
    out = []
    for neg in scene.negatives:
        if neg["kind"] != kind:
            continue
        c = neg["geometry"].centroid
        line = lines[int(np.argmin(shapely.distance(c, lines)))]
        q = np.asarray(line.interpolate(line.project(c)).coords[0])
        h = centre - q
        v = np.asarray(c.coords[0]) - q
        out.append(int(np.sign(h[0] * v[1] - h[1] * v[0])))
    return out


@pytest.mark.parametrize("side, sign", [("right", -1), ("left", 1)])
def test_stop_lines_on_the_incoming_half(crossroads, side, sign):
    model, inp = crossroads
    stops: list[int] = []
    arrows: list[int] = []
    for seed in range(6):
        scene = build_scene(inp, seed=seed, options=SynthOptions(driving_side=side, arm_crossings=0.0))
        assert scene.crs == model.roads.crs
        stops += _sides(model, scene, "stop_line")
        arrows += _sides(model, scene, "arrow")
    # every stop line and lane arrow of these two-way arms on the incoming (driving side's) half;
    # before driving_side, Singapore's were all on the right (the oncoming lane)
    assert len(stops) >= 8 and len(arrows) >= 3
    assert stops == [sign] * len(stops)
    assert arrows == [sign] * len(arrows)


def test_driving_side_checked():
    with pytest.raises(OptionError, match="driving_side must be 'right' or 'left'"):
        SynthOptions(driving_side="LHT")
