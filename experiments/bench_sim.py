"""Simulator speed: a 1000 s drive (200 Hz) with and without writing the Boreas folder.

    /work/venv/bin/python experiments/bench_sim.py [--route suburbs|campus|boreas:SEQ_DIR] [--scenario drift]
        [--preset default|hilly|realistic|consumer]

Target: <= 10 s for 1000 s including the files. Prints the best of ``--repeat`` runs.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ogfg.sim import simulate, write_boreas


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--route", default="suburbs")
    ap.add_argument("--scenario", default="drift")
    ap.add_argument("--duration", type=float, default=1000.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--preset", default=None, help="a simulator preset (default: the default configuration)")
    args = ap.parse_args()
    sim_t, write_t = [], []
    for i in range(args.repeat):
        t0 = time.perf_counter()
        res = simulate(args.scenario, args.route, seed=i, duration_s=args.duration, preset=args.preset)
        t1 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            out = write_boreas(res, Path(tmp) / "seq")
            t2 = time.perf_counter()
            size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
        sim_t.append(t1 - t0)
        write_t.append(t2 - t1)
    n = len(res.truth.stamps)
    print(f"route {args.route}, scenario {args.scenario}, preset {args.preset or 'default'}: {res.meta['duration_s']:.0f} s, "
          f"{res.meta['length_m'] / 1000:.2f} km, {n} samples at 200 Hz, {len(res.drive.encoder)} encoder rows")
    print(f"  simulate only           : {min(sim_t):6.2f} s (best of {args.repeat})")
    print(f"  simulate + write folder : {min(s + w for s, w in zip(sim_t, write_t)):6.2f} s "
          f"(writing {min(write_t):.2f} s, {size / 1e6:.0f} MB)")


if __name__ == "__main__":
    main()
