"""Non-rigid tyres: the rear axle's cornering compliance (``Calibration.rear_compliance``).

In a turn a real tyre runs at a side-slip angle proportional to the lateral acceleration, so the
rear wheel slides out of the turn at ``C u^2 omega``. Rigid-tyre OG (the paper's) integrates that
as position error; the simulator's ``VehicleParams.rear_compliance`` produces it (0.3 deg per m/s^2
on the realistic preset roughly doubles OG's error), ``ogfg calibrate`` fits C and OG, the
preintegration and the smoother's non-holonomic factor take it out again.
"""
import dataclasses
import json

import numpy as np
import pytest
import yaml

from factors import preintegration as P
from factors import se2
from ogfg.cli import main
from ogfg.drive import Calibration
from ogfg.og import run_og
from ogfg.pipeline import evaluate
from ogfg.sim import simulate
from ogfg.sim.vehicle import VehicleParams
from ogfg.smoother import SmootherOptions, smooth

COMPLIANCE = np.radians(0.3)


def _t_err(drive, traj):
    return evaluate(drive, traj)[3]["t_err_percent"]


def _with_c(drive, C):
    return dataclasses.replace(drive, calib=dataclasses.replace(drive.calib, rear_compliance=C))


@pytest.fixture(scope="module")
def compliant():
    """A 400 s suburbs drive of a car whose rear axle slides out of turns (0.3 deg per m/s^2)."""
    return simulate("nominal", "suburbs", 3, duration_s=400, vehicle=VehicleParams(rear_compliance=COMPLIANCE))


def test_the_true_compliance_takes_the_side_slip_out_of_og_and_the_smoother(compliant):
    d = compliant.drive
    C = d.calib.rear_compliance
    assert C == pytest.approx(-COMPLIANCE)                    # the true calibration carries it
    rigid, right, wrong = (run_og(_with_c(d, c)) for c in (0.0, C, -C))
    e = [_t_err(d, og.trajectory) for og in (rigid, right, wrong)]
    print(f"\nOG rigid {e[0]:.4f} %, with C {e[1]:.4f} %, with -C {e[2]:.4f} %")
    assert e[1] < 0.7 * e[0] and e[2] > 1.3 * e[0]             # the sign is the calibration's
    assert rigid.steps.lateral is None and np.abs(right.steps.lateral).max() > 0
    # the smoother with the same calibration gains as much (its wheel factors and NHC carry C)
    s_rigid, s_right = (smooth(_with_c(d, c), og=og) for c, og in ((0.0, rigid), (C, right)))
    es = [_t_err(d, s.trajectory) for s in (s_rigid, s_right)]
    assert es[1] < 0.7 * es[0], es


def test_og_stays_the_smoothers_special_case_with_compliance(compliant):
    d = compliant.drive
    og = run_og(d)
    res = smooth(d, SmootherOptions(accel=False, motion_prior=False, fix_bias=True), og=og)
    assert np.abs(res.trajectory.poses[:, :2] - og.trajectory.poses[:, :2]).max() <= 1e-9
    # the preintegrated chain is OG with the sideways steps, to rounding
    st = og.steps
    kf = P.keyframes_by_time(st.stamps, 0.1)
    pre = P.preintegrate(st.d, st.dtheta_raw, st.dt, st.bias, kf, lateral=st.lateral)
    chain = pre.chain(og.trajectory.poses[0])
    assert np.abs(chain[:, :2] - og.trajectory.poses[kf, :2]).max() < 1e-9
    assert np.abs(se2.wrap(chain[:, 2] - og.trajectory.poses[kf, 2])).max() < 1e-12
    with pytest.raises(ValueError, match="lateral"):
        P.preintegrate(st.d, st.dtheta_raw, st.dt, st.bias, kf, lateral=st.lateral[:-1])


def test_calibration_file_carries_the_compliance(tmp_path):
    c = Calibration(rear_compliance=-0.005)
    for name in ("c.yaml", "c.json"):
        assert Calibration.load(c.save(tmp_path / name)).rear_compliance == -0.005
    assert "rear_compliance" not in Calibration().to_dict()           # rigid files stay as they were
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**Calibration().to_dict(), "rear_compliance": 0.3}))
    with pytest.raises(ValueError, match=r"bad\.yaml.*rear_compliance"):
        Calibration.load(bad)
    bad.write_text(yaml.safe_dump({**Calibration().to_dict(), "rear_compliance": "soft"}))
    with pytest.raises(ValueError, match=r"bad\.yaml.*rear_compliance is not a number"):
        Calibration.load(bad)


