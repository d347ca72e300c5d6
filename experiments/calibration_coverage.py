"""How honest are the calibration's reported standard deviations? Coverage over many seeds.

For ``--seeds`` seeds of realistic nominal drives on both route kinds (procedural suburbs and the
replay of the real Boreas route in ``../shared``), calibrate and compare every parameter's true
error with its reported std: the fraction of seeds with |error| <= 2 std (target >= 90 %) and the
ratio of the mean reported std to the RMS error (~1 is ideal: < 1 optimistic, >> 1 useless).

* **velocity method** (``ogfg.calibration.calibrate``, GT velocities with ``APPLANIX_GT_NOISE``):
  "before" = the first estimator (fixed 20 s blocks, no cornering compliance, no small-sample
  factor), "planar" = today's estimator with the planar lever arm (``wheel_z=0``), "after" = the
  defaults now (3-D lever arm from the GT's roll / pitch rates and the wheel 1.6 m below the GT);
* **position method** (``ogfg.calibration_positions.calibrate_positions``): the same drives with
  their GT replaced by 1 Hz fixes of the GT origin with 1 m white noise (a plain GNSS receiver).

Truth: the wheel pose from the simulator; the scale is the drive's **effective** one, the true
ground distance of the wheel along its axis over the calibration's moving windows divided by their
encoder counts (= the simulator's m_per_count on a drive without tyre growth or slip; with a
speed-dependent radius it is the scale at the drive's own speeds, what OG needs). Velocities
measure the 3-D rolling distance, fixes the horizontal one: on grades the position method's truth
is the horizontal distance per count. The lever arm's truth is the simulator's wheel pose for the
3-D model; for the planar variants (and the position method) it is the planar one the data define
on rolled roads (:func:`effective_wheel_pose`: camber and body roll move a GT origin 1.6 m above
the axle by ``h sin(roll)``, 3-6 cm with the realistic preset's 2 % camber).

    python experiments/calibration_coverage.py [--quick] [--seeds N] [--out DIR]

writes ``calibration_coverage.md`` and ``calibration_coverage.csv`` (per parameter and variant) and
``calibration_coverage_runs.csv`` (per drive) to ``experiments/results/``.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from _tables import md_table, write_csv
from ogfg.calibration import calibrate, calibration_samples, window_mean
from ogfg.calibration_positions import calibrate_positions
from ogfg.drive import BOREAS_M_PER_COUNT, Calibration, GroundTruth
from ogfg.sim import APPLANIX_GT_NOISE, simulate
from ogfg.trajectory import Trajectory

OUT = Path(__file__).resolve().parent / "results"
REAL_ROUTE = Path(__file__).resolve().parents[2] / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"
PARAMS = ("scale", "x", "y", "yaw")
UNITS = {"scale": "%", "x": "cm", "y": "cm", "yaw": "deg"}


def realistic_overrides() -> tuple[dict, str]:
    """Simulator options of a realistic nominal drive and their description: ``ogfg.sim``'s
    ``realistic`` preset when it has one, else the realistic physics the simulator offers, each at
    a typical passenger-car level: Applanix-class GT velocity noise, centrifugal tyre growth
    (k = 2e-3), rear cornering compliance (0.45 deg of side slip per m/s^2), a 0.3 % gyro
    scale-factor spread and hilly terrain (the real altitude on the replayed route)."""
    import ogfg.sim as S
    try:
        from ogfg.sim.presets import PRESETS
        if "realistic" in PRESETS:
            return {"preset": "realistic"}, "preset 'realistic' (ogfg.sim.presets)"
    except ImportError:
        pass
    over, desc = {"gt_noise": APPLANIX_GT_NOISE}, ["GT noise APPLANIX_GT_NOISE"]
    for field, cls, kw, what in (("encoder", "EncoderParams", {"tyre_growth": 2e-3}, "tyre growth k = 2e-3"),
                                 ("vehicle", "VehicleParams", {"rear_compliance": np.radians(0.45)},
                                  "rear compliance 0.45 deg per m/s^2"),
                                 ("imu", "ImuParams", {"gyro_scale_sigma": 0.003}, "gyro scale sigma 0.3 %")):
        try:
            over[field] = getattr(S, cls)(**kw)
            desc.append(what)
        except TypeError:
            pass
    try:
        from ogfg.sim.terrain import TerrainParams
        over["terrain"] = TerrainParams()
        desc.append("terrain: grades up to 8 % (procedural), real altitude (replay)")
    except ImportError:
        pass
    return over, ", ".join(desc)


def routes(quick: bool) -> list[str]:
    out = ["suburbs"]
    if (REAL_ROUTE / "applanix" / "radar_poses.csv").is_file():
        out.append(f"boreas:{REAL_ROUTE}")
    return out


def effective_scale(res, samples) -> float:
    """True ground distance along the wheel axis / encoder counts over the calibration windows."""
    tr = res.drive.truth
    ground = window_mean(tr["stamps"], tr["wheel_ground_speed"], samples.lo, samples.hi) * (samples.hi - samples.lo) * 1e-9
    counts = samples.count_rate * (samples.hi - samples.lo) * 1e-9
    return float(np.sum(ground) / np.sum(counts))


def effective_wheel_pose(res, samples=None):
    """The true planar wheel pose the data define. On a rolled road (camber, body roll in turns)
    the GT origin, ``gt_height_m`` above the rear axle, sits ``h sin(roll)`` sideways (GT -x, the
    Applanix x pointing right) of its body-frame position in the horizontal plane, so the planar
    lever arm that velocities or positions see is shifted: weighted by omega^2 over the velocity
    method's windows (the lateral lever arm is seen in turns), by time for positions."""
    truth = res.truth.calib
    x, y, yaw = truth.T_gt_wheel
    tr = res.drive.truth
    h = getattr(res.config.vehicle, "gt_height_m", 0.0)
    if "roll" not in tr or not h:
        return x, y, yaw
    if samples is not None:
        roll = window_mean(tr["stamps"], tr["roll"], samples.lo, samples.hi)
        w = samples.omega ** 2
    else:
        roll, w = tr["roll"], np.ones(len(tr["roll"]))
    return x - h * float(np.sum(w * np.sin(roll)) / np.sum(w)), y, yaw


