"""Training pieces: tiny training runs export loadable ONNX with metadata; split; augmentation."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from shapely.geometry import Point, Polygon
from test_models import rendered_chips

from zebra_gis.training.data import hard_negative_map, rasterise, read_yolo_labels

pytest.importorskip("torch")
pytest.importorskip("onnx")

from zebra_gis.detect import Classifier, Detector  # noqa: E402
from zebra_gis.training.augment import (  # noqa: E402
    AugmentConfig,
    degrade_crossings,
    geometric_matrix,
    transform_points,
    warp_sample,
)
from zebra_gis.training.data import (  # noqa: E402
    Sample,
    load_synthetic,
    merge_touching,
)
from zebra_gis.training.split import find_links, group_tiles, spatial_split  # noqa: E402


@pytest.fixture(scope="module")
def synth_folder(tmp_path_factory):
    """A tiny synth-patches style folder (4 rendered Helsinki patches, YOLO-seg labels)."""
    from zebra_gis.synth.patches import _yolo_lines

    d = tmp_path_factory.mktemp("synth")
    (d / "images").mkdir()
    (d / "labels").mkdir()
    meta = {"gsd": 0.1, "size": 512, "source": "helsinki_clip.osm.bz2", "images": {}}
    for k, (patch, _chip) in enumerate(rendered_chips()):
        cv2.imwrite(str(d / "images" / f"p{k:06d}.jpg"), patch.image[..., ::-1])
        (d / "labels" / f"p{k:06d}.txt").write_text("\n".join(_yolo_lines(patch.labels, 512)) + "\n")
        meta["images"][f"p{k:06d}"] = {"crossings": patch.info["crossings"]}
    (d / "orientation.json").write_text(json.dumps(meta))
    return d


def test_load_synthetic_resamples_labels(synth_folder):
    samples = load_synthetic(synth_folder, model_gsd=0.2)
    assert len(samples) == len(rendered_chips())
    for s in samples:
        assert s.image.shape == (256, 256, 3) and s.mask.shape == (256, 256)
        assert s.pos, "every patch is centred near a crossing"
        # the mask covers the (resampled) polygons
        area = sum(Polygon(p).intersection(Polygon([(0, 0), (256, 0), (256, 256), (0, 256)])).area for p in s.pos)
        assert (s.mask > 127).sum() == pytest.approx(area, rel=0.15)
    lab = read_yolo_labels(synth_folder / "labels" / "p000000.txt", 512, 512)
    assert all(c in (1, 2) for c, _ in lab) and all(p.max() <= 512 for _, p in lab)


def test_tiny_detector_training_exports_onnx(synth_folder, tmp_path):
    from zebra_gis.training.detector import train_detector

    out = tmp_path / "det.onnx"
    s = train_detector(out=out, synthetic=[synth_folder], synthetic_val=[synth_folder], epochs=1, max_steps=2,
                       batch_size=2, crop=96, seed=1, log_file=tmp_path / "log.jsonl")
    assert s["steps"] == 2 and out.exists()
    det = Detector(out)
    md = det.metadata
    assert md["seed"] == 1 and md["gsd_m"] == 0.2 and md["training"]["steps"] == 2
    assert md["training_data"]["synthetic:" + synth_folder.name]["train_patches"] == len(rendered_chips())
    assert "synthetic_heldout:" + synth_folder.name in md["val_metrics"]
    prob = det.probability(np.full((100, 130, 3), 128, np.uint8))
    assert prob.shape == (100, 130) and np.isfinite(prob).all()
    # the export ends the head's blocked layout before the final upsampling (single_channel_head)
    import onnx
    nodes = onnx.load(str(out)).graph.node
    assert [n.op_type for n in nodes[-3:]] == ["Reshape", "Resize", "Sigmoid"]
    lines = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert lines[0]["event"] == "data" and lines[-1]["event"] == "done"


def test_detector_warm_start_from_saved_state(synth_folder, tmp_path):
    """--save-state writes the weights, --init starts from them (fine-tuning); bad files fail clearly."""
    import torch

    from zebra_gis.errors import InputFileNotFoundError, ModelError
    from zebra_gis.training.detector import train_detector

    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=2, crop=96, seed=1)
    train_detector(out=tmp_path / "a.onnx", save_state=True, **kw)
    a = torch.load(tmp_path / "a.pt", weights_only=True)
    # a (practically) zero learning rate: the convolution weights stay those of the init file
    train_detector(out=tmp_path / "b.onnx", init=tmp_path / "a.pt", lr=1e-12, save_state=True, **kw)
    b = torch.load(tmp_path / "b.pt", weights_only=True)
    convs = [k for k, v in a.items() if k.endswith("weight") and v.ndim == 4]
    assert convs and all(torch.allclose(a[k], b[k], atol=1e-9) for k in convs)
    md = Detector(tmp_path / "b.onnx").metadata["training"]["init"]
    assert md["init"] == "a.pt" and len(md["sha256_16"]) == 16
    # from scratch with another seed the weights differ: the comparison above can fail
    train_detector(out=tmp_path / "c.onnx", save_state=True, **{**kw, "seed": 2})
    c = torch.load(tmp_path / "c.pt", weights_only=True)
    assert not all(torch.allclose(a[k], c[k], atol=1e-3) for k in convs)
    with pytest.raises(ModelError, match="--width"):
        train_detector(out=tmp_path / "d.onnx", init=tmp_path / "a.pt", width=(8, 16, 24, 32), **kw)
    with pytest.raises(InputFileNotFoundError, match="--save-state"):
        train_detector(out=tmp_path / "e.onnx", init=tmp_path / "missing.pt", **kw)
    # a .pt start takes its settings from the ONNX of its run beside it (it took the from-scratch
    # defaults: a 0.1 m start fine-tuned at 0.2 m lost its recall, 0.867 to 0.200, in an audit)
    import logging

    from zebra_gis.training.detector import _SETTING_DEFAULTS, _settings_from_init

    a_md = Detector(tmp_path / "a.onnx").metadata
    unset = dict(model_gsd=None, crop=None, score_threshold=None, tta=None)
    assert _settings_from_init(tmp_path / "a.pt", **unset) == (a_md["gsd_m"], 96, a_md["score_threshold"],
                                                               a_md["tta"])
    assert _SETTING_DEFAULTS["crop"] != 96  # the ONNX's crop, not the default
    (tmp_path / "a.onnx").rename(tmp_path / "elsewhere.onnx")
    logger = logging.getLogger("zebra_gis.training.detector")
    seen = []
    handler = logging.Handler()
    handler.emit = lambda r: seen.append(r.getMessage())
    logger.addHandler(handler)
    try:
        got = _settings_from_init(tmp_path / "a.pt", **{**unset, "crop": 96})
    finally:
        logger.removeHandler(handler)
    assert got[1] == 96 and got[0] == _SETTING_DEFAULTS["model_gsd"]
    assert any("no ONNX beside it" in m and "model_gsd" in m and "crop" not in m.split("(")[0] for m in seen)


def test_widened_warm_start_computes_the_same_function(synth_folder, tmp_path):
    """--init of a narrower net into a wider --width: the wider net starts as exactly the old function
    (eval mode, on a rendered chip), its extra channels are live (not all zero), and the metadata say so."""
    import torch

    from zebra_gis.errors import ModelError
    from zebra_gis.training.detector import train_detector
    from zebra_gis.training.nets import CrossingSegNet, width_of_state

    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=2, crop=96, seed=1)
    train_detector(out=tmp_path / "a.onnx", save_state=True, **kw)
    state = torch.load(tmp_path / "a.pt", weights_only=True)
    assert width_of_state(state) == (16, 32, 48, 64)
    old = CrossingSegNet()
    old.load_state_dict(state)
    with torch.no_grad():  # two steps leave the head near its -3 bias: give it weights that matter
        old.head.weight.normal_(0.0, 1.0, generator=torch.Generator().manual_seed(0))
    state = old.state_dict()
    wide = CrossingSegNet(width=(24, 40, 64, 80))
    assert wide.load_widened(state) == (16, 32, 48, 64)
    img = _crossing_crop(0, 192)
    x = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32))
    x = (x - 110.0) / 55.0
    with torch.no_grad():
        y_old, y_wide = old.eval()(x), wide.eval()(x)
        feats = wide.enc4(wide.enc3(wide.enc2(wide.stem(x))))
    assert float(y_old.std()) > 0.02  # an output that varies over the chip, not a constant
    assert float((y_old - y_wide).abs().max()) < 1e-5
    assert float(feats[:, 64:].abs().mean()) > 1e-3  # the 16 extra stride-16 channels compute something
    # a different start: the widened output would differ, so the comparison above can fail
    other = CrossingSegNet(width=(24, 40, 64, 80))
    with torch.no_grad():
        assert float((y_old - other.eval()(x)).abs().max()) > 0.02
    # through the trainer: the widening is recorded in the metadata
    train_detector(out=tmp_path / "w.onnx", init=tmp_path / "a.pt", width=(24, 40, 64, 80), save_state=True,
                   **kw)
    init = Detector(tmp_path / "w.onnx").metadata["training"]["init"]
    assert init["widened_from"] == [16, 32, 48, 64] and init["init"] == "a.pt"
    # averaging never widens: a soup needs runs of one width from one start
    from zebra_gis.training.detector import average_detectors
    with pytest.raises(ModelError, match="--width"):
        average_detectors([tmp_path / "w.pt", tmp_path / "a.pt"], out=tmp_path / "soup.onnx",
                          like=tmp_path / "w.onnx", width=(24, 40, 64, 80))
    assert not (tmp_path / "soup.onnx").exists()
    with pytest.raises(ModelError, match="cannot widen"):  # wider to narrower is refused
        CrossingSegNet(width=(8, 32, 48, 64)).load_widened(state)
    # a state of another net (the classifier's) is refused with a clear error
    from zebra_gis.training.nets import CropClassifier
    torch.save(CropClassifier().state_dict(), tmp_path / "cls.pt")
    with pytest.raises(ModelError, match="CrossingSegNet"):
        train_detector(out=tmp_path / "x.onnx", init=tmp_path / "cls.pt", **kw)
    assert not (tmp_path / "x.onnx").exists()


def test_stride2_net_starts_from_a_stride4_state_and_trains(synth_folder, tmp_path):
    """--out-stride 2: a stride-4 state of the same width starts the stride-2 net at exactly its
    upsampled logits; the stride-2 stage then learns (its head leaves zero), the ONNX outputs a map at
    the input resolution, the metadata say stride 2, and mismatched starts are refused."""
    import torch
    from torch.nn import functional as F  # noqa: N812

    from zebra_gis.errors import ModelError, OptionError
    from zebra_gis.training.detector import average_detectors, train_detector
    from zebra_gis.training.nets import CrossingSegNet, stride_of_state

    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=2, crop=96, seed=1)
    train_detector(out=tmp_path / "a.onnx", save_state=True, **kw)
    old = CrossingSegNet()
    old.load_state_dict(torch.load(tmp_path / "a.pt", weights_only=True))
    with torch.no_grad():  # give the head weights that matter (two steps leave it near its bias)
        old.head.weight.normal_(0.0, 1.0, generator=torch.Generator().manual_seed(0))
    state = old.state_dict()
    assert stride_of_state(state) == 4
    fine = CrossingSegNet(out_stride=2)
    fine.load_stride4(state)
    img = _crossing_crop(0, 192)
    x = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32))
    x = (x - 110.0) / 55.0
    with torch.no_grad():
        y4, y2 = old.eval()(x), fine.eval()(x)
    assert y4.shape[-1] == 48 and y2.shape[-1] == 96
    assert float(y4.std()) > 0.02
    up = F.interpolate(y4, scale_factor=2.0, mode="bilinear", align_corners=False)
    assert float((up - y2).abs().max()) < 1e-5
    # a randomly initialised stride-4 part would give other logits: the comparison can fail
    with torch.no_grad():
        assert float((up - CrossingSegNet(out_stride=2).eval()(x)).abs().max()) > 0.02
    # through the trainer: the stride-2 stage trains, the ONNX map has the input's size
    s = train_detector(out=tmp_path / "s2.onnx", init=tmp_path / "a.pt", out_stride=2, save_state=True, **kw)
    assert s["params"] > sum(v.numel() for k, v in state.items() if not k.endswith(("running_mean", "running_var",
                                                                                 "num_batches_tracked")))
    s2 = torch.load(tmp_path / "s2.pt", weights_only=True)
    assert stride_of_state(s2) == 2 and float(s2["head1.weight"].abs().max()) > 0
    det = Detector(tmp_path / "s2.onnx")
    assert det.metadata["out_stride"] == 2 and det.metadata["training"]["init"]["from_stride"] == 4
    import onnx  # the two heads' sum is reshaped to one channel before the final upsampling too
    nodes = onnx.load(str(tmp_path / "s2.onnx")).graph.node
    assert [n.op_type for n in nodes[-3:]] == ["Reshape", "Resize", "Sigmoid"]
    assert next(n for n in nodes if n.output[0] == nodes[-3].input[0]).op_type == "Add"
    assert "out_stride=2" in det.metadata["architecture"]
    prob = det.probability(np.full((100, 130, 3), 128, np.uint8))
    assert prob.shape == (100, 130) and np.isfinite(prob).all()
    # a stride-2 state does not start a stride-4 net; a stride-4 one of another width no stride-2 net
    with pytest.raises(ModelError, match="stride-2 net"):
        train_detector(out=tmp_path / "x.onnx", init=tmp_path / "s2.pt", **kw)
    with pytest.raises(ModelError, match="same width"):
        train_detector(out=tmp_path / "y.onnx", init=tmp_path / "a.pt", out_stride=2, width=(24, 40, 64, 80),
                       **kw)
    with pytest.raises(OptionError, match="out_stride"):
        train_detector(out=tmp_path / "z.onnx", out_stride=8, **kw)
    assert not any((tmp_path / n).exists() for n in ("x.onnx", "y.onnx", "z.onnx"))
    # two stride-2 states average into a stride-2 net
    train_detector(out=tmp_path / "s2b.onnx", init=tmp_path / "a.pt", out_stride=2, save_state=True,
                   **{**kw, "seed": 2})
    r = average_detectors([tmp_path / "s2.pt", tmp_path / "s2b.pt"], out=tmp_path / "soup.onnx",
                          like=tmp_path / "s2.onnx", save_state=True)
    soup = torch.load(tmp_path / "soup.pt", weights_only=True)
    s2b = torch.load(tmp_path / "s2b.pt", weights_only=True)
    assert torch.allclose(soup["head1.weight"], (s2["head1.weight"] + s2b["head1.weight"]) / 2, atol=1e-6)
    assert Detector(r["out"]).probability(np.full((64, 64, 3), 100, np.uint8)).shape == (64, 64)
    # runs of different strides are not averaged, in either order (the stride-2 stage would be
    # taken from one run only)
    for mixed in ([tmp_path / "s2.pt", tmp_path / "a.pt"], [tmp_path / "a.pt", tmp_path / "s2.pt"]):
        with pytest.raises(ModelError, match="stride"):
            average_detectors(mixed, out=tmp_path / "mixed.onnx", like=tmp_path / "s2.onnx")
    assert not (tmp_path / "mixed.onnx").exists()
    # widening is for stride-4 nets only (its layer map has no stride-2 stage)
    with pytest.raises(ModelError, match="stride-4 nets can be widened"):
        CrossingSegNet(width=(24, 40, 64, 80), out_stride=2).load_widened(s2)
    with pytest.raises(ModelError, match="stride-4 nets can be widened"):
        CrossingSegNet(width=(24, 40, 64, 80)).load_widened(s2)


def _crossing_crop(k: int, size: int) -> np.ndarray:
    """A ``size``² window of rendered chip ``k`` around its first clean crossing (RGB uint8)."""
    from test_models import clean_crossings

    patch = rendered_chips()[k][0]
    c = Polygon(clean_crossings(patch)[0]["footprint_px"]).centroid
    x0, y0 = (int(np.clip(v - size / 2, 0, patch.image.shape[0] - size)) for v in (c.x, c.y))
    return np.ascontiguousarray(patch.image[y0:y0 + size, x0:x0 + size])


def _chip_batch():
    """Two rendered chips with crossings, 192² RGB float32 NCHW 0–255 (each around a clean crossing)."""
    imgs = [_crossing_crop(k, 192) for k in (0, 1)]
    return np.ascontiguousarray(np.stack(imgs).transpose(0, 3, 1, 2), dtype=np.float32)


def test_state_from_onnx_reads_the_shipped_detector_back(tmp_path):
    """The shipped ONNX read back into torch computes the same probabilities (folded batch norms);
    batch-norm calibration keeps that eval-mode function and makes training mode agree with it;
    files that are no detector export fail clearly."""
    import copy

    import onnxruntime as ort
    import torch

    from zebra_gis.errors import ModelError
    from zebra_gis.models.runtime import package_model_path
    from zebra_gis.training.detector import MEAN, STD
    from zebra_gis.training.nets import (
        CrossingSegNet,
        SegExportWrapper,
        calibrate_batchnorm,
        state_from_onnx,
    )

    state, width, stride = state_from_onnx(package_model_path("detector.onnx"))
    assert width == (16, 32, 48, 64) and stride == 4
    net = CrossingSegNet(width=width, out_stride=stride)
    net.load_state_dict(state)
    wrap = SegExportWrapper(net, MEAN, STD).eval()
    x = _chip_batch()
    ref = ort.InferenceSession(str(package_model_path("detector.onnx")), providers=["CPUExecutionProvider"]).run(
        None, {"image": x})[0]
    with torch.no_grad():
        got = wrap(torch.from_numpy(x)).numpy()
    assert ref.max() > 0.9 and ref.min() < 0.05   # the chips hold crossings and background
    assert float(np.abs(got - ref).max()) < 1e-4
    # a fresh net of the same shape computes something else: the comparison above can fail
    with torch.no_grad():
        assert float(np.abs(SegExportWrapper(CrossingSegNet(), MEAN, STD).eval()(torch.from_numpy(x)).numpy()
                            - ref).max()) > 0.3
    xn = (torch.from_numpy(x) - torch.tensor(MEAN).view(1, 3, 1, 1)) / torch.tensor(STD).view(1, 3, 1, 1)

    def train_mode_logits(model):
        m = copy.deepcopy(model).train()   # training mode normalises by the batch's own statistics
        with torch.no_grad():
            return m(xn)

    with torch.no_grad():
        eval_logits = net.eval()(xn)
    before = float((train_mode_logits(net) - eval_logits).abs().max())
    info = calibrate_batchnorm(net, [xn])
    assert info["layers"] == 12 and info["max_rel_change"] > 0.5
    with torch.no_grad():
        assert float((net.eval()(xn) - eval_logits).abs().max()) < 1e-3   # eval-mode function kept
    after = float((train_mode_logits(net) - eval_logits).abs().max())
    assert before > 1.0 and after < 1e-2, (before, after)
    with pytest.raises(ModelError, match="not a zebra_gis detector export"):
        state_from_onnx(package_model_path("classifier.onnx"))
    bad = tmp_path / "corrupt.onnx"
    bad.write_bytes(b"\x08\x07not a protobuf" * 10)
    with pytest.raises(ModelError, match="not a readable ONNX"):
        state_from_onnx(bad)


def test_fine_tune_and_average_from_the_shipped_onnx(synth_folder, tmp_path):
    """--init with the shipped detector .onnx: a (practically) frozen fine-tune still computes the
    shipped model's probabilities (batch norms calibrated first, recorded in the metadata); an average
    of the .onnx and a .pt fine-tuned from it is taken in folded form and computes the same."""
    import torch
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.errors import ModelError
    from zebra_gis.models.runtime import package_model_path
    from zebra_gis.training.detector import train_detector
    from zebra_gis.training.nets import CrossingSegNet, fold_batchnorm, state_from_onnx

    shipped = package_model_path("detector.onnx")
    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=1, batch_size=2, crop=96, seed=3, save_state=True)
    train_detector(out=tmp_path / "ft.onnx", init=shipped, lr=1e-12, **kw)
    init = Detector(tmp_path / "ft.onnx").metadata["training"]["init"]
    assert init["init"] == "detector.onnx" and init["version"] == Detector(shipped).version  # which release
    assert init["batchnorm_calibration"]["batches"] == 8 and init["batchnorm_calibration"]["layers"] == 12
    img = _crossing_crop(0, 256)
    p_ship = Detector(shipped, tta=1).probability(img)
    p_ft = Detector(tmp_path / "ft.onnx", tta=1).probability(img)
    assert p_ship.max() > 0.9
    # one training step moves the running statistics a little (momentum 0.1), nothing else: a
    # fraction of a per cent on average, at most 0.08 (1.4.0, 0.10 m) at a pixel
    assert float(np.abs(p_ft - p_ship).max()) < 0.12 and float(np.abs(p_ft - p_ship).mean()) < 2e-3
    # the fine-tune's own .pt is in calibrated (unfolded) form; folded it equals the ONNX weights
    net = CrossingSegNet()
    net.load_state_dict(torch.load(tmp_path / "ft.pt", weights_only=True))
    assert not torch.allclose(net.enc2[0][1].running_var, torch.ones(32))
    fold_batchnorm(net)
    ref = state_from_onnx(shipped)[0]
    # exactly the ONNX weights up to a scale per output channel: the one step's update of the
    # running variances (momentum 0.1; 0.946-1.029 on the tests' renders)
    got, want = net.state_dict()["enc4.2.0.weight"], ref["enc4.2.0.weight"]
    scale = (got * want).sum((1, 2, 3)) / (want * want).sum((1, 2, 3))
    assert float((got - scale.view(-1, 1, 1, 1) * want).norm() / want.norm()) < 1e-5
    assert float((scale - 1).abs().max()) < 0.1
    res = CliRunner().invoke(main, ["average-detectors", str(shipped), str(tmp_path / "ft.pt"),
                                    "--like", str(shipped), "--out", str(tmp_path / "m.onnx"), "--save-state"])
    assert res.exit_code == 0, res.output
    p_m = Detector(tmp_path / "m.onnx", tta=1).probability(img)
    assert float(np.abs(p_m - p_ship).max()) < 0.12
    # the shipped release's own keys are not inherited through --like
    m_md = Detector(tmp_path / "m.onnx").metadata
    assert "score_threshold_verified" not in m_md and "changes" not in m_md
    assert Detector(tmp_path / "m.onnx").score_threshold_verified == Detector(shipped).score_threshold
    # that average's .pt holds folded weights: averaged with the unfolded ft.pt it is folded too
    res = CliRunner().invoke(main, ["average-detectors", str(tmp_path / "m.pt"), str(tmp_path / "ft.pt"),
                                    "--like", str(shipped), "--out", str(tmp_path / "m2.onnx"), "--save-state"])
    assert res.exit_code == 0, res.output
    assert float(np.abs(Detector(tmp_path / "m2.onnx", tta=1).probability(img) - p_ship).max()) < 0.12
    m2 = torch.load(tmp_path / "m2.pt", weights_only=True)
    bn_vars = [v for k, v in m2.items() if k.endswith("running_var")]
    assert len(bn_vars) == 12 and all(torch.allclose(v, torch.full_like(v, 1 - 1e-5)) for v in bn_vars)
    # averaging the unfolded .pt with the folded .onnx as they are would mix two forms of the weights
    mixed = {k: (v + torch.load(tmp_path / "ft.pt", weights_only=True)[k]) / 2 if v.is_floating_point() else v
             for k, v in ref.items()}
    raw = CrossingSegNet()
    raw.load_state_dict(mixed)
    assert not torch.allclose(raw.state_dict()["stem.1.running_var"], net.state_dict()["stem.1.running_var"])
    with pytest.raises(ModelError, match="not a zebra_gis detector export"):
        train_detector(out=tmp_path / "x.onnx", init=package_model_path("classifier.onnx"), **kw)
    assert not (tmp_path / "x.onnx").exists()


def test_average_detectors_is_the_mean_of_the_weights(synth_folder, tmp_path):
    """average-detectors ("model soup" of runs fine-tuned from one init): weights = elementwise mean,
    metadata from --like plus the averaged files, output loads and runs; bad input fails clearly."""
    import torch
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.training.detector import DETECTOR_VERSION, train_detector

    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=2, crop=96, save_state=True)
    train_detector(out=tmp_path / "a.onnx", seed=1, **kw)
    train_detector(out=tmp_path / "b.onnx", seed=2, **kw)
    res = CliRunner().invoke(main, ["average-detectors", str(tmp_path / "a.pt"), str(tmp_path / "b.pt"),
                                    "--like", str(tmp_path / "a.onnx"), "--out", str(tmp_path / "m.onnx"),
                                    "--synthetic-val", str(synth_folder), "--save-state", "--threshold", "0.75"])
    assert res.exit_code == 0, res.output
    a, b, m = (torch.load(tmp_path / f"{n}.pt", weights_only=True) for n in "abm")
    floats = [k for k in a if a[k].is_floating_point()]
    assert floats and all(torch.allclose(m[k], (a[k] + b[k]) / 2, atol=1e-6) for k in floats)
    assert any(not torch.allclose(m[k], a[k], atol=1e-4) for k in floats)
    det = Detector(tmp_path / "m.onnx")
    md = det.metadata
    assert [x["init"] for x in md["training"]["averaged_from"]] == ["a.pt", "b.pt"]
    assert md["gsd_m"] == Detector(tmp_path / "a.onnx").metadata["gsd_m"]
    assert md["score_threshold"] == 0.75 and Detector(tmp_path / "m.onnx").score_threshold == 0.75
    assert Detector(tmp_path / "a.onnx").metadata["score_threshold"] != 0.75   # --like's was replaced
    assert md["version"] == DETECTOR_VERSION
    vm = md["val_metrics"]["synthetic_heldout:" + synth_folder.name]   # the average's own validation
    assert vm["images"] == len(rendered_chips()) and 0.0 <= vm["f1"] <= 1.0
    assert np.isfinite(det.probability(np.full((64, 64, 3), 100, np.uint8))).all()
    res = CliRunner().invoke(main, ["average-detectors", str(tmp_path / "a.pt"), str(tmp_path / "nope.pt"),
                                    "--like", str(tmp_path / "a.onnx"), "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code != 0 and "nope.pt" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x.onnx").exists()
    res = CliRunner().invoke(main, ["average-detectors", str(tmp_path / "a.pt"), "--like", str(tmp_path / "a.onnx"),
                                    "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "at least two" in res.output


def test_training_options_fail_clearly_before_loading(synth_folder, tmp_path):
    """No data, a crop the stride-4 head cannot predict, or poznan_repeat 0: one-line errors
    (exit 1, no traceback, nothing written) — before, a crop of 90 px died inside torch."""
    from click.testing import CliRunner

    from zebra_gis.cli import main
    from zebra_gis.errors import OptionError, ZebraGisError
    from zebra_gis.training.detector import DETECTOR_VERSION, train_detector

    out = tmp_path / "x.onnx"
    cases = [(["train-detector", "--out", str(out)], "no training data"),
             (["train-classifier", "--out", str(out)], "no training data"),
             (["train-detector", "--out", str(out), "--synthetic", str(synth_folder), "--crop", "90"],
              "--crop 88 or --crop 92")]
    for args, msg in cases:
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 1 and msg in res.output and "Traceback" not in res.output, res.output
    assert not out.exists()
    with pytest.raises(OptionError, match="poznan_repeat"):
        train_detector(out=out, synthetic=[synth_folder], poznan_repeat=0)
    assert issubclass(OptionError, ZebraGisError) and issubclass(OptionError, ValueError)
    # a crop that is a multiple of 4 but not of 16 trains (the decoder output is exactly crop / 4);
    # model GSD and operating threshold reach the metadata the Detector reads
    res = CliRunner().invoke(main, ["train-detector", "--out", str(out), "--synthetic", str(synth_folder),
                                    "--epochs", "1", "--max-steps", "1", "--batch-size", "2", "--crop", "100",
                                    "--gsd", "0.15", "--threshold", "0.75"])
    assert res.exit_code == 0, res.output
    det = Detector(out)
    assert det.gsd == pytest.approx(0.15) and det.score_threshold == pytest.approx(0.75)
    assert det.metadata["input_size"] == [100, 100] and det.metadata["version"] == DETECTOR_VERSION


def test_tiny_classifier_training_exports_onnx(synth_folder, tmp_path):
    from zebra_gis.errors import OptionError
    from zebra_gis.training.classifier import auc, train_classifier

    out = tmp_path / "cls.onnx"
    s = train_classifier(out=out, synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=8, seed=2,
                         hard_negative_weight=3.0)
    assert s["steps"] == 2
    cls = Classifier(out)
    tr = cls.metadata["training"]
    assert tr["hard_negative_weight"] == 3.0 and tr["hard_negatives_mined_at"] is None
    # the data summary counts the crossings, as the detector's does
    n_cross = sum(len(s.pos) for s in load_synthetic(synth_folder, model_gsd=0.2))
    assert cls.metadata["training_data"]["synthetic:" + synth_folder.name] == {"train_patches": len(rendered_chips()),
                                                                            "crossings": n_cross}
    for bad in ({"hard_negative_weight": 0.0}, {"mine_at": "tile"}):
        with pytest.raises(OptionError, match=next(iter(bad))):
            train_classifier(out=tmp_path / "bad.onnx", synthetic=[synth_folder], max_steps=1, **bad)
    assert not (tmp_path / "bad.onnx").exists()
    assert cls.input_size == 80 and cls.crop_size_m == pytest.approx(16.0)
    p = cls.classify(np.full((300, 300, 3), 100, np.uint8), np.array([[150.0, 150.0], [10.0, 20.0]]), gsd=0.1)
    assert p.shape == (2,) and np.all((p >= 0) & (p <= 1))
    assert auc([0.9, 0.8, 0.1], [True, True, False]) == 1.0
    assert auc([0.1, 0.9], [True, False]) == 0.0
    assert auc([0.5, 0.5], [True, False]) == 0.5


def test_classifier_mines_the_detector_at_the_source_resolution(synth_folder):
    """Hard-negative mining runs the detector on each file as stored (0.10 m here) and maps its
    detections to the classifier's 0.20 m pixels: the same crossings as when it runs on the
    resampled image, at the same places in metres; a bad ``mine_at`` is a clear error."""
    from zebra_gis.errors import OptionError
    from zebra_gis.training.classifier import _mining_image, candidates

    det = Detector.from_package(threads=1, tta=1)
    samples = load_synthetic(synth_folder, model_gsd=0.2)
    img, g = _mining_image(samples[0], 0.2, "source")
    assert g == pytest.approx(0.1) and img.shape[:2] == (512, 512) and samples[0].image.shape[:2] == (256, 256)
    assert _mining_image(samples[0], 0.2, "model")[1] == 0.2
    # a 16-bit source is mined as training and inference read it (stretched), not cut to 8 bits by cv2
    import dataclasses

    from zebra_gis.detect import read_image

    deep = synth_folder.parent / "deep16.png"
    cv2.imwrite(str(deep), (img[..., ::-1].astype(np.uint16) * 64 + 1000))
    img16, g16 = _mining_image(dataclasses.replace(samples[0], source=str(deep)), 0.2, "source")
    assert g16 == pytest.approx(0.1) and img16.dtype == np.uint8 and np.array_equal(img16, read_image(deep)[0])
    assert img16.std() > 20  # the content, not a saturated or blank image
    got = {}
    for mode in ("source", "model"):
        c = candidates(samples, gsd=0.2, rng=np.random.default_rng(0), detector=det, n_random=0, mine_at=mode)
        got[mode] = [(k, x, y) for k, x, y, _lab, kind in c if kind == "det_tp"]
    n_labels = sum(len(s.pos) for s in samples)
    assert len(got["source"]) >= 0.8 * n_labels and abs(len(got["source"]) - len(got["model"])) <= 2
    for k, x, y in got["source"]:
        d_m = min(np.hypot(x - x2, y - y2) for k2, x2, y2 in got["model"] if k2 == k) * 0.2
        assert d_m < 0.5
    with pytest.raises(OptionError, match="mine_at"):
        candidates(samples, gsd=0.2, rng=np.random.default_rng(0), detector=det, mine_at="tile")


def test_training_is_deterministic(synth_folder):
    from zebra_gis.training.detector import make_batch

    samples = load_synthetic(synth_folder, model_gsd=0.2)
    a = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig())
    b = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig())
    c = make_batch(np.random.default_rng([1, 0]), samples, 96, AugmentConfig())
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def _weights_sha256(path: Path) -> str:
    """sha256 of an ONNX file's graph (initialisers and nodes), the metadata (timestamps) left out."""
    import onnx

    return hashlib.sha256(onnx.load(str(path)).graph.SerializeToString()).hexdigest()