def test_calibrate_writes_the_compliance_and_og_uses_it(tmp_path, capsys):
    """``ogfg calibrate`` on a drive of a realistic car writes the fitted compliance, and ``ogfg og``
    with that file beats the same calibration with rigid tyres (on the calibration drive itself: on
    another day's drive the realistic preset's 0.1 % radius spread masks part of the gain, see
    ``experiments/results/sim_realism.md``)."""
    seq = tmp_path / "seq"
    assert main(["-q", "simulate", "--preset", "realistic", "--route", "suburbs", "--seed", "11",
                 "--duration", "400", "--out", str(seq)]) == 0
    cal = tmp_path / "cal.yaml"
    assert main(["-q", "calibrate", str(seq), "--out", str(cal)]) == 0
    out = capsys.readouterr().out
    assert "cornering compliance" in out
    fitted = yaml.safe_load(cal.read_text())
    from ogfg.sim import SimConfig
    truth = -np.degrees(SimConfig.preset("realistic").vehicle.rear_compliance)     # -0.23 deg per m/s^2
    assert abs(np.degrees(fitted["rear_compliance"]) - truth) < 0.05
    rigid = tmp_path / "rigid.yaml"
    rigid.write_text(yaml.safe_dump({k: v for k, v in fitted.items() if k != "rear_compliance"}))
    err = {}
    for name, f in (("compliant", cal), ("rigid", rigid)):
        assert main(["-q", "og", str(seq), "--calib", str(f), "--out", str(tmp_path / name)]) == 0
        err[name] = json.loads((tmp_path / name / "metrics.json").read_text())["t_err_percent"]
    print(f"\nOG: rigid {err['rigid']:.4f} %, with the fitted compliance {err['compliant']:.4f} %")
    assert err["compliant"] < 0.75 * err["rigid"]
    # --rigid-tyres: the paper's OG from the same (compliant) calibration file
    assert main(["-q", "og", str(seq), "--calib", str(cal), "--rigid-tyres", "--out", str(tmp_path / "forced")]) == 0
    forced = json.loads((tmp_path / "forced" / "metrics.json").read_text())["t_err_percent"]
    assert forced == pytest.approx(err["rigid"], rel=1e-9)


def test_bag_reader_keeps_the_compliance_of_the_calibration_file(husky_bag, tmp_path):
    """A calibration file given to a bag reader keeps its compliance (not silently rigid)."""
    from ogfg.readers import open_drive
    f = Calibration(1e-6, (0.0, 0.0, 0.0), rear_compliance=-0.004).save(tmp_path / "c.yaml")
    d = open_drive(husky_bag, wheel_topic="/husky_velocity_controller/odom", imu_up="y", calib=str(f))
    assert d.calib.rear_compliance == -0.004
    assert run_og(d).steps.lateral is not None


def test_isam2_takes_the_compliance_as_the_batch_does():
    """iSAM2 builds on the same model: with a compliance its optimum is the batch one (Cauchy)."""
    from ogfg.smoother.isam import smooth_incremental
    r = simulate("drift", "suburbs", 0, duration_s=60, vehicle=VehicleParams(rear_compliance=COMPLIANCE))
    og = run_og(r.drive)
    opt = SmootherOptions(robust="cauchy")
    batch = smooth(r.drive, opt, og=og)
    inc = smooth_incremental(r.drive, opt, og=og, covariances=False)
    assert np.abs(inc.state.X[:, :2] - batch.state.X[:, :2]).max() < 1e-3
    rigid = smooth(_with_c(r.drive, 0.0), opt, og=run_og(_with_c(r.drive, 0.0)))
    assert np.abs(rigid.state.X[:, :2] - batch.state.X[:, :2]).max() > 0.05     # the compliance mattered


def test_the_linear_compliance_in_a_drift_keeps_the_slide_visible():
    """The model assumes a linear tyre (side slip C a_lat) everywhere, slides included: on drift and
    locked-wheel drives of a compliant car the default smoother with the true C still takes out the
    slides (< 0.3 %) and flags them about as well as with rigid tyres."""
    from ogfg.smoother.outputs import flag_scores, interval_labels
    for scenario in ("drift", "locked_drift"):
        r = simulate(scenario, "suburbs", 2, duration_s=300, vehicle=VehicleParams(rear_compliance=COMPLIANCE))
        f1 = {}
        for name, d in (("compliant", r.drive), ("rigid", _with_c(r.drive, 0.0))):
            sm = smooth(d, og=run_og(d))
            f1[name] = flag_scores(sm.slip_flags(), interval_labels(sm)["flag"])["f1"]
            if name == "compliant":
                err, og_err = _t_err(d, sm.trajectory), _t_err(d, sm.model.og.trajectory)
        print(f"\n{scenario}: OG {og_err:.3f} %, smoothed {err:.3f} %, F1 {f1}")
        assert og_err > 1.0 and err < 0.3
        assert f1["compliant"] > 0.8 and f1["compliant"] > f1["rigid"] - 0.05
