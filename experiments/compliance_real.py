"""Does the real Boreas car's rear axle slide out of turns? Cornering compliance from real GT alone.

The lateral half of the calibration equation does not involve the encoder: the GT velocity of the
rear-left wheel point, ``v_GT + w x p`` (3-D lever arm: ``ogfg.calibration.gt_velocity_at_wheel_height``
with the GT's roll / pitch rates and the wheel 1.61 m below the Applanix), taken along the wheel's
lateral axis, is ``C u^2 omega`` for a tyre with cornering compliance C (rad per m/s^2 of lateral
acceleration u omega; ``Calibration.rear_compliance``'s convention, C < 0: out of the turn), zero for
a rigid one. Per 1 s window (speed > 3 m/s) the lateral wheel velocity is regressed on
``[u^2 omega, omega, u, 1]``: the other columns absorb an error of the forward lever arm (omega),
of the wheel's yaw (u: the direction of the wheel point's GT velocity is the yaw a calibration finds,
so this term is the real wheel yaw minus the assumed one) and a GT velocity bias. Std: block
bootstrap over 30 s blocks.

The same estimator on the simulator's replay of the same route (same turns and speeds) with the
``realistic`` preset (true C = -0.23 deg per m/s^2: the preset took the value this script measures
on the real car) and with the ``default`` preset (rigid) shows what it returns when the answer is
known.

    python experiments/compliance_real.py [--seeds 3] [--quick]

writes ``experiments/results/compliance_real.md`` (needs ``../shared/data/boreas``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ogfg.calibration import window_mean
from ogfg.drive import Calibration
from ogfg.readers.boreas import _gt_wheel_velocity

HERE = Path(__file__).resolve().parent
OUT = HERE / "results"
REAL = HERE.parent.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"
WINDOW_S = 1.0
MIN_SPEED = 3.0
BLOCK_S = 30.0


def lateral_regression(gt, calib: Calibration, n_boot=500, seed=0) -> dict:
    """C [rad per m/s^2] and its block-bootstrap std from the GT wheel-point lateral velocity (module
    docstring), plus the fit's other coefficients and its residual RMS."""
    t = gt.stamps
    lat = _gt_wheel_velocity(gt, calib, wheel_z=gt.wheel_z)[:, 1]   # wheel-frame lateral velocity [m/s]
    lo = np.arange(t[0], t[-1] - int(WINDOW_S * 1e9), int(WINDOW_S * 1e9))
    hi = lo + int(WINDOW_S * 1e9)
    y = window_mean(t, lat[:, None], lo, hi)[:, 0]
    u = window_mean(t, np.linalg.norm(gt.body_velocity, axis=1)[:, None], lo, hi)[:, 0]
    w = window_mean(t, gt.yaw_rate[:, None], lo, hi)[:, 0]
    ok = np.isfinite(y) & (u > MIN_SPEED)
    X = np.column_stack([u * u * w, w, u, np.ones_like(u)])[ok]
    y, tk = y[ok], lo[ok]
    coef = np.linalg.lstsq(X, y, rcond=None)[0]
    blocks = np.unique((tk - tk[0]) // int(BLOCK_S * 1e9), return_inverse=True)[1]
    nb = blocks.max() + 1
    XtX = np.zeros((nb, 4, 4))                               # per-block normal equations
    np.add.at(XtX, blocks, X[:, :, None] * X[:, None, :])
    Xty = np.zeros((nb, 4))
    np.add.at(Xty, blocks, X * y[:, None])
    M = np.zeros((n_boot, nb))                               # block multiplicities of each replicate
    picks = np.random.default_rng(seed).integers(0, nb, (n_boot, nb))
    np.add.at(M, (np.repeat(np.arange(n_boot), nb), picks.ravel()), 1.0)
    reps = np.linalg.solve(np.einsum("rb,bij->rij", M, XtX), np.einsum("rb,bi->ri", M, Xty)[..., None])[..., 0]
    sd = np.std(reps, axis=0)
    return {"C [deg per m/s^2]": float(np.degrees(coef[0])), "std [deg per m/s^2]": float(np.degrees(sd[0])),
            "lever arm term [m]": float(coef[1]), "yaw term [deg]": float(np.degrees(coef[2])),
            "yaw term std [deg]": float(np.degrees(sd[2])),
            "windows": int(ok.sum()), "max |u omega| [m/s^2]": float(np.max(np.abs(u * w)[ok])),
            "residual RMS [m/s]": float(np.sqrt(np.mean((y - X @ coef) ** 2)))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one simulated seed per preset")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds = 1
    if not (REAL / "applanix" / "lidar_poses.csv").is_file():
        sys.exit(f"{REAL}: the real Boreas sequence is needed (../shared/data/boreas)")
    from ogfg.readers.boreas import read_boreas_gt
    from ogfg.sim import simulate
    t0 = time.perf_counter()
    rows = []
    gt = read_boreas_gt(REAL, "lidar")[0]
    rows.append({"data": "real Boreas car (lidar poses, Boreas default wheel pose)", "true C [deg per m/s^2]": "?",
                 **lateral_regression(gt, Calibration())})
    for preset in ("realistic", "default"):
        for seed in range(1, args.seeds + 1):                # a loop per simulated drive
            res = simulate("nominal", f"boreas:{REAL}", seed, preset=preset)
            rows.append({"data": f"simulated replay, {preset} preset, seed {seed}",
                         "true C [deg per m/s^2]": f"{np.degrees(res.truth.calib.rear_compliance):+.3f}",
                         **lateral_regression(res.drive.gt, res.truth.calib)})
    cols = list(rows[0])
    fmt = lambda v: f"{v:+.4f}" if isinstance(v, float) else str(v)
    table = "\n".join(["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
                      + ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows])
    md = ["# Cornering compliance of the real Boreas car, from its ground truth alone", "",
          f"`python experiments/compliance_real.py --seeds {args.seeds}` ({time.perf_counter() - t0:.0f} s). "
          f"Lateral velocity of the rear-left wheel point (GT, 3-D lever arm) per {WINDOW_S:g} s window above "
          f"{MIN_SPEED:g} m/s, regressed on [u^2 omega, omega, u, 1]; std: {BLOCK_S:g} s block bootstrap. "
          "Convention of `Calibration.rear_compliance` (C < 0: the wheel slides out of the turn). See the "
          "script's docstring.", "", table, "",
          "The bootstrap std is optimistic: on the simulated replays the estimate scatters around the true "
          "value by 2-4x its std (few turns; suspension roll in them), so read the real car's value as "
          "about +-0.05 deg per m/s^2.", ""]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "compliance_real.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