def test_seeded_runs_write_identical_weights_and_state_files(synth_folder, tmp_path):
    """Two runs of one seed give the same ONNX graph and the same --save-state bytes; another seed
    differs. The .pt files differed although their tensors were equal: torch named the zip records
    after the random temporary file (so a --init .pt's recorded sha256 could not be matched)."""
    from zebra_gis.training.classifier import train_classifier
    from zebra_gis.training.detector import train_detector

    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=2, crop=96, threads=1, save_state=True)
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train_detector(out=tmp_path / name / "detector.onnx", seed=seed, **kw)
    graph = {n: _weights_sha256(tmp_path / n / "detector.onnx") for n in "abc"}
    state = {n: hashlib.sha256((tmp_path / n / "detector.pt").read_bytes()).hexdigest() for n in "abc"}
    assert graph["a"] == graph["b"] and graph["a"] != graph["c"]
    assert state["a"] == state["b"] and state["a"] != state["c"]
    ckw = dict(synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=8, threads=1)
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train_classifier(out=tmp_path / name / "classifier.onnx", seed=seed, **ckw)
    cls = {n: _weights_sha256(tmp_path / n / "classifier.onnx") for n in "abc"}
    assert cls["a"] == cls["b"] and cls["a"] != cls["c"]


def test_separation_map_marks_the_gap_between_nearby_crossings():
    """U-Net border weight: high on the background between two zebras 1.5 m apart (and between a
    zebra and its cycle crossing), zero inside the crossings and far away, none for a lone crossing;
    only overlapping crossing pieces count as one object (as the evaluation merges them)."""
    from zebra_gis.training.data import separation_map

    gsd = 0.2
    a = np.array([[20.0, 40.0], [60.0, 40.0], [60.0, 60.0], [20.0, 60.0]])    # 8 x 4 m
    b = a + [47.5, 0.0]                                                       # 1.5 m to the right
    m = separation_map([a, b], [], (100, 140), gsd=gsd)
    assert m is not None and m.dtype == np.uint8
    gap = m[45:55, 61:67]                       # the 1.5 m strip between them: d1 + d2 ≈ 1.5 m
    assert gap.min() >= 0.55 * 255, gap.min()   # exp(-1.5² / 4.5) = 0.61
    assert m[41:59, 21:59].max() == 0           # inside a crossing
    assert m[:, :5].max() < 0.02 * 255 and m[95:, :].max() < 0.05 * 255   # far from both
    assert separation_map([a], [], (100, 140), gsd=gsd) is None
    # a label 0.6 m away is another crossing (one per carriageway across a median): its gap is
    # weighted highest; merging labels within 1 m (the evaluation's protocol up to 1.3.1) leaves
    # nothing to separate, which is why the map no longer merges them by default
    near = separation_map([a, a + [43.0, 0.0]], [], (100, 140), gsd=gsd)
    assert near is not None and near[45:55, 61:63].min() >= 0.9 * 255   # exp(-0.6² / 4.5) = 0.92
    assert separation_map([a, a + [43.0, 0.0]], [], (100, 140), gsd=gsd, merge_m=1.0) is None
    # a cycle crossing beside the zebra is an object: its own pixels next to the zebra are weighted
    bike = np.array([[20.0, 61.0], [60.0, 61.0], [60.0, 71.0], [20.0, 71.0]])
    mb = separation_map([a], [bike], (100, 140), gsd=gsd)
    assert mb is not None and mb[62:64, 25:55].min() >= 0.9 * 255


