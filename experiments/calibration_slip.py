"""Position calibration (GNSS fixes) on drives with wheel slip: does ``ogfg calibrate`` say so, and does
leaving the slipping segments out help? (issue "Right on real vehicles", item 5)

Per simulated drive (``realistic`` preset, 1 m fixes at 1 Hz of the GT origin,
``calibration_coverage.position_only``; scenarios ``nominal``, ``drift``, ``locked_drift``; routes
``suburbs`` and the replayed real route of ``../shared``):
:func:`ogfg.calibration_positions.calibrate_positions` as ``ogfg calibrate`` runs it (segments named
in a warning, kept) and with ``drop_inconsistent=True`` (``--drop-slipping-segments``). The scale error
is against ``SimResult.horizontal_m_per_count()``, the horizontal distance per count over the slip-free
samples (a slide's ground distance is not rolled). On the **real Husky bag** of ``../shared`` (a
skid-steer, ~1 m GPS): the segments named, and OG's ATE against the GPS with either calibration.

    python experiments/calibration_slip.py [--quick] [--seeds N] [--duration S] [--out DIR]

writes ``OUT/calibration_slip.md`` and ``calibration_slip.csv``.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _tables import md_table, run_grid, seeded_run_parser, write_csv  # noqa: E402

OUT = HERE / "results"
SHARED = HERE.parent.parent / "shared" / "data"
REPLAY = SHARED / "boreas" / "boreas-2021-09-02-11-42"
HUSKY = SHARED / "rosbag" / "husky_test1.bag"
HUSKY_ARGS = {"wheel_topic": "/husky_velocity_controller/odom", "imu_up": "y", "gt_topic": "/fix"}


def simulated_row(scenario, route, seed, duration):
    from calibration_coverage import position_only
    from ogfg.calibration_positions import calibrate_positions
    from ogfg.drive import Calibration
    from ogfg.sim import simulate
    spec = "suburbs" if route == "suburbs" else f"boreas:{REPLAY}"
    res = simulate(scenario, spec, seed, duration_s=duration, preset="realistic")
    d = position_only(res, 1.0, 1.0, seed)
    t = res.truth.calib
    start = Calibration(t.m_per_count, (0.0, 0.0, t.T_gt_wheel[2]))
    m_ref = res.horizontal_m_per_count()
    row = {"scenario": scenario, "route": route, "seed": seed}
    for label, drop in (("kept", False), ("left out", True)):
        r = calibrate_positions([d], initial=start, drop_inconsistent=drop)
        row[f"{label}: scale err [%]"] = 100 * (r.calibration.m_per_count / m_ref - 1)
        row[f"{label}: scale std [%]"] = 100 * r.std["m_per_count"] / r.calibration.m_per_count
        if not drop:
            row["segments"], row["named"] = r.n_segments, r.segments_named
    row["kept |err|/std"] = abs(row["kept: scale err [%]"]) / row["kept: scale std [%]"]
    row["left out |err|/std"] = abs(row["left out: scale err [%]"]) / row["left out: scale std [%]"]
    return row


def husky_row():
    """The real skid-steer: the segments named, OG's ATE vs the GPS with each calibration."""
    from ogfg.calibration_positions import calibrate_positions
    from ogfg.og import run_og
    from ogfg.pipeline import evaluate
    from ogfg.readers import open_drive
    d = open_drive(HUSKY, **HUSKY_ARGS)
    row = {"scenario": "real Husky bag", "route": "husky_test1", "seed": None}
    for label, drop in (("kept", False), ("left out", True)):
        r = calibrate_positions([d], drop_inconsistent=drop)
        dd = dataclasses.replace(d, calib=dataclasses.replace(r.calibration, T_gt_radar=d.calib.T_gt_radar))
        row[f"{label}: OG ATE [m]"] = evaluate(dd, run_og(dd).trajectory)[3]["ate_rmse_m"]
        if not drop:
            row["segments"], row["named"] = r.n_segments, r.segments_named
    return row


def summary(rows):
    out = []
    for scenario in dict.fromkeys(r["scenario"] for r in rows if r["seed"] is not None):
        rs = [r for r in rows if r["scenario"] == scenario]
        s = {"scenario": scenario, "drives": len(rs), "drives named": sum(r["named"] > 0 for r in rs),
             "segments named": f"{sum(r['named'] for r in rs)}/{sum(r['segments'] for r in rs)}"}
        for label in ("kept", "left out"):
            e = np.array([r[f"{label}: scale err [%]"] for r in rs])
            s[f"{label}: scale err range [%]"] = f"{e.min():+.3f}..{e.max():+.3f}"
            s[f"{label}: within 2 std"] = float(np.mean([r[f"{label} |err|/std"] <= 2 for r in rs]))
        out.append(s)
    return out


def main(argv=None):
    a = seeded_run_parser(__doc__, "smoke mode: 1 seed, 400 s, suburbs, nominal + drift", 600.0, OUT).parse_args(argv)
    scenarios = ["nominal", "drift", "locked_drift"]
    routes = ["suburbs"] + (["replay"] if (REPLAY / "applanix" / "radar_poses.csv").is_file() else [])
    seeds = list(range(1, a.seeds + 1))
    if a.quick:
        scenarios, routes, seeds, a.duration = ["nominal", "drift"], ["suburbs"], [2], 400.0
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = run_grid(simulated_row, scenarios, routes, seeds, a.duration,
                    lambda r: f"{r['named']}/{r['segments']} segments named; scale {r['kept: scale err [%]']:+.3f} % "
                              f"kept, {r['left out: scale err [%]']:+.3f} % left out")
    husky = husky_row() if HUSKY.is_file() and not a.quick else None
    summ = summary(rows)
    md = ["# Position calibration on drives with wheel slip", "",
          f"`python experiments/calibration_slip.py{' --quick' if a.quick else ''} --seeds {len(seeds)} "
          f"--duration {a.duration:g}` ({time.perf_counter() - t0:.0f} s). Realistic preset, 1 m fixes at 1 Hz; scale "
          "error against the slip-free horizontal distance per count. **kept**: as `ogfg calibrate` runs (the "
          "slipping segments named in a warning), **left out**: `--drop-slipping-segments`. Scenarios and method: "
          "the script's docstring.", "", md_table(summ), ""]
    if husky is not None:
        md += ["Real Husky bag (skid-steer, ~1 m GPS): "
               f"{husky['named']} of {husky['segments']} segments named; OG's ATE against the GPS "
               f"{husky['kept: OG ATE [m]']:.2f} m with the segments kept, {husky['left out: OG ATE [m]']:.2f} m "
               "with them left out (they are its turning segments, which carry the lever arm): why leaving "
               "them out is not the default.", ""]
        rows.append(husky)
    md += ["Per drive: `calibration_slip.csv`.", ""]
    (a.out / "calibration_slip.md").write_text("\n".join(md))
    write_csv(a.out / "calibration_slip.csv", rows)
    print("\n".join(md))


if __name__ == "__main__":
    main()
