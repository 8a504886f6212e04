"""Benchmark: CPU of the stages after detection on an OSM extract (no imagery): the road model,
``verify_location``, ``conflate_with_osm``, ``crossing_control``, ``links_from_crossings`` and
``verification_sweep`` (16 location checks: 8 width factors, two rules).

Usage::

    python benchmarks/verify_links_osm.py [OSM_FILE] [--rounds 3]
    python benchmarks/verify_links_osm.py /work/shared/data/osm/paris_bss_valhalla.osm.pbf --compare /work/main

The detections are the extract's OSM crossing nodes within ``w/2`` of their nearest road (what a
detector reports), walking square to that road, with ``score`` and ``cls_score`` 0.9; the sweep's
truth is the same points. Printed: the median over ``--rounds`` of each stage's process CPU (s) and
a hash of every output (each frame's attributes as JSON and its geometries' WKB), which must be the
same before and after a change that keeps the outputs. ``--compare CHECKOUT`` also runs the script
on another checkout's code (``PYTHONPATH=CHECKOUT``, in a subprocess) in the same minutes, rounds
interleaved, and prints both side by side: ``before`` is that checkout, ``after`` this one.

Data: OpenStreetMap © OpenStreetMap contributors (ODbL).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "sample_data" / "paris_sample.osm.bz2"
STAGES = ("roads", "verify", "conflate", "control", "links", "sweep")


def _round(path: str) -> tuple[dict[str, float], str, dict[str, int]]:
    """One run of every stage: (CPU s per stage, hash of the outputs, sizes)."""
    import numpy as np
    import shapely

    from zebra_gis.conflate import conflate_with_osm, crossing_control
    from zebra_gis.geo import carriageway_widths_m
    from zebra_gis.links import links_from_crossings
    from zebra_gis.roads import road_model_from_file
    from zebra_gis.verification_report import verification_sweep
    from zebra_gis.verify import decide, verify_location

    cpu: dict[str, float] = {}

    def stage(name, f):
        c0 = time.process_time()
        out = f()
        cpu[name] = time.process_time() - c0
        return out

    model = stage("roads", lambda: road_model_from_file(path))
    cr = model.osm_crossings.to_crs(model.crs)
    nodes = cr[cr["kind"] == "node"].reset_index(drop=True)
    w = carriageway_widths_m(model.roads, purpose="for the benchmark")
    _, near = model.roads.sindex.nearest(nodes.geometry.values, return_all=False)
    on = shapely.distance(nodes.geometry.values, model.roads.geometry.values[near]) <= w[near] / 2
    det = nodes.loc[on, ["geometry"]].reset_index(drop=True)
    det["crossing_id"] = np.arange(len(det))
    det["score"] = det["cls_score"] = 0.9
    det["crossing_bearing_deg"] = (model.roads["bearing_deg"].to_numpy()[near][on] + 90.0) % 180.0
    extent = model.data_extent_polygon()
    v = stage("verify", lambda: verify_location(det, blocks=model.blocks, roads=model.roads, extent=extent))
    v["cls_valid"] = True
    v = decide(v)
    c, o = stage("conflate", lambda: conflate_with_osm(v, model.osm_crossings, roads=model.roads))
    ctrl = stage("control", lambda: crossing_control(c, model.osm_crossings))
    links = stage("links", lambda: links_from_crossings(c[c["verified"]], model.blocks, roads=model.roads))
    sweep = stage("sweep", lambda: verification_sweep(det, det, blocks=model.blocks, roads=model.roads,
                                                      data_extent=extent))
    h = hashlib.sha1()
    for df in (model.roads, model.blocks, model.intersections, v, c, o, links):
        h.update(df.drop(columns="geometry").to_json(default_handler=str, double_precision=15).encode())
        h.update(b"".join(shapely.to_wkb(df.geometry.values)))
    h.update(sweep.to_json(double_precision=15).encode())
    h.update(json.dumps([str(x) for x in ctrl]).encode())
    sizes = {"roads": len(model.roads), "blocks": len(model.blocks), "detections": len(det),
             "verified": int(v["verified"].sum()), "links": len(links)}
    return cpu, h.hexdigest()[:16], sizes


def _child(path: str, rounds: int) -> None:
    for _ in range(rounds):
        cpu, digest, sizes = _round(path)
        print(json.dumps({"cpu": cpu, "hash": digest, "sizes": sizes}), flush=True)


def _run(pythonpath: str, path: str) -> dict:
    env = {**os.environ, "PYTHONPATH": pythonpath, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, __file__, path, "--child", "--rounds", "1"], env=env,
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("osm", nargs="?", default=str(DEFAULT))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compare", default=None, help="another checkout (its root), measured as 'before'")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.osm, a.rounds)
        return
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    labels = {"before": str(Path(a.compare).resolve())} if a.compare else {}
    labels["after"] = str(ROOT)
    for _ in range(a.rounds):
        for label, tree in labels.items():
            runs[label].append(_run(tree, a.osm))
    print(f"{Path(a.osm).name}: {runs['after'][0]['sizes']}")
    header = f"{'stage':10s}" + "".join(f"{k + ' s':>12s}" for k in labels) + ("   saved" if a.compare else "")
    print(header)
    for st in STAGES:
        med = {k: statistics.median(r["cpu"][st] for r in runs[k]) for k in labels}
        line = f"{st:10s}" + "".join(f"{med[k]:12.3f}" for k in labels)
        if a.compare:
            line += f"   {med['before'] - med['after']:6.3f} s ({med['before'] / max(med['after'], 1e-9):.2f}x)"
        print(line)
    hashes = {k: {r["hash"] for r in runs[k]} for k in labels}
    print("outputs hash: " + ", ".join(f"{k} {' '.join(sorted(v))}" for k, v in hashes.items())
          + (f"  ({'identical' if hashes['before'] == hashes['after'] else 'DIFFERENT'})" if a.compare else ""))


if __name__ == "__main__":
    main()