def test_separation_weight_in_batches_and_training(synth_folder, tmp_path):
    from zebra_gis.errors import OptionError
    from zebra_gis.training.data import separation_map
    from zebra_gis.training.detector import make_batch, train_detector

    samples = load_synthetic(synth_folder, model_gsd=0.2)
    for smp in samples:
        smp.sep = separation_map(smp.pos, smp.neg, smp.image.shape[:2], gsd=0.2)
    assert any(smp.sep is not None for smp in samples)
    a = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig())
    b = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig(), sep_weight=5.0)
    # same crops and targets (the weights draw no random numbers); weights 1 .. 6, above 1 off the crossings
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and np.all(a[2] == 1.0)
    w, y = b[2], b[1]
    assert w.min() >= 1.0 and w.max() <= 6.0 + 1e-6 and (w > 1.5).any()
    # zero on crossing pixels; the crop's bilinear warp and the area resize to the target grid bleed
    # a few thousandths into a cell at a crossing's edge (1.0025 measured)
    assert np.all(w[y >= 0.999] <= 1.01)
    out = tmp_path / "sep.onnx"
    s = train_detector(out=out, synthetic=[synth_folder], epochs=1, max_steps=2, batch_size=2, crop=96,
                       separation_weight=5.0)
    sep = Detector(out).metadata["training_data"]["separation"]
    assert s["steps"] == 2 and sep["weight"] == 5.0 and sep["images_with_map"] >= 1
    with pytest.raises(OptionError, match="separation_weight"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder], separation_weight=-1)
    assert not (tmp_path / "x.onnx").exists()


