"""The zebra_crossings Processing algorithms, run for real through ``processing.run`` in QGIS."""

import json
import sqlite3
import sys

import pytest

ALGORITHMS = ("detect", "roads", "orientation", "verify", "export_osm")
ROAD_LAYERS = ("roads", "intersections", "blocks", "osm_crossings")


def gpkg_layers(path):
    """{layer name: feature count} of the feature/attribute tables of a GeoPackage (sqlite3)."""
    with sqlite3.connect(path) as con:
        names = [r[0] for r in con.execute("SELECT table_name FROM gpkg_contents")]
        return {n: con.execute(f'SELECT COUNT(*) FROM "{n}"').fetchone()[0] for n in names}


def run_info(path):
    with sqlite3.connect(path) as con:
        return dict(con.execute("SELECT key, value FROM run_info"))


def read(path, layer):
    import geopandas as gpd

    return gpd.read_file(path, layer=layer)


# --- provider -----------------------------------------------------------------------------------


def test_provider_lists_five_algorithms_with_help(qgis_app):
    from qgis.core import QgsApplication

    provider = QgsApplication.processingRegistry().providerById("zebra_crossings")
    assert provider is not None
    ids = sorted(a.id() for a in provider.algorithms())
    assert ids == sorted(f"zebra_crossings:{n}" for n in ALGORITHMS)
    for alg in provider.algorithms():
        assert len(alg.shortHelpString()) > 150, alg.id()
        for p in alg.parameterDefinitions():
            assert len(p.help()) > 20, f"{alg.id()} {p.name()} has no help"
            assert p.description(), f"{alg.id()} {p.name()} has no description"


def test_plugin_metadata_and_lazy_class_factory(qgis_app):
    import configparser

    import zebra_crossings
    from conftest import PLUGIN_DIR

    meta = configparser.ConfigParser()
    meta.read(PLUGIN_DIR / "zebra_crossings" / "metadata.txt")
    general = meta["general"]
    assert general["hasProcessingProvider"] == "yes"
    assert general["qgisMinimumVersion"] == "3.22"
    for key in (
        "name",
        "description",
        "about",
        "version",
        "author",
        "email",
        "repository",
        "tags",
        "experimental",
    ):
        assert general.get(key), key
    assert (PLUGIN_DIR / "zebra_crossings" / general["icon"]).exists()
    plugin = zebra_crossings.classFactory(None)
    assert type(plugin).__name__ == "ZebraCrossingsPlugin"


# --- roads --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def roads_gpkg(qgis_app, sample_osm, tmp_path_factory):
    import processing

    out = str(tmp_path_factory.mktemp("roads") / "paris_roads.gpkg")
    res = processing.run("zebra_crossings:roads", {"OSM": sample_osm, "OUTPUT": out})
    return out, res


def test_roads_writes_the_four_layers_matching_the_library(roads_gpkg, sample_osm):
    from zebra_gis.roads import road_model_from_file

    out, res = roads_gpkg
    assert res["OUTPUT"] == out
    counts = gpkg_layers(out)
    model = road_model_from_file(sample_osm)
    for name in ROAD_LAYERS:
        assert counts[name] == len(getattr(model, name)) == res[f"N_{name.upper()}"], name
    # the sample's README: 149 street segments, 71 intersections, 262 crossing nodes (12 on signal nodes)
    assert counts["roads"] == 149
    assert counts["intersections"] == 71
    assert counts["osm_crossings"] == 262
    assert counts["blocks"] >= 10
    assert res["OUTPUT_LAYERS"] == [f"{out}|layername={n}" for n in ROAD_LAYERS]


def test_roads_layers_have_fields_geometry_and_utm_crs(roads_gpkg):
    out, _ = roads_gpkg
    roads = read(out, "roads")
    blocks = read(out, "blocks")
    inter = read(out, "intersections")
    assert roads.crs.to_epsg() == 32631  # Paris: UTM 31N
    assert {"width_m", "bearing_deg"} <= set(roads.columns)
    assert roads.geom_type.isin(["LineString", "MultiLineString"]).all()
    assert (roads["width_m"] > 2).all() and (roads["width_m"] < 40).all()
    assert ((roads["bearing_deg"] >= 0) & (roads["bearing_deg"] < 180)).all()
    assert "block_id" in blocks.columns and blocks["block_id"].is_unique
    assert blocks.geom_type.isin(["Polygon", "MultiPolygon"]).all()
    assert (blocks.area > 20).all()
    assert (inter.geom_type == "Point").all()
    info = run_info(out)
    assert info["tool"] == "qgis:zebra_crossings:roads"
    assert json.loads(info["tolerance_m"]) == 10.0


def test_roads_bbox_in_another_crs_limits_the_area(qgis_app, sample_osm, tmp_path):
    """An extent in Web Mercator is converted to WGS84 before it reaches the library."""
    import processing
    from pyproj import Transformer

    to_3857 = Transformer.from_crs(4326, 3857, always_xy=True)
    (x0, x1), (y0, y1) = to_3857.transform([2.359, 2.362], [48.861, 48.863])
    out = str(tmp_path / "bbox.gpkg")
    res = processing.run(
        "zebra_crossings:roads",
        {"OSM": sample_osm, "BBOX": f"{x0},{x1},{y0},{y1} [EPSG:3857]", "OUTPUT": out},
    )
    full = 149
    assert 0 < res["N_ROADS"] < full
    import geopandas as gpd
    from shapely.geometry import box

    roads = read(out, "roads")
    area = gpd.GeoSeries([box(2.359, 48.861, 2.362, 48.863)], crs=4326).to_crs(roads.crs).iloc[0]
    # ways touching the bbox are kept whole: every road is near the box, none far from it
    assert roads.distance(area).max() < 250  # metres
    # typed as W,S,E,N, QGIS reads xmin,xmax,ymin,ymax: a 46-degree box, refused with the order
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException, match=r"xmin,xmax,ymin,ymax \(W,E,S,N\) in QGIS, not W,S,E,N"):
        processing.run("zebra_crossings:roads", {"OSM": sample_osm, "BBOX": "2.3590,48.8610,2.3620,48.8630",
                                                 "OUTPUT": str(tmp_path / "wsen.gpkg")})
    # the service roads when asked for (the command line's --network drive_service)
    service = processing.run("zebra_crossings:roads", {"OSM": sample_osm, "NETWORK": 1,
                                                       "OUTPUT": str(tmp_path / "service.gpkg")})
    assert service["N_ROADS"] > full and (read(str(tmp_path / "service.gpkg"), "roads").highway == "service").any()


def test_roads_result_layers_load_with_their_stored_styles(project, sample_osm, tmp_path):
    import processing
    from qgis.core import QgsVectorLayer

    from zebra_gis.export.gpkg import default_style

    out = str(tmp_path / "styled.gpkg")
    processing.runAndLoadResults("zebra_crossings:roads", {"OSM": sample_osm, "OUTPUT": out})
    layers = {lyr.name(): lyr for lyr in project.mapLayers().values()}
    assert sorted(layers) == sorted(ROAD_LAYERS)
    qml_dir = tmp_path / "qml"
    qml_dir.mkdir()
    for name in ROAD_LAYERS:
        lyr = layers[name]
        assert lyr.isValid() and lyr.featureCount() > 0
        assert lyr.source().endswith(f"|layername={name}")
        # reference: the same layer with the packaged QML applied explicitly
        ref = QgsVectorLayer(f"{out}|layername={name}", "ref", "ogr")
        qml = qml_dir / f"{name}.qml"
        qml.write_text(default_style(name), encoding="utf-8")
        msg, ok = ref.loadNamedStyle(str(qml))
        assert ok, msg
        assert lyr.renderer().dump() == ref.renderer().dump(), name
        # and a layer without the style looks different (QGIS's random default symbol)
        plain = QgsVectorLayer(
            f"{out}|layername={name}",
            "plain",
            "ogr",
            QgsVectorLayer.LayerOptions(loadDefaultStyle=False),
        )
        assert plain.renderer().dump() != ref.renderer().dump(), name
        del ref, plain


def test_roads_reports_progress_and_messages(qgis_app, sample_osm, tmp_path, feedback_factory):
    import processing

    fb = feedback_factory()
    processing.run(
        "zebra_crossings:roads",
        {"OSM": sample_osm, "OUTPUT": str(tmp_path / "p.gpkg")},
        feedback=fb,
    )
    assert len(fb.progress) >= 5
    assert all(0 <= p <= 100 for p in fb.progress)
    assert max(fb.progress) == 100
    # the OSM file, then the blocks: each stage half of the bar, which never moves back
    assert fb.progress == sorted(fb.progress), fb.progress
    assert any(45 <= p <= 55 for p in fb.progress)
    assert "reading OSM" in fb.infos
    assert any("149 roads" in i for i in fb.infos)


def test_cancelled_run_stops_and_writes_nothing(qgis_app, sample_osm, tmp_path, feedback_factory):
    import processing
    from qgis.core import QgsProcessingException

    fb = feedback_factory(cancel_after_first_progress=True)
    out = tmp_path / "cancelled.gpkg"
    with pytest.raises(QgsProcessingException, match="^Cancelled: cancelled during: reading OSM"):
        processing.run(
            "zebra_crossings:roads", {"OSM": sample_osm, "OUTPUT": str(out)}, feedback=fb
        )
    assert fb.isCanceled()
    assert len(fb.progress) == 1  # stopped at the first report
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary files left either


def test_library_error_is_one_clear_processing_error(qgis_app, tmp_path, feedback_factory):
    import processing
    from qgis.core import QgsProcessingException

    bad = tmp_path / "broken.osm"
    bad.write_text("<osm><node id='1' lat='x'", encoding="utf-8")
    fb = feedback_factory()
    with pytest.raises(QgsProcessingException) as excinfo:
        processing.run(
            "zebra_crossings:roads",
            {"OSM": str(bad), "OUTPUT": str(tmp_path / "o.gpkg")},
            feedback=fb,
        )
    message = str(excinfo.value)
    assert "\n" not in message  # the library's one-line message, as it is
    assert "broken.osm" in message
    assert "Traceback" not in message
    assert not (tmp_path / "o.gpkg").exists()


def test_library_messages_name_the_processing_parameters(qgis_app, sample_osm, sample_ortho, tmp_path):
    """The library's messages name command-line options (--bbox, --max-zoom); in QGIS they name
    the parameters a user can set there."""
    import processing
    from qgis.core import QgsProcessingException
    from zebra_crossings.feedback import qgis_wording

    assert qgis_wording("give a bbox (W,S,E,N) or leave --bbox out; pass --max-zoom (max_zoom=)") == (
        "give a bbox (W,S,E,N) or leave the area of interest (BBOX) out; pass the XYZ layer's maximum zoom (zmax)")
    assert qgis_wording("use --mode corridors, or --osm FILE with --osm-margin; --osm-x stays") == (
        "use MODE 'Along streets (corridors)', or the OpenStreetMap file (OSM) with the OSM margin "
        "(OSM_MARGIN); --osm-x stays")
    assert qgis_wording("--osm overpass needs --bbox W,S,E,N: the area; check --overpass-url") == (
        "'Download the OpenStreetMap data from Overpass' (OVERPASS) needs the area of interest (BBOX): the area; "
        "check the Overpass API URL (OVERPASS_URL)")
    # an option in brackets is the parameter alone: it said "(the OpenStreetMap file (OSM))"
    assert qgis_wording("give the OSM file the detection ran on (--osm); or a local OSM file (--osm FILE), "
                        "(--overpass-url), (--allow-synthetic)") == (
        "give the OSM file the detection ran on (OSM); or a local OSM file (OSM), (OVERPASS_URL), (ALLOW_SYNTHETIC)")
    # a check box is ticked: export_osm on a synth render said "pass 'Allow a run on synthetic imagery'"
    assert qgis_wording("run detect on real imagery, or pass --allow-synthetic to test the export") == (
        "run detect on real imagery, or tick 'Allow a run on synthetic imagery' (ALLOW_SYNTHETIC) to test the export")
    with pytest.raises(QgsProcessingException) as ei:  # a bbox beside the imagery
        processing.run("zebra_crossings:detect", {"OSM": sample_osm, "IMAGERY": sample_ortho,
                                                  "BBOX": "2.4122,2.4222,48.8605,48.8645 [EPSG:4326]",
                                                  "OUTPUT": str(tmp_path / "far.gpkg")})
    assert "--" not in str(ei.value) and "(BBOX)" in str(ei.value), str(ei.value)


