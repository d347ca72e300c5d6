"""Calibration of several wheels (``ogfg.calibration_wheels``): recovery over seeds and layouts.

For ``--seeds`` seeds of two simulated campus laps (625 s, four full turns; ``APPLANIX_GT_NOISE``)
with single-wheel slip (one wheel on ice now and then, the inner rear wheel spinning in some turns),
for a car's rear pair (track 1.6 m), a differential drive (0.55 m) and a four-wheel skid-steer
(0.6 m geometric, chi = 1.5: effective 0.9 m):

* **GT** (``calibrate_wheels``, from the linear start): the worst wheel's scale error, the effective
  track's error and its reported std, chi;
* **no GT** (``calibrate_wheels_gyro``) from an initial calibration with every wheel 0.7 % too large
  plus 0.2 % more per wheel: the worst scale-ratio error, the track's error in units of the (held,
  unobservable) scale, its std; and the same fit with plain least squares (``loss="linear"``) to show
  what the single-wheel slip does without the robust loss and the slip-window exclusion.

Targets (issue 10): scale <= 0.05 %, track <= 1 %. ``cover 2 std``: the fraction of runs whose error
is within 2 reported std.

    python experiments/calibration_wheels.py [--quick] [--seeds N] [--out DIR]

writes ``calibration_wheels.md`` / ``.csv`` (per layout) and ``calibration_wheels_runs.csv`` to
``experiments/results/``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from _tables import md_table, write_csv
from ogfg.calibration_wheels import calibrate_wheels, calibrate_wheels_gyro, geometric_track
from ogfg.drive import Calibration, WheelCalibration
from ogfg.sim import APPLANIX_GT_NOISE, WheelSetParams, simulate

OUT = Path(__file__).resolve().parent / "results"
LAYOUTS = {"rear_axle": {}, "diff_drive": {"track_m": 0.55}, "skid_steer": {"track_m": 0.6, "wheelbase_m": 0.5}}


def run(layout: str, seed: int, duration: float | None, n_boot: int) -> dict:
    sim = simulate("nominal", "campus", seed=seed, duration_s=duration, gt_noise=APPLANIX_GT_NOISE,
                   wheels=WheelSetParams(layout, slip=("ice", "inner_spin"), **LAYOUTS[layout]))
    d = sim.drive
    chi = sim.meta["wheels"]["track_scale"]
    scales = {n: w.m_per_count for n, w in d.calib.wheels.items()}
    track = chi * geometric_track({n: w.T_gt_wheel for n, w in d.calib.wheels.items()})
    t = time.perf_counter()
    a = calibrate_wheels([d], n_boot=n_boot)
    t_gt = time.perf_counter() - t
    se = {n: 100 * (a.calibration.wheels[n].m_per_count / s - 1) for n, s in scales.items()}
    worst = max(se, key=lambda n: abs(se[n]))
    init = Calibration(wheels={n: WheelCalibration(w.m_per_count * (1.007 + 0.002 * k), w.T_gt_wheel)
                               for k, (n, w) in enumerate(d.calib.wheels.items())})
    t = time.perf_counter()
    g = calibrate_wheels_gyro([d], initial=init, n_boot=n_boot)
    t_g = time.perf_counter() - t
    plain = calibrate_wheels_gyro([d], initial=init, loss="linear", std_method="formal")
    mt = np.mean(list(scales.values()))
    re = {n: 100 * (g.ratios[n] / (s / mt) - 1) for n, s in scales.items()}
    worst_r = max(re, key=lambda n: abs(re[n]))
    held = np.mean([w.m_per_count for w in g.calibration.wheels.values()]) / mt
    return {"layout": layout, "seed": seed, "duration_s": round(d.duration_s, 1),
            "turned_deg": float(np.degrees(np.abs(np.diff(np.unwrap(d.gt.trajectory.poses[:, 2]))).sum())),
            "true_track_m": track, "chi": chi,
            "gt_scale_err_pct": se[worst], "gt_scale_std_pct": 100 * a.std[worst]["m_per_count"] / scales[worst],
            "gt_track_err_pct": 100 * (a.track / track - 1), "gt_track_std_pct": 100 * a.track_std / track,
            "gt_chi": a.track_scale, "gt_s": t_gt,
            "gyro_ratio_err_pct": re[worst_r], "gyro_ratio_std_pct": 100 * g.ratio_std[worst_r],
            "gyro_track_per_scale_err_pct": 100 * (g.track / held / track - 1),
            "gyro_track_std_pct": 100 * g.track_std / g.track, "gyro_held_scale_pct": 100 * (held - 1),
            "gyro_s": t_g, "plain_track_per_scale_err_pct": 100 * (plain.track / held / track - 1)}


def summarise(runs: list[dict]) -> list[dict]:
    rows = []
    for layout in LAYOUTS:
        r = [x for x in runs if x["layout"] == layout]
        if not r:
            continue

        def worst(k):
            return float(np.max(np.abs([x[k] for x in r])))

        def cover(e, s):
            return 100 * float(np.mean([abs(x[e]) <= 2 * x[s] for x in r]))
        rows.append({"layout": layout, "runs": len(r), "track [m]": r[0]["true_track_m"], "chi": r[0]["chi"],
                     "GT: worst scale err [%]": worst("gt_scale_err_pct"),
                     "GT: scale cover 2 std [%]": cover("gt_scale_err_pct", "gt_scale_std_pct"),
                     "GT: worst track err [%]": worst("gt_track_err_pct"),
                     "GT: mean track std [%]": float(np.mean([x["gt_track_std_pct"] for x in r])),
                     "GT: track cover 2 std [%]": cover("gt_track_err_pct", "gt_track_std_pct"),
                     "no GT: worst ratio err [%]": worst("gyro_ratio_err_pct"),
                     "no GT: worst track/scale err [%]": worst("gyro_track_per_scale_err_pct"),
                     "no GT: mean track std [%]": float(np.mean([x["gyro_track_std_pct"] for x in r])),
                     "no GT: track cover 2 std [%]": cover("gyro_track_per_scale_err_pct", "gyro_track_std_pct"),
                     "no GT, plain LSQ: worst track err [%]": worst("plain_track_per_scale_err_pct"),
                     "s per run (GT + gyro)": float(np.mean([x["gt_s"] + x["gyro_s"] for x in r]))})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed of 240 s, 20 bootstrap replicates (a smoke run)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per layout (default 5; --quick 1)")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    seeds = a.seeds or (1 if a.quick else 5)
    duration, n_boot = (240.0, 20) if a.quick else (None, 100)
    t0 = time.perf_counter()
    runs = [run(layout, s, duration, n_boot) for layout in LAYOUTS for s in range(1, seeds + 1)]
    rows = summarise(runs)
    a.out.mkdir(parents=True, exist_ok=True)
    write_csv(a.out / "calibration_wheels.csv", rows)
    write_csv(a.out / "calibration_wheels_runs.csv", runs)
    text = (f"# Calibration of several wheels: recovery ({seeds} seed(s) per layout, "
            f"{'240 s' if a.quick else 'two campus laps'}, single-wheel ice + inner spin, Applanix-like GT noise)\n\n"
            "`python experiments/calibration_wheels.py" + (" --quick" if a.quick else "") + f"` ({time.perf_counter() - t0:.0f} s). "
            "Targets: scale <= 0.05 %, track <= 1 %. No GT: the absolute scale is not observable and held at an "
            "initial calibration 0.7-1.3 % off; the track is scored in units of that scale.\n\n" + md_table(rows) + "\n")
    (a.out / "calibration_wheels.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