def test_hard_negative_map_marks_the_detections_that_are_not_labelled():
    """A probability blob off every label (score 0.8) is a hard negative, grown by 0.5 m; one on a
    label, one scoring below the floor and one under 2 m² are not; label pixels are never marked."""
    from zebra_gis.training.data import hard_negative_map

    gsd = 0.1
    prob = np.zeros((200, 300), np.float32)
    label = np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 60.0], [20.0, 60.0]])
    prob[20:60, 20:80] = 0.9            # the labelled crossing, found
    prob[120:160, 150:230] = 0.8        # a false positive, 8 x 4 m
    prob[20:60, 200:260] = 0.45         # a weak one (score 0.45 < 0.5)
    prob[180:190, 20:30] = 0.9          # 1 m²: below min_area_m2
    m, n = hard_negative_map(prob, [label], gsd=gsd, score_threshold=0.5)
    assert n == 1 and m is not None and m.dtype == np.uint8
    assert m[120:160, 150:230].min() == 255 and m[115:118, 160:220].min() == 255   # grown by 5 px
    assert m[:, :100].max() == 0 and m[20:60, 200:260].max() == 0
    m2, n2 = hard_negative_map(prob, [label], gsd=gsd, score_threshold=0.4)
    assert n2 == 2 and m2[30:50, 210:250].min() == 255
    # a blob half on the label is the label's (found loosely), not a false positive
    prob2 = np.zeros_like(prob)
    prob2[20:60, 50:110] = 0.9
    assert hard_negative_map(prob2, [label], gsd=gsd) == (None, 0)


