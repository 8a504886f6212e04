"""Benchmark: CPU of the orientation stage alone, on the windows a sample run measures.

Usage::

    python benchmarks/orientation_cpu.py --record windows.pkl          # run the pipeline, keep its windows
    python benchmarks/orientation_cpu.py --windows windows.pkl [--rounds 3] [--method default]

``--record`` runs ``detect_crossings`` on the whole sample in corridor mode (as the demo) and pickles
every :class:`~zebra_gis.orientation.OrientationWindow` the pipeline measures (102 on the sample).
``--windows`` measures them all with :func:`~zebra_gis.orientation.orient_window` and prints the
process CPU seconds of each round, their median, and a hash of every result field: run it with
``PYTHONPATH`` set to two checkouts in turn (interleaved) to compare their speed, and their hashes
to check that the results are the same to the bit.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import pickle
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--record", type=Path)
    ap.add_argument("--windows", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--method", default=None)
    a = ap.parse_args()
    import zebra_gis.pipeline as P

    if a.record:
        rec = []
        real = P.orient_window

        def keep(w, **k):
            rec.append((w, k))
            return real(w, **k)

        P.orient_window = keep
        P.detect_crossings(osm=ROOT / "sample_data" / "paris_sample.osm.bz2",
                           imagery=ROOT / "sample_data" / "paris_sample_ortho.tif", mode="corridors")
        a.record.write_bytes(pickle.dumps(rec))
        print(f"{len(rec)} windows recorded in {a.record}")
    if a.windows:
        from zebra_gis.orientation import orient_window

        rec = pickle.loads(a.windows.read_bytes())
        cpu = []
        for _ in range(a.rounds):
            out = []
            c0 = time.process_time()
            for w, k in rec:
                out.append(dataclasses.astuple(orient_window(w, **(dict(k, method=a.method) if a.method else k))))
            cpu.append(time.process_time() - c0)
        h = hashlib.sha256(pickle.dumps(out)).hexdigest()[:16]
        print(f"{len(rec)} windows: CPU {statistics.median(cpu):.2f} s median "
              f"(rounds {', '.join(f'{c:.2f}' for c in cpu)}); results hash {h}")


if __name__ == "__main__":
    main()