def position_only(res, sigma_m=1.0, rate_hz=1.0, seed=0):
    d = res.drive
    g = d.gt.trajectory
    idx = np.arange(0, len(g), int(round(200 / rate_hz)))
    xy = g.xy[idx] + sigma_m * np.random.default_rng(seed).standard_normal((len(idx), 2))
    gt = GroundTruth(Trajectory(g.stamps[idx], np.column_stack([xy, np.zeros(len(idx))]), frame="gps", world="enu"))
    return dataclasses.replace(d, gt=gt, gt_radar=None, meta={**d.meta, "gt_position_only": True})


def _wheel_frame(xy, yaw):
    """The GT origin in the wheel frame (what positions observe)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return -np.array([c * xy[0] + s * xy[1], -s * xy[0] + c * xy[1]])


VELOCITY_VARIANTS = ("before", "planar", "after")


def velocity_rows(res, route_kind, seed, variants=VELOCITY_VARIANTS):
    """Errors and std of the velocity calibration: 'before' = the first estimator (fixed 20 s
    blocks, no cornering compliance, no small-sample factor, planar lever arm), 'planar' = the
    defaults with the planar lever arm (``wheel_z=0``), 'after' = the defaults now (3-D)."""
    d = res.drive
    truth = res.truth.calib
    rows = []
    for variant in variants:
        k = {q: 1.0 for q in ("m_per_count", "x", "y", "yaw")}
        z = None if variant == "after" else 0.0
        if variant == "before":
            cr = calibrate([d], time_offsets=False, block_s=20.0, fit_compliance=False, wheel_z=0.0)
            k = cr.std_inflation                       # undo the small-sample factor
        else:
            cr = calibrate([d], time_offsets=False, wheel_z=z)
        s = calibration_samples(d, cr.window_s, cr.min_speed, wheel_z=z)
        m_eff = effective_scale(res, s)
        xe, ye, _ = effective_wheel_pose(res, s) if z == 0.0 else truth.T_gt_wheel
        c = cr.calibration
        err = {"scale": 100 * (c.m_per_count / m_eff - 1),
               "x": 100 * (c.T_gt_wheel[0] - xe), "y": 100 * (c.T_gt_wheel[1] - ye),
               "yaw": float(np.degrees(c.T_gt_wheel[2] - truth.T_gt_wheel[2]))}
        conv = {"scale": 100 / c.m_per_count, "x": 100, "y": 100, "yaw": np.degrees(1)}
        key = {"scale": "m_per_count", "x": "x", "y": "y", "yaw": "yaw"}
        row = {"method": "velocity", "variant": variant, "route": route_kind, "seed": seed,
               "true scale vs simulator m_per_count [%]": 100 * (m_eff / truth.m_per_count - 1),
               "scale error vs simulator m_per_count [%]": 100 * (c.m_per_count / truth.m_per_count - 1),
               "x error vs simulator wheel pose [cm]": 100 * (c.T_gt_wheel[0] - truth.T_gt_wheel[0]),
               "block [s]": cr.block_s, "residual correlation [s]": cr.correlation_s,
               "compliance [deg per m/s^2]": np.degrees(cr.compliance) if cr.compliance is not None else None,
               "std method": cr.std_method}
        for p in PARAMS:
            row[f"{p} error"] = err[p]
            row[f"{p} std"] = cr.std[key[p]] / k[key[p]] * conv[p]
        rows.append(row)
    return rows


def position_rows(res, route_kind, seed, sigma_m=1.0):
    d = position_only(res, sigma_m, 1.0, seed)
    truth = res.truth.calib
    init = Calibration(BOREAS_M_PER_COUNT, (0.0, 0.0, truth.T_gt_wheel[2]))
    cr = calibrate_positions([d], initial=init)
    c = cr.calibration
    m_eff = res.horizontal_m_per_count()        # horizontal: what fixes measure
    xe, ye, yawt = effective_wheel_pose(res)
    e_w = 100 * (_wheel_frame(c.T_gt_wheel[:2], c.T_gt_wheel[2]) - _wheel_frame((xe, ye), yawt))
    yaw = c.T_gt_wheel[2]
    sx, sy = cr.std["x"], cr.std["y"]
    s_w = 100 * np.sqrt([(np.cos(yaw) * sx) ** 2 + (np.sin(yaw) * sy) ** 2, (np.sin(yaw) * sx) ** 2 + (np.cos(yaw) * sy) ** 2])
    row = {"method": f"positions ({sigma_m:g} m fixes)", "variant": "after", "route": route_kind, "seed": seed,
           "true scale vs simulator m_per_count [%]": 100 * (m_eff / truth.m_per_count - 1), "std method": cr.std_method,
           "scale error": 100 * (c.m_per_count / m_eff - 1), "scale std": 100 * cr.std["m_per_count"] / c.m_per_count,
           "x error": e_w[0], "x std": s_w[0], "y error": e_w[1], "y std": s_w[1]}
    return [row]


def ablation_rows(seeds, dur):
    """Mean velocity-calibration errors (scale vs the effective truth; forward lever arm and yaw vs
    the simulator's) on flat realistic drives with one preset component switched off at a time,
    with the planar (``wheel_z=0``) and the 3-D lever arm (which physics biases what?)."""
    try:
        from ogfg.sim.presets import preset_fields
        from ogfg.sim.terrain import TerrainParams
    except ImportError:
        return []
    base = preset_fields("realistic")
    base["terrain"] = TerrainParams(max_grade=0.0, camber=0.0)
    variants = {"realistic, flat": {}, "no suspension (pitch/roll)": {"suspension": None},
                "GT origin at axle height": {"vehicle": dataclasses.replace(base["vehicle"], gt_height_m=0.0)},
                "no tyre growth": {"encoder": dataclasses.replace(base["encoder"], tyre_growth=0.0)},
                "no GT noise": {"gt_noise": type(base["gt_noise"])()}}
    rows = []
    for name, ov in variants.items():                     # a loop per variant and seed
        e = {z: [] for z in (0.0, None)}
        for seed in seeds:
            res = simulate("nominal", "suburbs", seed, duration_s=dur, **{**base, **ov})
            t = res.truth.calib
            for z in e:                                   # planar, 3-D
                c = calibrate([res.drive], time_offsets=False, std_method="formal", wheel_z=z).calibration
                m_eff = effective_scale(res, calibration_samples(res.drive, wheel_z=z))
                e[z].append((100 * (c.m_per_count / m_eff - 1), 100 * (c.T_gt_wheel[1] - t.T_gt_wheel[1]),
                             np.degrees(c.T_gt_wheel[2] - t.T_gt_wheel[2])))
        row = {"variant": name, "seeds": len(seeds)}
        for z, lab in ((0.0, "planar"), (None, "3-D")):
            a = np.array(e[z])
            row[f"{lab}: mean scale error [%]"] = float(a[:, 0].mean())
            row[f"{lab}: scale errors [%]"] = " ".join(f"{v:+.4f}" for v in a[:, 0])
            row[f"{lab}: mean y error [cm]"] = float(a[:, 1].mean())
            row[f"{lab}: mean yaw error [deg]"] = float(a[:, 2].mean())
        rows.append(row)
    return rows


def coverage(rows, method, variant):
    sel = [r for r in rows if r["method"] == method and r["variant"] == variant]
    out = []
    for p in PARAMS:
        if f"{p} error" not in sel[0]:
            continue
        e = np.array([r[f"{p} error"] for r in sel])
        s = np.array([r[f"{p} std"] for r in sel])
        rms = float(np.sqrt(np.mean(e ** 2)))
        out.append({"method": method, "std": variant, "parameter": p if method == "velocity" or p == "scale"
                    else f"{p} (wheel frame: {'forward' if p == 'x' else 'lateral'})", "unit": UNITS[p],
                    "drives": len(sel), "mean error": float(np.mean(e)), "RMS error": rms,
                    "mean reported std": float(np.mean(s)), "mean std / RMS error": float(np.mean(s)) / rms,
                    "within 2 std [%]": 100 * float(np.mean(np.abs(e) <= 2 * s)),
                    "max |error| / std": float(np.max(np.abs(e) / s))})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 short drives per route (a smoke run)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per route kind (default 50; --quick 3)")
    ap.add_argument("--duration", type=float, default=None, help="drive length [s] (default 600; --quick 240)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    n = args.seeds or (3 if args.quick else 50)
    dur = args.duration or (240.0 if args.quick else 600.0)
    over, physics = realistic_overrides()
    rows = []
    for route in routes(args.quick):
        kind = "suburbs" if route == "suburbs" else "real-route replay"
        for k in range(n):                               # a loop per simulated drive
            seed = 7000 + k
            res = simulate("nominal", route, seed, duration_s=dur, **over)
            rows += velocity_rows(res, kind, seed)
            rows += position_rows(res, kind, seed)
            print(f"{kind} seed {seed}: " + ", ".join(
                f"{r['method']}/{r['variant']} scale {r['scale error']:+.4f}+-{r['scale std']:.4f} %"
                for r in rows[-len(VELOCITY_VARIANTS) - 1:]), flush=True)
    table = []
    for method, variant in (*(("velocity", v) for v in VELOCITY_VARIANTS), (rows[-1]["method"], "after")):
        table += coverage(rows, method, variant)
    print(md_table(table))
    abl = ablation_rows((7100, 7101) if args.quick else (7100, 7101, 7102, 7103), dur)
    if abl:
        print(md_table(abl))
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "calibration_coverage.csv", table)
    write_csv(args.out / "calibration_coverage_runs.csv", rows)
    cols = ["method", "std", "parameter", "unit", "drives", "mean error", "RMS error", "mean reported std",
            "mean std / RMS error", "within 2 std [%]", "max |error| / std"]
    text = f"""# Calibration uncertainty: coverage of the reported std

Generated by `python experiments/calibration_coverage.py{' --quick' if args.quick else ''}` in
{time.perf_counter() - t0:.0f} s: {n} seeds x {len(routes(args.quick))} route kind(s) ({', '.join(sorted({r['route'] for r in rows}))}),
nominal drives of {dur:.0f} s; simulator: {physics}.
Velocity method: `ogfg.calibration.calibrate` defaults (cauchy, 0.2 s windows, block bootstrap), from
the Boreas defaults. Position method: the same drives with 1 Hz fixes of 1 m white noise,
`ogfg.calibration_positions.calibrate_positions` defaults (lever arm compared in the wheel frame:
the yaw is not observable from positions and held at the truth).

{md_table(table, cols)}

"within 2 std" should be >= 90 % (95 % for Gaussian errors); "mean std / RMS error" ~1 is ideal.

## What made the old std optimistic, and what was done

* **Cornering compliance** (side slip of the rear axle in turns, C v^2 omega sideways) looks exactly
  like a forward lever arm C E[v^2]: "before" y is off by decimetres at 0 % coverage. Fitted as a
  nuisance now (``fit_compliance``): y within 2 std.
* **Few blocks, unevenly informative**: the lever arm is seen in the turns only, so a handful of
  blocks carry it. The std is multiplied by a Student-t factor with Welch-Satterthwaite degrees of
  freedom from the blocks' information shares (``honest_std``); the block length follows the
  residuals' autocorrelation (``block_length``; 20-30 s for Applanix-like GT noise).
* **Speed-dependent radius** (tyre growth): there is no single scale; the truth here is the
  drive's effective one (+0.03 % over the standstill radius); the fit's speed^2 weighting differs
  from the distance weighting by ~0.004 %.
* **Rolled roads and body pitch / roll with a high GT origin** (fixed: "planar" vs "after"): the
  GT origin 1.6 m above the axle moves with the body's pitch and roll rates, and on a rolled body
  (camber, the lean in turns) the yaw rate has components about the roll and pitch axes, so the GT
  origin runs on another radius than the wheel. The planar model ``omega x p`` missed it: the
  scale was biased by ~+0.02 % (h omega sin(roll) with the lean ~ u omega: it looks like distance;
  58 % coverage, 54 % in the previous run of this script) and the lateral lever arm shifted by
  h sin(roll) (3-6 cm; the planar variants are compared with that effective lever arm). The
  calibration now takes the 3-D lever-arm velocity ``w x (x, y, z)`` with the GT's roll / pitch
  rates (``GroundTruth.body_rates``: Boreas ``angvel_x``/``angvel_y``, the simulator's truth) and
  the wheel's height in the GT frame (``GroundTruth.wheel_z``: -1.61 m on Boreas, the simulator's
  ``-gt_height_m``): both biases are gone and the residual falls from ~0.013 to ~0.010 m/s
  (ablation below: switching the suspension off or lowering the GT origin no longer matters).
* **Cornering compliance driven by the wrong speed** (fixed): the rear axle's side slip is
  C u^2 omega with u the axle centre's speed; the wheel's own speed d = u - omega h (h = 0.8 m from
  the centre line) left a one-signed 2 C h d omega^2 sideways that biased the yaw (-0.003 deg,
  half its std) and the forward lever arm (+0.5 to +2 cm). The term now uses the GT speed |v_GT|
  (the Applanix sits on the centre line).
* **Block-length estimate** (fixed): on these non-stationary drives the demeaned scores' noisy
  negative autocorrelation tail, weighted by the lag, cancelled the 2 s GT-error correlation to
  0 s; the sums now stop at the first non-positive lag (1-2.5 s found). The bootstrap variance is
  also corrected for the covariance the blocks cut (x 1 / (1 - corr / block), ~1.05 on the std).
* **Remaining**: the scale's truth is the distance-weighted effective one, the fit's is
  speed^2-weighted (tyre growth: ~+0.002 % on flat drives, ~+0.003 % on the replayed real route
  with its grades); the yaw's std is still ~5 % small (std / RMS 0.95; 91 % within 2 std, 90 % on
  the replayed route), with no bias left (the errors come from the GT's 2 s correlated velocity
  noise: with white GT noise alone std / RMS is 1.1 over 30 drives).