def test_hard_negatives_mined_by_a_detector_in_batches_and_training(synth_folder, tmp_path):
    """The shipped detector's detections on patches whose labels were removed are all false
    positives: they weight the loss; crops and targets stay those of the seed; the metadata
    records what was mined."""
    import shutil

    from zebra_gis.detect import package_model_path
    from zebra_gis.errors import InputFileNotFoundError, ModelError, OptionError
    from zebra_gis.training.data import hard_negative_map
    from zebra_gis.training.detector import make_batch, train_detector

    unlabelled = tmp_path / "unlabelled"
    shutil.copytree(synth_folder, unlabelled)
    for f in (unlabelled / "labels").iterdir():
        f.write_text("")
    detector = package_model_path("detector.onnx")
    samples = load_synthetic(unlabelled, model_gsd=0.1)
    det = Detector(detector, tta=1)
    n_found = 0
    for smp in samples:
        assert not smp.pos
        found = det.detect_chip(smp.image, gsd=0.1, score_threshold=0.3)
        smp.hard, n = hard_negative_map(det.probability(smp.image), smp.pos, gsd=0.1)
        assert n >= len(found)   # the detector's own components, scored as it scores them (before its NMS)
        n_found += n
        if n:
            centre = np.array(found[0].polygon.centroid.coords[0])
            assert smp.hard[int(centre[1]), int(centre[0])] == 255
    marked = [smp for smp in samples if smp.hard is not None]
    assert n_found >= 2 and marked
    a = make_batch(np.random.default_rng([0, 0]), marked, 128, AugmentConfig())
    b = make_batch(np.random.default_rng([0, 0]), marked, 128, AugmentConfig(), hard_weight=3.0)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and np.all(a[2] == 1.0)
    assert b[2].max() <= 4.0 + 1e-6
    out = tmp_path / "hard.onnx"
    s = train_detector(out=out, synthetic=[unlabelled], epochs=1, max_steps=2, batch_size=2, crop=96,
                       model_gsd=0.1, hard_negatives_from=detector, hard_negatives_on="synthetic")
    hard = Detector(out).metadata["training_data"]["hard_negatives"]
    assert s["steps"] == 2 and hard["weight"] == 3.0 and hard["score"] == 0.3 and hard["on"] == "synthetic"
    assert hard["by_domain"]["synthetic"] == {"images": len(samples), "images_with_fp": len(marked),
                                              "fp_regions": n_found}
    # several detectors: the union of their maps (the same detector twice marks the same pixels)
    union = tmp_path / "union.onnx"
    train_detector(out=union, synthetic=[unlabelled], epochs=1, max_steps=1, batch_size=2, crop=96,
                   model_gsd=0.1, hard_negatives_from=[detector, out], hard_negatives_on="synthetic")
    hu = Detector(union).metadata["training_data"]["hard_negatives"]
    assert hu["from"] == ["detector.onnx", "hard.onnx"] and len(hu["version"]) == 2
    assert hu["sha256_16"] == [hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16] for p in (detector, out)]
    assert hu["fp_regions_by_detector"][0] == n_found
    assert hu["by_domain"]["synthetic"]["fp_regions"] == n_found + hu["fp_regions_by_detector"][1]
    assert hu["by_domain"]["synthetic"]["images_with_fp"] >= len(marked)
    with pytest.raises(InputFileNotFoundError, match="--hard-negatives-from"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder], hard_negatives_from=tmp_path / "no.onnx")
    with pytest.raises(OptionError, match="hard_negative_weight"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder], hard_negative_weight=0)
    with pytest.raises(ModelError, match="--hard-negatives-from: classifier.onnx is a crossing classifier"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder],
                       hard_negatives_from=package_model_path("classifier.onnx"))
    with pytest.raises(OptionError, match="hard_negatives_on"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder], hard_negatives_on="roofs")
    # by default only the real tiles are mined: renders alone give none
    s = train_detector(out=tmp_path / "d.onnx", synthetic=[unlabelled], epochs=1, max_steps=1, batch_size=2, crop=96,
                       model_gsd=0.1, hard_negatives_from=detector)
    assert Detector(tmp_path / "d.onnx").metadata["training_data"]["hard_negatives"]["by_domain"] == {}
    assert not (tmp_path / "x.onnx").exists()


def test_crossing_degradations_in_batches_and_training(synth_folder, tmp_path):
    """``wear_p`` / ``canopy_p`` change the crops and reach the metadata; the label of a degraded
    crop stays as it was; 0 leaves every crop of a seed as it was."""
    from zebra_gis.errors import OptionError
    from zebra_gis.training.detector import make_batch, train_detector

    samples = load_synthetic(synth_folder, model_gsd=0.2)
    a = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig())
    b = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig(wear_p=0.0, canopy_p=0.0))
    c = make_batch(np.random.default_rng([0, 0]), samples, 96, AugmentConfig(wear_p=1.0, canopy_p=1.0))
    assert np.array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])
    assert np.array_equal(a[1][0], c[1][0])    # the first crop's geometry is drawn before, its label kept
    out = tmp_path / "wc.onnx"
    train_detector(out=out, synthetic=[synth_folder], epochs=1, max_steps=1, batch_size=2, crop=96,
                   wear_p=0.3, canopy_p=0.5)
    aug = Detector(out).metadata["training"]["augmentation"]
    assert "worn p=0.3" in aug and "canopy shadow p=0.5" in aug
    with pytest.raises(OptionError, match="wear_p and canopy_p"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder], canopy_p=1.5)
    assert not (tmp_path / "x.onnx").exists()


def test_augmentation_keeps_mask_and_polygons_aligned():
    rng = np.random.default_rng(3)
    poly = np.array([[60.0, 40.0], [120.0, 50.0], [115.0, 80.0], [55.0, 70.0]])
    img = np.zeros((200, 200, 3), np.uint8)
    mask = rasterise([poly], (200, 200))
    for _ in range(5):
        m = geometric_matrix(rng, (90.0, 60.0), 128, AugmentConfig())
        _, wm = warp_sample(img, mask, m, 128)
        expect = rasterise([transform_points(poly, m)], (128, 128))
        inter = np.logical_and(wm > 127, expect > 127).sum()
        union = np.logical_or(wm > 127, expect > 127).sum()
        assert inter / union > 0.9


