"""Left- and right-hand traffic in the synthetic scenes (``SynthOptions.driving_side``).

Data: a crossroads of two-way streets written by the test, at Singapore's Bayfront (103.85 E,
1.29 N; Singapore, like Japan and the UK, drives on the left).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from crossroads import LAT0, LON0, D, write_crossroads_osm

from zebra_gis.errors import OptionError
from zebra_gis.roads import road_model_from_file
from zebra_gis.synth import SynthOptions, build_scene
from zebra_gis.synth.inputs import scene_inputs


@pytest.fixture(scope="module")
def crossroads(tmp_path_factory):
    path = write_crossroads_osm(tmp_path_factory.mktemp("ds") / "crossroads.osm")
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