* **Position method: cornering compliance** (fixed): the forward lever arm (wheel frame) was
  biased by -14 cm (RMS 17.7 cm, 86 % within 2 std): OG ignores the rear axle's side slip in turns,
  C u^2 omega, which a rigid model can only explain by a forward lever arm. The position model now
  carries C as a nuisance (OG's displacement gets the sideways ``C u omega J dp``, u omega from OG's
  speed and yaw rate; bounded C <= 0 as in the velocity method): mean error -0.6 cm, RMS 14 cm,
  99 % within 2 std. That std is now **pessimistic** (mean 31 cm vs RMS 14 cm; 37 vs 11 cm on the
  replayed real route): C and the forward lever arm separate only through turns at different speeds,
  and bootstrap replicates that miss some of the few turning segments cannot separate them.

Real Boreas data: the shared sequence's pose files (10 Hz) carry ``angvel_x/y`` with ~0.04 rad/s
of sample-to-sample noise that their velocities do not show (about 0.05 m/s on a 0.2 s window at
1.61 m); the 3-D term then adds that much noise to the windows (the bootstrap std includes it).
Whether the 200 Hz ``gps_post_process.csv`` rates are cleaner could not be checked (not shared).

Ablation on flat realistic drives (4 seeds; with GT noise each drive scatters by +-0.01 % in scale,
so only the "no GT noise" row shows the biases themselves):

""" + (md_table(abl) if abl else "") + "\n"
    (args.out / "calibration_coverage.md").write_text(text)
    print(f"wrote {args.out / 'calibration_coverage.md'} in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