def _painted_zebra(size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Grey asphalt (value 90 ± noise) with a zebra of seven 4-px stripes (value 220) at 0.125 m/px,
    and its label mask (the painted area, 255)."""
    rng = np.random.default_rng(5)
    img = np.clip(rng.normal(90, 4, (size, size, 3)), 0, 255).astype(np.uint8)
    y0, y1 = 100, 148                                  # 6 m long stripes
    for k in range(7):                                 # 0.5 m stripes, 0.5 m gaps
        img[y0:y1, 100 + 8 * k:104 + 8 * k] = 220
    mask = np.zeros((size, size), np.uint8)
    mask[y0:y1, 100:156] = 255
    return img, mask


def test_degrade_crossings_wears_and_shades_only_the_labelled_crossing():
    """Worn paint and canopy shadow act on and around the labelled crossing, nowhere else; off,
    they return the crop as it was and draw no random number (a seed's crops stay as before)."""
    img, mask = _painted_zebra()
    stripes = (img[..., 0] > 200) & (mask > 0)
    far = np.zeros(mask.shape, bool)
    far[:, :20] = True                                 # 80 px (10 m) from the crossing
    rng = np.random.default_rng(0)
    assert degrade_crossings(rng, img, mask, AugmentConfig()) is img
    assert rng.random() == np.random.default_rng(0).random()
    assert degrade_crossings(rng, img, np.zeros_like(mask), AugmentConfig(wear_p=1, canopy_p=1)) is img

    contrast0 = img[stripes].mean() - img[~stripes & (mask > 0)].mean()
    worn_contrast, shade = [], []
    for seed in range(8):
        w = degrade_crossings(np.random.default_rng(seed), img, mask, AugmentConfig(wear_p=1))
        assert w.dtype == np.uint8 and w.shape == img.shape
        assert np.array_equal(w[far], img[far])        # wear stays on the paint
        worn_contrast.append(w[stripes].mean() - w[~stripes & (mask > 0)].mean())
        c = degrade_crossings(np.random.default_rng(seed), img, mask, AugmentConfig(canopy_p=1))
        assert np.abs(c[:, :8].astype(int) - img[:, :8]).max() <= 1   # crowns ≤ 10 m across, near the paint
        shade.append(1 - c[mask > 0].astype(float).mean() / img[mask > 0].astype(float).mean())
    # the paint loses 10-90 % of its contrast against the asphalt (blotches, 40-90 % strength)
    lost = 1 - np.array(worn_contrast) / contrast0
    assert lost.min() > 0.05 and lost.max() < 0.95 and np.median(lost) > 0.15, lost
    # the shadow darkens the crossing (to 25-55 % where it falls) somewhere on it in every draw
    assert min(shade) > 0.03 and max(shade) < 0.8, shade


def test_merge_touching_labels():
    a = np.array([[0, 0], [10, 0], [10, 5], [0, 5]], float)
    b = a + [15, 0]      # 5 px away
    c = a + [100, 0]
    merged = merge_touching([a, b, c], tol_px=6)
    assert len(merged) == 2
    areas = sorted(Polygon(m).area for m in merged)
    assert areas == pytest.approx([50, 125])
    assert len(merge_touching([a, b, c], tol_px=4)) == 3


def test_spatial_split_groups_overlapping_tiles(tmp_path):
    """Tiles cut with overlap from one image are linked and kept on one side of the split."""
    patch, _ = rendered_chips()[0]
    big = cv2.resize(patch.image, (768, 768))
    paths = []
    for k, (x, y) in enumerate([(0, 0), (120, 40), (220, 160)]):
        p = tmp_path / f"a{k}.jpg"
        cv2.imwrite(str(p), big[y:y + 512, x:x + 512, ::-1])
        paths.append(p)
    other = rendered_chips()[3][0].image
    for k in range(3):
        p = tmp_path / f"b{k}.jpg"
        cv2.imwrite(str(p), np.rot90(other, k)[..., ::-1])
        paths.append(p)
    links = find_links(paths)
    pairs = {(i, j) for i, j, kind, _ in links if kind == "overlap"}
    assert {(0, 1), (1, 2)} <= pairs
    assert not any(i >= 3 or j >= 3 for i, j in pairs)  # rotated copies share no translation
    groups = group_tiles(len(paths), links)
    assert groups[0] == groups[1] == groups[2] and len(set(groups[3:])) == 3
    split = spatial_split(paths, val_fraction=0.3, seed=0, cache=tmp_path / "split.json")
    a_names = {str(p) for p in paths[:3]}
    assert a_names <= set(split["train"]) or a_names <= set(split["val"])
    again = spatial_split(paths, val_fraction=0.3, seed=0, cache=tmp_path / "split.json")
    assert again["val"] == split["val"]
    (tmp_path / "split.json").write_text('{"paths": [')  # a cache cut off: computed again, not a JSONDecodeError
    assert spatial_split(paths, val_fraction=0.3, seed=0, cache=tmp_path / "split.json")["val"] == split["val"]


def test_label_scans_and_patch_records_refuse_bad_values_in_one_line(tmp_path):
    from zebra_gis.errors import CorruptFileError
    from zebra_gis.training.data import load_synthetic, scan_yolo_labels

    lab = tmp_path / "a.txt"
    poly = " 0.1 0.1 0.2 0.1 0.2 0.2"
    lab.write_text(f"2{poly}\ninf{poly}\n1.5{poly}\n2.0{poly}\n")
    scan = scan_yolo_labels([lab])
    assert scan.polygons == {2: 2}  # inf raised OverflowError, 1.5 counted as class 1
    folder = tmp_path / "patches"
    (folder / "images").mkdir(parents=True)
    (folder / "orientation.json").write_text('{"gsd": 0.1, ')
    with pytest.raises(CorruptFileError, match=r"orientation.json is not valid JSON"):
        load_synthetic(folder, model_gsd=0.125)


def test_render_patch_set_takes_synth_options(tmp_path):
    """A heavily degraded training set: the options reach the renderer and are recorded."""
    from test_models import BBOX, HELSINKI

    from zebra_gis.synth.options import SynthOptions
    from zebra_gis.training.synthdata import render_patch_set

    hard = SynthOptions(wear_share=1.0, vehicle_on_crossing_share=0.0)
    render_patch_set(HELSINKI, tmp_path / "h", n=3, bbox=BBOX, gsd=0.2, size=128, seed=3, options=hard)
    render_patch_set(HELSINKI, tmp_path / "n", n=3, bbox=BBOX, gsd=0.2, size=128, seed=3,
                     options=SynthOptions(wear_share=0.0, vehicle_on_crossing_share=0.0))
    mh = json.loads((tmp_path / "h" / "orientation.json").read_text())
    mn = json.loads((tmp_path / "n" / "orientation.json").read_text())
    assert mh["options"]["wear_share"] == 1.0 and mn["options"]["wear_share"] == 0.0
    ch = [c for im in mh["images"].values() for c in im["crossings"]]
    cn = [c for im in mn["images"].values() for c in im["crossings"]]
    assert ch and all("wear" in c["degradations"] for c in ch)
    assert not any("wear" in c["degradations"] for c in cn)
    assert np.mean([c["faded_fraction"] for c in ch]) > np.mean([c["faded_fraction"] for c in cn]) + 0.1


def test_render_patch_set_centres_patches_on_the_hard_negatives_asked_for(tmp_path):
    """``negative_kinds`` restricts the hard negatives patches are centred on; balanced, every kind
    present gets its share (by default an instance is drawn, so common kinds dominate); an unknown
    kind is a one-line error before any rendering."""
    from test_models import BBOX, HELSINKI

    from zebra_gis.errors import OptionError
    from zebra_gis.training.synthdata import render_patch_set

    kw = dict(bbox=BBOX, gsd=0.2, size=96, crossing_share=0.0, negative_share=1.0)
    render_patch_set(HELSINKI, tmp_path / "s", n=4, seed=3, negative_kinds=("striped_roof",), **kw)
    ms = json.loads((tmp_path / "s" / "orientation.json").read_text())
    assert ms["negative_kinds"] == ["striped_roof"] and ms["negatives_available"]["striped_roof"] >= 1
    assert [im["kind"] for im in ms["images"].values()] == ["negative:striped_roof"] * 4
    render_patch_set(HELSINKI, tmp_path / "b", n=20, seed=4, balance_negative_kinds=True, **kw)
    mb = json.loads((tmp_path / "b" / "orientation.json").read_text())
    avail = mb["negatives_available"]
    assert len(avail) >= 3 and mb["balance_negative_kinds"] is True
    kinds = [im["kind"].split(":")[1] for im in mb["images"].values()]
    assert set(kinds) <= set(avail) and len(set(kinds)) >= 3
    assert max(kinds.count(k) for k in set(kinds)) <= 10      # no kind takes half of 20 draws
    with pytest.raises(OptionError, match="negative_kinds"):
        render_patch_set(HELSINKI, tmp_path / "x", n=1, negative_kinds=("zebra",), **kw)
    assert not (tmp_path / "x").exists()


def test_classifier_candidates_include_the_rendered_hard_negatives(tmp_path):
    """Patches rendered near a hard negative record it (``target_xy``); the classifier's candidates
    then hold a negative crop centred on it, mapped through the patch's affine at the model GSD."""
    from shapely.geometry import Point
    from test_models import BBOX, HELSINKI

    from zebra_gis.training.classifier import _target_px, candidates
    from zebra_gis.training.synthdata import render_patch_set

    render_patch_set(HELSINKI, tmp_path / "r", n=6, bbox=BBOX, gsd=0.2, size=128, seed=5, crossing_share=0.5,
                     negative_share=0.5, negative_kinds=("striped_roof",))
    meta = json.loads((tmp_path / "r" / "orientation.json").read_text())
    kinds = [im["kind"] for im in meta["images"].values()]
    assert set(kinds) == {"crossing", "negative:striped_roof"}
    for model_gsd in (0.2, 0.1):
        samples = load_synthetic(tmp_path / "r", model_gsd=model_gsd)
        for s in samples:
            x, y = _target_px(s, model_gsd)
            # the patch centre is the target plus the renderer's jitter: the same offset in metres
            cx, cy = s.info["center"]
            off_m = float(np.hypot(s.info["target_xy"][0] - cx, s.info["target_xy"][1] - cy))
            off_px = float(np.hypot(x - s.image.shape[1] / 2, y - s.image.shape[0] / 2))
            assert off_px * model_gsd == pytest.approx(off_m, abs=0.05)
            if s.info["kind"] == "crossing" and 0 <= x < s.image.shape[1] and 0 <= y < s.image.shape[0]:
                assert min(Polygon(p).distance(Point(x, y)) for p in s.pos) * model_gsd < 0.3
    cands = candidates(samples, gsd=0.1, rng=np.random.default_rng(0), n_random=0)
    neg = [c for c in cands if c[4] == "synth_negative"]
    n_roof_inside = sum(1 for s in samples if s.info["kind"] == "negative:striped_roof"
                        and all(0 <= v < n for v, n in zip(_target_px(s, 0.1), s.image.shape[1::-1], strict=True)))
    assert 1 <= len(neg) <= n_roof_inside and all(c[3] == 0 for c in neg)
    for k, x, y, _lab, _kind in neg:
        assert samples[k].info["kind"] == "negative:striped_roof"
        assert all(Polygon(p).distance(Point(x, y)) * 0.1 > 3.0 for p in samples[k].pos)
    # folders rendered before targets were recorded (and Poznań tiles) add none
    bare = Sample(image=samples[0].image, pos=[], neg=[], mask=samples[0].mask)
    assert _target_px(bare, 0.1) is None
    assert [c for c in candidates([bare], gsd=0.1, rng=np.random.default_rng(0)) if c[4] == "synth_negative"] == []


def test_training_seed_does_not_move_the_poznan_split(synth_folder, tmp_path):
    """Runs with other training seeds (for a model soup) keep the validation tiles of --split-seed."""
    import shutil

    from zebra_gis.training.detector import train_detector

    root = tmp_path / "pz"
    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
    imgs = sorted((synth_folder / "images").iterdir())
    for k, p in enumerate(imgs):  # Poznań layout: images/<split>/x.jpg ↔ labels/<split>/x.txt
        split = "train" if k % 2 else "val"
        shutil.copy(p, root / "images" / split / p.name)
        shutil.copy(synth_folder / "labels" / (p.stem + ".txt"), root / "labels" / split / (p.stem + ".txt"))
    cache = tmp_path / "split.json"
    kw = dict(poznan=root, epochs=1, max_steps=1, batch_size=2, crop=96, split_cache=cache, val_fraction=0.5)
    train_detector(out=tmp_path / "a.onnx", seed=0, **kw)
    first = json.loads(cache.read_text())
    train_detector(out=tmp_path / "b.onnx", seed=5, **kw)
    assert json.loads(cache.read_text()) == first and first["seed"] == 0
    c = train_detector(out=tmp_path / "c.onnx", seed=5, split_seed=3, **kw)
    assert json.loads(cache.read_text())["seed"] == 3
    # the metadata say which split it was: its seed, share and held-out tiles
    summary = c["data"]["poznan"]["split"]
    assert (summary["seed"], summary["val_fraction"]) == (3, 0.5)
    val = "\n".join(sorted(f"{Path(v).parent.name}/{Path(v).name}" for v in json.loads(cache.read_text())["val"]))
    assert summary["val_sha256_16"] == hashlib.sha256(val.encode()).hexdigest()[:16]


def test_unwritable_log_file_fails_before_training(synth_folder, tmp_path):
    from zebra_gis.errors import OutputError
    from zebra_gis.training.detector import train_detector

    with pytest.raises(OutputError, match="training log.*--log-file"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[synth_folder], max_steps=1,
                       log_file=tmp_path / "no" / "such" / "dir" / "log.jsonl")
    assert not (tmp_path / "x.onnx").exists()


def test_single_channel_head_leaves_the_probabilities_as_they_were():
    """The shipped detector's graph has the one-channel reshape before its final upsampling; taking
    it out gives the graph as exported before 1.3.2, which computes the same map on a rendered chip
    (and which ``single_channel_head`` turns back into the shipped graph)."""
    import onnx
    import onnxruntime as ort

    from zebra_gis.models.runtime import package_model_path
    from zebra_gis.training.export import single_channel_head

    shipped = onnx.load(str(package_model_path("detector.onnx")))
    assert not single_channel_head(shipped)  # already there: nothing inserted twice
    old = onnx.load(str(package_model_path("detector.onnx")))
    g = old.graph
    reshape = next(n for n in g.node if n.name == "/SingleChannelHead")
    resize = next(n for n in g.node if n.op_type == "Resize" and n.input[0] == reshape.output[0])
    resize.input[0] = reshape.input[0]
    g.node.remove(reshape)
    onnx.checker.check_model(old)
    img = rendered_chips()[0][0].image[:416, :416]
    x = np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32)

    def run(model):
        sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
        return sess.run(None, {"image": x})[0]

    p_old, p_new = run(old), run(shipped)
    assert p_new.shape == (1, 1, 416, 416) and p_old.max() > 0.9
    assert float(np.abs(p_new - p_old).max()) < 1e-5
    assert single_channel_head(old)
    onnx.checker.check_model(old)
    assert [t.name for t in old.graph.initializer].count("zebra_gis_single_channel_shape") == 1
    assert float(np.abs(run(old) - p_old).max()) < 1e-5
    assert [n.op_type for n in old.graph.node[-3:]] == ["Reshape", "Resize", "Sigmoid"]


def _own_city(synth_folder, root, *, cls: int = 0, suffix: str = ".png", boxes: bool = False):
    """A user's dataset in the Poznań layout from the rendered patches: crossings of class ``cls``,
    PNG tiles, images/train and images/val of their own."""
    imgs = sorted((synth_folder / "images").iterdir())
    for k, p in enumerate(imgs):
        split = "val" if k == 0 else "train"
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / "images" / split / (p.stem + suffix)), cv2.imread(str(p)))
        lines = []
        for line in (synth_folder / "labels" / (p.stem + ".txt")).read_text().splitlines():
            v = line.split()
            if v[0] != "2":
                continue
            xy = np.asarray(v[1:], float).reshape(-1, 2)
            if boxes:  # YOLO detection format: class cx cy w h
                (x0, y0), (x1, y1) = xy.min(0), xy.max(0)
                lines.append(f"{cls} {(x0 + x1) / 2:.6f} {(y0 + y1) / 2:.6f} {x1 - x0:.6f} {y1 - y0:.6f}")
            else:
                lines.append(f"{cls} " + " ".join(v[1:]))
        (root / "labels" / split / (p.stem + ".txt")).write_text("\r\n".join(lines) + "\r\n")
    return root