def test_output_in_a_folder_that_is_a_file_is_one_clear_processing_error(qgis_app, sample_osm, tmp_path,
                                                                          feedback_factory):
    import processing
    from qgis.core import QgsProcessingException

    notes = tmp_path / "notes.txt"
    notes.write_text("x")
    with pytest.raises(QgsProcessingException) as excinfo:
        processing.run("zebra_crossings:roads", {"OSM": sample_osm, "OUTPUT": str(notes / "o.gpkg")},
                       feedback=feedback_factory())
    message = str(excinfo.value)
    assert "\n" not in message and "Traceback" not in message
    assert "notes.txt" in message, message
    assert notes.read_text() == "x"


def test_outputs_that_would_destroy_an_input_or_are_no_geopackage_are_refused_first(
        qgis_app, sample_osm, tmp_path, feedback_factory):
    """OUTPUT = the OSM input (it became a GeoPackage), or a name without .gpkg (a GeoPackage was
    written as r.shp): one line before any work (no progress reported), the input intact."""
    import shutil

    import processing
    from qgis.core import QgsProcessingException

    osm = tmp_path / "copy.osm.bz2"
    shutil.copy(sample_osm, osm)
    before = osm.read_bytes()
    for alg, params, match in (
        ("roads", {"OSM": str(osm), "OUTPUT": str(osm)}, "is the OpenStreetMap input"),
        ("roads", {"OSM": str(osm), "OUTPUT": str(tmp_path / "r.shp")}, r"must be a GeoPackage file \(.gpkg\)"),
    ):
        fb = feedback_factory()
        with pytest.raises(QgsProcessingException, match=match) as excinfo:
            processing.run(f"zebra_crossings:{alg}", params, feedback=fb)
        assert "\n" not in str(excinfo.value) and fb.progress == [], (alg, fb.progress)
    assert osm.read_bytes() == before and not (tmp_path / "r.shp").exists()


def test_verify_into_the_input_geopackage_adds_its_layer_and_keeps_the_others(
        qgis_app, roads_gpkg, tmp_path, feedback_factory):
    """A verify output naming a new layer of the GeoPackage its inputs come from adds that layer
    (with the crossings style) and keeps roads, blocks... (the file was replaced by the one layer);
    naming the input layer itself is refused; blocks and roads in degrees are verified in UTM."""
    import shutil

    import processing
    from qgis.core import QgsProcessingException

    out, _ = roads_gpkg
    shared = tmp_path / "shared.gpkg"
    shutil.copy(out, shared)
    before = gpkg_layers(shared)
    params = {"INPUT": f"{shared}|layername=osm_crossings", "BLOCKS": f"{shared}|layername=blocks",
              "ROADS": f"{shared}|layername=roads"}
    fb = feedback_factory()
    res = processing.run("zebra_crossings:verify", {**params, "OUTPUT": f"{shared}|layername=verified"}, feedback=fb)
    assert fb.progress == sorted(fb.progress) and max(fb.progress) == 100 and len(fb.progress) > 100  # per crossing
    after = gpkg_layers(shared)
    assert after["verified"] == 262 == res["N_CROSSINGS"]
    assert {k: v for k, v in after.items() if k in before and k not in ("layer_styles", "run_info")} == {
        k: v for k, v in before.items() if k not in ("layer_styles", "run_info")}
    with sqlite3.connect(shared) as con:
        styled = {r[0] for r in con.execute("SELECT f_table_name FROM layer_styles")}
        described = dict(con.execute("SELECT table_name, description FROM gpkg_contents").fetchall())
    assert {"verified", "roads", "blocks"} <= styled
    # the added layer says what it holds and whose data (the ODbL's attribution), like the others
    assert "location rule" in described["verified"] and "© OpenStreetMap contributors" in described["verified"]
    assert run_info(shared)["verified:tool"] == "qgis:zebra_crossings:verify"
    with pytest.raises(QgsProcessingException, match="output layer 'blocks' of shared.gpkg is the city blocks layer"):
        processing.run("zebra_crossings:verify", {**params, "OUTPUT": f"{shared}|layername=blocks"},
                       feedback=feedback_factory())
    assert gpkg_layers(shared)["blocks"] == before["blocks"]
    # blocks and roads in EPSG:4326 (a detect output's): reprojected, the same verdicts
    deg = tmp_path / "deg.gpkg"
    for name in ("blocks", "roads"):
        read(str(shared), name).to_crs(4326).to_file(deg, layer=name)
    fb = feedback_factory()
    res_deg = processing.run("zebra_crossings:verify", {
        "INPUT": f"{shared}|layername=osm_crossings", "BLOCKS": f"{deg}|layername=blocks",
        "ROADS": f"{deg}|layername=roads", "OUTPUT": str(tmp_path / "v_deg.gpkg")}, feedback=fb)
    assert any("The blocks are in WGS 84; verifying in WGS 84 / UTM zone 31N" in i for i in fb.infos), fb.infos
    assert abs(res_deg["N_VALID"] - res["N_VALID"]) <= 2, (res_deg["N_VALID"], res["N_VALID"])


