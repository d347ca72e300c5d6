"""Honest calibration std (issue 8, item 8): the coverage machinery of
experiments/calibration_coverage.py on a few short seeds, the block length chosen from the residual
correlation, the small-sample factor, and the cornering-compliance nuisance that removes the
forward lever-arm bias of a car's side slip in turns."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from ogfg.calibration import block_length, calibrate, calibration_samples, honest_std, window_scores
from ogfg.sim import APPLANIX_GT_NOISE, GtNoiseParams, simulate

EXP = Path(__file__).resolve().parents[1] / "experiments"


def _load():
    spec = importlib.util.spec_from_file_location("exp_calibration_coverage", EXP / "calibration_coverage.py")
    mod = importlib.util.module_from_spec(spec)
    import sys
    sys.path.insert(0, str(EXP))
    spec.loader.exec_module(mod)
    return mod


def test_honest_std_factor():
    reps = np.random.default_rng(0).standard_normal((4000, 1))
    sd, k = honest_std(reps, 10)
    assert k[0] == pytest.approx(np.sqrt(10 / 9) * 2.2622 / 1.96, rel=1e-3)       # t_9(0.975) = 2.2622
    assert sd[0] == pytest.approx(k[0], rel=0.05)
    assert honest_std(reps, 30)[1][0] == pytest.approx(1.061, abs=2e-3)
    assert honest_std(reps, 1000)[1][0] == pytest.approx(1.0, abs=2e-3)
    # equal block shares: nu = n - 1; all the information in 3 of 30 blocks: nu = 2
    even, few = np.ones((30, 1)), np.zeros((30, 1))
    few[:3] = 1.0
    assert honest_std(reps, 30, even)[1][0] == pytest.approx(honest_std(reps, 30)[1][0])
    assert honest_std(reps, 30, few)[1][0] == pytest.approx(np.sqrt(30 / 29) * 4.3027 / 1.96, rel=1e-3)


def test_block_length_follows_the_gt_error_correlation():
    """White GT errors: the minimum 20 s; Applanix-like (GM 2 s): ~20 s; errors correlated over
    30 s: blocks of several minutes (capped by the drive, with a warning)."""
    out = {}
    for name, gn in (("white", GtNoiseParams(0.014, 0.0, 2.0, 3e-4, 0.0, 100.0)), ("applanix", APPLANIX_GT_NOISE),
                     ("gm30", GtNoiseParams(0.005, 0.02, 30.0, 3e-4, 5e-5, 100.0))):
        d = simulate("nominal", "suburbs", 3, duration_s=600, gt_noise=gn).drive
        cr = calibrate([d], std_method="formal", time_offsets=False)
        s = calibration_samples(d)
        x = np.array([cr.calibration.m_per_count, *cr.calibration.T_gt_wheel, cr.compliance])
        out[name] = block_length(s, window_scores(x, s, "cauchy", 0.05), 0.2)
        if name == "gm30":
            res = calibrate([d], n_boot=30, time_offsets=False)
            assert any("correlated over" in w for w in res.warnings)
            assert res.block_s == pytest.approx(60, abs=1.5)               # 10 blocks of a 600 s drive
    print("\nblock length, correlation [s]:", {k: tuple(round(float(v), 1) for v in b) for k, b in out.items()})
    assert out["white"][0] == 20.0 and out["white"][1] < 1.0
    assert 1.0 < out["applanix"][1] < 6.0
    assert out["gm30"][1] > 15 and out["gm30"][0] > 150


def test_compliance_nuisance_removes_the_lever_arm_bias():
    """A rear axle with 0.45 deg of side slip per m/s^2 of lateral acceleration: fitted with the
    paper's model the forward lever arm (Applanix y) is off by decimetres, far outside its std;
    with the compliance as a nuisance it is within 2 std and the compliance is recovered."""
    from ogfg.sim import VehicleParams
    C = np.radians(0.45)
    d = simulate("nominal", "suburbs", 8, duration_s=600, gt_noise=APPLANIX_GT_NOISE,
                 vehicle=VehicleParams(rear_compliance=C))
    truth = d.truth.calib
    old = calibrate([d.drive], fit_compliance=False, n_boot=50, time_offsets=False)
    new = calibrate([d.drive], n_boot=50, time_offsets=False)
    e_old = old.calibration.T_gt_wheel[1] - truth.T_gt_wheel[1]
    e_new = new.calibration.T_gt_wheel[1] - truth.T_gt_wheel[1]
    print(f"\nforward lever arm error: paper model {100 * e_old:+.1f} cm (std {100 * old.std['y']:.1f}), with compliance "
          f"{100 * e_new:+.1f} cm (std {100 * new.std['y']:.1f}); compliance {np.degrees(new.compliance):.3f} deg per m/s^2")
    assert abs(e_old) > 5 * old.std["y"] and abs(e_old) > 0.08
    assert abs(e_new) < 2 * new.std["y"]
    assert abs(abs(new.compliance) - C) < 3 * new.std["compliance"]


def test_coverage_machinery_on_a_few_seeds(tmp_path):
    """The experiment's rows and table on 3 short seeds of one route: errors and std of every
    parameter, the table's columns, and the reported std not optimistic by more than 2x (on 3
    seeds a single 2-sigma miss is chance; the full run's coverage is in experiments/results)."""
    mod = _load()
    over, physics = mod.realistic_overrides()
    rows = []
    for seed in (1, 2, 3):
        res = simulate("nominal", "suburbs", seed, duration_s=300, **over)
        rows += mod.velocity_rows(res, "suburbs", seed)
        rows += mod.position_rows(res, "suburbs", seed)
    assert len(rows) == 12 and {r["variant"] for r in rows} == {"before", "planar", "after"}
    after = mod.coverage(rows, "velocity", "after")
    assert [r["parameter"] for r in after] == ["scale", "x", "y", "yaw"]
    for r in after:
        assert r["drives"] == 3 and r["RMS error"] > 0 and r["mean reported std"] > 0
        assert r["mean std / RMS error"] > 0.5, r                     # not optimistic by more than 2x
    pos = mod.coverage(rows, rows[-1]["method"], "after")
    assert len(pos) == 3 and all(r["mean std / RMS error"] > 0.4 for r in pos), pos
    assert "GT noise" in physics or "preset" in physics