def test_a_city_of_ones_own_trains_with_its_class_id_split_and_version(synth_folder, tmp_path):
    """Tiles of another city (PNG, crossings labelled 0, its own train/val folders): the class id
    names them (with the default 2 the crossings became negatives and training 'succeeded' on no
    crossing), --keep-split validates on images/val (the spatial re-split trained on 4 of 5 of a
    user's val tiles), and the metadata says which data, class and version the model has."""
    from zebra_gis.errors import EmptyAreaError
    from zebra_gis.training.classifier import train_classifier
    from zebra_gis.training.detector import train_detector

    root = _own_city(synth_folder, tmp_path / "city")
    kw = dict(poznan=root, epochs=1, max_steps=1, batch_size=2, crop=96, model_gsd=0.2)
    with pytest.raises(EmptyAreaError, match=r"no crossing polygon of class 2.*class 0: \d+.*--crossing-class 0"):
        train_detector(out=tmp_path / "d.onnx", **kw)
    with pytest.raises(EmptyAreaError, match="--crossing-class 0"):
        train_classifier(out=tmp_path / "c.onnx", poznan=root, epochs=1, max_steps=1, batch_size=4)
    s = train_detector(out=tmp_path / "d.onnx", crossing_class=0, keep_split=True, model_version="city-0.1", **kw)
    pz = s["data"]["poznan"]
    n = len(list((synth_folder / "images").iterdir()))
    assert (pz["train_tiles"], pz["val_tiles"], pz["crossing_class"], pz["folder"]) == (n - 1, 1, 0, "city")
    assert pz["train_crossings"] > 0 and pz["val_crossings"] > 0 and pz["split"]["method"] == "folders"
    md = Detector(tmp_path / "d.onnx").metadata
    assert md["version"] == "city-0.1" and "'city'" in md["license_note"] and "Poznan" not in md["license_note"]
    # which tiles were held out (a hash of their split/name list) and the software it was made with
    val = sorted(f"val/{p.name}" for p in (root / "images" / "val").iterdir())
    assert pz["split"]["val_sha256_16"] == hashlib.sha256("\n".join(val).encode()).hexdigest()[:16]
    import cv2
    import torch

    assert md["software"]["torch"] == torch.__version__ and md["software"]["opencv"] == cv2.__version__
    assert set(md["software"]) == {"python", "zebra_gis", "torch", "numpy", "opencv", "onnx", "onnxruntime"}
    c = train_classifier(out=tmp_path / "c.onnx", poznan=root, epochs=1, max_steps=1, batch_size=4,
                         crossing_class=0, keep_split=True, model_version="city-cls-0.1")
    assert c["data"]["poznan"]["val_tiles"] == 1
    assert (c["data"]["poznan"]["train_crossings"], c["data"]["poznan"]["val_crossings"]) == (
        pz["train_crossings"], pz["val_crossings"])  # the classifier's summary counts them as the detector's
    assert c["data"]["poznan"]["split"]["val_sha256_16"] == pz["split"]["val_sha256_16"]
    assert Classifier(tmp_path / "c.onnx").metadata["software"] == md["software"]
    # box labels (YOLO detection format) are not polygons: said so, not trained on as no crossing
    boxes = _own_city(synth_folder, tmp_path / "boxes", cls=2, boxes=True)
    with pytest.raises(EmptyAreaError, match=r"YOLO box lines.*YOLO-seg polygons"):
        train_detector(out=tmp_path / "b.onnx", **{**kw, "poznan": boxes})


def test_a_fine_tune_keeps_the_settings_of_the_model_it_starts_from(synth_folder, tmp_path):
    """--init with the shipped ONNX and no --gsd/--crop/--threshold/--tta: the shipped model's
    (0.1 m, 320 px, 0.55, 4), not the from-scratch defaults (0.2 m: recall 0.867 -> 0.200 after 3
    steps on an audit's tiles); given ones still win."""
    from zebra_gis.models.runtime import package_model_path
    from zebra_gis.training.detector import train_detector

    shipped = package_model_path("detector.onnx")
    want = Detector(shipped).metadata
    kw = dict(synthetic=[synth_folder], epochs=1, max_steps=1, batch_size=1, init=shipped, lr=1e-12)
    train_detector(out=tmp_path / "ft.onnx", **kw)
    md = Detector(tmp_path / "ft.onnx").metadata
    assert (md["gsd_m"], md["input_size"], md["score_threshold"], md["tta"]) == \
        (want["gsd_m"], want["input_size"], want["score_threshold"], want["tta"]) == (0.1, [320, 320], 0.55, 4)
    train_detector(out=tmp_path / "ft2.onnx", crop=96, tta=1, **kw)
    md = Detector(tmp_path / "ft2.onnx").metadata
    assert (md["gsd_m"], md["input_size"], md["tta"]) == (0.1, [96, 96], 1)


