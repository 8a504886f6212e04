"""Conflation of detections with OSM crossings (5 m / 15 m + bearing rule)."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
from shapely.geometry import LineString, Point

from zebra_gis.conflate import conflate_with_osm
from zebra_gis.geo import angle_diff_undirected as undirected_diff_deg

CRS = "EPSG:32631"
X0, Y0 = 450_000.0, 5_411_000.0


def _det(xy, bearings):
    return gpd.GeoDataFrame(
        {"crossing_bearing_deg": bearings}, geometry=[Point(x, y) for x, y in xy], crs=CRS
    )


def _osm_way(x, y, bearing_deg, osm_id=7):
    a = np.radians(bearing_deg)
    dx, dy = 6 * np.sin(a), 6 * np.cos(a)
    return gpd.GeoDataFrame(
        {"osm_id": [osm_id], "osm_type": ["way"], "bearing_deg": [bearing_deg]},
        geometry=[LineString([(x - dx, y - dy), (x + dx, y + dy)])],
        crs=CRS,
    )


def test_within_5m_is_mapped_whatever_the_bearing():
    osm = gpd.GeoDataFrame(
        {"osm_id": [42], "osm_type": ["node"]}, geometry=[Point(X0 + 3, Y0 + 4)], crs=CRS
    )
    det, osm2 = conflate_with_osm(_det([(X0, Y0)], [77.0]), osm)
    assert det.osm_status.iloc[0] == "mapped"
    assert det.osm_match_id.iloc[0] == 42
    assert det.dist_to_osm_m.iloc[0] == pytest.approx(5.0)
    assert bool(osm2.seen.iloc[0]) and osm2.status.iloc[0] == "seen"


def test_12m_with_agreeing_bearing_is_mapped():
    osm = _osm_way(X0 + 12, Y0, 10.0)  # a way 12 m east, walking bearing 10 deg
    det, _ = conflate_with_osm(_det([(X0, Y0)], [25.0]), osm)  # 15 deg apart
    assert det.osm_status.iloc[0] == "mapped"
    assert det.dist_to_osm_m.iloc[0] == pytest.approx(12.0 * np.cos(np.radians(10)), abs=1e-6)  # ⟂ distance to the way


def test_12m_with_crossing_bearing_is_new():
    osm = _osm_way(X0 + 12, Y0, 10.0)
    det, osm2 = conflate_with_osm(_det([(X0, Y0)], [100.0]), osm)  # perpendicular
    assert det.osm_status.iloc[0] == "new"
    assert det.osm_match_id.iloc[0] == -1
    assert not bool(osm2.seen.iloc[0]) and osm2.status.iloc[0] == "not_seen"


def test_beyond_15m_is_new():
    osm = _osm_way(X0 + 30, Y0, 0.0)
    det, _ = conflate_with_osm(_det([(X0, Y0)], [0.0]), osm)
    assert det.osm_status.iloc[0] == "new"
    assert np.isnan(det.dist_to_osm_m.iloc[0])


def test_node_bearing_from_road():
    # a crossing node 10 m away on an east-west road: its walking bearing is 0 (north-south)
    osm = gpd.GeoDataFrame(
        {"osm_id": [5], "osm_type": ["node"]}, geometry=[Point(X0 + 10, Y0)], crs=CRS
    )
    roads = gpd.GeoDataFrame(
        {"bearing_deg": [90.0]}, geometry=[LineString([(X0 - 100, Y0), (X0 + 100, Y0)])], crs=CRS
    )
    agree, _ = conflate_with_osm(_det([(X0, Y0)], [175.0]), osm, roads=roads)
    cross, _ = conflate_with_osm(_det([(X0, Y0)], [90.0]), osm, roads=roads)
    nobear, _ = conflate_with_osm(_det([(X0, Y0)], [175.0]), osm)
    assert agree.osm_status.iloc[0] == "mapped"
    assert cross.osm_status.iloc[0] == "new"
    assert nobear.osm_status.iloc[0] == "new"  # node without a bearing: only the 5 m rule


def test_node_bearing_from_the_road_at_the_node_not_end_to_end():
    # an L-shaped road edge (100 m east, then 100 m north): its end-to-end bearing_deg is 45, but
    # a crossing node on the east-west arm is walked north-south (0); a detection 12 m along the
    # arm walking 0 deg is that crossing (the old end-to-end bearing, 135, was 45 deg off: "new")
    osm = gpd.GeoDataFrame(
        {"osm_id": [5], "osm_type": ["node"]}, geometry=[Point(X0 - 50, Y0)], crs=CRS
    )
    roads = gpd.GeoDataFrame(
        {"bearing_deg": [45.0]},
        geometry=[LineString([(X0 - 100, Y0), (X0, Y0), (X0, Y0 + 100)])],
        crs=CRS,
    )
    det, osm2 = conflate_with_osm(_det([(X0 - 38, Y0)], [2.0]), osm, roads=roads)
    assert osm2.bearing_deg.iloc[0] == pytest.approx(179.49, abs=0.01)  # grid north, 0.51 deg of convergence
    assert det.osm_status.iloc[0] == "mapped"
    assert det.dist_to_osm_m.iloc[0] == pytest.approx(12.0)
    # on the north arm: walked east-west
    _, osm3 = conflate_with_osm(_det([(X0, Y0)], [0.0]), osm.set_geometry([Point(X0, Y0 + 60)], crs=CRS), roads=roads)
    assert osm3.bearing_deg.iloc[0] == pytest.approx(89.49, abs=0.01)


def test_a_way_without_its_own_bearing_takes_the_roads_at_its_centre():
    # a closed footway=crossing way (a ring round a traffic island) has no end-to-end bearing
    # (NaN, as does a layer without bearing_deg): it takes the road's, at its centroid. The road
    # bearing at the node (thirty-seventh session) fed its LineString to the chord along the road:
    # GEOSException 'third argument of GEOSProject_r must be Point'
    ring = LineString([(X0 - 3, Y0 - 3), (X0 + 3, Y0 - 3), (X0 + 3, Y0 + 3), (X0 - 3, Y0 + 3), (X0 - 3, Y0 - 3)])
    osm = gpd.GeoDataFrame({"osm_id": [7], "osm_type": ["way"], "bearing_deg": [np.nan]}, geometry=[ring], crs=CRS)
    roads = gpd.GeoDataFrame({"bearing_deg": [80.0]}, geometry=[LineString([(X0 - 100, Y0), (X0 + 100, Y0)])],
                             crs=CRS)
    det, osm2 = conflate_with_osm(_det([(X0, Y0 + 1)], [0.0]), osm, roads=roads)
    assert osm2.bearing_deg.iloc[0] == pytest.approx(179.487, abs=0.01)  # square to the grid-east road
    assert det.osm_status.iloc[0] == "mapped" and det.osm_match_id.iloc[0] == 7


def test_undirected_diff():
    assert undirected_diff_deg(179.0, 1.0) == pytest.approx(2.0)
    assert undirected_diff_deg(0.0, 90.0) == pytest.approx(90.0)
    assert undirected_diff_deg(350.0, 10.0) == pytest.approx(20.0)


def test_matching_is_one_to_one_closest_first():
    """Two detections 3 m and 9 m either side of one OSM way (bearings agreeing): the nearer is
    mapped, the farther is new (the map lacks it) — not both ``mapped`` to one crossing."""
    osm = _osm_way(X0, Y0, 0.0, osm_id=11)   # a north-south way at x = X0
    det, osm2 = conflate_with_osm(_det([(X0 + 9, Y0), (X0 - 3, Y0)], [0.0, 0.0]), osm)
    assert list(det.osm_status) == ["new", "mapped"]
    assert list(det.osm_match_id) == [-1, 11]
    assert det.dist_to_osm_m.to_numpy() == pytest.approx([9.0, 3.0])   # the distance stays, for review
    assert int(osm2.match_count.iloc[0]) == 1


def test_a_claimed_crossing_goes_to_the_next_detection_s_other_candidate():
    """Detection A is 2 m from node 1; detection B is 4 m from node 1 and 7 m from way 2 (bearing
    agreeing): B, beaten to node 1, takes way 2 instead of staying unmatched."""
    nodes = gpd.GeoDataFrame({"osm_id": [1], "osm_type": ["node"]}, geometry=[Point(X0 + 2, Y0)], crs=CRS)
    osm = gpd.GeoDataFrame(pd.concat([nodes, _osm_way(X0 + 6 + 7, Y0 + 4, 0.0, osm_id=2)], ignore_index=True),
                           crs=CRS)
    det, osm2 = conflate_with_osm(_det([(X0, Y0), (X0 + 6, Y0 + 4)], [0.0, 0.0]), osm)
    assert list(det.osm_match_id) == [1, 2]
    assert list(osm2.match_count) == [1, 1] and list(osm2.status) == ["seen", "seen"]


def test_two_halves_of_one_crossing_share_its_osm_node():
    """A crossing split by a median island: both halves within 5 m of the one OSM node are mapped."""
    osm = gpd.GeoDataFrame({"osm_id": [8], "osm_type": ["node"]}, geometry=[Point(X0, Y0)], crs=CRS)
    det, osm2 = conflate_with_osm(_det([(X0, Y0 + 3.5), (X0, Y0 - 4.0)], [0.0, 0.0]), osm)
    assert list(det.osm_status) == ["mapped", "mapped"] and list(det.osm_match_id) == [8, 8]
    assert int(osm2.match_count.iloc[0]) == 2


def test_osm_layer_carries_the_bearing_used():
    """Nodes get ⟂ their road; ways keep their own; a node with no road nearby stays NaN."""
    nodes = gpd.GeoDataFrame({"osm_id": [5, 6], "osm_type": ["node", "node"]},
                             geometry=[Point(X0 + 10, Y0), Point(X0 + 5000, Y0 + 5000)], crs=CRS)
    osm = gpd.GeoDataFrame(pd.concat([nodes, _osm_way(X0, Y0 + 50, 30.0, osm_id=7)], ignore_index=True), crs=CRS)
    # the line's own direction at the node wins over its bearing_deg column (the edge's end to
    # end): a grid-east line 0.5 km west of the central meridian runs at 89.49 deg true
    roads = gpd.GeoDataFrame({"bearing_deg": [80.0]}, geometry=[LineString([(X0 - 100, Y0), (X0 + 100, Y0)])],
                             crs=CRS)
    _, with_roads = conflate_with_osm(_det([(X0, Y0)], [0.0]), osm, roads=roads)
    assert with_roads.bearing_deg.iloc[0] == pytest.approx(179.487, abs=0.01) and with_roads.bearing_deg.iloc[2] == 30.0
    assert np.isnan(with_roads.bearing_deg.iloc[1])   # 5 km from the road: on no road we have
    _, without = conflate_with_osm(_det([(X0, Y0)], [0.0]), osm)
    assert np.isnan(without.bearing_deg.iloc[0]) and without.bearing_deg.iloc[2] == 30.0


def test_a_detection_between_two_osm_crossings_leaves_the_nearer_to_a_detection_with_no_other():
    """Nodes at x = 0 and 7 m; detection 1 at 3 m (4 m from the second node), detection 2 at
    -3.5 m (its only candidate is the first node: the second is 10.5 m away and a node has no
    bearing here). Closest-first would give both the first node and leave the second not_seen."""
    osm = gpd.GeoDataFrame({"osm_id": [100, 200], "osm_type": ["node", "node"]},
                           geometry=[Point(X0, Y0), Point(X0 + 7, Y0)], crs=CRS)
    det, osm2 = conflate_with_osm(_det([(X0 + 3, Y0), (X0 - 3.5, Y0)], [0.0, 90.0]), osm)
    assert list(det.osm_match_id) == [200, 100]
    assert list(osm2.status) == ["seen", "seen"] and list(osm2.match_count) == [1, 1]
    assert det.dist_to_osm_m.to_numpy() == pytest.approx([3.0, 3.5])   # the nearest, whatever the match


def test_layers_in_other_units_or_crs_are_refused_not_misread():
    """Distances in feet (EPSG:2263) or in Web Mercator's inflated metres were used as metres, and
    roads in another CRS or OSM crossings without one matched nothing, silently; now CRSErrors."""
    from zebra_gis.errors import CRSError

    det = _det([(X0, Y0)], [0.0])
    osm = _osm_way(X0 + 3, Y0, 0.0)
    roads = gpd.GeoDataFrame({"bearing_deg": [90.0]}, geometry=[LineString([(X0 - 50, Y0), (X0 + 50, Y0)])], crs=CRS)
    for crs, problem in (("EPSG:2263", "whose unit is 0.3048"), ("EPSG:3857", "whose scale there is 1.5")):
        with pytest.raises(CRSError, match=f"the detections: .*{problem}.*estimate_utm_crs"):
            conflate_with_osm(det.to_crs(crs), osm.to_crs(crs))
    with pytest.raises(CRSError, match=r"the roads are in EPSG:4326 but the detections in EPSG:32631"):
        conflate_with_osm(det, osm, roads=roads.to_crs(4326))
    with pytest.raises(CRSError, match="the OSM crossings have no CRS"):
        conflate_with_osm(det, osm.set_crs(None, allow_override=True))
    ok, _ = conflate_with_osm(det, osm, roads=roads)
    assert ok.osm_status.iloc[0] == "mapped"


def test_the_matched_osm_crossing_s_own_control_is_carried():
    # a node and a way with the same id (distinct OSM objects): each detection gets its own
    # match's `crossing` value, by row, not by id; a new detection gets ""
    node = gpd.GeoDataFrame({"osm_id": [7], "osm_type": ["node"], "crossing": ["traffic_signals"]},
                            geometry=[Point(X0, Y0 + 1)], crs=CRS)
    way = _osm_way(X0 + 100, Y0, 0.0).assign(crossing="uncontrolled")
    det, _ = conflate_with_osm(_det([(X0, Y0), (X0 + 100, Y0), (X0 + 400, Y0)], [0.0, 0.0, 0.0]),
                               pd.concat([node, way], ignore_index=True))
    assert det.osm_match_id.tolist() == [7, 7, -1]
    assert det.osm_crossing.tolist() == ["traffic_signals", "uncontrolled", ""]
    # OSM crossings without the column (a layer of the user's): "" for all
    det2, _ = conflate_with_osm(_det([(X0, Y0)], [0.0]), node.drop(columns="crossing"))
    assert det2.osm_status.tolist() == ["mapped"] and det2.osm_crossing.tolist() == [""]


def test_crossing_control_from_the_crossing_s_own_tag_then_its_neighbours():
    from zebra_gis.conflate import crossing_control

    # a signalised junction's arms at (0, +-20) and (+-20, 0) m; an uncontrolled zebra 300 m east
    osm = gpd.GeoDataFrame(
        {"osm_id": [1, 2, 3, 4, 5], "crossing": ["traffic_signals", "traffic_signals", "uncontrolled",
                                                 "traffic_signals", "marked"]},
        geometry=[Point(X0, Y0 + 20), Point(X0 + 20, Y0), Point(X0 - 20, Y0), Point(X0, Y0 - 20), Point(X0 + 300, Y0)],
        crs=CRS)
    det = gpd.GeoDataFrame(
        {"osm_crossing": ["uncontrolled", "", "", "", "unmarked"],
         "traffic_signals": [True, True, False, True, False]},
        geometry=[Point(X0 - 20, Y0), Point(X0 + 5, Y0 + 5), Point(X0 + 305, Y0), Point(X0 + 1000, Y0),
                  Point(X0 + 2000, Y0)],
        crs=CRS)
    got = crossing_control(det, osm)
    # its own OSM tag wins; else the 3-to-1 majority of the junction's arms; else the marked zebra
    # 5 m away; nothing within 40 m: unknown beside signals, uncontrolled elsewhere ("unmarked" is no control)
    assert got.tolist() == ["uncontrolled", "traffic_signals", "uncontrolled", "unknown", "uncontrolled"]
    # a tie between neighbours decides nothing
    tie = crossing_control(det.iloc[[1]], osm.iloc[[0, 2]])
    assert tie.tolist() == ["unknown"]
    away = crossing_control(det.iloc[[1]].assign(traffic_signals=False), osm.iloc[[0, 2]])
    assert away.tolist() == ["unknown"]  # a signalled neighbour 16 m away: not "uncontrolled"
    with pytest.raises(Exception, match="detections' CRS"):
        crossing_control(det, osm.to_crs(4326))


def test_signal_nodes_vote_on_the_control_only_where_no_crossing_is_mapped_near():
    """A ``highway=traffic_signals`` + ``crossing=traffic_signals`` node marks the signalled arm
    (often the main road's only): two such nodes outvoted the junction's mapped uncontrolled
    crossing (Paris extract, each crossing predicted from the others: 19 signals claimed that
    OSM does not map, 9 now)."""
    from zebra_gis.conflate import crossing_control

    signal = json.dumps({"highway": "traffic_signals", "crossing": "traffic_signals"})
    zebra = json.dumps({"highway": "crossing", "crossing": "uncontrolled"})
    osm = gpd.GeoDataFrame(
        {"crossing": ["traffic_signals", "traffic_signals", "uncontrolled", "traffic_signals"],
         "tags": [signal, signal, zebra, signal]},
        geometry=[Point(X0 + 25, Y0 + 8), Point(X0 + 25, Y0 - 8), Point(X0, Y0 + 15), Point(X0 + 500, Y0)],
        crs=CRS)
    det = gpd.GeoDataFrame({"traffic_signals": [True, True]},
                           geometry=[Point(X0, Y0 - 15), Point(X0 + 500, Y0 + 20)], crs=CRS)
    # the mapped zebra 30 m away decides, not the 2 signal nodes 25-26 m away; a signal node
    # with no mapped crossing near still tells
    assert crossing_control(det, osm).tolist() == ["uncontrolled", "traffic_signals"]
    # without tags (a layer of the user's own) every crossing votes: 2 to 1 for the signals
    assert crossing_control(det, osm.drop(columns="tags")).tolist() == ["traffic_signals", "traffic_signals"]


# --- cases found by mutation testing (thirty-third session): each fails on a plausible slip


def test_bearing_rule_accepts_up_to_the_tolerance():
    """Between 5 and 15 m a detection is mapped when its bearing is within 30 deg of the
    OSM way's (25 and exactly 30 deg here), new beyond (31 deg)."""
    from zebra_gis.conflate import conflate_with_osm

    def status(bearing):
        a = np.radians(10.0)
        osm = gpd.GeoDataFrame({"osm_id": [7], "osm_type": ["way"], "bearing_deg": [10.0]},
                               geometry=[LineString([(X0 + 12 - 6 * np.sin(a), Y0 - 6 * np.cos(a)),
                                                     (X0 + 12 + 6 * np.sin(a), Y0 + 6 * np.cos(a))])], crs=CRS)
        det = gpd.GeoDataFrame({"crossing_bearing_deg": [bearing]}, geometry=[Point(X0, Y0)], crs=CRS)
        return conflate_with_osm(det, osm)[0].osm_status.iloc[0]

    assert [status(35.0), status(40.0), status(41.0)] == ["mapped", "mapped", "new"]


def test_a_crossing_mapped_as_node_and_way_is_one_crossing_matched_on_its_node():
    """The usual mapping where sidewalks are drawn: a highway=crossing node on the road and a
    footway=crossing way through it. A detection 2 m along the way from the node (0 m from the
    way) is matched to the node, the object a mapper tags (it went to the way, and export-osm gave
    the node no crossing:markings), and both are seen: the node stayed not_seen, a false lead
    "mapped but not painted" (Helsinki's test clip: 51 such pairs, each left one not_seen; Monaco's 49)."""
    way = _osm_way(X0, Y0, 90.0, osm_id=7)  # the footway=crossing way, walking east
    node = gpd.GeoDataFrame({"osm_id": [7], "osm_type": ["node"], "bearing_deg": [90.0]},
                            geometry=[Point(X0, Y0)], crs=CRS)  # same id as the way: told apart by osm_type
    lone = gpd.GeoDataFrame({"osm_id": [9], "osm_type": ["node"], "bearing_deg": [90.0]},
                            geometry=[Point(X0 + 40, Y0)], crs=CRS)  # nobody's twin
    osm = pd.concat([way, node, lone], ignore_index=True)
    det, osm2 = conflate_with_osm(_det([(X0 + 2, Y0)], [90.0]), osm)
    assert (det.osm_status.iloc[0], det.osm_match_type.iloc[0], det.osm_match_id.iloc[0]) == ("mapped", "node", 7)
    assert det.dist_to_osm_m.iloc[0] == pytest.approx(0.0)
    assert osm2.status.tolist() == ["seen", "seen", "not_seen"]
    assert osm2.match_count.tolist() == [0, 1, 0]
    # a second detection 3 m from the node on the other side takes no other object: the same crossing
    det, osm2 = conflate_with_osm(_det([(X0 + 2, Y0), (X0 - 3, Y0)], [90.0, 90.0]), osm)
    assert det.osm_status.tolist() == ["mapped", "mapped"] and osm2.status.tolist() == ["seen", "seen", "not_seen"]
    assert det.osm_match_type.tolist()[0] == "node"


def test_a_second_detection_beside_a_node_and_way_crossing_is_no_match_of_the_way():
    """One crossing mapped twice (a node and the crossing way through it) is one OSM object to
    hold. A second detection within 5 m of the pair is a part of that crossing, mapped to the node
    the first holds (it took the way: two matches for one crossing, the way given a detection of
    its own, and export-osm proposed that way's node as if OSM lacked one); one 8 m down the
    road, its bearing the way's, is another crossing, new (it was matched to the way by the 15 m
    bearing rule)."""
    way = _osm_way(X0, Y0, 90.0, osm_id=7)  # walking east: the road runs north-south
    node = gpd.GeoDataFrame({"osm_id": [8], "osm_type": ["node"], "bearing_deg": [90.0]},
                            geometry=[Point(X0, Y0)], crs=CRS)
    osm = pd.concat([way, node], ignore_index=True)
    det, osm2 = conflate_with_osm(_det([(X0 + 0.5, Y0), (X0 - 3, Y0 + 0.3)], [90.0, 90.0]), osm)
    assert det.osm_status.tolist() == ["mapped", "mapped"]
    assert det.osm_match_type.tolist() == ["node", "node"] and det.osm_match_id.tolist() == [8, 8]
    assert osm2.match_count.tolist() == [0, 2] and osm2.status.tolist() == ["seen", "seen"]
    det, osm2 = conflate_with_osm(_det([(X0 + 1, Y0), (X0, Y0 + 8)], [90.0, 90.0]), osm)
    assert det.osm_status.tolist() == ["mapped", "new"] and det.osm_match_id.tolist() == [8, -1]
    assert det.osm_match_type.tolist() == ["node", ""] and osm2.match_count.tolist() == [0, 1]
    # the way is matched by a detection on it farther than 5 m from its node only (the far half of
    # a wide crossing, or where the way meets another road): the node's detection keeps the node
    det, osm2 = conflate_with_osm(_det([(X0 - 5, Y0), (X0 + 4.9, Y0)], [90.0, 90.0]), osm.assign(geometry=[
        LineString([(X0 - 6, Y0), (X0 + 6, Y0)]), Point(X0 - 5.5, Y0)]))
    assert det.osm_match_type.tolist() == ["node", "way"] and osm2.match_count.tolist() == [1, 1]


def test_twin_crossings_of_the_helsinki_clip_are_matched_once_each():
    """tests/data/helsinki_clip.osm.bz2 maps 51 crossing nodes with a crossing way through them. Two
    detections on each (2 m and 3 m either side of the node along the way: one crossing) were 102
    matches, 51 of them to ways (36 of the second detections), 23 ways given a detection; one 8 m
    down the road, another crossing, was matched to the way 21 times (27 new). Now every detection
    of the pairs holds a node, the ways none, and 47 of those 8 m off are new (1 lies 3.2 m off a
    way through two crossing nodes, 8 m from both: that way's; 3 hold another crossing beside)."""
    import math
    from pathlib import Path

    from zebra_gis.conflate import _twins
    from zebra_gis.roads import crossings_from_file

    osm = crossings_from_file(Path(__file__).parent / "data" / "helsinki_clip.osm.bz2", crs="EPSG:32635")
    osm = osm.reset_index(drop=True)
    twins = _twins(osm)
    kind = osm.osm_type.astype(str).to_numpy()
    pairs = [(n, twins[n][0]) for n in range(len(osm)) if kind[n] == "node" and twins[n]]
    assert len(osm) == 413 and len(pairs) == 51

    def detections(offsets):
        pts, bearings = [], []
        for n, w in pairs:
            p, b = osm.geometry.iloc[n], math.radians(float(osm.bearing_deg.iloc[w]))
            u, v = (math.sin(b), math.cos(b)), (math.cos(b), -math.sin(b))  # along the way, the road
            for a, r in offsets:
                pts.append(Point(p.x + a * u[0] + r * v[0], p.y + a * u[1] + r * v[1]))
                bearings.append(math.degrees(b) % 180)
        return gpd.GeoDataFrame({"crossing_bearing_deg": bearings}, geometry=pts, crs="EPSG:32635")

    det, osm2 = conflate_with_osm(detections([(2, 0), (-3, 0)]), osm)
    assert (det.osm_status == "mapped").sum() == 102 and (det.osm_match_type == "way").sum() == 0
    assert ((osm2.osm_type == "way") & (osm2.match_count > 0)).sum() == 0 and (osm2.status == "not_seen").sum() == 339
    det, osm2 = conflate_with_osm(detections([(1, 0), (0, 8)]), osm)
    second = det.iloc[1::2]
    assert (det.osm_match_type == "way").sum() == 1 and (second.osm_status == "new").sum() == 47
    assert (det.iloc[0::2].osm_status == "mapped").all()


def test_a_detection_where_a_crossing_way_meets_another_road_is_the_ways_not_its_nodes_by_bearing():
    """A crossing way through a crossing node (on a first road) that goes on over two more roads,
    5.7 m and 12 m from the node, with no crossing node there (Monaco: way 176678016 meets road
    93137635 5.7 m from its node 642353783). A detection at each of those junctions, none at the node:
    the one 5.7 m off took the node by the 15 m bearing rule (the other the way), and export-osm
    left its crossing out as ``mapped_far``. A detection on the way farther than 5 m from its nodes
    is the way's: both are mapped to the way (export-osm proposes their nodes on the roads), the
    node is seen through its way."""
    way = gpd.GeoDataFrame({"osm_id": [7], "osm_type": ["way"], "bearing_deg": [90.0]},
                           geometry=[LineString([(X0 - 2, Y0), (X0 + 14, Y0)])], crs=CRS)
    node = gpd.GeoDataFrame({"osm_id": [8], "osm_type": ["node"], "bearing_deg": [90.0]},
                            geometry=[Point(X0, Y0)], crs=CRS)
    osm = pd.concat([way, node], ignore_index=True)
    det, osm2 = conflate_with_osm(_det([(X0 + 5.7, Y0), (X0 + 12, Y0)], [90.0, 90.0]), osm)
    assert det.osm_status.tolist() == ["mapped", "mapped"]
    assert det.osm_match_type.tolist() == ["way", "way"] and det.osm_match_id.tolist() == [7, 7]
    assert osm2.match_count.tolist() == [2, 0] and osm2.status.tolist() == ["seen", "seen"]
    # off the way (a crossing of the first road 5.7 m down it) the bearing rule still gives the node
    det, osm2 = conflate_with_osm(_det([(X0, Y0 + 5.7)], [90.0]), osm)
    assert det.osm_match_type.tolist() == ["node"] and det.osm_match_id.tolist() == [8]


def test_the_other_carriageways_node_under_a_matched_band_is_seen():
    """A crossing way over a dual carriageway with a crossing node on each (10 m apart along the
    walk) and one band painted over both (12 m long, its centre 2 m from the first node): the
    detection holds the first node, and the second, under the same paint (within 1.5 m beside the
    band, not beyond its ends), is seen too, as export-osm marks it; it was not_seen, a false lead
    "mapped but not painted" (the /work/shared Monaco extract, a 12 m band between the two nodes of
    each of its 31 crossing ways with two: 18 of 62 not_seen, 16 of them marked by export-osm; now 2, none
    marked). A band of 8 m, ending 2 m short
    of it, or one without a length, leaves it not_seen; so does one 1.6 m beside it."""
    way = gpd.GeoDataFrame({"osm_id": [7], "osm_type": ["way"], "bearing_deg": [0.0]},
                           geometry=[LineString([(X0, Y0 - 3), (X0, Y0 + 13)])], crs=CRS)
    nodes = gpd.GeoDataFrame({"osm_id": [1, 2], "osm_type": ["node", "node"], "bearing_deg": [0.0, 0.0]},
                             geometry=[Point(X0, Y0), Point(X0, Y0 + 10)], crs=CRS)
    osm = pd.concat([nodes, way], ignore_index=True)

    def status(length, dx=0.0):
        det = _det([(X0 + dx, Y0 + 4)], [0.0]).assign(crossing_length_m=[length])
        d, o = conflate_with_osm(det, osm)
        assert (d.osm_status.iloc[0], d.osm_match_id.iloc[0]) == ("mapped", 1)  # the nearer node
        return o.status.tolist(), o.match_count.tolist()

    assert status(13.0) == (["seen", "seen", "seen"], [1, 0, 0])
    assert status(8.0)[0] == ["seen", "not_seen", "seen"]
    assert status(float("nan"))[0] == ["seen", "not_seen", "seen"]
    assert status(13.0, dx=1.6)[0] == ["seen", "not_seen", "seen"]
    assert status(13.0, dx=1.4)[0] == ["seen", "seen", "seen"]


def test_a_node_beside_the_matched_one_on_its_own_road_is_not_seen_by_its_band():
    """Another crossing node under a matched detection's band but on the matched node's own road
    (a cycle crossing mapped 1.2 m beside the zebra, on the same carriageway) is another crossing,
    which export-osm leaves alone: the conflation marked it seen (the /work/shared Helsinki extract,
    two crossing nodes 1.4 m apart on one road way, a detection at either: 2 of 2 seen, 0 marked
    by the export; now 0 seen). The other carriageway's node under the band stays seen (a road of
    its own, or another OSM way of one road segment: a one-way pair joined at a U-turn); so does
    the cycle node without roads, where the conflation cannot tell the carriageways apart."""
    nodes = gpd.GeoDataFrame({"osm_id": [1, 2, 3], "osm_type": ["node"] * 3, "bearing_deg": [0.0] * 3},
                             geometry=[Point(X0, Y0), Point(X0, Y0 + 10), Point(X0 + 1.2, Y0)], crs=CRS)
    det = _det([(X0, Y0 + 4)], [0.0]).assign(crossing_length_m=[13.0])
    two = gpd.GeoDataFrame({"edge_id": [5, 6], "bearing_deg": [90.0, 90.0]},
                           geometry=[LineString([(X0 - 50, Y0), (X0 + 50, Y0)]),
                                     LineString([(X0 + 50, Y0 + 10), (X0 - 50, Y0 + 10)])], crs=CRS)
    # one segment of two one-way ways joined at a U-turn: east along y = Y0, back west along Y0 + 10
    u_turn = gpd.GeoDataFrame(
        {"edge_id": [5], "bearing_deg": [90.0], "osm_way_ids": [[101, 102]],
         "osm_way_pieces": [[[101, 0, 2, "Avenue"], [102, 2, 3, "Avenue"]]]},
        geometry=[LineString([(X0 - 50, Y0), (X0 + 50, Y0), (X0 + 50, Y0 + 10), (X0 - 50, Y0 + 10)])], crs=CRS)

    def seen(roads):
        d, o = conflate_with_osm(det, nodes, roads=roads)
        assert (d.osm_status.iloc[0], d.osm_match_id.iloc[0]) == ("mapped", 1)
        return o.status.tolist()

    assert seen(two) == ["seen", "seen", "not_seen"]
    assert seen(u_turn) == ["seen", "seen", "not_seen"]
    assert seen(None) == ["seen", "seen", "seen"]
    # the segment without its pieces does not say which way is which: one carriageway as far as known
    assert seen(u_turn.drop(columns="osm_way_pieces")) == ["seen", "not_seen", "not_seen"]


# --- cases found by mutation testing (fortieth session): each fails on a plausible slip


def test_walking_band_runs_along_the_grid_bearing_at_the_detection():
    """The band is ``length_m`` long through the centre, along the true bearing turned to the grid
    (UTM 31N 50 km west of its central meridian at 48.9° N: grid north is 0.51° off true north)."""
    from zebra_gis.conflate import walking_band
    from zebra_gis.geo import grid_convergence_deg

    gamma = float(grid_convergence_deg(X0, Y0, CRS))
    assert gamma == pytest.approx(-0.51, abs=0.01)
    for bearing in (0.0, 30.0, 90.0):
        band = walking_band(X0, Y0, bearing, 12.0, CRS)
        (xa, ya), (xb, yb) = band.coords
        assert band.length == pytest.approx(12.0)
        assert ((xa + xb) / 2, (ya + yb) / 2) == pytest.approx((X0, Y0))
        grid = np.degrees(np.arctan2(xb - xa, yb - ya)) % 360.0
        assert grid == pytest.approx((bearing - gamma) % 360.0, abs=1e-6)   # e.g. 0 → 0.51°, 90 → 90.51°
    assert walking_band(X0, Y0, float("nan"), 12.0, CRS) is None
    assert walking_band(X0, Y0, 0.0, 0.0, CRS) is None


def test_under_band_is_within_1_5_m_beside_it_and_not_beyond_its_ends():
    from zebra_gis.conflate import BAND_NODE_M, under_band

    assert BAND_NODE_M == 1.5
    band = LineString([(X0, Y0 - 6), (X0, Y0 + 6)])
    assert under_band(band, Point(X0 + 1.4, Y0 + 5.9))
    assert not under_band(band, Point(X0 + 1.6, Y0))          # beside it, 1.6 m off
    assert not under_band(band, Point(X0, Y0 + 6.5))          # on its line 0.5 m past the end
    assert not under_band(band, Point(X0 + 0.5, Y0 - 7.0))    # past the other end


def test_mark_not_imaged_leaves_seen_crossings_seen_even_outside_the_searched_area():
    """Only a crossing no detection matched and no chip looked at becomes not_imaged; one that
    was matched keeps ``seen`` (a detection's chip may reach past the searched area's edge)."""
    from shapely.geometry import box

    from zebra_gis.conflate import mark_not_imaged

    osm = gpd.GeoDataFrame({"seen": [True, False, False], "status": ["seen", "not_seen", "not_seen"]},
                           geometry=[Point(X0 + 50, Y0), Point(X0 + 60, Y0), Point(X0 + 5, Y0)], crs=CRS)
    out = mark_not_imaged(osm, box(X0, Y0 - 10, X0 + 20, Y0 + 10))
    assert out.status.tolist() == ["seen", "not_imaged", "not_seen"]
    assert out.seen.tolist() == [True, False, False]
    assert mark_not_imaged(osm, None).status.tolist() == ["seen", "not_seen", "not_seen"]


def test_telling_the_matched_node_s_road_does_not_visit_every_road_for_each_node(monkeypatch):
    """Each crossing node under a matched band had ways_at index every road (O(nodes x roads)):
    624 Helsinki detections with its road layer copied to 48,640 roads took 3.1-3.3 s of CPU
    against 0.7 s with its own 304. With 40,000 roads far away the statuses are the same and the
    roads near the node only are asked about (100 detections, 200 -> 40,200 roads)."""
    import shapely

    import zebra_gis.roads as roads_module

    asked: list[int] = []
    real = roads_module.ways_at

    def counted(rows, *args, **kwargs):
        asked.append(len(rows))
        return real(rows, *args, **kwargs)

    monkeypatch.setattr(roads_module, "ways_at", counted)

    k = np.arange(100)
    dx = np.repeat(100.0 * k, 3)
    nodes = gpd.GeoDataFrame({"osm_id": np.arange(300) + 1, "osm_type": ["node"] * 300, "bearing_deg": [0.0] * 300},
                             geometry=shapely.points(X0 + dx + np.tile([0.0, 0.0, 1.2], 100),
                                                     Y0 + np.tile([0.0, 10.0, 0.0], 100)), crs=CRS)
    det = _det([(X0 + 100.0 * i, Y0 + 4) for i in k], [0.0] * 100).assign(crossing_length_m=13.0)

    def carriageways(n: int, x: float) -> gpd.GeoDataFrame:
        """``n`` pairs of carriageways (y = Y0 and Y0 + 10, 100 m long) from ``x``, 100 m apart."""
        xs = x + 100.0 * np.repeat(np.arange(n), 2)
        ys = Y0 + np.tile([0.0, 10.0], n)
        return gpd.GeoDataFrame({"edge_id": np.arange(2 * n) + (0 if x == X0 else 10_000), "bearing_deg": 90.0},
                                geometry=shapely.linestrings(np.stack([np.column_stack([xs - 50, ys]),
                                                                       np.column_stack([xs + 50, ys])], axis=1)),
                                crs=CRS)

    own = carriageways(100, X0)
    city = gpd.GeoDataFrame(pd.concat([own, carriageways(20_000, X0 + 50_000.0)], ignore_index=True), crs=CRS)
    assert len(city) == 40_200
    assert city.sindex.size == len(city)  # (built once, as the road model's)
    status = {}
    for label, roads in (("own", own), ("city", city)):
        asked.clear()
        d, o = conflate_with_osm(det, nodes, roads=roads)
        status[label] = o.status.tolist()
    assert status["own"] == status["city"] == ["seen", "seen", "not_seen"] * 100
    assert asked and max(asked) <= 4, max(asked)  # the carriageways near the node, not the 40,200 roads


def test_the_signal_node_beside_a_matched_crossing_node_on_its_road_is_seen():
    """Paris maps a signalled crossing as a ``highway=crossing`` node on the paint and a
    ``highway=traffic_signals`` + ``crossing=traffic_signals`` node 2-5 m before it at the stop
    line (19 of the /work/shared Paris extract's 31 such signal nodes): both OSM crossings of one
    crossing. A detection holds the crossing node and the signal node stayed not_seen, a false lead
    "mapped but not painted" (the demo: 7 of its 120 not_seen, 2.8-4.4 m from the matched node; now
    seen). A signal node on another road (the cross street's, 3 m away at the junction), one 5.5 m
    off, and any without roads (which road each is on is not known) stay not_seen. A detection
    nearer to the signal node than to the crossing node is the crossing node's (it took the signal
    node, whose traffic_signals node export-osm marked)."""
    sig = json.dumps({"crossing": "traffic_signals", "highway": "traffic_signals"})
    cro = json.dumps({"crossing": "uncontrolled", "highway": "crossing"})
    nodes = gpd.GeoDataFrame(
        {"osm_id": [1, 2, 3, 4], "osm_type": ["node"] * 4, "tags": [cro, sig, sig, sig]},
        geometry=[Point(X0, Y0), Point(X0 + 3.5, Y0), Point(X0 - 3, Y0 + 3), Point(X0 - 5.5, Y0)], crs=CRS)
    roads = gpd.GeoDataFrame({"edge_id": [5, 6], "osm_way_ids": [[101], [102]]},
                             geometry=[LineString([(X0 - 50, Y0), (X0 + 50, Y0)]),
                                       LineString([(X0 - 3, Y0 + 1), (X0 - 3, Y0 + 50)])], crs=CRS)
    det = _det([(X0 + 0.2, Y0 + 0.3)], [0.0]).assign(crossing_length_m=[8.0])
    d, o = conflate_with_osm(det, nodes, roads=roads)
    assert (d.osm_status.iloc[0], d.osm_match_id.iloc[0]) == ("mapped", 1)
    assert o.status.tolist() == ["seen", "seen", "not_seen", "not_seen"]
    assert o.match_count.tolist() == [1, 0, 0, 0]
    _, o = conflate_with_osm(det, nodes, roads=None)
    assert o.status.tolist() == ["seen", "not_seen", "not_seen", "not_seen"]
    # a highway=crossing node beside it is another crossing (a cycle crossing), not seen by this rule
    _, o = conflate_with_osm(det, nodes.assign(tags=[cro, cro, sig, sig]), roads=roads)
    assert o.status.tolist() == ["seen", "not_seen", "not_seen", "not_seen"]
    # a detection nearer to the signal node (1.5 m) than to the crossing node (2.0 m) took the
    # signal node (and export-osm gave the traffic_signals node the crossing's markings): the
    # crossing node holds it, the signal node is seen with it
    d, o = conflate_with_osm(_det([(X0 + 2.0, Y0)], [0.0]), nodes, roads=roads)
    assert (d.osm_status.iloc[0], d.osm_match_id.iloc[0]) == ("mapped", 1)
    assert o.status.tolist() == ["seen", "seen", "not_seen", "not_seen"]
    _, o = conflate_with_osm(_det([(X0 + 2.0, Y0)], [0.0]), nodes, roads=None)  # without roads: the nearer
    assert o.status.tolist() == ["not_seen", "seen", "not_seen", "not_seen"]
