"""What the yaw rate OG integrates is made of, besides the true heading rate: road geometry and a
gyro scale that is not one constant.

1. **Heading rate vs body z rate.** OG integrates the rate about the vehicle's vertical (the gyro z
   axis, levelled by the static mounting only). On a grade theta and a bank phi a steady turn gives
   ``omega_z = psi_dot cos(theta) cos(phi)``: the heading changes faster than the body z rate. Per 1 s
   window the GT heading change is regressed on the GT body z rate integrated over the window
   (``ogfg.gyro_scale.block_regression``: one offset per 20 s block, cluster-robust std), on the
   real Boreas GT in ``../shared`` and on the simulator's drives of the same kind (``realistic``
   preset: the suburbs route with its 4 % hills and 2 % camber, and the replay of the real route).
   Then OG on the simulated drives with and without the geometric difference added to its gyro (the
   oracle: what an OG integrating the heading rate would get).
2. **A gyro scale that is not one constant.** Consumer preset, no constant scale error: the
   left / right asymmetry and the trend per hour ``ogfg calibrate`` measures (``fit_gyro_scale``)
   on clean drives (what the road fakes), and OG's error with an asymmetry of 0.3 / 0.6 %.

    python experiments/yaw_rate_study.py [--seeds 4] [--quick]

writes ``experiments/results/yaw_rate_study.md`` and ``.csv``.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from ogfg.gyro_scale import block_regression, fit_gyro_scale
from ogfg.og import bias_and_standstill, BiasParams, run_og
from ogfg.pipeline import evaluate
from ogfg.sim import simulate
from ogfg.sim.presets import preset_fields

HERE = Path(__file__).resolve().parent
OUT = HERE / "results"
REAL = HERE.parent.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"
WINDOW_S = 1.0
BLOCK_S = 20.0
TURNING = 0.05          # rad/s of mean heading rate over a window: used


def heading_vs_body_z(stamps, heading, yaw_rate) -> tuple[float, float, float]:
    """(slope, std, turning deg): GT heading change per 1 s window regressed on the integrated body z
    rate (one offset per 20 s block; slope > 1: the heading turns faster than the body z axis)."""
    t = (np.asarray(stamps, np.int64) - stamps[0]) * 1e-9
    ang = np.concatenate([[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * np.diff(t))])
    edges = np.arange(0.0, t[-1], WINDOW_S)
    psi = np.interp(edges, t, np.unwrap(heading))
    th = np.interp(edges, t, ang)
    x, y, tc = np.diff(th), np.diff(psi), edges[:-1]
    ok = np.abs(y) > TURNING * WINDOW_S
    block = np.unique((tc[ok] // BLOCK_S).astype(np.int64), return_inverse=True)[1]
    beta, cov = block_regression(block, x[ok, None], y[ok])
    return float(beta[0]), float(np.sqrt(cov[0, 0])), float(np.degrees(np.abs(y[ok]).sum()))


def real_boreas() -> dict | None:
    if not (REAL / "applanix").is_dir():
        return None
    from ogfg.readers.boreas import read_boreas_gt
    gt = read_boreas_gt(REAL, "lidar")[0]
    s, sd, turn = heading_vs_body_z(gt.stamps, gt.trajectory.poses[:, 2], gt.yaw_rate)
    return {"what": "real Boreas GT (lidar_poses, 10 Hz)", "slope": s, "std": sd, "turning_deg": turn}


def og_heading_oracle(res) -> tuple[float, float, float]:
    """(OG %, OG with the heading rate %, geometric share of |rate|): the oracle adds psi_dot - omega_z
    (from the simulator's truth) along the axis OG takes as vertical."""
    d, tr = res.drive, res.truth
    t = (tr.stamps - tr.stamps[0]) * 1e-9
    extra = np.gradient(np.unwrap(tr.pose[:, 2]), t) - tr.yaw_rate
    up = bias_and_standstill(d, BiasParams())[2].R_level_imu[2]
    gyro = d.imu.gyro + np.interp((d.imu.stamps - tr.stamps[0]) * 1e-9, t, extra)[:, None] * up[None, :]
    oracle = dataclasses.replace(d, imu=dataclasses.replace(d.imu, gyro=gyro))
    e = [evaluate(x, run_og(x).trajectory)[3]["t_err_percent"] for x in (d, oracle)]
    return e[0], e[1], float(np.mean(np.abs(extra)) / np.mean(np.abs(tr.yaw_rate)))


def part1(seeds, duration, routes):
    rows = []
    r = real_boreas()
    if r is not None:
        rows.append({**r, "seeds": 1})
    for route in routes:                                      # a loop per route kind
        sl, og, orc, share = [], [], [], []
        for seed in seeds:
            res = simulate("nominal", route, seed, duration_s=duration, preset="realistic")
            tr = res.truth
            sl.append(heading_vs_body_z(tr.stamps, tr.pose[:, 2], tr.yaw_rate)[0])
            a, b, c = og_heading_oracle(res)
            og.append(a), orc.append(b), share.append(c)
        name = "replay of the real route" if route.startswith("boreas:") else route
        rows.append({"what": f"simulated {name} (realistic preset, truth)", "seeds": len(seeds),
                     "slope": float(np.mean(sl)), "std": float(np.std(sl)), "og_percent": float(np.mean(og)),
                     "og_heading_rate_percent": float(np.mean(orc)), "geometric_share": float(np.mean(share))})
    return rows


def part2(seeds, duration):
    rows = []
    base = dataclasses.replace(preset_fields("consumer")["imu"], gyro_scale=(0.0, 0.0, 0.0), gyro_scale_sigma=0.0,
                               gyro_misalignment_sigma=0.0)
    for a in (0.0, 0.003, 0.006):                             # a loop per asymmetry
        for seed in seeds:
            d = simulate("nominal", "suburbs", seed, duration_s=duration, preset="consumer",
                         imu=dataclasses.replace(base, gyro_scale_asymmetry=a)).drive
            f = fit_gyro_scale([d])
            rows.append({"asymmetry": a, "seed": seed, "og_percent": evaluate(d, run_og(d).trajectory)[3]["t_err_percent"],
                         "measured": f.asymmetry[0], "measured_std": f.asymmetry[1],
                         "trend_z": f.trend_per_hour[0] / f.trend_per_hour[1], "warnings": len(f.warnings()),
                         "turning_deg": float(np.degrees(f.turning_rad))})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--quick", action="store_true", help="one seed, short drives, suburbs only (a smoke test)")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    t0 = time.time()
    seeds = list(range(40, 40 + (1 if a.quick else a.seeds)))
    duration = 200.0 if a.quick else a.duration
    routes = ["suburbs"] + ([] if a.quick or not REAL.is_dir() else [f"boreas:{REAL}"])
    p1 = part1(seeds, duration, routes)
    p2 = part2(seeds, 300.0 if a.quick else 1.5 * duration)
    a.out.mkdir(parents=True, exist_ok=True)
    L = [f"# The yaw rate OG integrates: road geometry and a gyro scale that is not constant\n",
         f"`python experiments/yaw_rate_study.py{' --quick' if a.quick else ''} --seeds {len(seeds)}` "
         f"({time.time() - t0:.0f} s). Method: the script's docstring.\n",
         "## 1. GT heading change per 1 s window against the integrated GT body z rate\n",
         "| source | seeds | slope | std | OG [%] | OG with the heading rate [%] | geometric share of the rate |",
         "|---|---|---|---|---|---|---|"]
    f = lambda v, k=4: "-" if v is None else f"{v:.{k}f}"
    for r in p1:
        L.append(f"| {r['what']} | {r['seeds']} | {r['slope']:.5f} | {r['std']:.5f} | {f(r.get('og_percent'))} | "
                 f"{f(r.get('og_heading_rate_percent'))} | {f(r.get('geometric_share'), 5)} |")
    L += ["", "Slope - 1 is how much faster the heading turns than the body z axis (std: over 20 s blocks for the "
          "real GT, over seeds for the simulator).", "",
          "## 2. Gyro scale asymmetry (consumer preset, suburbs, no constant scale error)\n",
          "| true asymmetry [%] | seed | OG [%] | measured [%] | std [%] | trend z | warnings | turns [deg] |",
          "|---|---|---|---|---|---|---|---|"]
    for r in p2:
        L.append(f"| {100 * r['asymmetry']:.1f} | {r['seed']} | {r['og_percent']:.3f} | {100 * r['measured']:+.3f} | "
                 f"{100 * r['measured_std']:.3f} | {r['trend_z']:+.2f} | {r['warnings']} | {r['turning_deg']:.0f} |")
    (a.out / "yaw_rate_study.md").write_text("\n".join(L) + "\n")
    with open(a.out / "yaw_rate_study.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=sorted({k for r in p1 + p2 for k in r}))
        w.writeheader()
        w.writerows(p1 + p2)
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
