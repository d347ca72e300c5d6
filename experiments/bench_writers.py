"""Benchmark: how long writing the output files takes, alone and as a share of ``ogfg og``.

    /work/venv/bin/python experiments/bench_writers.py [--quick] [--out DIR]

1. ``write_tum`` / ``write_leaderboard`` on a 336k-pose trajectory (an 8 km Boreas-route drive on
   OG's merged time line), best of 3, against the former writer (Python ``"%.17g" % v`` per value,
   kept below as the reference): the bytes must be identical; prints the speed-up.
2. ``ogfg og`` on a simulated drive of that length (the real Boreas route replayed by the
   simulator when ``../shared`` has it, else the suburbs route for 1680 s), in-process: the
   progress stages' times, and the share of the wall time spent writing files (target <= 10 %).

``--quick``: 20k poses and a 120 s drive (smoke test). Writes ``bench_writers.md`` to
``experiments/results/`` (or ``--out``).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _tables import best_of, md_table  # noqa: E402
from factors import se2  # noqa: E402
from ogfg import progress, writers  # noqa: E402
from ogfg.trajectory import Trajectory  # noqa: E402

SEQ = ROOT.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"


def reference_tum(path, traj: Trajectory):
    """The former ``write_tum``: Python's formatter on every numpy value, joined per row."""
    th = traj.theta
    vals = np.column_stack([traj.xy, np.zeros((len(traj), 3)), np.sin(0.5 * th), np.cos(0.5 * th)])
    st = [f"{s // 10**9}.{s % 10**9:09d}" for s in traj.stamps.tolist()]
    body = [" ".join("%.17g" % v for v in row) for row in vals]
    Path(path).write_text("# timestamp tx ty tz qx qy qz qw\n" + "\n".join(f"{c} {b}" for c, b in zip(st, body)) + "\n")


def reference_leaderboard(path, traj: Trajectory):
    M = writers.leaderboard_matrices(traj)[:, :3, :].reshape(-1, 12)
    st = [str(int(v)) for v in (traj.stamps + 500) // 1000]
    body = [" ".join("%.17g" % v for v in row) for row in M]
    Path(path).write_text("\n".join(f"{c} {b}" for c, b in zip(st, body)) + "\n")


def trajectory(n: int, seed: int = 0) -> Trajectory:
    """n poses at 200 Hz along a wiggly 8 km-scale path in ENU-sized coordinates."""
    rng = np.random.default_rng(seed)
    xi = np.column_stack([rng.uniform(0.0, 0.1, n - 1), rng.normal(0, 1e-4, n - 1), rng.normal(0, 3e-3, n - 1)])
    poses = se2.accumulate_exp(xi, start=(623422.85, 4848820.47, 2.9))
    return Trajectory(1630597331060160000 + np.arange(n, dtype=np.int64) * 5_000_000 + rng.integers(0, 999, n), poses)


def bench_files(n: int, tmp: Path) -> list[dict]:
    tr = trajectory(n)
    rows = []
    for name, new, ref in (("TUM", writers.write_tum, reference_tum),
                           ("leaderboard", writers.write_leaderboard, reference_leaderboard)):
        t_new, _ = best_of(lambda: new(tmp / "new.txt", tr))
        t_ref, _ = best_of(lambda: ref(tmp / "ref.txt", tr))
        same = (tmp / "new.txt").read_bytes() == (tmp / "ref.txt").read_bytes()
        rows.append({"file": name, "poses": n, "MB": (tmp / "new.txt").stat().st_size / 1e6,
                     "former writer [s]": t_ref, "now [s]": t_new, "speed-up": t_ref / t_new,
                     "bytes identical": "yes" if same else "NO"})
        if not same:
            raise SystemExit(f"{name}: the written bytes differ from the reference writer")
    return rows


def bench_og(duration_s: float, tmp: Path) -> tuple[list[dict], dict]:
    from ogfg.cli import main
    from ogfg.sim import simulate_to_folder
    route = f"boreas:{SEQ}" if SEQ.is_dir() and duration_s > 600 else "suburbs"
    seq = simulate_to_folder("nominal", route, seed=0, out=tmp / "sim-8km",
                             duration_s=None if route != "suburbs" else duration_s)
    progress.take_history()
    t0 = time.perf_counter()
    rc = main(["-q", "og", str(seq), "--out", str(tmp / "og"), "--no-plots"])
    wall = time.perf_counter() - t0
    assert rc == 0
    stages = progress.take_history()
    rows = [{"stage": label, "s": dt, "share [%]": 100 * dt / wall} for label, dt in stages]
    writing = sum(dt for label, dt in stages if label.startswith("writing "))
    rows.append({"stage": "all writing", "s": writing, "share [%]": 100 * writing / wall})
    rows.append({"stage": "ogfg og wall time (in-process, imports excluded)", "s": wall, "share [%]": 100.0})
    return rows, {"route": route, "writing_share_percent": 100 * writing / wall, "wall_s": wall}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20k poses and a 120 s drive (smoke test)")
    ap.add_argument("--out", type=Path, default=ROOT / "experiments" / "results")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    progress.set_quiet(True)
    n, dur = (20_000, 120.0) if args.quick else (336_000, 1680.0)
    with tempfile.TemporaryDirectory(prefix="bench_writers_") as tmp:
        files = bench_files(n, Path(tmp))
        og_rows, og = bench_og(dur, Path(tmp))
    print(md_table(files))
    print()
    print(md_table(og_rows))
    print(f"\nwriting = {og['writing_share_percent']:.1f} % of the ogfg og run (target <= 10 %)")
    md = f"""# Output writing speed (`python experiments/bench_writers.py{' --quick' if args.quick else ''}`)

Files alone, {n} poses, best of 3; the former writer formatted every value with Python's `"%.17g"`:

{md_table(files)}

`ogfg og` on a simulated drive ({og['route']}), no plots; stage times from the progress lines:

{md_table(og_rows)}

Writing is **{og['writing_share_percent']:.1f} %** of the run (target <= 10 %).
"""
    (args.out / "bench_writers.md").write_text(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