def test_library_warnings_reach_the_processing_log(qgis_app, sample_osm, sample_ortho, tmp_path, feedback_factory):
    """A 0.5 m orthophoto: the library's coarse-imagery warning is a Processing warning (it went
    to the console only)."""
    import processing
    import rasterio
    from rasterio.enums import Resampling

    coarse = tmp_path / "coarse.tif"
    with rasterio.open(sample_ortho) as ds:
        f = 5
        data = ds.read(out_shape=(ds.count, ds.height // f, ds.width // f), resampling=Resampling.average)
        prof = ds.profile | {"width": ds.width // f, "height": ds.height // f,
                             "transform": ds.transform * ds.transform.scale(f, f)}
        for k in ("blockxsize", "blockysize", "tiled"):
            prof.pop(k, None)
    with rasterio.open(coarse, "w", **prof) as out:
        out.write(data)
    fb = feedback_factory()
    processing.run("zebra_crossings:detect", {"OSM": sample_osm, "IMAGERY": str(coarse),
                                              "OUTPUT": str(tmp_path / "c.gpkg")}, feedback=fb)
    assert any("0.50 m per pixel" in w and "not resolved" in w for w in fb.warnings), fb.warnings
    assert fb.progress == sorted(fb.progress) and fb.progress[-1] == 100
    # libraries' deprecation notices stay out of the user's log; each warning once
    assert not any("matmul" in w or "Deprecat" in w for w in fb.warnings), fb.warnings
    assert len(fb.warnings) == len(set(fb.warnings))


def test_stray_file_system_errors_become_one_line(qgis_app):
    from qgis.core import QgsProcessingException
    from zebra_crossings.feedback import library_errors

    with pytest.raises(QgsProcessingException, match=r"^Permission denied \(/x/o\.gpkg\); check the path"):
        with library_errors():
            raise PermissionError(13, "Permission denied", "/x/o.gpkg")


def test_missing_library_explains_how_to_install(
    qgis_app, tmp_path, feedback_factory, monkeypatch, sample_osm
):
    import processing
    from qgis.core import QgsProcessingException
    from zebra_crossings.deps import zebra_gis_error

    assert zebra_gis_error() is None
    # sys.modules[name] = None makes "import name" raise ImportError (documented Python behaviour)
    for mod in [m for m in sys.modules if m == "zebra_gis" or m.startswith("zebra_gis.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "zebra_gis", None)
    message = zebra_gis_error()
    assert "pip install" in message and "zebra_gis" in message
    assert "/usr/bin/python3" in message  # Linux: QGIS's Python
    fb = feedback_factory()
    with pytest.raises(QgsProcessingException, match="pip install"):
        processing.run(
            "zebra_crossings:roads",
            {"OSM": sample_osm, "OUTPUT": str(tmp_path / "x.gpkg")},
            feedback=fb,
        )
    assert not (tmp_path / "x.gpkg").exists()


# --- verify -------------------------------------------------------------------------------------


def test_verify_with_osm_and_with_block_layers_agree(roads_gpkg, sample_osm, tmp_path):
    import processing

    from zebra_gis.verify import verify_location

    out, _ = roads_gpkg
    crossings_uri = f"{out}|layername=osm_crossings"
    via_osm = processing.run(
        "zebra_crossings:verify",
        {"INPUT": crossings_uri, "OSM": sample_osm, "OUTPUT": str(tmp_path / "v1.gpkg")},
    )
    via_layers = processing.run(
        "zebra_crossings:verify",
        {
            "INPUT": crossings_uri,
            "BLOCKS": f"{out}|layername=blocks",
            "ROADS": f"{out}|layername=roads",
            "OUTPUT": str(tmp_path / "v2.gpkg"),
        },
    )
    a = read(str(tmp_path / "v1.gpkg"), "crossings")
    b = read(str(tmp_path / "v2.gpkg"), "crossings")
    assert via_osm["OUTPUT"] == f"{tmp_path / 'v1.gpkg'}|layername=crossings"
    assert len(a) == len(b) == 262 == via_osm["N_CROSSINGS"]
    for col in ("loc_valid", "on_street", "block_a", "block_b", "n_blocks_near"):
        assert col in a.columns and col in b.columns, col
    assert a["loc_valid"].dtype == bool
    # same answer as the library on the same inputs
    lib = verify_location(
        read(out, "osm_crossings"), blocks=read(out, "blocks"), roads=read(out, "roads")
    )
    assert (b["loc_valid"].to_numpy() == lib["loc_valid"].to_numpy()).all()
    assert (b["n_blocks_near"].to_numpy() == lib["n_blocks_near"].to_numpy()).all()
    assert int(b["loc_valid"].sum()) == via_layers["N_VALID"]
    # the road model read from the OSM file around the crossings is (nearly) the same model
    agree = (a["loc_valid"].to_numpy() == b["loc_valid"].to_numpy()).mean()
    assert agree > 0.9
    # mapped crossings are real: most of them lie on a street between two blocks
    assert 0.3 < via_layers["N_VALID"] / 262 <= 1.0
    valid = b[b["loc_valid"]]
    assert valid["on_street"].all()


def test_verify_names_the_osm_way_and_street_of_each_crossing_as_the_library(roads_gpkg, sample_osm, tmp_path):
    """verify gives each crossing the osm_way_id and road_name of the OSM way it lies on, of its
    segment's ways, as detect (the library's verify path) does: it called verify_location and wrote
    neither. Segment 146 joins Rue des Vertus, Rue au Maire and Rue Volta (its name: Rue Volta); its
    five OSM crossing nodes lie on three ways."""
    import processing

    from zebra_gis.roads import ways_at

    out, _ = roads_gpkg
    crossings_uri = f"{out}|layername=osm_crossings"
    roads = read(out, "roads")
    results = {}
    for how, params in (("layers", {"BLOCKS": f"{out}|layername=blocks", "ROADS": f"{out}|layername=roads"}),
                        ("osm", {"OSM": sample_osm})):
        processing.run("zebra_crossings:verify",
                       {"INPUT": crossings_uri, **params, "OUTPUT": str(tmp_path / f"{how}.gpkg")})
        v = read(str(tmp_path / f"{how}.gpkg"), "crossings")
        assert len(v) == 262 and {"osm_way_id", "road_name"} <= set(v.columns), how
        assert (v["osm_way_id"] >= 0).sum() == 262 and (v["road_name"] != "").sum() == 262, how
        assert v["road_name"].nunique() == 53, how
        way, name = ways_at(roads, v["road_edge_id"].to_numpy(), v.geometry)  # the library's own
        assert (v["osm_way_id"].to_numpy() == way).all() and (v["road_name"].to_numpy() == name).all(), how
        results[how] = v
    assert (results["layers"]["osm_way_id"] == results["osm"]["osm_way_id"]).all()
    on_146 = results["layers"][results["layers"]["road_edge_id"] == 146].sort_values("osm_id")
    assert on_146["osm_id"].tolist() == [602488249, 708000015, 3889454158, 5526534271, 5526534272]
    assert on_146["osm_way_id"].tolist() == [26443111, 26443114, 26443111, 4574306, 26443114]
    assert on_146["road_name"].tolist() == ["Rue des Vertus", "Rue Volta", "Rue des Vertus", "Rue au Maire",
                                            "Rue Volta"]
    # the segment's own name would be wrong for three of the 262
    seg_name = results["layers"]["road_edge_id"].map(roads.set_index("edge_id")["name"])
    assert (results["layers"]["road_name"] != seg_name).sum() == 3


def test_verify_with_the_osm_file_builds_the_streets_asked_for(qgis_app, roads_gpkg, sample_osm, tmp_path):
    """verify's road model from the OSM file takes the Streets choice of detect and roads (NETWORK):
    it always built public streets only, so a detection run with service roads could not be checked
    against the same model. The sample's 262 OSM crossings: 249 location-valid on public streets,
    256 with service roads (168 roads, 49 blocks)."""
    import processing
    from qgis.core import QgsApplication

    out, _ = roads_gpkg
    registry = QgsApplication.processingRegistry()
    mine = registry.algorithmById("zebra_crossings:verify").parameterDefinition("NETWORK")
    roads = registry.algorithmById("zebra_crossings:roads").parameterDefinition("NETWORK")
    assert mine is not None and mine.options() == roads.options() and mine.defaultValue() == roads.defaultValue() == 0
    n_valid = {}
    for network in (0, 1):
        target = tmp_path / f"v{network}.gpkg"
        res = processing.run("zebra_crossings:verify", {"INPUT": f"{out}|layername=osm_crossings", "OSM": sample_osm,
                                                        "NETWORK": network, "OUTPUT": str(target)})
        n_valid[network] = res["N_VALID"]
        assert res["N_CROSSINGS"] == 262
        assert run_info(str(target))["network"] == ("drive", "drive_service")[network]
    assert n_valid == {0: 249, 1: 256}


def test_verify_needs_osm_or_both_layers(roads_gpkg, tmp_path, feedback_factory):
    import processing
    from qgis.core import QgsProcessingException

    out, _ = roads_gpkg
    fb = feedback_factory()
    with pytest.raises(QgsProcessingException, match="OpenStreetMap file, or both"):
        processing.run(
            "zebra_crossings:verify",
            {
                "INPUT": f"{out}|layername=osm_crossings",
                "BLOCKS": f"{out}|layername=blocks",
                "OUTPUT": str(tmp_path / "v.gpkg"),
            },
            feedback=fb,
        )


# --- orientation --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def crossing_tif(tmp_path_factory):
    """A GeoTIFF (UTM 31N, 10 cm/px) with one synthetic zebra crossing of known stripe angle."""
    from affine import Affine
    from conftest import ROOT
    from pyproj import Transformer

    from zebra_gis.imagery.geotiff import write_geotiff

    sys.path.insert(0, str(ROOT))
    from benchmarks._crossing_patterns import CrossingSpec, render_crossing

    spec = CrossingSpec(
        stripe_angle_deg=35.0,
        gsd=0.1,
        n_stripes=8,
        stripe_width_m=0.5,
        gap_m=0.6,
        stripe_length_m=4.0,
        size_m=40.0,
    )
    img, info = render_crossing(spec, "clean", seed=5)
    x0, y0 = Transformer.from_crs(4326, 32631, always_xy=True).transform(2.36, 48.86)
    t = Affine(0.1, 0, x0, 0, -0.1, y0)
    path = tmp_path_factory.mktemp("ori") / "crossing.tif"
    write_geotiff(path, img, t, "EPSG:32631", cog=False, overviews=False)
    cx, cy = t @ info["center_px"]
    return str(path), spec, (cx, cy)


def _memory_layer(kind, crs, fields, rows):
    """A QGIS memory layer ``kind`` ('Point', 'LineString') with (attrs, wkt) rows."""
    from qgis.core import QgsFeature, QgsGeometry, QgsVectorLayer

    spec = "&".join(f"field={n}:{t}" for n, t in fields)
    lyr = QgsVectorLayer(f"{kind}?crs={crs}&{spec}", "mem", "memory")
    feats = []
    for attrs, wkt in rows:
        f = QgsFeature(lyr.fields())
        f.setAttributes(list(attrs))
        f.setGeometry(QgsGeometry.fromWkt(wkt))
        feats.append(f)
    assert lyr.dataProvider().addFeatures(feats)[0]
    return lyr


def test_orientation_of_a_memory_layer_matches_the_painted_stripes(
    qgis_app, crossing_tif, tmp_path
):
    import math

    import processing
    from pyproj import Proj, Transformer

    from benchmarks._crossing_patterns import angle_error

    path, spec, (cx, cy) = crossing_tif
    lon, lat = Transformer.from_crs(32631, 4326, always_xy=True).transform(cx, cy)
    conv = Proj("EPSG:32631").get_factors(lon, lat).meridian_convergence
    expected_walk = (spec.crossing_angle_deg + conv) % 180
    expected_stripe = (spec.stripe_angle_deg + conv) % 180
    # a crossing point in WGS84 (the raster is UTM) and one far outside the imagery
    points = _memory_layer(
        "Point",
        "EPSG:4326",
        [("name", "string")],
        [(["a"], f"POINT({lon} {lat})"), (["far"], "POINT(2.5 48.9)")],
    )
    ux, uy = (
        math.sin(math.radians(spec.stripe_angle_deg)),
        math.cos(math.radians(spec.stripe_angle_deg)),
    )
    road = f"LINESTRING({cx - 30 * ux} {cy - 30 * uy}, {cx + 30 * ux} {cy + 30 * uy})"
    roads = _memory_layer(
        "LineString", "EPSG:32631", [("bearing_deg", "double")], [([expected_stripe - 4.0], road)]
    )
    out = str(tmp_path / "oriented.gpkg")
    res = processing.run(
        "zebra_crossings:orientation",
        {"INPUT": points, "IMAGERY": path, "ROADS": roads, "OUTPUT": out},
    )
    assert res["OUTPUT"] == f"{out}|layername=crossings"
    got = read(out, "crossings")
    assert list(got["name"]) == ["a", "far"]
    assert got.crs.to_epsg() == 4326  # the input's CRS is kept
    for col in (
        "crossing_bearing_deg",
        "stripe_bearing_deg",
        "road_bearing_deg",
        "skew_deg",
        "band_measured",
        "orientation_confidence",
        "stripe_count",
        "stripe_period_m",
    ):
        assert col in got.columns, col
    a = got.iloc[0]
    assert angle_error(a.crossing_bearing_deg, expected_walk) < 1.0
    assert angle_error(a.stripe_bearing_deg, expected_stripe) < 1.0
    # road attributes: as the library gives them for the same crossing and road
    import geopandas as gpd
    from shapely import wkt as shapely_wkt

    from zebra_gis.orientation import orient_crossings

    lib = orient_crossings(
        gpd.GeoDataFrame(
            {"name": ["a"]}, geometry=[shapely_wkt.loads(f"POINT({lon} {lat})")], crs=4326
        ),
        path,
        roads=gpd.GeoDataFrame(
            {"bearing_deg": [expected_stripe - 4.0]}, geometry=[shapely_wkt.loads(road)], crs=32631
        ),
    ).iloc[0]
    assert a.road_bearing_deg == pytest.approx(lib.road_bearing_deg, abs=1e-6)
    assert a.skew_deg == pytest.approx(lib.skew_deg, abs=1e-6)
    assert abs(a.skew_deg) < 5.0
    assert a.stripe_count == 8
    assert a.stripe_period_m == pytest.approx(1.1, abs=0.1)
    assert math.isnan(got.iloc[1].crossing_bearing_deg)  # outside the imagery: empty, not a failure
    assert "footprint_diff_deg" in got.columns and got["footprint_diff_deg"].isna().all()  # points: no footprint
    del points, roads


def test_orientation_of_crossing_nodes_and_ways_in_one_layer_warns_of_nothing(qgis_app, crossing_tif, tmp_path):
    """The osm_crossings layer of roads and detect holds crossing nodes and crossing ways (QGIS
    reports it as points): the plugin's temporary copy was a point layer, and GDAL warned "A
    geometry of type LINESTRING is inserted into layer crossings of geometry type POINT". The
    copy now takes any geometry; the output is the library's for the same features."""
    import math

    import geopandas as gpd
    import processing
    from osgeo import gdal
    from qgis.core import QgsVectorLayer, QgsWkbTypes
    from shapely.geometry import LineString, Point

    from benchmarks._crossing_patterns import angle_error
    from zebra_gis.orientation import orient_crossings

    path, spec, (cx, cy) = crossing_tif
    ux, uy = math.sin(math.radians(spec.crossing_angle_deg)), math.cos(math.radians(spec.crossing_angle_deg))
    mixed = gpd.GeoDataFrame(
        {"osm_id": [1, 2]},
        geometry=[Point(cx, cy), LineString([(cx - 3 * ux, cy - 3 * uy), (cx + 3 * ux, cy + 3 * uy)])],
        crs=32631)
    gpkg = tmp_path / "mixed.gpkg"
    mixed.to_file(gpkg, layer="osm_crossings")
    layer = QgsVectorLayer(f"{gpkg}|layername=osm_crossings", "osm_crossings", "ogr")
    assert layer.wkbType() == QgsWkbTypes.Point and layer.featureCount() == 2  # what QGIS makes of it
    said = []
    gdal.PushErrorHandler(lambda cls, no, msg: said.append(msg))
    try:
        res = processing.run("zebra_crossings:orientation", {"INPUT": f"{gpkg}|layername=osm_crossings",
                                                             "IMAGERY": path, "OUTPUT": str(tmp_path / "o.gpkg")})
    finally:
        gdal.PopErrorHandler()
    assert not [m for m in said if "inserted into layer" in m], said
    got = gpd.read_file(res["OUTPUT"].split("|")[0], layer="crossings")
    assert list(got.geom_type) == ["Point", "LineString"] and list(got["osm_id"]) == [1, 2]
    assert got.geometry.geom_equals_exact(mixed.geometry, 1e-6).all()
    lib = orient_crossings(mixed, path)
    for col in ("crossing_bearing_deg", "stripe_bearing_deg", "stripe_count", "stripe_period_m"):
        assert list(got[col]) == pytest.approx(list(lib[col]), abs=1e-6), col
    lon, lat = gpd.GeoSeries([Point(cx, cy)], crs=32631).to_crs(4326).iloc[0].coords[0]
    from pyproj import Proj

    walk = (spec.crossing_angle_deg + Proj("EPSG:32631").get_factors(lon, lat).meridian_convergence) % 180
    assert angle_error(got.crossing_bearing_deg.iloc[0], walk) < 1.0


# --- detect -------------------------------------------------------------------------------------


def test_detect_on_the_sample_writes_every_layer_like_the_library(
    project, sample_osm, sample_ortho, shipped_models, tmp_path
):
    import processing

    from zebra_gis.pipeline import CROSSING_COLUMNS, LAYER_ORDER, detect_crossings

    out = str(tmp_path / "detect.gpkg")
    res = processing.runAndLoadResults(
        "zebra_crossings:detect",
        {
            "OSM": sample_osm,
            "IMAGERY": sample_ortho,
            "MODE": 0,
            "CLS_THRESHOLD": 0.5,
            "OUTPUT": out,
        },
    )
    counts = gpkg_layers(out)
    lib = detect_crossings(
        osm=sample_osm, imagery=sample_ortho, mode="intersections", cls_threshold=0.5
    )
    for name in LAYER_ORDER:
        assert counts[name] == len(lib.layers[name]), name
    crossings = read(out, "crossings")
    assert len(crossings) == res["N_CROSSINGS"] > 0
    assert int(crossings["verified"].sum()) == res["N_VERIFIED"]
    assert set(CROSSING_COLUMNS) <= set(crossings.columns)
    # one chip per intersection of the sample inside the orthophoto
    assert counts["chips"] == len(lib.layers["chips"]) >= 30
    assert counts["blocks"] > 10 and counts["roads"] == 149
    # every layer is in the project, named after its table, with its stored style
    loaded = {lyr.name(): lyr for lyr in project.mapLayers().values()}
    assert sorted(loaded) == sorted(LAYER_ORDER)
    for name, lyr in loaded.items():
        assert lyr.featureCount() == counts[name], name
    assert res["OUTPUT_LAYERS"] == [f"{out}|layername={n}" for n in lib.layers]
    # the OSM margin's default (300 m around the orthophoto) reaches the library, as from the CLI
    with sqlite3.connect(out) as con:
        info = dict(con.execute("SELECT key, value FROM run_info").fetchall())
    assert lib.run_info["osm_bbox"] is not None
    assert json.loads(info["osm_bbox"]) == pytest.approx(lib.run_info["osm_bbox"], abs=1e-9)


@pytest.mark.parametrize("whole", [False, True])
def test_detect_osm_whole_file_ignores_the_margin(qgis_app, sample_osm, sample_ortho, shipped_models, tmp_path, whole,
                                                 feedback_factory):
    """OSM_WHOLE_FILE is the CLI's --osm-margin all: the graph and blocks of every way of the file.
    The bar has a quarter per stage: the OSM file, the blocks, the chips, orienting the crossings."""
    import processing

    from zebra_gis.pipeline import detect_crossings

    out = str(tmp_path / "d.gpkg")
    bbox = (2.3595, 48.8615, 2.3615, 48.8630)
    fb = feedback_factory()
    processing.run(
        "zebra_crossings:detect",
        {"OSM": sample_osm, "IMAGERY": sample_ortho, "BBOX": f"{bbox[0]},{bbox[2]},{bbox[1]},{bbox[3]} [EPSG:4326]",
         "MODE": 1, "OSM_MARGIN": 0.0, "OSM_WHOLE_FILE": whole, "OUTPUT": out},
        feedback=fb,
    )
    assert fb.progress == sorted(fb.progress) and max(fb.progress) == 100
    # the chips end at three quarters; the orientation of each crossing moves the last quarter
    n = gpkg_layers(out)["crossings"]
    assert n >= 2 and "orienting crossings" in fb.infos
    assert fb.progress[-n - 1:] == pytest.approx([75 + 25 * k / n for k in range(n + 1)]), fb.progress
    lib = detect_crossings(osm=sample_osm, imagery=sample_ortho, bbox=bbox, mode="corridors",
                           osm_margin_m=None if whole else 0.0)
    counts = gpkg_layers(out)
    assert counts["roads"] == len(lib.layers["roads"])
    assert counts["blocks"] == len(lib.layers["blocks"])
    if whole:
        assert counts["roads"] == 149  # every road of the sample file
        assert run_info(out)["osm_bbox"] is None
    else:
        assert counts["roads"] < 149
        assert json.loads(run_info(out)["osm_bbox"]) == pytest.approx(list(bbox), abs=1e-6)


def test_detect_needs_imagery(qgis_app, sample_osm, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException, match="orthophoto raster layer or an XYZ"):
        processing.run(
            "zebra_crossings:detect", {"OSM": sample_osm, "OUTPUT": str(tmp_path / "d.gpkg")}
        )
    assert not (tmp_path / "d.gpkg").exists()


def test_verify_result_is_loaded_as_the_named_gpkg_layer(project, roads_gpkg, tmp_path):
    import processing

    out, _ = roads_gpkg
    target = str(tmp_path / "loaded.gpkg")
    processing.runAndLoadResults(
        "zebra_crossings:verify",
        {
            "INPUT": f"{out}|layername=osm_crossings",
            "BLOCKS": f"{out}|layername=blocks",
            "ROADS": f"{out}|layername=roads",
            "OUTPUT": target,
        },
    )
    layers = list(project.mapLayers().values())
    assert len(layers) == 1
    lyr = layers[0]
    assert lyr.source().endswith("loaded.gpkg|layername=crossings")
    assert lyr.featureCount() == 262
    assert "loc_valid" in lyr.fields().names()


def test_orientation_of_the_sample_footprints_matches_the_library_and_the_truth(
    qgis_app, sample_ortho, tmp_path
):
    import numpy as np
    import processing
    from conftest import ROOT

    from zebra_gis.orientation import orient_crossings

    labels = str(ROOT / "sample_data" / "paris_sample_labels.gpkg")
    truth = read(labels, "crossings")
    out = str(tmp_path / "sample_oriented.gpkg")
    processing.run(
        "zebra_crossings:orientation",
        {"INPUT": f"{labels}|layername=crossings", "IMAGERY": sample_ortho, "OUTPUT": out},
    )
    got = read(out, "crossings")
    assert len(got) == len(truth) > 100
    assert list(got["crossing_id"]) == list(truth["crossing_id"])
    assert (got.geom_type == "Polygon").all()
    lib = orient_crossings(truth.drop(columns=["crossing_bearing_deg"]), sample_ortho)
    np.testing.assert_allclose(got["crossing_bearing_deg"], lib["crossing_bearing_deg"], atol=1e-6)
    # the walking bearing against each polygon's axis, as the library gives it (it lacked the field)
    np.testing.assert_allclose(got["footprint_diff_deg"], lib["footprint_diff_deg"], atol=1e-6)
    ok = np.isfinite(got["crossing_bearing_deg"])
    assert np.isfinite(got["footprint_diff_deg"][ok]).all()
    assert ((got["footprint_diff_deg"][ok] >= 0) & (got["footprint_diff_deg"][ok] <= 45)).all()
    err = np.abs((got["crossing_bearing_deg"] - truth["crossing_bearing_deg"] + 90) % 180 - 90)
    assert np.nanmedian(err) < 2.0  # degrees
    assert (err < 10).mean() > 0.5


def test_imagery_from_gdal_and_xyz_layers(qgis_app, sample_ortho):
    from qgis.core import QgsRasterLayer
    from zebra_crossings.qgis_io import imagery_from_layer

    xyz = QgsRasterLayer(
        "type=xyz&url=https://tiles.example.org/%7Bz%7D/%7Bx%7D/%7By%7D.jpg&zmax=19&zmin=0",
        "xyz",
        "wms",
    )
    assert imagery_from_layer(xyz) == "https://tiles.example.org/{z}/{x}/{y}.jpg"
    tif = QgsRasterLayer(sample_ortho, "ortho")
    assert tif.isValid() and imagery_from_layer(tif) == sample_ortho
    # the XYZ layer's own settings reach the tile source (its zmax was dropped: read at zoom 19)
    from zebra_crossings.qgis_io import xyz_layer_options

    retina = QgsRasterLayer("type=xyz&url=https://tiles.example.org/%7Bz%7D/%7Bx%7D/%7By%7D.jpg&zmax=21&zmin=0"
                            "&tilePixelRatio=2&referer=https://maps.example.org/", "retina", "wms")
    assert xyz_layer_options(xyz) == {"max_zoom": 19}
    assert xyz_layer_options(retina) == {"max_zoom": 21, "tile_size": 512,
                                         "headers": {"Referer": "https://maps.example.org/"}}
    assert xyz_layer_options(tif) == {}
    del xyz, tif, retina


def test_export_osm_writes_the_review_file_the_library_writes(qgis_app, sample_osm, sample_ortho, tmp_path,
                                                              feedback_factory):
    """The mapper's JOSM file from QGIS (it needed the command line): the same file as
    write_osm_review, a synthetic run refused unless allowed, in one line."""
    import bz2
    import re

    import processing
    from qgis.core import QgsProcessingException

    from zebra_gis.export.osm import write_osm_review
    from zebra_gis.pipeline import detect_crossings, write_result

    stamped = tmp_path / "stamped.osm"  # the sample's objects with metadata, as an extract has it
    xml = bz2.decompress(open(sample_osm, "rb").read()).decode()
    stamped.write_text(re.sub(r'(<(?:node|way|relation) id="-?\d+")', r'\1 timestamp="2024-05-01T10:00:00Z"', xml))
    gpkg = tmp_path / "d.gpkg"
    write_result(detect_crossings(osm=sample_osm, imagery=sample_ortho, bbox=(2.3595, 48.8615, 2.3625, 48.8635)), gpkg)
    params = {"INPUT": str(gpkg), "OSM": str(stamped), "OUTPUT": str(tmp_path / "qgis.osm")}
    with pytest.raises(QgsProcessingException, match="synth") as ei:
        processing.run("zebra_crossings:export_osm", params)
    assert "\n" not in str(ei.value) and "Traceback" not in str(ei.value)
    assert "or tick 'Allow a run on synthetic imagery' (ALLOW_SYNTHETIC) to test" in str(ei.value), str(ei.value)
    fb = feedback_factory()
    res = processing.run("zebra_crossings:export_osm", {**params, "ALLOW_SYNTHETIC": True}, feedback=fb)
    want = write_osm_review(gpkg, tmp_path / "lib.osm", osm=stamped, allow_synthetic=True)
    assert (res["N_NEW"], res["N_TAGGED"], res["N_MARKED"]) == (want["nodes_new"], want["nodes_tagged"],
                                                                want["nodes_marked"])
    assert res["N_MARKED"] >= 3 and res["OUTPUT_FILE"] == str(tmp_path / "qgis.osm")
    drop = re.compile(r"<!--.*?-->", re.S)  # the header names the output's own path
    assert drop.sub("", (tmp_path / "qgis.osm").read_text()) == drop.sub("", (tmp_path / "lib.osm").read_text())
    assert fb.progress[-1] == 100 and any("open " in i and "JOSM" in i for i in fb.infos)


def _export_inputs(tmp_path, sample_osm):
    """A stamped copy of the sample's OSM file (object versions and timestamps, as an extract with
    metadata has them) and a detection GeoPackage of three verified crossings OSM lacks, each in
    the middle of a road segment of that file (write_osm_review's inputs, without a detection run)."""
    import bz2
    import re
    from pathlib import Path

    import geopandas as gpd
    from shapely.geometry import Point

    from zebra_gis.export.gpkg import write_geopackage
    from zebra_gis.export.osm import read_road_ways

    stamped = tmp_path / "stamped.osm"
    xml = bz2.decompress(Path(sample_osm).read_bytes()).decode()
    stamped.write_text(re.sub(r'(<(?:node|way|relation) id="-?\d+")', r'\1 timestamp="2024-05-01T10:00:00Z"', xml))
    ways = read_road_ways(stamped)
    points = []
    for wid in sorted(ways.ways)[:: max(1, len(ways.ways) // 3)][:3]:
        a, b = (ways.nodes[n] for n in ways.ways[wid][0][:2])
        points.append(Point((a[0] + b[0]) / 2, (a[1] + b[1]) / 2))
    gpkg = tmp_path / "det.gpkg"
    write_geopackage(gpkg, {"crossings": gpd.GeoDataFrame(
        {"verified": [True] * 3, "osm_status": ["new"] * 3, "crossing_bearing_deg": [0.0] * 3},
        geometry=points, crs=4326)}, run_info={"osm": str(stamped)})
    return gpkg, stamped


def test_export_osm_moves_through_every_stage_with_nothing_to_place(qgis_app, sample_osm, tmp_path,
                                                                    feedback_factory):
    """With no crossing to place (none verified and new) the bar still passes each stage in its
    third: the library left out "placing the crossings", so "writing the review file" took the
    second third (the bar stopped at 2/3 and jumped to 100 % at the end, and the log went from
    reading the OSM file to writing the review file)."""
    import geopandas as gpd
    import processing

    from zebra_gis.export.gpkg import write_geopackage

    gpkg, stamped = _export_inputs(tmp_path, sample_osm)
    cr = gpd.read_file(gpkg, layer="crossings")
    cr["verified"] = False
    empty = tmp_path / "none.gpkg"
    write_geopackage(empty, {"crossings": cr}, run_info={"osm": str(stamped)})
    fb = feedback_factory()
    bar_at: dict[str, float] = {}  # the bar when each line reaches the log
    push = fb.pushInfo
    fb.pushInfo = lambda info: (bar_at.setdefault(info, fb.progress[-1] if fb.progress else 0.0), push(info))
    res = processing.run("zebra_crossings:export_osm", {"INPUT": str(empty), "OUTPUT": str(tmp_path / "r.osm")},
                         feedback=fb)
    assert res["N_NEW"] == res["N_TAGGED"] == res["N_MARKED"] == 0
    stages = ["reading the OSM file", "placing the crossings on the roads", "writing the review file"]
    assert [i for i in fb.infos if i in stages] == stages
    assert fb.progress == sorted(fb.progress) and fb.progress[-1] == 100
    # each stage's text as the bar enters its third (writing came at 1/3 before)
    assert [bar_at[m] for m in stages] == pytest.approx([0, 100 / 3, 200 / 3]), bar_at
    assert any(abs(p - 200 / 3) < 1e-6 for p in fb.progress)


def test_export_osm_shows_its_progress_and_can_be_cancelled(qgis_app, sample_osm, tmp_path, feedback_factory):
    """*export_osm* moves the bar through the library's stages (reading the OSM file, placing the
    crossings, writing the file) and Cancel stops it: no review file, an existing one left as it
    was, no temporary file (it had no progress hook: the bar jumped from 0 to 100 and Cancel was
    ignored until the file was written)."""
    import processing
    from qgis.core import QgsProcessingException

    gpkg, _stamped = _export_inputs(tmp_path, sample_osm)
    out = tmp_path / "review.osm"
    fb = feedback_factory()
    res = processing.run("zebra_crossings:export_osm", {"INPUT": str(gpkg), "OUTPUT": str(out)}, feedback=fb)
    assert res["N_NEW"] + res["N_TAGGED"] == 3 and out.exists()
    stages = ["reading the OSM file", "placing the crossings on the roads", "writing the review file"]
    assert [i for i in fb.infos if i in stages] == stages
    assert fb.progress == sorted(fb.progress) and fb.progress[-1] == 100
    # a third of the bar per stage: the OSM file read, each crossing placed
    assert any(abs(p - 100 / 3) < 0.5 for p in fb.progress) and any(33.4 < p < 66.6 for p in fb.progress)
    for cancel, stage in (({"cancel_after_first_progress": True}, stages[0]),
                          ({"cancel_on_message": stages[1]}, stages[1]),
                          ({"cancel_on_message": stages[2]}, stages[2])):  # the last chance: nothing written yet
        for existing in (False, True):
            target = tmp_path / "cancelled.osm"
            if existing:
                target.write_bytes(b"<!-- the mapper's own file -->")
            fb = feedback_factory(**cancel)
            with pytest.raises(QgsProcessingException, match=f"^Cancelled: cancelled during: {stage}$"):
                processing.run("zebra_crossings:export_osm", {"INPUT": str(gpkg), "OUTPUT": str(target)},
                               feedback=fb)
            assert fb.isCanceled()
            if not existing:
                assert not target.exists()
            else:
                assert target.read_bytes() == b"<!-- the mapper's own file -->"
                target.unlink()
            assert sorted(p.name for p in tmp_path.iterdir()) == ["det.gpkg", "review.osm", "stamped.osm"]


#: (algorithm, parameter, command, option's parameter name, zebra_gis.ranges name): the numeric
#: parameters a Processing algorithm shares with its zebra-gis command
SHARED_NUMBERS = [
    ("detect", "SCORE_THRESHOLD", "detect", "score_threshold", "SCORE_THRESHOLD"),
    ("detect", "CLS_THRESHOLD", "detect", "cls_threshold", "CLS_THRESHOLD"),
    ("detect", "OSM_MARGIN", "detect", "osm_margin", "OSM_MARGIN_M"),
    ("detect", "THREADS", "detect", "threads", "THREADS"),
    ("roads", "TOLERANCE", "roads", "tolerance", "TOLERANCE_M"),
    ("export_osm", "MAX_DIST", "export-osm", "max_dist_m", "MAX_DIST_M"),
]
#: numeric parameters of algorithms without a command of their own (verify, orientation)
QGIS_ONLY_NUMBERS = {("verify", "WIDTH_FACTOR"), ("verify", "MIN_RADIUS"), ("verify", "MIN_BLOCKS")}


def test_numeric_parameters_have_the_command_lines_bounds_and_defaults(qgis_app, sample_osm, sample_ortho, tmp_path):
    """Each number a Processing algorithm shares with its command takes the same minimum, maximum
    and default (zebra_gis.ranges); they differed: SCORE_THRESHOLD 0.01-1 (--score-threshold: above
    0, below 1), TOLERANCE from 0.01 (above 0), OSM_MARGIN to 99999 (below 100000). QGIS's bounds
    are inclusive: a value on an open bound is refused in one line naming the parameter."""
    import click
    import processing
    from qgis.core import QgsApplication, QgsProcessingException, QgsProcessingParameterNumber

    from zebra_gis import ranges
    from zebra_gis.cli import main

    registry = QgsApplication.processingRegistry()
    numbers = {(alg, p.name()) for alg in ALGORITHMS
               for p in registry.algorithmById(f"zebra_crossings:{alg}").parameterDefinitions()
               if isinstance(p, QgsProcessingParameterNumber)}
    assert numbers == {(a, p) for a, p, *_ in SHARED_NUMBERS} | QGIS_ONLY_NUMBERS  # every one compared
    for alg, name, command, option, range_name in SHARED_NUMBERS:
        p = registry.algorithmById(f"zebra_crossings:{alg}").parameterDefinition(name)
        o = next(o for o in main.commands[command].params if o.name == option)
        r = getattr(ranges, range_name)
        cli_default = float(o.default) if isinstance(o.default, str) else o.default
        if isinstance(o.type, click.FloatRange | click.IntRange):  # (--osm-margin is text: metres or 'all')
            assert (o.type.min, o.type.max) == (r.low, r.high), (command, option)
        assert (p.minimum(), p.maximum(), p.defaultValue()) == (r.low, r.high, cli_default), (alg, name)
        assert (p.dataType() == QgsProcessingParameterNumber.Integer) == r.integer, (alg, name)
    # without zebra_gis the provider still loads, each parameter with the range's default (repeated
    # in the plugin: QGIS refused a parameter without one before the message explaining the install)
    hidden = {m: sys.modules.pop(m) for m in list(sys.modules) if m == "zebra_gis" or m.startswith("zebra_gis.")}
    sys.modules["zebra_gis"] = None
    try:
        for alg, name, _command, _option, range_name in SHARED_NUMBERS:
            instance = registry.algorithmById(f"zebra_crossings:{alg}").create()  # (initAlgorithm again)
            default = instance.parameterDefinition(name).defaultValue()
            assert default == getattr(ranges, range_name).default, (alg, name)
    finally:
        del sys.modules["zebra_gis"]
        sys.modules.update(hidden)
    params = {"OSM": sample_osm, "IMAGERY": sample_ortho, "OUTPUT": str(tmp_path / "d.gpkg")}
    for extra, message in (({"SCORE_THRESHOLD": 0.0}, r"^SCORE_THRESHOLD=0 must be a number > 0 and <= 1$"),
                           ({"OSM_MARGIN": 100000.0}, r"^OSM_MARGIN=100000 must be a number >= 0 and < 100000$")):
        with pytest.raises(QgsProcessingException, match=message):
            processing.run("zebra_crossings:detect", {**params, **extra})
    assert not (tmp_path / "d.gpkg").exists()


#: (algorithm, enum parameter, the plugin's values of its choices (module, name), command, option's
#: parameter name): the choices a Processing algorithm shares with its zebra-gis command
SHARED_CHOICES = [
    ("detect", "MODE", ("detect", "MODES"), "detect", "mode"),
    ("detect", "LOCATION_RULE", ("detect", "LOCATION_RULES"), "detect", "location_rule"),
    ("detect", "ORIENTATION", ("orientation", "METHODS"), "detect", "orientation_method"),
    ("detect", "NETWORK", ("base", "NETWORKS"), "detect", "network"),
    ("roads", "NETWORK", ("base", "NETWORKS"), "roads", "network"),
]
#: choice options of the commands without a Processing parameter: detect's --rule (verified is
#: always both checks), --tta, --tile-size (an XYZ layer's tile pixel ratio)
CLI_ONLY_CHOICES = {("detect", "rule"), ("detect", "tta"), ("detect", "tile_size")}
#: enum parameters of algorithms without a command of their own
QGIS_ONLY_CHOICES = {("orientation", "METHOD"), ("verify", "RULE"), ("verify", "NETWORK")}


def test_choice_parameters_offer_the_command_lines_choices_with_its_default(qgis_app):
    """Each choice an algorithm shares with its command offers the command's values in its order,
    the command's default first chosen; detect had no LOCATION_RULE (--location-rule sides/paper:
    the paper's Algorithm 1 alone was out of QGIS's reach) nor ORIENTATION (--orientation)."""
    import importlib

    import click
    from qgis.core import QgsApplication, QgsProcessingParameterEnum

    from zebra_gis.cli import main

    registry = QgsApplication.processingRegistry()
    enums = {(alg, p.name()) for alg in ALGORITHMS
             for p in registry.algorithmById(f"zebra_crossings:{alg}").parameterDefinitions()
             if isinstance(p, QgsProcessingParameterEnum)}
    assert enums == {(a, p) for a, p, *_ in SHARED_CHOICES} | QGIS_ONLY_CHOICES  # every one compared
    choices = {(c, o.name) for c in {c for *_, c, _ in SHARED_CHOICES}
               for o in main.commands[c].params if isinstance(o.type, click.Choice)}
    assert choices == {(c, o) for *_, c, o in SHARED_CHOICES} | CLI_ONLY_CHOICES
    for alg, name, (module, values), command, option in SHARED_CHOICES:
        p = registry.algorithmById(f"zebra_crossings:{alg}").parameterDefinition(name)
        values = getattr(importlib.import_module(f"zebra_crossings.algorithms.{module}"), values)
        o = next(o for o in main.commands[command].params if o.name == option)
        assert list(values) == list(o.type.choices), (alg, name)
        assert len(p.options()) == len(values), (alg, name)
        assert values[p.defaultValue()] == o.default, (alg, name)
        assert not p.allowMultiple() and p.help(), (alg, name)


#: W,E,S,N around the sample's intersection 2: 4 detections, 2 of them accepted by loc_rule
#: both_sides (one block on both sides of the street)
BOTH_SIDES_BBOX = "2.3565,2.3572,48.8655,48.8660 [EPSG:4326]"


def test_detect_location_rule_paper_and_linescan_are_the_papers_method(qgis_app, sample_osm, sample_ortho,
                                                                     shipped_models, tmp_path):
    """LOCATION_RULE 1 is the command line's --location-rule paper: of the 4 detections at the
    sample's intersection 2 the 2 accepted by both_sides are no longer location-valid. With
    ORIENTATION 1 (--orientation linescan) it is the paper's whole method."""
    import processing

    params = {"OSM": sample_osm, "IMAGERY": sample_ortho, "BBOX": BOTH_SIDES_BBOX}
    got = {}
    for value, rule, method in ((None, "sides", "default"), (1, "paper", "linescan")):
        out = str(tmp_path / f"{rule}.gpkg")
        extra = {} if value is None else {"LOCATION_RULE": value, "ORIENTATION": value}
        res = processing.run("zebra_crossings:detect", {**params, **extra, "OUTPUT": out})
        assert (run_info(out)["location_rule"], run_info(out)["orientation_method"]) == (rule, method)
        c = read(out, "crossings")
        assert method in set(c["orientation_method"]) <= {method, "road"}  # (road: no stripes seen)
        got[rule] = (res["N_CROSSINGS"], res["N_VERIFIED"], int(c["loc_valid"].sum()),
                     sorted(r for r in c["loc_rule"] if isinstance(r, str) and r))
    assert got["sides"] == (4, 4, 4, ["both_sides", "both_sides", "two_blocks", "two_blocks"])
    assert got["paper"] == (4, 2, 2, ["two_blocks", "two_blocks"])


def test_detect_records_a_relative_imagery_path_as_absolute(qgis_app, sample_osm, sample_ortho, shipped_models,
                                                           tmp_path, monkeypatch):
    """IMAGERY given relative to the working folder (qgis_process run ... IMAGERY=hel.tif): each
    crossing's source_image is the file's absolute path, as run_info's imagery; it was the name as
    typed ('paris_sample_ortho.tif'), meaningless from another folder."""
    import os

    import processing

    monkeypatch.chdir(os.path.dirname(sample_ortho))
    out = str(tmp_path / "rel.gpkg")
    res = processing.run("zebra_crossings:detect", {"OSM": sample_osm, "IMAGERY": os.path.basename(sample_ortho),
                                                    "BBOX": BOTH_SIDES_BBOX, "OUTPUT": out})
    c = read(out, "crossings")
    assert res["N_CROSSINGS"] == len(c) == 4
    assert set(c["source_image"]) == {sample_ortho}
    assert run_info(out)["imagery"] == sample_ortho


def test_only_plain_relative_file_paths_are_made_absolute(qgis_app, sample_ortho, tmp_path, monkeypatch):
    """GDAL connection strings, /vsi paths, URLs, XYZ templates and missing files stay as given."""
    import os

    from zebra_crossings.qgis_io import absolute_file_path

    monkeypatch.chdir(os.path.dirname(sample_ortho))
    name = os.path.basename(sample_ortho)
    assert absolute_file_path(name) == sample_ortho
    assert absolute_file_path(f"./{name}") == sample_ortho
    assert absolute_file_path(sample_ortho) == sample_ortho
    assert absolute_file_path(".") == os.path.dirname(sample_ortho)  # a folder (of tiles)
    for kept in (f"GPKG:{name}:ortho", f'NETCDF:"{name}":band', f"/vsizip/{name}.zip/{name}", f"/vsicurl/https://x.org/{name}",
                 "https://tiles.example.org/{z}/{x}/{y}.png", "tiles/{z}/{x}/{y}.png", "missing.tif", "", None):
        assert absolute_file_path(kept) == kept, kept


# --- OSM from Overpass --------------------------------------------------------------------------


@pytest.fixture()
def overpass_server(monkeypatch, tmp_path):
    """A loopback Overpass answering with the sample clip (with the metadata ``out meta`` gives)."""
    import bz2
    import re

    from conftest import ROOT, SAMPLE_OSM

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    sys.path.insert(0, str(ROOT / "tests"))
    from tileserver import TileServer

    xml = bz2.decompress(SAMPLE_OSM.read_bytes()).decode()
    xml = re.sub(r'(<(?:node|way|relation) id="\d+")', r'\1 timestamp="2024-05-01T10:00:00Z" uid="1" user="m"', xml)
    with TileServer() as srv:
        srv.route("/api/interpreter", xml, content_type="application/osm3s+xml")
        yield srv


def test_roads_and_detect_from_overpass_instead_of_a_file(qgis_app, overpass_server, sample_osm, tmp_path,
                                                           feedback_factory):
    """OVERPASS downloads the area of interest once (roads: the same road model as the file's);
    detect without an area takes the orthophoto raster's extent grown by the OSM margin."""
    import re
    from urllib.parse import unquote_plus

    import processing
    import rasterio
    import rasterio.warp
    from conftest import SAMPLE_ORTHO
    from qgis.core import QgsProcessingException
    from rasterio.windows import Window

    from zebra_gis.roads import road_model_from_file

    url = overpass_server.url + "/api/interpreter"
    bbox = (2.3595, 48.8615, 2.3625, 48.8635)
    extent = f"{bbox[0]},{bbox[2]},{bbox[1]},{bbox[3]} [EPSG:4326]"
    out = str(tmp_path / "r.gpkg")
    processing.run("zebra_crossings:roads", {"OVERPASS": True, "OVERPASS_URL": url, "BBOX": extent, "OUTPUT": out},
                   feedback=feedback_factory())
    (cached,) = (tmp_path / "xdg" / "zebra_gis" / "overpass").glob("osm_*.osm")
    want = road_model_from_file(cached, bbox=bbox)
    counts = gpkg_layers(out)
    for name in ROAD_LAYERS:
        assert counts[name] == len(getattr(want, name)), name
    assert counts["roads"] > 10 and run_info(out)["osm"] == str(cached)
    assert len(overpass_server.requests_for("/api/interpreter")) == 1
    processing.run("zebra_crossings:roads", {"OVERPASS": True, "OVERPASS_URL": url, "BBOX": extent,
                                             "OUTPUT": str(tmp_path / "r2.gpkg")})
    assert len(overpass_server.requests_for("/api/interpreter")) == 1  # the cache answered
    # every wrong combination is one line naming the parameters
    for params, message in (
        ({}, r"Give an OpenStreetMap file \(OSM\), or tick 'Download"),
        ({"OVERPASS": True}, r"needs an area of interest \(BBOX\)"),
        ({"OVERPASS": True, "BBOX": extent, "OSM": sample_osm}, "not both"),
    ):
        with pytest.raises(QgsProcessingException, match=message):
            processing.run("zebra_crossings:roads", {**params, "OVERPASS_URL": url, "OUTPUT": str(tmp_path / "x.gpkg")})
    assert not (tmp_path / "x.gpkg").exists()
    # detect: no area given, a small orthophoto: its extent and the 50 m margin are downloaded
    small = tmp_path / "small.tif"
    with rasterio.open(SAMPLE_ORTHO) as ds:
        win = Window(600, 600, 1200, 900)
        profile = {**ds.profile, "width": 1200, "height": 900, "transform": ds.window_transform(win)}
        with rasterio.open(small, "w", **profile) as dst:
            dst.write(ds.read(window=win))
        w, s, e, n = rasterio.warp.transform_bounds(ds.crs, "EPSG:4326", *rasterio.windows.bounds(win, ds.transform))
    overpass_server.reset_log()
    det = str(tmp_path / "d.gpkg")
    res = processing.run("zebra_crossings:detect", {"OVERPASS": True, "OVERPASS_URL": url, "IMAGERY": str(small),
                                                    "OSM_MARGIN": 50.0, "OUTPUT": det})
    (post,) = overpass_server.requests_for("/api/interpreter")
    query = unquote_plus(overpass_server.bodies[overpass_server.log.index(post)].decode())
    qs, qw, qn, qe = (float(v) for v in re.search(r'way\["highway"\]\(([^)]+)\)', query).group(1).split(","))
    assert (s - qs) * 111_200 == pytest.approx(50, rel=0.03) and (qn - n) * 111_200 == pytest.approx(50, rel=0.03)
    assert qw < w < e < qe
    assert res["N_CROSSINGS"] >= 1 and "zebra_gis/overpass/osm_" in run_info(det)["osm"]


def test_the_crossing_arrow_points_along_the_true_walking_bearing_on_any_map(qgis_app):
    """The style rotated the arrow by the true bearing as a screen angle: on an EPSG:4326 map at
    Paris a 45 degree crossing was drawn at 45 instead of 56.7 (a degree of longitude is shorter
    there), 11.7 degrees off its footprint; on a UTM map off by the grid convergence."""
    import math

    from conftest import ROOT
    from pyproj import Transformer
    from qgis.core import (
        QgsCoordinateReferenceSystem,
        QgsExpressionContext,
        QgsExpressionContextUtils,
        QgsFeature,
        QgsGeometry,
        QgsMapSettings,
        QgsPointXY,
        QgsSymbolLayer,
        QgsVectorLayer,
    )

    layer = QgsVectorLayer("Point?crs=EPSG:4326&field=crossing_bearing_deg:double&field=status:string", "c", "memory")
    _, ok = layer.loadNamedStyle(str(ROOT / "zebra_gis" / "styles" / "crossings.qml"))
    assert ok
    arrow = layer.renderer().symbol().symbolLayer(1)  # the arrow over the status circle
    prop = arrow.dataDefinedProperties().property(QgsSymbolLayer.PropertyAngle)
    lon, lat = 2.36, 48.86
    f = QgsFeature(layer.fields())
    f.setGeometry(QgsGeometry.fromPointXY(QgsPointXY(lon, lat)))

    def drawn(bearing, map_crs):
        f["crossing_bearing_deg"] = bearing
        ms = QgsMapSettings()
        ms.setDestinationCrs(QgsCoordinateReferenceSystem(map_crs))
        ctx = QgsExpressionContext()
        ctx.appendScopes([QgsExpressionContextUtils.globalScope(), QgsExpressionContextUtils.mapSettingsScope(ms),
                          QgsExpressionContextUtils.layerScope(layer)])
        ctx.setFeature(f)
        value, ok = prop.valueAsDouble(ctx, -999.0)
        assert ok
        return value % 360

    for bearing in (0.0, 45.0, 120.0):
        b = math.radians(bearing)
        want_4326 = math.degrees(math.atan2(math.sin(b) / math.cos(math.radians(lat)), math.cos(b))) % 360
        assert drawn(bearing, "EPSG:4326") == pytest.approx(want_4326, abs=0.05)
        # UTM 31N: the grid bearing, the true one minus the convergence (about 0.5 degrees here)
        to_utm = Transformer.from_crs(4326, 32631, always_xy=True)
        x0, y0 = to_utm.transform(lon, lat)
        x1, y1 = to_utm.transform(lon + math.sin(b) * 1e-5 / math.cos(math.radians(lat)), lat + math.cos(b) * 1e-5)
        want_utm = math.degrees(math.atan2(x1 - x0, y1 - y0)) % 360
        assert drawn(bearing, "EPSG:32631") == pytest.approx(want_utm, abs=0.05)
        assert abs(want_utm - bearing) > 0.3  # the convergence the field alone ignored
    assert drawn(45.0, "EPSG:4326") == pytest.approx(56.7, abs=0.1)


# --- models, batch and locale (a QGIS power user's review, thirty-third session) ------------------


def test_each_result_layer_is_an_output_a_model_can_chain(qgis_app, roads_gpkg, tmp_path):
    """A model could hand on only the bare GeoPackage (which opens its first layer: roads for the
    road model, so verify got lines as blocks); each layer is now an output of its own."""
    import processing
    from qgis.core import (
        QgsApplication,
        QgsProcessing,
        QgsProcessingOutputVectorLayer,
        QgsVectorLayer,
    )

    out, res = roads_gpkg
    alg = QgsApplication.processingRegistry().algorithmById("zebra_crossings:roads")
    kinds = {o.name(): o.dataType() for o in alg.outputDefinitions() if isinstance(o, QgsProcessingOutputVectorLayer)}
    assert kinds == {"ROADS": QgsProcessing.TypeVectorLine, "INTERSECTIONS": QgsProcessing.TypeVectorPoint,
                     "BLOCKS": QgsProcessing.TypeVectorPolygon, "OSM_CROSSINGS": QgsProcessing.TypeVectorPoint}
    for name in ROAD_LAYERS:
        assert res[name.upper()] == f"{out}|layername={name}"
    assert QgsVectorLayer(res["BLOCKS"], "b", "ogr").geometryType() == 2  # polygons
    detect = QgsApplication.processingRegistry().algorithmById("zebra_crossings:detect")
    from zebra_gis.pipeline import LAYER_ORDER

    assert [o.name() for o in detect.outputDefinitions() if isinstance(o, QgsProcessingOutputVectorLayer)] == [
        n.upper() for n in LAYER_ORDER]
    # the chain of a model: the road model's layers straight into verify
    v = processing.run("zebra_crossings:verify", {"INPUT": res["OSM_CROSSINGS"], "BLOCKS": res["BLOCKS"],
                                                  "ROADS": res["ROADS"], "OUTPUT": str(tmp_path / "v.gpkg")})
    assert v["N_CROSSINGS"] == 262 and 0.3 < v["N_VALID"] / 262 <= 1.0


def test_an_optional_threshold_typed_with_a_decimal_comma_is_refused(qgis_app, sample_osm, sample_ortho, tmp_path,
                                                                     feedback_factory):
    """QGIS passes any text for an optional number and parameterAsDouble read "0,95" (a German or
    French decimal comma) as 0.0: every detection was verified, silently."""
    import processing
    from qgis.core import QgsProcessingException

    for value in ("0,95", "abc", "1_0"):
        with pytest.raises(QgsProcessingException, match=rf"CLS_THRESHOLD: '{value}' is not a number; write it "
                                                         "with a decimal point"):
            processing.run("zebra_crossings:detect", {"OSM": sample_osm, "IMAGERY": sample_ortho,
                                                      "CLS_THRESHOLD": value, "OUTPUT": str(tmp_path / "d.gpkg")},
                           feedback=feedback_factory())
    assert not (tmp_path / "d.gpkg").exists()


def test_an_extent_in_metres_without_its_crs_is_named(qgis_app, sample_osm, tmp_path, feedback_factory):
    """Metres typed without [EPSG:...] (no project CRS) were read as degrees and called a wrong order."""
    import processing
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException, match="looks like projected coordinates .metres., but no CRS came "
                                                     "with it.*add the CRS"):
        processing.run("zebra_crossings:roads", {"OSM": sample_osm, "BBOX": "452900,453300,5412200,5412600",
                                                 "OUTPUT": str(tmp_path / "r.gpkg")}, feedback=feedback_factory())


def test_a_raster_given_its_crs_in_qgis_is_used_with_it(qgis_app, sample_ortho, tmp_path, feedback_factory):
    """A file without CRS whose layer was given one in Layer Properties was refused ("has a
    position but no CRS"); the plugin hands the library a VRT carrying the layer's CRS. A raster
    table of a GeoPackage (GPKG:file:table) is imagery too (it was "does not exist")."""
    from osgeo import gdal
    from qgis.core import QgsCoordinateReferenceSystem, QgsRasterLayer
    from zebra_crossings.qgis_io import imagery_from_layer

    from zebra_gis.imagery.geotiff import open_imagery

    nocrs = str(tmp_path / "nocrs.tif")  # a plain TIFF and its world file: a position, no CRS
    gdal.Translate(nocrs, sample_ortho, creationOptions=["PROFILE=BASELINE", "TFW=YES"])
    for aux in tmp_path.glob("nocrs.tif.aux.xml"):
        aux.unlink()
    ds = gdal.Open(nocrs)
    assert ds.GetSpatialRef() is None and ds.GetGeoTransform(can_return_null=True) is not None
    ds = None
    layer = QgsRasterLayer(nocrs, "ortho")
    layer.setCrs(QgsCoordinateReferenceSystem("EPSG:32631"))
    fb = feedback_factory()
    path = imagery_from_layer(layer, fb)
    assert path.endswith(".vrt") and any("using the layer's EPSG:32631" in m for m in fb.infos)
    with open_imagery(path) as src, open_imagery(sample_ortho) as ref:
        assert src.crs == ref.crs and src.bounds_lonlat() == pytest.approx(ref.bounds_lonlat(), abs=1e-9)
    assert imagery_from_layer(QgsRasterLayer(sample_ortho, "o")) == sample_ortho  # a CRS of its own: as it is
    gpkg = str(tmp_path / "o.gpkg")
    gdal.Translate(gpkg, sample_ortho, format="GPKG", creationOptions=["RASTER_TABLE=luftbild", "TILE_FORMAT=PNG"])
    layer = QgsRasterLayer(f"GPKG:{gpkg}:luftbild", "g")
    assert layer.isValid()
    with open_imagery(imagery_from_layer(layer)) as src:
        assert src.crs.to_epsg() == 32631


def test_verifying_detect_layers_in_degrees_warns_about_nothing_the_user_chose(
        qgis_app, roads_gpkg, tmp_path, feedback_factory):
    """detect's layers are in EPSG:4326; the plugin moves the blocks to UTM and the library then
    warned on every run about reprojecting the roads and crossings ("pass it in that CRS")."""
    import processing

    out, _ = roads_gpkg
    deg = {}
    for name in ("osm_crossings", "blocks", "roads"):
        r = processing.run("native:reprojectlayer", {"INPUT": f"{out}|layername={name}",
                                                     "TARGET_CRS": "EPSG:4326", "OUTPUT": str(tmp_path / f"{name}.gpkg")})
        deg[name] = r["OUTPUT"]
    fb = feedback_factory()
    res = processing.run("zebra_crossings:verify", {"INPUT": deg["osm_crossings"], "BLOCKS": deg["blocks"],
                                                    "ROADS": deg["roads"], "OUTPUT": str(tmp_path / "v.gpkg")},
                         feedback=fb)
    said = " ".join(fb.infos + fb.warnings)
    assert "reprojecting" not in said and "pass it in that CRS" not in said, said
    assert read(str(tmp_path / "v.gpkg"), "crossings").crs.to_epsg() == 4326  # the crossings' own CRS
    assert res["N_CROSSINGS"] == 262 and 0.3 < res["N_VALID"] / 262 <= 1.0


# --- input layers without a usable CRS ----------------------------------------------------------


def test_a_crossing_layer_without_a_crs_is_named_with_the_fix(roads_gpkg, sample_osm, sample_ortho, tmp_path):
    """A layer with no CRS (a shapefile without .prj, a memory layer without crs=) or with metres
    under EPSG:4326 (QGIS's default for such a file) is refused with one line naming the layer,
    before any work; it failed deep in the library ("utm_crs_for needs finite lon/lat",
    "bbox (-180.0, 5412128.0, 180.0, 90.0) is not in degrees", or a GeoPackage write error
    advising to "check the layer's column types")."""
    import processing
    from qgis.core import QgsProcessingException, QgsProject, QgsVectorFileWriter, QgsVectorLayer

    out_gpkg, _ = roads_gpkg
    utm = [([i], f"POINT({x} {y})") for i, (x, y) in enumerate([(453052.2, 5412385.9), (453100.0, 5412400.0)])]
    no_crs = _memory_layer("Point", "", [("id", "integer")], utm)
    assert not no_crs.crs().isValid()
    in_degrees = _memory_layer("Point", "EPSG:4326", [("id", "integer")], utm)
    shp = str(tmp_path / "no_prj.shp")
    opts = QgsVectorFileWriter.SaveVectorOptions()
    opts.driverName = "ESRI Shapefile"
    QgsVectorFileWriter.writeAsVectorFormatV3(no_crs, shp, QgsProject.instance().transformContext(), opts)
    assert QgsVectorLayer(shp, "shp", "ogr").featureCount() == 2
    assert not QgsVectorLayer(shp, "shp", "ogr").crs().isValid()
    blocks, roads = f"{out_gpkg}|layername=blocks", f"{out_gpkg}|layername=roads"
    runs = {
        "orientation": {"IMAGERY": sample_ortho},
        "verify": {"BLOCKS": blocks, "ROADS": roads},
        "verify (OSM)": {"OSM": sample_osm},
    }
    fix = "assign the CRS its coordinates are in"
    for layer, problem in ((no_crs, "has no CRS"), (shp, "has no CRS"),
                           (in_degrees, r"is in EPSG:4326 \(degrees\) but its coordinates \(453052, 5412386 to "
                                        r"453100, 5412400\) are not degrees")):
        for alg, params in runs.items():
            out = tmp_path / f"{alg.split()[0]}.gpkg"
            with pytest.raises(QgsProcessingException, match=rf"^The crossings layer \(INPUT\) {problem}.*{fix}"):
                processing.run(f"zebra_crossings:{alg.split()[0]}", {"INPUT": layer, **params, "OUTPUT": str(out)})
            assert not out.exists()
    # the blocks layer too (a memory layer without crs= is given EPSG:4326 by QGIS)
    blocks_no_crs = QgsVectorLayer("Polygon?field=block_id:integer", "b", "memory")
    assert blocks_no_crs.dataProvider().addFeatures(list(QgsVectorLayer(blocks, "b", "ogr").getFeatures()))[0]
    with pytest.raises(QgsProcessingException, match=rf"^The blocks layer \(BLOCKS\) is in EPSG:4326 \(degrees\).*{fix}"):
        processing.run("zebra_crossings:verify", {"INPUT": f"{out_gpkg}|layername=osm_crossings",
                                                  "BLOCKS": blocks_no_crs, "ROADS": roads,
                                                  "OUTPUT": str(tmp_path / "v.gpkg")})
    del no_crs, in_degrees, blocks_no_crs


# --- orientation on an XYZ layer ----------------------------------------------------------------


def _cut_xyz_tiles(tif, out_dir, zoom, centre, radius_m=20.0):
    """Warp the GeoTIFF into the Web-Mercator tiles of ``zoom`` within ``radius_m`` of ``centre``
    (lon, lat); PNG files ``out_dir/z/x/y.png``. Returns the number of tiles."""
    import cv2
    import mercantile
    import numpy as np
    import rasterio
    import rasterio.warp
    from affine import Affine
    from rasterio.enums import Resampling

    lon, lat = centre
    d = radius_m / 111_320.0
    n = 0
    with rasterio.open(tif) as ds:
        src = ds.read()
        for t in mercantile.tiles(lon - 1.6 * d, lat - d, lon + 1.6 * d, lat + d, [zoom]):
            b = mercantile.xy_bounds(t)
            dst_t = Affine((b.right - b.left) / 256, 0, b.left, 0, -(b.top - b.bottom) / 256, b.top)
            rgb = np.zeros((3, 256, 256), np.uint8)
            rasterio.warp.reproject(src, rgb, src_transform=ds.transform, src_crs=ds.crs, dst_transform=dst_t,
                                    dst_crs="EPSG:3857", resampling=Resampling.bilinear)
            f = out_dir / str(t.z) / str(t.x) / f"{t.y}.png"
            f.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(f), np.dstack([rgb[2], rgb[1], rgb[0]]))
            n += 1
    return n


def test_orientation_on_an_xyz_layer_uses_its_zmax_and_referer(qgis_app, crossing_tif, tmp_path, monkeypatch):
    """An XYZ tile layer as IMAGERY brings its settings to *orientation* as to *detect*: its zmax
    (the service here has zoom 20 only) and its referer (sent with every tile request). They were
    dropped: the tiles were asked at zoom 19 (404) without a Referer, and no crossing was oriented.
    Its tiles are read at their own resolution (0.098 m at zoom 20 here; *detect* reads tile chips at
    the detector's 0.1 m): the chips were read at 0.1 m, resampling every tile a second time, and the
    stripe counter found 1 stripe of the 8 (the bearing was still within 1°)."""
    import processing
    from conftest import ROOT
    from pyproj import Transformer
    from qgis.core import QgsRasterLayer

    from benchmarks._crossing_patterns import angle_error

    sys.path.insert(0, str(ROOT / "tests"))
    from tileserver import TileServer

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))  # no tile cache shared with other runs
    path, _spec, (cx, cy) = crossing_tif
    lon, lat = Transformer.from_crs(32631, 4326, always_xy=True).transform(cx, cy)
    points = _memory_layer("Point", "EPSG:4326", [("name", "string")], [(["a"], f"POINT({lon} {lat})")])
    ref = processing.run("zebra_crossings:orientation",
                         {"INPUT": points, "IMAGERY": path, "OUTPUT": str(tmp_path / "tif.gpkg")})
    expected = read(ref["OUTPUT"].split("|")[0], "crossings").iloc[0]
    assert expected.crossing_bearing_deg == expected.crossing_bearing_deg  # measured on the GeoTIFF
    tiles = tmp_path / "tiles"
    assert _cut_xyz_tiles(path, tiles, 20, (lon, lat)) >= 4
    with TileServer(tiles) as srv:
        url = srv.template.replace("{", "%7B").replace("}", "%7D")
        layer = QgsRasterLayer(f"type=xyz&url={url}&zmax=20&zmin=0&referer=https://mapper.example/", "xyz", "wms")
        assert layer.isValid()
        res = processing.run("zebra_crossings:orientation",
                             {"INPUT": points, "IMAGERY": layer, "OUTPUT": str(tmp_path / "xyz.gpkg")})
        tile_requests = [(p, h) for _m, p, _t, h in srv.log if p.startswith("/tiles/")]
    got = read(res["OUTPUT"].split("|")[0], "crossings").iloc[0]
    assert tile_requests and all(p.startswith("/tiles/20/") for p, _h in tile_requests)
    assert all(h.get("Referer") == "https://mapper.example/" for _p, h in tile_requests)
    assert angle_error(got.crossing_bearing_deg, expected.crossing_bearing_deg) < 1.0
    assert got.stripe_period_m == pytest.approx(expected.stripe_period_m, abs=0.05)
    from zebra_gis.imagery.xyz import ground_resolution

    assert got.stripe_count == expected.stripe_count == 8
    assert float(run_info(res["OUTPUT"].split("|")[0])["gsd_m"]) == pytest.approx(ground_resolution(20, lat), rel=1e-3)
    assert got.crossing_length_m == pytest.approx(expected.crossing_length_m, abs=0.3)
    del points, layer


def test_verify_of_crossings_outside_the_osm_file_names_the_crossings(qgis_app, sample_osm, tmp_path):
    """Without BBOX the road model is read around the crossings; crossings outside the OSM file
    are said to be so, with the fix (it was the library's "bbox (1.99597, 47.99729, ...) lies
    outside the data ...; choose a bbox inside it", of a bbox the user never gave)."""
    import processing
    from qgis.core import QgsProcessingException

    far = _memory_layer("Point", "EPSG:4326", [("id", "integer")], [([1], "POINT(2.0 48.0)")])
    out = tmp_path / "v.gpkg"
    with pytest.raises(QgsProcessingException) as err:
        processing.run("zebra_crossings:verify", {"INPUT": far, "OSM": sample_osm, "OUTPUT": str(out)})
    assert str(err.value) == (
        "the crossings (INPUT) and 300 m around them (1.99597,47.99729,2.00403,48.00271) lie outside the data "
        "of paris_sample.osm.bz2 (which covers 2.35351,48.85766,2.36774,48.86731); give the OpenStreetMap file "
        "of the crossings' area, or the City blocks and Roads layers (BLOCKS, ROADS)")
    assert not out.exists()
    # an area of interest the user gives keeps the library's message about it
    with pytest.raises(QgsProcessingException, match=r"^bbox \(2\.0, 48\.0, 2\.01, 48\.01\) lies outside the data"):
        processing.run("zebra_crossings:verify", {"INPUT": far, "OSM": sample_osm, "BBOX": "2.0,2.01,48.0,48.01 [EPSG:4326]",
                                                  "OUTPUT": str(out)})
    del far


def test_verify_rule_says_which_rule_accepted_and_can_keep_the_papers_alone(roads_gpkg, tmp_path):
    """verify's default is the library's rule="sides": 45 of the 249 crossings it accepts on the
    sample have fewer than two blocks near (loc_rule both_sides / across_carriageways), which the
    help's "within one road width of at least two distinct city blocks" did not say; RULE=1 keeps
    the paper's Algorithm 1 alone (204 valid, each with two blocks near)."""
    import processing

    out_gpkg, _ = roads_gpkg
    params = {"INPUT": f"{out_gpkg}|layername=osm_crossings", "BLOCKS": f"{out_gpkg}|layername=blocks",
              "ROADS": f"{out_gpkg}|layername=roads"}
    default = processing.run("zebra_crossings:verify", {**params, "OUTPUT": str(tmp_path / "sides.gpkg")})
    paper = processing.run("zebra_crossings:verify", {**params, "RULE": 1, "OUTPUT": str(tmp_path / "paper.gpkg")})
    sides, alg1 = read(str(tmp_path / "sides.gpkg"), "crossings"), read(str(tmp_path / "paper.gpkg"), "crossings")
    assert (default["N_CROSSINGS"], default["N_VALID"], paper["N_VALID"]) == (262, 249, 204)
    assert sides.loc[sides.loc_valid, "loc_rule"].value_counts().to_dict() == {
        "two_blocks": 204, "both_sides": 42, "across_carriageways": 3}
    assert set(alg1.loc[alg1.loc_valid, "loc_rule"]) == {"two_blocks"}
    assert (alg1.loc[alg1.loc_valid, "n_blocks_near"] >= 2).all()
    assert run_info(str(tmp_path / "paper.gpkg"))["rule"] == "paper"


def test_verify_says_which_road_model_it_used_when_given_more(roads_gpkg, sample_osm, tmp_path, feedback_factory):
    """An OSM file beside both layers, or one layer beside the OSM file, is not used: the log says
    so (it was silently ignored: a mapper's edited blocks without roads were never verified against)."""
    import processing

    out_gpkg, _ = roads_gpkg
    crossings = {"INPUT": f"{out_gpkg}|layername=osm_crossings"}
    fb = feedback_factory()
    both = processing.run("zebra_crossings:verify", {**crossings, "OSM": sample_osm, "BLOCKS": f"{out_gpkg}|layername=blocks",
                                                     "ROADS": f"{out_gpkg}|layername=roads",
                                                     "OUTPUT": str(tmp_path / "a.gpkg")}, feedback=fb)
    assert both["N_VALID"] == 249
    assert fb.warnings == ["Both the OpenStreetMap file (OSM) and the City blocks and Roads layers (BLOCKS, ROADS) "
                           "were given: the layers are used, the OSM file is not read."]
    assert not any(i.startswith("reading OSM") for i in fb.infos)
    fb = feedback_factory()
    processing.run("zebra_crossings:verify", {**crossings, "OSM": sample_osm, "BLOCKS": f"{out_gpkg}|layername=blocks",
                                              "OUTPUT": str(tmp_path / "b.gpkg")}, feedback=fb)
    assert fb.warnings == ["City blocks (BLOCKS) given without Roads (ROADS): not used; the road model is built from "
                           "the OpenStreetMap file (OSM). Give both layers to verify against them."]
    assert "reading OSM" in fb.infos


def test_library_messages_name_the_features_by_their_qgis_ids(qgis_app, roads_gpkg, sample_ortho, tmp_path,
                                                              feedback_factory):
    """The library names crossings by their index: the QGIS feature ids (the fid of a GeoPackage
    layer), not their rank among the selected features (it said "(5, 6)" for features 13 and 21)."""
    import processing
    from qgis.core import QgsProcessingFeatureSourceDefinition, QgsProject, QgsVectorLayer

    out_gpkg, _ = roads_gpkg
    layer = QgsVectorLayer(f"{out_gpkg}|layername=osm_crossings", "osm_crossings", "ogr")
    QgsProject.instance().addMapLayer(layer)
    try:
        layer.selectByIds([1, 2, 3, 5, 8, 13, 21])
        fb = feedback_factory()
        res = processing.run("zebra_crossings:orientation", {
            "INPUT": QgsProcessingFeatureSourceDefinition(layer.id(), True), "IMAGERY": sample_ortho,
            "OUTPUT": str(tmp_path / "o.gpkg")}, feedback=fb)
    finally:
        QgsProject.instance().removeMapLayer(layer.id())
    import geopandas as gpd

    got = gpd.read_file(res["OUTPUT"].split("|")[0], layer="crossings", fid_as_index=True)
    assert list(got.index) == [1, 2, 3, 5, 8, 13, 21]  # the output keeps the input's fids
    assert list(got.index[got["crossing_bearing_deg"].isna()]) == [13, 21]
    assert fb.warnings == ["2 of 7 crossings lie where the imagery has no pixel (13, 21): no orientation"]


def test_orientation_of_crossings_off_the_imagery_is_refused(qgis_app, sample_ortho, tmp_path):
    """Crossings of another place than the orthophoto (all 5 km east of it): one line giving both
    extents, and no output; it wrote a layer of empty orientations with a warning only."""
    import processing
    from qgis.core import (
        QgsFeature,
        QgsGeometry,
        QgsPointXY,
        QgsProcessingException,
        QgsVectorLayer,
    )

    layer = QgsVectorLayer("Point?crs=EPSG:32631", "far", "memory")
    feats = []
    for dx in (0.0, 20.0, 40.0):
        f = QgsFeature()
        f.setGeometry(QgsGeometry.fromPointXY(QgsPointXY(453100.0 + 5000.0 + dx, 5412400.0)))
        feats.append(f)
    layer.dataProvider().addFeatures(feats)
    out = tmp_path / "far.gpkg"
    with pytest.raises(QgsProcessingException) as ei:
        processing.run("zebra_crossings:orientation", {"INPUT": layer, "IMAGERY": sample_ortho, "OUTPUT": str(out)})
    msg = str(ei.value)
    assert msg.startswith("none of the 3 crossings lies where the imagery has pixels (the crossings cover lon "), msg
    assert msg.endswith("no orientation; give the orthophoto of the crossings' area"), msg
    assert ", the imagery lon " in msg and "\n" not in msg
    assert not out.exists()
