"""Benchmark: CPU of ``links_from_crossings(roads=)`` as the roads layer grows (its road look-ups
should not grow with roads far from every crossing; ``tests/test_conflate.py`` holds the
conflation's look-ups to the roads near each node the same way).

Usage: python benchmarks/links_roads.py [--copies 10000] [--rounds 3]

The links case is the tests' hand-made dual carriageway (``tests/test_chips_links.py``): 100
crossings over it, with its 4 road lines alone and with ``--copies`` copies of them 10 km away
(a city's road layer). Rounds are interleaved and the median of the rounds is printed, in s of
process CPU; the links of both are checked to be identical.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import geopandas as gpd
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import test_chips_links as T  # noqa: E402

from zebra_gis.links import links_from_crossings  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--copies", type=int, default=10_000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    blocks, roads, cr = T._dual_carriageway()
    many = gpd.GeoDataFrame(pd.concat([cr.assign(crossing_id=cr.crossing_id + 10 * k) for k in range(50)],
                                      ignore_index=True), crs=cr.crs)
    city = T._with_far_roads(roads, args.copies)
    city.sindex  # built once, as the road model's  # noqa: B018
    times: dict[str, list[float]] = {"own": [], "city": []}
    out = {}
    for _ in range(args.rounds):
        for label, rr in (("own", roads), ("city", city)):
            t0 = time.process_time()
            out[label] = links_from_crossings(many, blocks, roads=rr)
            times[label].append(time.process_time() - t0)
    assert out["own"].road_edge_ids.tolist() == out["city"].road_edge_ids.tolist()
    own, big = statistics.median(times["own"]), statistics.median(times["city"])
    print(f"links_from_crossings, {len(many)} crossings: {len(roads)} roads {own:.3f} s, "
          f"{len(city)} roads {big:.3f} s (x{big / own:.2f})")


if __name__ == "__main__":
    main()
