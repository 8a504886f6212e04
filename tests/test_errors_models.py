"""Bad model files and training options fail with one-line ZebraGisErrors, not tracebacks.

A classifier ONNX given as the detector (or the reverse) is refused when it is loaded; the
averaging refuses a ``--like`` that is no detector; the training entry points check their numeric
options before torch sees them; a text file given as a state file is named as such (PyTorch's
``weights_only`` text is not repeated). Uses the shipped models and tiny files under ``tmp_path``.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from zebra_gis.cli import main
from zebra_gis.detect import Classifier, Detector, load_models
from zebra_gis.errors import (
    CRSError,
    InputFileNotFoundError,
    ModelError,
    OptionError,
    ZebraGisError,
)
from zebra_gis.models.runtime import OnnxModel, model_kind, package_model_path

DETECTOR = package_model_path("detector.onnx")
CLASSIFIER = package_model_path("classifier.onnx")
REPO = Path(__file__).resolve().parents[1]


def cli_error(args: list[str], *phrases: str) -> str:
    """Run the CLI; assert exit status 1 with an ``Error:`` line holding ``phrases``, no traceback."""
    res = CliRunner().invoke(main, [str(a) for a in args])
    assert res.exit_code == 1, res.output
    # an uncaught exception would also give status 1 (CliRunner keeps it in res.exception)
    assert isinstance(res.exception, SystemExit), res.exc_info
    assert "Error:" in res.output and "Traceback" not in res.output, res.output
    for phrase in phrases:
        assert phrase in res.output, res.output
    return res.output


def with_metadata(src: Path, dst: Path, *, drop: tuple[str, ...] = (), **changes) -> Path:
    """A copy of ``src`` whose metadata lacks ``drop`` and has ``changes``."""
    pytest.importorskip("onnx")
    from zebra_gis.training.export import set_metadata

    md = OnnxModel(src, required=()).metadata
    shutil.copy(src, dst)
    set_metadata(dst, {**{k: v for k, v in md.items() if k not in drop}, **changes})
    return dst


@pytest.fixture
def image(tmp_path) -> Path:
    p = tmp_path / "img.png"
    cv2.imwrite(str(p), np.full((96, 96, 3), 110, np.uint8))
    return p


@pytest.fixture
def notes(tmp_path) -> Path:
    """A text file that torch.load fails on with its long ``weights_only`` UnpicklingError."""
    p = tmp_path / "notes.txt"
    p.write_text("crossing notes\nrun b: lr 1e-4\n")
    return p


@pytest.fixture
def synth(tmp_path) -> Path:
    """A tiny synth-patches style folder: 3 grey 256 px patches, one painted crossing each."""
    d = tmp_path / "synth"
    (d / "images").mkdir(parents=True)
    (d / "labels").mkdir()
    for k in range(3):
        img = np.full((256, 256, 3), 90, np.uint8)
        for i in range(6):
            cv2.rectangle(img, (80 + 16 * i, 100), (88 + 16 * i, 160), (235, 235, 235), -1)
        cv2.imwrite(str(d / "images" / f"p{k:06d}.jpg"), img)
        xy = np.array([[80, 100], [176, 100], [176, 160], [80, 160]]) / 256
        (d / "labels" / f"p{k:06d}.txt").write_text("2 " + " ".join(f"{v:.5f}" for v in xy.ravel()) + "\n")
    (d / "orientation.json").write_text(json.dumps({"gsd": 0.1, "images": {}}))
    return d


# ----------------------------------------------------------------------------------------------
# 1. a classifier where a detector is expected, and the reverse


def test_classifier_as_detector_is_refused_when_loaded():
    with pytest.raises(ModelError, match=r"classifier\.onnx is a crossing classifier \(task .*\), not a "
                                         r"detector; pass it as --classifier"):
        Detector(CLASSIFIER)
    with pytest.raises(ModelError, match=r"detector\.onnx is a crossing detector \(task .*\), not a "
                                         r"classifier; pass it as --detector"):
        Classifier(DETECTOR)
    for kw in ({"detector": CLASSIFIER}, {"classifier": DETECTOR}):
        with pytest.raises(ModelError, match="not a"):
            load_models(**kw)
    # the shipped models, as they are
    assert model_kind(Detector(DETECTOR).metadata)[0] == "detector"
    assert model_kind(Classifier(CLASSIFIER).metadata)[0] == "classifier"


def test_load_models_refuses_objects_of_the_other_kind():
    det, cls = Detector(DETECTOR), Classifier(CLASSIFIER)
    with pytest.raises(ModelError, match="crossing classifier, not a detector"):
        load_models(cls, cls)
    with pytest.raises(ModelError, match="crossing detector, not a classifier"):
        load_models(det, det)
    with pytest.raises(OptionError, match="detector=3 is not a model"):
        load_models(3)
    with pytest.raises(OptionError, match="not as a Classifier"):
        Detector(cls)  # type: ignore[arg-type]
    assert load_models(det, cls) == (det, cls)
    assert load_models(det, False) == (det, None)
    assert isinstance(load_models(det, True)[1], Classifier)   # True: the shipped classifier


def test_cli_refuses_swapped_models(image, tmp_path, synth):
    cli_error(["detect-image", image, "--gsd", "0.1", "--detector", CLASSIFIER],
              "is a crossing classifier", "not a detector", "--classifier")
    cli_error(["detect-image", image, "--gsd", "0.1", "--classifier", DETECTOR],
              "is a crossing detector", "not a classifier")
    (tmp_path / "ev" / "images").mkdir(parents=True)
    (tmp_path / "ev" / "labels").mkdir()
    shutil.copy(image, tmp_path / "ev" / "images" / "a.png")
    (tmp_path / "ev" / "labels" / "a.txt").write_text("")
    cli_error(["evaluate", "--images", tmp_path / "ev" / "images", "--labels", tmp_path / "ev" / "labels",
               "--out", tmp_path / "evout", "--detector", CLASSIFIER], "not a detector")
    assert not (tmp_path / "evout").exists()
    # train-classifier --detector: refused before the data are loaded, nothing written
    cli_error(["train-classifier", "--synthetic", synth, "--out", tmp_path / "c.onnx", "--detector", CLASSIFIER],
              "not a detector")
    assert not (tmp_path / "c.onnx").exists()


def test_models_without_a_task_key_are_told_by_their_other_metadata_and_graph(tmp_path):
    det = with_metadata(DETECTOR, tmp_path / "det_notask.onnx", drop=("task",))
    assert Detector(det).gsd == pytest.approx(0.1)                      # still a detector
    with pytest.raises(ModelError, match="crossing detector .architecture 'CrossingSegNet"):
        Classifier(det)
    cls = with_metadata(CLASSIFIER, tmp_path / "cls_notask.onnx", drop=("task",))
    assert Classifier(cls).input_size == 80
    with pytest.raises(ModelError, match="crossing classifier .architecture 'CropClassifier"):
        Detector(cls)
    cls = with_metadata(CLASSIFIER, tmp_path / "cls_classes.onnx", drop=("task", "architecture"))
    with pytest.raises(ModelError, match="crossing classifier .classes"):
        Detector(cls)
    # nothing in the metadata names a kind: the graph does (fixed 80x80 input, one value per crop)
    bare = ("task", "architecture", "classes")
    cls = with_metadata(CLASSIFIER, tmp_path / "cls_bare.onnx", drop=bare, architecture="x", classes={})
    with pytest.raises(ModelError, match="fixed size 80x80 px.*not a detector"):
        Detector(cls)
    det = with_metadata(DETECTOR, tmp_path / "det_bare.onnx", drop=bare, architecture="x", classes={},
                        crop_size_m=16.0)
    with pytest.raises(ModelError, match="not one probability per crop"):
        Classifier(det)
    assert Detector(det).model.metadata["architecture"] == "x"        # a detector of another origin


def test_unusable_metadata_values_are_model_errors(tmp_path):
    # a model from a stranger (a security review): stride 1e9 raised IndexError in the tiling,
    # gsd_m 1e-6 made detect resample a chip to 13.8 PiB
    cases = (("score_threshold", "high"), ("gsd_m", 0), ("stride", 0), ("input_size", [0, 0]), ("stride", 1e9),
             ("gsd_m", 1e-6), ("gsd_m", 50.0), ("tile_size", 1e7), ("single_tile_max", 1e9),
             ("input_size", [1_000_000, 1_000_000]), ("tile_size", 8))  # (below the stride: tiles of 0 px)
    for k, (key, value) in enumerate(cases):
        bad = with_metadata(DETECTOR, tmp_path / f"bad_{k}.onnx", **{key: value})
        with pytest.raises(ModelError, match=f"metadata {key}="):
            Detector(bad)
    bad = with_metadata(CLASSIFIER, tmp_path / "bad_cls.onnx", gsd_m=1e-6)
    with pytest.raises(ModelError, match=r"metadata gsd_m=1e-06, not a ground sampling distance from 0.01 to 5"):
        Classifier(bad)


@pytest.mark.parametrize("key, value", [("mask_threshold", 7), ("score_threshold", 1e9), ("score_threshold", -1),
                                        ("score_threshold_verified", 1.5)])
def test_probability_thresholds_outside_0_1_are_model_errors_not_silently_no_detections(tmp_path, key, value):
    """Found by mutation fuzzing: a detector declaring mask_threshold=7 (or score_threshold=1e9)
    loaded and found 0 crossings in a synthetic patch where the shipped one finds 1, with no error; the
    thresholds are probabilities, so a value outside [0, 1] is a ModelError naming the key."""
    img = np.full((64, 64, 3), 90, np.uint8)
    bad = with_metadata(DETECTOR, tmp_path / "bad.onnx", **{key: value})
    with pytest.raises(ModelError, match=rf"metadata {key}={value!r}, not a usable number \(from 0 to 1\)"):
        Detector(bad)
    cv2.imwrite(str(tmp_path / "x.png"), img)
    cli_error(["detect-image", tmp_path / "x.png", "--gsd", "0.1", "--detector", bad], f"metadata {key}=")
    cls = with_metadata(CLASSIFIER, tmp_path / "bad_cls.onnx", score_threshold=5)
    with pytest.raises(ModelError, match=r"metadata score_threshold=5, not a usable number \(from 0 to 1\)"):
        Classifier(cls)


OLD_DETECTORS = {"d6bf669": "1.3.2", "7e37d32": "1.3.1", "5a1d552": "1.3.0", "a37135f": "1.4.0",
                 "4e03e08": "1.1.0"}


def test_detectors_of_earlier_releases_still_load_as_detectors(tmp_path):
    """The detector.onnx files of 1.1.0 and 1.3.x/1.4.0 in the git history load as detectors (and
    are refused as classifiers); state_from_onnx reads them back, also 1.1.0 whose architecture
    names no out_stride."""
    for commit, version in OLD_DETECTORS.items():
        try:
            blob = subprocess.run(["git", "show", f"{commit}:zebra_gis/models/detector.onnx"], cwd=REPO,
                                  capture_output=True, check=True, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            pytest.skip("no git history of the shipped models here")
        path = tmp_path / f"detector_{version}.onnx"
        path.write_bytes(blob)
        det = Detector(path)
        assert det.version == version
        assert det.probability(np.full((64, 64, 3), 100, np.uint8)).shape == (64, 64)
        with pytest.raises(ModelError, match="is a crossing detector"):
            Classifier(path)
        pytest.importorskip("torch")
        from zebra_gis.training.nets import state_from_onnx

        assert state_from_onnx(path)[1:] == ((16, 32, 48, 64), 4)


# ----------------------------------------------------------------------------------------------
# 2. average-detectors --like


def test_average_detectors_refuses_a_like_that_is_not_a_detector(tmp_path):
    pytest.importorskip("torch")
    from zebra_gis.training.detector import average_detectors

    out = tmp_path / "x.onnx"
    with pytest.raises(ModelError, match=r"--like: classifier\.onnx is a crossing classifier .*not a detector; "
                                         r"give the detector \.onnx of one of the averaged runs as --like"):
        average_detectors([DETECTOR, DETECTOR], out=out, like=CLASSIFIER)
    with pytest.raises(InputFileNotFoundError, match="--like .*no such file"):
        average_detectors([DETECTOR, DETECTOR], out=out, like=tmp_path / "none.onnx")
    narrow = with_metadata(DETECTOR, tmp_path / "narrow.onnx",
                           architecture="CrossingSegNet(width=[8, 16, 24, 32], out_stride=4) plain-conv U-Net")
    with pytest.raises(ModelError, match=r"--like narrow\.onnx is a detector of width \[8, 16, 24, 32\]"):
        average_detectors([DETECTOR, DETECTOR], out=out, like=narrow)
    cli_error(["average-detectors", DETECTOR, DETECTOR, "--like", CLASSIFIER, "--out", out],
              "--like", "not a detector")
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# 3. numeric options of the training entry points


DETECTOR_BAD_OPTIONS = [
    ({"width": (0, 0, 0, 0)}, "width="), ({"width": (16, 32, 48)}, "width="),
    ({"lr": -1}, "lr=-1"), ({"lr": 0}, "lr=0"), ({"lr": float("nan")}, "lr=nan"),
    ({"epochs": 0}, "epochs=0"), ({"batch_size": 0}, "batch_size=0"), ({"model_gsd": 0}, "model_gsd=0"),
    ({"crop": 96.5}, "crop=96.5"), ({"max_steps": 0}, "max_steps=0"), ({"threads": 0}, "threads=0"),
    ({"val_every": 0}, "val_every=0"), ({"val_fraction": 1.0}, "val_fraction=1"), ({"tta": 3}, "tta=3"),
    ({"score_threshold": 1.5}, "score_threshold=1.5"), ({"max_images": 0}, "max_images=0"),
    ({"crop": 5000}, "crop=5000"),  # its input_size would be refused when the model is loaded
]


@pytest.mark.parametrize(("bad", "phrase"), DETECTOR_BAD_OPTIONS, ids=[p for _, p in DETECTOR_BAD_OPTIONS])
def test_train_detector_checks_numeric_options_first(tmp_path, bad, phrase):
    pytest.importorskip("torch")
    from zebra_gis.training.detector import train_detector

    out = tmp_path / "x.onnx"
    # the synthetic folder does not exist: the options are checked before any data is read
    with pytest.raises(OptionError, match=phrase.replace(".", r"\.")) as err:
        train_detector(out=out, synthetic=[tmp_path / "not-read"], **bad)
    assert isinstance(err.value, ZebraGisError) and isinstance(err.value, ValueError)
    assert "\n" not in str(err.value)
    assert not out.exists()


CLASSIFIER_BAD_OPTIONS = [
    ({"width": (16, 0, 48, 64)}, "width="), ({"lr": 0}, "lr=0"), ({"epochs": 0}, "epochs=0"),
    ({"batch_size": 0}, "batch_size=0"), ({"model_gsd": -0.2}, "model_gsd=-0.2"),
    ({"crop_size_m": 0.5}, "crop_size_m=0.5"), ({"max_steps": 0}, "max_steps=0"), ({"threads": 0}, "threads=0"),
    ({"hard_negative_weight": "x"}, "hard_negative_weight"), ({"hard_negative_weight": 0}, "hard_negative_weight=0"),
    ({"crop_size_m": 64, "model_gsd": 0.01}, "more than the 4096 px a model may take"),
]


@pytest.mark.parametrize(("bad", "phrase"), CLASSIFIER_BAD_OPTIONS, ids=[p for _, p in CLASSIFIER_BAD_OPTIONS])
def test_train_classifier_checks_numeric_options_first(tmp_path, bad, phrase):
    pytest.importorskip("torch")
    from zebra_gis.training.classifier import train_classifier

    with pytest.raises(OptionError, match=phrase.replace(".", r"\.")):
        train_classifier(out=tmp_path / "x.onnx", synthetic=[tmp_path / "not-read"], **bad)
    assert not (tmp_path / "x.onnx").exists()


def test_average_detectors_checks_its_options_first(tmp_path):
    pytest.importorskip("torch")
    from zebra_gis.training.detector import average_detectors

    out = tmp_path / "x.onnx"
    with pytest.raises(OptionError, match=r"at least two detectors to average, got 1; give \.pt files of "
                                          r"train-detector --save-state or detector \.onnx files"):
        average_detectors([DETECTOR], out=out, like=DETECTOR)
    with pytest.raises(OptionError, match="width="):
        average_detectors([DETECTOR, DETECTOR], out=out, like=DETECTOR, width=(0, 32, 48, 64))
    with pytest.raises(OptionError, match="score_threshold=1.5"):
        average_detectors([DETECTOR, DETECTOR], out=out, like=DETECTOR, score_threshold=1.5)
    assert not out.exists()


def test_cli_training_options(tmp_path, synth):
    out = tmp_path / "x.onnx"
    base = ["train-detector", "--synthetic", synth, "--out", out, "--epochs", "1", "--max-steps", "1",
            "--batch-size", "2", "--crop", "96"]
    cli_error([*base, "--width", "0,0,0,0"], "width=[0, 0, 0, 0]", "--width 16,32,48,64")
    short = CliRunner().invoke(main, [str(a) for a in [*base, "--width", "16,32"]])
    assert short.exit_code == 2 and "--width needs four integers" in short.output
    cli_error([*base, "--lr", "-1"], "lr=-1", "--lr")
    cli_error([*base, "--lr", "0"], "lr=0", "> 0")
    assert not out.exists()


# ----------------------------------------------------------------------------------------------
# 4. a text file (or another pickle) as a state file


STATE_MSG = "is not a detector state file (.pt from --save-state) or detector .onnx"


def test_text_file_as_init_is_named_as_such(tmp_path, notes):
    pytest.importorskip("torch")
    import torch

    from zebra_gis.training.detector import train_detector

    odd = tmp_path / "list.pt"
    torch.save([1, 2, 3], odd)
    texts = {"todo.pt": "todo\n", "plain.txt": "hello notes\n"}   # other unpickling failures
    files = [notes, odd] + [tmp_path / n for n in texts]
    for n, t in texts.items():
        (tmp_path / n).write_text(t)
    for f in files:
        # checked before the data are loaded (the synthetic folder is never read)
        with pytest.raises(ModelError) as err:
            train_detector(out=tmp_path / "x.onnx", synthetic=[tmp_path / "not-read"], init=f)
        msg = str(err.value)
        assert msg.startswith(f"--init {f} {STATE_MSG}"), msg
        assert "weights_only" not in msg and "\n" not in msg
    assert not (tmp_path / "x.onnx").exists()


def test_average_detectors_names_its_arguments_not_init(tmp_path, notes):
    pytest.importorskip("torch")
    from zebra_gis.training.detector import average_detectors

    out = tmp_path / "x.onnx"
    with pytest.raises(ModelError) as err:
        average_detectors([notes, notes], out=out, like=DETECTOR)
    msg = str(err.value)
    assert msg.startswith(f"{notes} {STATE_MSG}") and "--init" not in msg and "weights_only" not in msg
    with pytest.raises(ModelError) as err:     # the second file is checked too
        average_detectors([DETECTOR, notes], out=out, like=DETECTOR)
    assert STATE_MSG in str(err.value) and "--init" not in str(err.value)
    with pytest.raises(InputFileNotFoundError) as err:
        average_detectors([DETECTOR, tmp_path / "nope.pt"], out=out, like=DETECTOR)
    assert "nope.pt: no such file" in str(err.value) and "--init" not in str(err.value)
    with pytest.raises(ModelError) as err:      # another width: no mention of --init either
        average_detectors([DETECTOR, DETECTOR], out=out, like=DETECTOR, width=(8, 16, 24, 32))
    assert "does not fit" in str(err.value) and "--width 8,16,24,32" in str(err.value)
    assert "--init" not in str(err.value)
    text = cli_error(["average-detectors", notes, notes, "--like", DETECTOR, "--out", out], STATE_MSG)
    assert "--init" not in text and "weights_only" not in text
    cli_error(["train-detector", "--synthetic", tmp_path / "not-read", "--out", out, "--init", notes],
              f"--init {notes} {STATE_MSG}")
    assert not out.exists()


def test_api_arguments_of_the_wrong_kind_are_one_zebra_gis_error():
    # a DataFrame or a list where a GeoDataFrame is needed, None or a number for a path: an
    # InputTypeError (a ZebraGisError and a TypeError) naming the argument, not a pathlib/pandas one
    import geopandas as gpd
    import pandas as pd
    from shapely.geometry import LineString, Point

    from zebra_gis.blocks import blocks_from_roads
    from zebra_gis.chips import intersection_chips
    from zebra_gis.conflate import conflate_with_osm
    from zebra_gis.errors import InputTypeError, ZebraGisError
    from zebra_gis.export.gpkg import write_geopackage
    from zebra_gis.imagery.geotiff import open_imagery
    from zebra_gis.links import links_from_crossings
    from zebra_gis.orientation import estimate_orientation, orient_crossings
    from zebra_gis.pipeline import detect_crossings, write_result
    from zebra_gis.roads import road_model_from_file
    from zebra_gis.verify import verify_location

    assert issubclass(InputTypeError, ZebraGisError) and issubclass(InputTypeError, TypeError)
    gdf = gpd.GeoDataFrame({"crossing_bearing_deg": [0.0]}, geometry=[Point(450_000, 5_411_000)], crs=32631)
    df = pd.DataFrame({"a": [1]})
    ortho = Path(__file__).parent.parent / "sample_data" / "paris_sample_ortho.tif"
    cases = [
        (lambda: blocks_from_roads(df), "the roads must be a geopandas.GeoDataFrame, got DataFrame"),
        (lambda: blocks_from_roads(gdf.geometry), "got GeoSeries"),
        (lambda: verify_location(df, blocks=gdf, roads=gdf), "the crossings must be"),
        (lambda: conflate_with_osm(gdf, [1, 2]), "the OSM crossings must be a geopandas.GeoDataFrame, got list"),
        (lambda: orient_crossings(df, "x.tif"), "the crossings must be"),
        (lambda: orient_crossings(gdf, None), "imagery must be a raster path or an imagery source"),
        (lambda: orient_crossings(gdf, ortho, roads=df), "the roads must be"),
        (lambda: links_from_crossings(gdf, df), "the blocks must be"),
        (lambda: intersection_chips(df), "the intersections must be"),
        (lambda: road_model_from_file(None), "the OSM file must be a file path"),
        (lambda: detect_crossings(osm=123, imagery=ortho), "osm (an OSM file or a RoadModel) must be a file path"),
        (lambda: detect_crossings(osm="x.osm", imagery=ortho, progress=1), "progress must be a callable"),
        (lambda: open_imagery(None), "the imagery must be a raster path"),
        (lambda: open_imagery(np.zeros((4, 4))), "got ndarray"),
        # AttributeError 'run_info' / shapely's "Please provide only Geometry objects" before
        (lambda: write_result(None, "/tmp/never.gpkg"), "result must be the DetectionResult of detect_crossings, got "
                                                        "NoneType"),
        (lambda: write_result("out.gpkg", "/tmp/never.gpkg"), "got str"),
        (lambda: estimate_orientation(np.zeros((64, 64, 3), np.uint8), gsd=0.1, footprint="POLYGON ((0 0, 1 0, 1 1))"),
         "footprint must be a shapely geometry in pixel coordinates, got str"),
    ]
    for call, message in cases:
        with pytest.raises(InputTypeError, match=re.escape(message)):
            call()
    with pytest.raises(ZebraGisError, match="layers must be a mapping"):
        write_geopackage("/tmp/never.gpkg", gdf)
    # a column twice (pandas: AttributeError 'DataFrame' has no 'dtype'), or twice but for case (GDAL:
    # "Error adding field", told to check the column types): one OptionError naming them, nothing written
    from zebra_gis.errors import OptionError

    for cols, named in ((["x", "x"], "'x', 'x'"), (["x", "X"], "'x', 'X'")):
        twice = gpd.GeoDataFrame(pd.DataFrame([[1, 2]], columns=cols), geometry=[Point(0, 0)], crs=4326)
        with pytest.raises(OptionError, match=f"has the columns {named}: GeoPackage field names must differ"):
            write_geopackage("/tmp/never.gpkg", {"a": twice})
        assert not Path("/tmp/never.gpkg").exists()
    # every check comes before the raster is opened: an error leaves no file handle open
    import zebra_gis.imagery.geotiff as geotiff

    opened = []
    real = geotiff.open_imagery

    def spy(*a, **k):
        opened.append(real(*a, **k))
        return opened[-1]

    import unittest.mock

    with unittest.mock.patch.object(geotiff, "open_imagery", spy):
        with pytest.raises(CRSError, match="the roads layer has no CRS"):
            lines = gpd.GeoDataFrame(geometry=[LineString([(450_000, 5_411_000), (450_010, 5_411_000)])])
            orient_crossings(gdf, ortho, roads=lines)
    assert opened == []


def _cli_without(module: str, args: list[str], *, cwd) -> subprocess.CompletedProcess:
    """``zebra-gis ARGS`` in a fresh interpreter as if ``module`` were not installed."""
    import sys

    code = (f"import sys; sys.modules[{module!r}] = None\n"
            "from zebra_gis.cli import run\n"
            f"sys.argv = ['zebra-gis'] + {args!r}\n"
            "run()\n")
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args", [["train-detector", "--synthetic", "x", "--out", "m.onnx"],
                                  ["train-classifier", "--synthetic", "x", "--out", "c.onnx"]])
def test_training_without_the_train_extra_says_how_to_install_it(tmp_path, args):
    """An install without [train] (a runtime-only wheel): one line naming the extra, not torch's
    ModuleNotFoundError traceback; the runtime commands do not need torch at all."""
    import sys

    r = _cli_without("torch", args, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        'Error: this command needs torch, which is not installed; install the [train] extra: pip install '
        '"zebra_gis[train]" (or pip install -e ".[train]" in a source checkout)']
    lean = subprocess.run([sys.executable, "-c", "import sys; sys.modules['torch'] = None\n"
                           "from zebra_gis.detect import load_models; load_models()"],
                          capture_output=True, text=True, timeout=120)
    assert lean.returncode == 0, lean.stderr


@pytest.mark.parametrize("args", [["train-detector", "--synthetic", "x", "--out", "m.onnx"],
                                  ["train-classifier", "--synthetic", "x", "--out", "c.onnx"],
                                  ["average-detectors", "a.pt", "b.pt", "--like", "a.onnx", "--out", "m.onnx"]])
def test_training_without_onnx_fails_before_the_data_are_read(tmp_path, args):
    """torch without onnx (a partial [train] install): the export's import of onnx failed only
    after the whole training run; now the command stops first (here before it finds that the
    folder ``x`` or the ``.pt`` files do not exist, which it said before)."""
    r = _cli_without("onnx", args, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines() == [
        'Error: this command needs onnx, which is not installed; install the [train] extra: pip install '
        '"zebra_gis[train]" (or pip install -e ".[train]" in a source checkout)']


def test_set_metadata_rewrites_the_model_atomically_and_names_bad_input(tmp_path, notes, monkeypatch):
    """The fix ModelError suggests must not destroy the model: a failed save (a full disk) left 7
    bytes of a 770 kB detector; a text file or a value JSON cannot hold were library tracebacks."""
    onnx = pytest.importorskip("onnx")
    from zebra_gis.errors import CorruptFileError, OutputError
    from zebra_gis.training.export import set_metadata

    dst = tmp_path / "det.onnx"
    shutil.copy(DETECTOR, dst)
    before = dst.read_bytes()
    md = OnnxModel(dst, required=()).metadata

    def full_disk(model, path, *a, **k):
        Path(path).write_bytes(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(onnx, "save", full_disk)
    with pytest.raises(OutputError, match="No space left on device"):
        set_metadata(dst, {**md, "version": "9.9.9"})
    assert dst.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["det.onnx", "notes.txt"]
    monkeypatch.undo()
    set_metadata(dst, {**md, "version": "9.9.9"})
    assert OnnxModel(dst, required=()).metadata["version"] == "9.9.9"
    with pytest.raises(CorruptFileError, match="notes.txt is not an ONNX model"):
        set_metadata(notes, md)
    with pytest.raises(OptionError, match="metadata for det.onnx"):
        set_metadata(dst, {"thing": object()})
    with pytest.raises(InputFileNotFoundError, match="does not exist"):
        set_metadata(tmp_path / "none.onnx", md)