def test_broken_training_tiles_and_labels_a_little_past_the_edge(synth_folder, tmp_path, caplog):
    """A truncated tile stops training naming it (it was trained on half grey); a label vertex up
    to 5 % past the edge, as annotation tools export, is clipped with a warning (it stopped the run
    with 'divide pixel coordinates'); farther is still an error; PNG tiles are read."""
    from zebra_gis.errors import CorruptFileError
    from zebra_gis.training.data import load_poznan, poznan_images, read_yolo_labels

    root = _own_city(synth_folder, tmp_path / "city", cls=2, suffix=".jpg")
    lab = tmp_path / "l.txt"
    lab.write_text("2 0.1 0.1 1.02 0.1 1.02 0.5 0.1 0.5\n")
    with caplog.at_level("WARNING", logger="zebra_gis.training.data"):
        ((c, xy),) = read_yolo_labels(lab, 100, 100)
    assert xy[:, 0].max() == 100.0 and "clipped" in caplog.text
    lab.write_text("2 0.1 0.1 1.2 0.1 1.2 0.5\n")
    with pytest.raises(CorruptFileError, match="coordinate 1.2 outside 0..1"):
        read_yolo_labels(lab, 100, 100)
    tile = poznan_images(root)[1]
    tile.write_bytes(tile.read_bytes()[: tile.stat().st_size // 2])
    with pytest.raises(CorruptFileError, match=rf"{tile.parent.name}/{tile.name} is a truncated or corrupt JPEG"):
        load_poznan(root, model_gsd=0.2)
    png = _own_city(synth_folder, tmp_path / "png", cls=2)
    assert [p.suffix for p in poznan_images(png)] == [".png"] * len(list((synth_folder / "images").iterdir()))
    assert sum(len(s.pos) for s in load_poznan(png, model_gsd=0.2)) > 0


def test_training_data_without_a_crossing_or_with_folders_of_one_name(synth_folder, tmp_path, caplog):
    """Label files missing: a run trained on no crossing exited 0; two folders named alike shared
    one record in the metadata (the second overwrote the first); a PNG patch folder said nothing
    of the format; --out model.pt beside --save-state overwrote the ONNX with the state."""
    import shutil

    from zebra_gis.detect import Detector as Det
    from zebra_gis.errors import EmptyAreaError, InputFileNotFoundError, OutputError
    from zebra_gis.training.detector import train_detector

    nolabels = tmp_path / "nolabels"
    shutil.copytree(synth_folder, nolabels)
    shutil.rmtree(nolabels / "labels")
    with pytest.raises(EmptyAreaError, match="hold .* images but no crossing label"):
        train_detector(out=tmp_path / "x.onnx", synthetic=[nolabels], epochs=1, max_steps=1, batch_size=2, crop=96,
                       model_gsd=0.1)
    png = tmp_path / "png"
    (png / "images").mkdir(parents=True)
    cv2.imwrite(str(png / "images" / "a.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(InputFileNotFoundError, match=r"holds no \.jpg patch \(only \.png files"):
        load_synthetic(png, model_gsd=0.1)
    with pytest.raises(OutputError, match="extension of torch state"):
        train_detector(out=tmp_path / "model.pt", synthetic=[synth_folder], save_state=True, epochs=1, max_steps=1)
    twin = tmp_path / "b" / synth_folder.name
    shutil.copytree(synth_folder, twin)
    out = tmp_path / "two.onnx"
    caplog.set_level("WARNING", logger="zebra_gis")
    train_detector(out=out, synthetic=[synth_folder, twin], synthetic_val=[synth_folder, twin], epochs=1,
                   max_steps=1, batch_size=2, crop=96, model_gsd=0.1)
    assert "two.onnx carries the code's version" in caplog.text and "--model-version" in caplog.text
    md = Det(out).metadata
    keys = [k for k in md["training_data"] if k.startswith("synthetic:")]
    assert keys == [f"synthetic:{synth_folder.name}", f"synthetic:{synth_folder.name}#2"]
    held = sorted(k for k in md["val_metrics"] if k.startswith("synthetic_heldout:"))
    assert held == [f"synthetic_heldout:{synth_folder.name}", f"synthetic_heldout:{synth_folder.name}#2"]


def test_classifier_fine_tunes_from_the_shipped_onnx(synth_folder, tmp_path):
    """``init``: the shipped classifier's weights are read back exactly, its batch norms calibrated,
    its settings kept; a short fine-tune stays the shipped model's function (a from-scratch run of
    the same steps does not separate anything), and a detector as ``init`` is refused first."""
    import torch

    from zebra_gis.errors import InputFileNotFoundError, ModelError
    from zebra_gis.models.runtime import package_model_path
    from zebra_gis.training.classifier import auc, train_classifier
    from zebra_gis.training.nets import CropClassifier, classifier_state_from_onnx

    shipped_path = package_model_path("classifier.onnx")
    shipped = Classifier(shipped_path)
    state, width = classifier_state_from_onnx(shipped_path)
    net = CropClassifier(width=width)
    net.load_state_dict(state)
    net.eval()
    x = np.random.default_rng(3).uniform(0, 255, (6, 3, 80, 80)).astype(np.float32)
    mean = torch.tensor([110.0, 112.0, 108.0]).view(1, 3, 1, 1)
    std = torch.tensor([55.0, 53.0, 52.0]).view(1, 3, 1, 1)
    torch_p = torch.sigmoid(net((torch.from_numpy(x) - mean) / std)).detach().numpy()
    ort_p = shipped.model.run(x)
    assert np.abs(torch_p - ort_p).max() < 1e-5

    # crossings' centres and background points 8 m or more from every crossing, at 0.1 m/px
    samples = load_synthetic(synth_folder, model_gsd=0.1)
    rng = np.random.default_rng(5)
    centres, labels, images = [], [], []
    for s in samples:
        polys = [Polygon(p) for p in s.pos]
        pts = [(p.centroid.x, p.centroid.y, True) for p in polys if 40 < p.centroid.x < 472 and 40 < p.centroid.y < 472]
        while sum(not lab for *_, lab in pts) < len(polys):
            q = rng.uniform(60, 452, 2)
            if all(p.distance(Point(q)) > 80 for p in polys):
                pts.append((q[0], q[1], False))
        images.append(s.image)
        centres.append(np.array([p[:2] for p in pts]))
        labels += [p[2] for p in pts]
    labels = np.array(labels)

    def probs(cls) -> np.ndarray:
        return np.concatenate([cls.classify(im, c, gsd=0.1) for im, c in zip(images, centres, strict=True)])

    p0 = probs(shipped)
    assert auc(p0, labels) >= 0.9

    kw = {"synthetic": [synth_folder], "epochs": 1, "max_steps": 3, "batch_size": 8, "seed": 4, "lr": 1e-4}
    s = train_classifier(out=tmp_path / "ft.onnx", init=shipped_path, **kw)
    tuned = Classifier(tmp_path / "ft.onnx")
    md = tuned.metadata
    assert md["gsd_m"] == pytest.approx(0.2) and md["input_size"] == [80, 80] and s["steps"] == 3
    init = md["training"]["init"]
    assert init["init"] == "classifier.onnx" and init["version"] == shipped.metadata["version"]
    assert len(init["sha256_16"]) == 16 and init["batchnorm_calibration"]["layers"] == 8
    p1 = probs(tuned)
    assert np.abs(p1 - p0).mean() < 0.05 and auc(p1, labels) >= 0.9

    train_classifier(out=tmp_path / "scratch.onnx", **kw)
    p2 = probs(Classifier(tmp_path / "scratch.onnx"))
    assert np.abs(p2 - p0).mean() > 4 * np.abs(p1 - p0).mean()

    # wrong starts: refused before any data is read, nothing written
    with pytest.raises(ModelError, match="it is a crossing detector"):
        train_classifier(out=tmp_path / "bad.onnx", synthetic=[tmp_path / "not-read"],
                         init=package_model_path("detector.onnx"))
    with pytest.raises(InputFileNotFoundError, match="--init"):
        train_classifier(out=tmp_path / "bad.onnx", synthetic=[tmp_path / "not-read"], init=tmp_path / "none.onnx")
    with pytest.raises(ModelError, match="width"):
        train_classifier(out=tmp_path / "bad.onnx", synthetic=[tmp_path / "not-read"], init=shipped_path,
                         width=(8, 16, 24, 32))
    assert not (tmp_path / "bad.onnx").exists()


# --- cases found by mutation testing, second round (thirty-third session)


def test_yolo_coordinates_scale_by_width_and_height(tmp_path):
    """Normalised YOLO-seg x scale by the image width and y by its height (a 200 x 100 px tile),
    the class id is the first number."""
    lab = tmp_path / "t.txt"
    lab.write_text("2 0.1 0.2 0.5 0.2 0.5 0.9\n")
    ((cls, xy),) = read_yolo_labels(lab, 200, 100)
    assert cls == 2
    assert np.allclose(xy, [[20.0, 20.0], [100.0, 20.0], [100.0, 90.0]])


def test_a_hard_negative_grown_next_to_a_label_never_covers_the_label():
    """A false positive 3 px beside a labelled crossing is grown by 0.5 m (5 px): the growth stops at
    the label, whose pixels stay 0, and covers the gap."""
    gsd = 0.1
    prob = np.zeros((100, 200), np.float32)
    label = np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 60.0], [20.0, 60.0]])
    prob[20:60, 20:80] = 0.9     # the labelled crossing, found
    prob[20:60, 83:140] = 0.8    # a false positive beside it
    m, n = hard_negative_map(prob, [label], gsd=gsd, score_threshold=0.5)
    assert n == 1
    on_label = rasterise([label], prob.shape) > 0
    assert on_label[20:60, 79].all() and m[on_label].max() == 0
    assert m[25:55, 81:83].min() == 255 and m[20:60, 83:140].min() == 255


def test_tile_split_uses_the_first_max_images_tiles_in_path_order(tmp_path):
    """``max_images`` keeps the first that many tiles (sorted by path: images/train before
    images/val) before the split, no more."""
    import cv2

    from zebra_gis.training.data import tile_split

    for split, names in (("train", "abc"), ("val", "de")):
        (tmp_path / "images" / split).mkdir(parents=True)
        (tmp_path / "labels" / split).mkdir(parents=True)
        for n in names:
            cv2.imwrite(str(tmp_path / "images" / split / f"{n}.png"), np.zeros((8, 8, 3), np.uint8))
            (tmp_path / "labels" / split / f"{n}.txt").write_text("0 0.1 0.1 0.5 0.1 0.5 0.5\n")
    s = tile_split(tmp_path, keep_split=True, val_fraction=0.2, seed=0, cache=None, max_images=4, crossing_class=0)
    assert [p.split("/")[-1] for p in s["train"]] == ["a.png", "b.png", "c.png"]
    assert [p.split("/")[-1] for p in s["val"]] == ["d.png"]
    assert s["summary"]["method"] == "folders" and s["summary"]["val"] == 1


def test_a_fractional_class_id_is_refused_naming_the_line(tmp_path):
    """The first number of a YOLO-seg line is a class id: ``1.5`` is no class (it was not read
    as class 1), the file and line are named."""
    import pytest

    from zebra_gis.errors import CorruptFileError

    lab = tmp_path / "t.txt"
    lab.write_text("0 0.1 0.1 0.5 0.1 0.5 0.5\n1.5 0.1 0.1 0.5 0.1 0.5 0.5\n")
    with pytest.raises(CorruptFileError, match=r"t\.txt:2: class '1\.5' is not a class id"):
        read_yolo_labels(lab, 100, 100)


def test_poznan_folder_mistakes_are_one_line_naming_the_problem(synth_folder, tmp_path):
    """A wrong --poznan path said "has no images/ folder" of a folder that does not exist; a folder
    without labels/ was split and loaded, then said "no crossing label"; a folder whose tiles the
    spatial split put in validation whole said "no training images ... check the paths"."""
    import shutil

    from zebra_gis.errors import EmptyAreaError, InputFileNotFoundError
    from zebra_gis.training.classifier import train_classifier
    from zebra_gis.training.detector import train_detector

    kw = dict(epochs=1, max_steps=1, batch_size=2, crop=96, model_gsd=0.1, threads=1)
    with pytest.raises(InputFileNotFoundError, match=r"the dataset folder \S+nope does not exist; check the --poznan"):
        train_detector(out=tmp_path / "x.onnx", poznan=tmp_path / "nope", **kw)
    root = _own_city(synth_folder, tmp_path / "city", cls=2, suffix=".jpg")
    with pytest.raises(InputFileNotFoundError, match="an images/ folder itself: pass the folder above it"):
        train_detector(out=tmp_path / "x.onnx", poznan=root / "images", **kw)
    shutil.rmtree(root / "labels")
    for train, extra in ((train_detector, {"crop": 96}), (train_classifier, {})):
        with pytest.raises(InputFileNotFoundError, match=r"city has no labels/ folder \(YOLO-seg, e\.g\. "
                                                         r"labels/train/p000001\.txt for images/train/p000001\.jpg\)"):
            train(out=tmp_path / "x.onnx", poznan=root, epochs=1, max_steps=1, batch_size=2, model_gsd=0.1, **extra)
    (root / "labels").mkdir()  # an empty labels/ folder: negative tiles only, refused for want of a crossing
    with pytest.raises(EmptyAreaError, match="no crossing label"):
        train_detector(out=tmp_path / "x.onnx", poznan=root, **kw)
    one = _own_city(synth_folder, tmp_path / "one", cls=2, suffix=".jpg")
    for p in sorted((one / "images" / "train").iterdir()):
        p.unlink()
    with pytest.raises(EmptyAreaError, match=r"the split of --poznan \S+one leaves no training tile: its 1 tile\(s\) "
                                             r"in 1 spatial group\(s\) all went to validation"):
        train_detector(out=tmp_path / "x.onnx", poznan=one, **kw)
    # with renders to train on, the lone tile validates
    s = train_detector(out=tmp_path / "y.onnx", poznan=one, synthetic=[synth_folder], **kw)
    assert s["data"]["poznan"]["train_tiles"] == 0 and s["data"]["poznan"]["val_tiles"] == 1


def test_classifier_metadata_name_the_mining_detector_by_version_and_hash(synth_folder, tmp_path):
    """The hard negatives' detector was recorded by file name only ("detector.onnx": any release of
    the shipped detector); now its version and sha256 as well, as ``training.init`` records a start."""
    from zebra_gis.models.runtime import package_model_path
    from zebra_gis.training.classifier import train_classifier

    shipped = package_model_path("detector.onnx")
    out = tmp_path / "cls.onnx"
    train_classifier(out=out, synthetic=[synth_folder], detector=shipped, epochs=1, max_steps=1, batch_size=8,
                     threads=1)
    tr = Classifier(out).metadata["training"]
    assert tr["hard_negatives_from"] == "detector.onnx"
    assert tr["hard_negatives_from_version"] == Detector(shipped).version
    assert tr["hard_negatives_from_sha256_16"] == hashlib.sha256(shipped.read_bytes()).hexdigest()[:16]
