"""The paper-table scripts in experiments/ run (``--quick``, into tmp_path) and give sensible numbers."""
import csv
import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXP = ROOT / "experiments"


def run_script(name, *args, timeout=120):
    """Run experiments/<name>.py in a fresh interpreter (as a user would); returns stdout."""
    p = subprocess.run([sys.executable, str(EXP / f"{name}.py"), *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, cwd=ROOT)
    assert p.returncode == 0, f"{name} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def num(v):
    return float(v) if v not in ("", None) else math.nan


def load_module(name):
    spec = importlib.util.spec_from_file_location(f"exp_{name}", EXP / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_table_boreas_quick(tmp_path):
    out = run_script("table_boreas", "--quick", "--out", tmp_path)
    for f in ("table_boreas.md", "table_boreas.csv", "table_boreas.png"):
        assert (tmp_path / f).is_file() and (tmp_path / f).stat().st_size > 0
    rows = read_csv(tmp_path / "table_boreas.csv")
    seqs = {r["scenario"]: r for r in rows if r["scenario"]}
    assert set(seqs) == {"nominal", "snow", "drift"} and len(rows) == 4
    mean = rows[-1]
    assert mean["sequence"].startswith("mean of 3")
    for col in ("OG t_err [%]", "smoothed t_err [%]", "OG r_err [deg/100m]", "smoothed r_err [deg/100m]"):
        vals = [num(r[col]) for r in seqs.values()]
        assert all(0 < v < 20 for v in vals), (col, vals)
        # the leaderboard number is the unweighted mean of the per-sequence values
        assert num(mean[col]) == pytest.approx(sum(vals) / 3, rel=1e-9)
    d, n = seqs["drift"], seqs["nominal"]
    assert num(d["smoothed t_err [%]"]) < 0.2 * num(d["OG t_err [%]"])      # slip-aware smoothing pays off
    assert num(d["OG t_err [%]"]) > 5 * num(n["OG t_err [%]"])              # drifts hurt OG
    assert num(d["flag recall"]) > 0.6 and num(d["flag precision"]) > 0.6
    assert int(n["flagged intervals"]) <= 3                                  # (almost) no false alarms
    md = (tmp_path / "table_boreas.md").read_text()
    assert "## Leaderboard" in md and "| OG |" in md and "| smoothed |" in md
    assert "| OG |" in out


def test_table_boreas_given_folders(tmp_path):
    """SEQ_DIR arguments: a Boreas-layout folder is scored, one without dmi.csv (the shared real
    sample, pose files only) is skipped with its reason."""
    from ogfg.sim import simulate_to_folder
    from conftest import BOREAS_SEQ
    seq = simulate_to_folder("drift", "campus", 3, out=tmp_path / "seqs" / "my-drive", duration_s=90)
    args = [seq]
    if (BOREAS_SEQ / "applanix").is_dir():
        args.append(BOREAS_SEQ)
    run_script("table_boreas", *args, "--out", tmp_path / "res")
    rows = read_csv(tmp_path / "res" / "table_boreas.csv")
    assert [r["sequence"] for r in rows][0] == "my-drive" and len(rows) == 2
    assert num(rows[0]["smoothed t_err [%]"]) < num(rows[0]["OG t_err [%]"])
    md = (tmp_path / "res" / "table_boreas.md").read_text()
    if len(args) == 2:
        assert f"skipped `{BOREAS_SEQ}`" in md and "dmi.csv" in md


def test_table_slip_quick(tmp_path):
    run_script("table_slip", "--quick", "--out", tmp_path)
    for f in ("table_slip.md", "table_slip.csv", "table_slip_runs.csv", "table_slip.png"):
        assert (tmp_path / f).is_file()
    rows = {(r["route"], r["scenario"]): r for r in read_csv(tmp_path / "table_slip.csv")}
    assert set(rows) == {(a, b) for a in ("suburbs", "campus") for b in ("nominal", "snow", "drift")}
    for route in ("suburbs", "campus"):
        nom, snow, drift = (rows[(route, s)] for s in ("nominal", "snow", "drift"))
        # slip statistics: drifts slide sideways, snow spins forward
        assert num(drift["RMS side slip [m/s]"]) > 5 * num(nom["RMS side slip [m/s]"])
        assert num(snow["RMS forward slip [m/s]"]) > 5 * num(nom["RMS forward slip [m/s]"])
        # OG: fine without slip with either calibration, bad with drifts; the accel smoother fixes drifts
        assert num(nom["OG current t_err [%]"]) < 0.2 and num(nom["OG old t_err [%]"]) < 0.2
        assert num(drift["OG current t_err [%]"]) > 0.3
        assert num(drift["smoothed accel t_err [%]"]) < 0.3 * num(drift["OG current t_err [%]"])
        assert num(drift["smoothed accel+GNSS t_err [%]"]) < 0.3 * num(drift["OG current t_err [%]"])
        assert num(drift["smoothed accel F1"]) > 0.7
        assert int(nom["smoothed accel flagged"]) <= 3
        assert num(drift["smoothed accel+GNSS ATE [m]"]) < num(drift["OG current ATE [m]"])
    md = (tmp_path / "table_slip.md").read_text()
    assert "Table III" in md and "Table IV" in md and "Slip flags" in md


def test_table_timing_quick(tmp_path):
    run_script("table_timing", "--quick", "--out", tmp_path)
    for f in ("table_timing.md", "table_timing.csv", "table_timing.png"):
        assert (tmp_path / f).is_file()
    rows = {r["method"]: r for r in read_csv(tmp_path / "table_timing.csv")}
    og, batch = rows["OG"], rows["batch smoother"]
    assert 0 < num(og["ms / frame"]) < num(batch["ms / frame"]) < 250       # faster than real time
    assert num(batch["t_err [%]"]) < num(og["t_err [%]"])                    # a drift drive
    assert og["gtsam"] not in ("", "not installed") and og["Python"] == sys.version.split()[0]
    assert int(og["radar frames"]) > 200
    md = (tmp_path / "table_timing.md").read_text()
    if load_module("table_timing").isam_available()[0] is not None:
        assert num(rows["iSAM2 online + final passes"]["ms / frame"]) > 0
    else:
        assert "iSAM2 rows skipped" in md


def test_table_timing_without_isam(monkeypatch):
    """A missing ogfg.smoother.isam makes the script skip the iSAM2 column, saying why."""
    mod = load_module("table_timing")
    monkeypatch.setitem(sys.modules, "ogfg.smoother.isam", None)       # import now raises ImportError
    fn, why = mod.isam_available()
    assert fn is None and "ogfg.smoother.isam is not available" in why


def test_bench_writers_quick(tmp_path):
    out = run_script("bench_writers", "--quick", "--out", tmp_path)
    md = (tmp_path / "bench_writers.md").read_text()
    assert "| TUM | 20000 |" in md and "NO" not in md.split("|")            # the bytes are identical
    assert "writing = " in out and "all writing" in md


def test_demo_report_quick(tmp_path):
    run_script("demo_report", "--quick", "--out", tmp_path, timeout=300)
    md = (tmp_path / "demo.md").read_text()
    assert "translation error [%]" in md and "slip episodes found / true" in md and "wall time" in md
    assert (tmp_path / "demo_trajectory.png").stat().st_size > 10_000


def test_table_wheels_quick(tmp_path):
    run_script("table_wheels", "--quick", "--out", tmp_path)
    rows = {(r["vehicle"], r["wheels"], r["imu"]): r for r in read_csv(tmp_path / "table_wheels.csv")}
    assert (tmp_path / "table_wheels.md").is_file()
    for vehicle, n in (("car", "2"), ("diff_drive", "2"), ("skid_steer", "4")):
        # slip from the wheels alone (no accelerometer): found; one wheel alone finds nothing
        assert num(rows[(vehicle, n, "no accel")]["flag F1"]) >= 0.8
        assert rows[(vehicle, "1", "no accel")]["redundancy"] == "none"
        assert num(rows[(vehicle, "1", "no accel")]["flag F1"]) == 0.0


def test_calibration_wheels_quick(tmp_path):
    run_script("calibration_wheels", "--quick", "--out", tmp_path)
    rows = read_csv(tmp_path / "calibration_wheels.csv")
    assert [r["layout"] for r in rows] == ["rear_axle", "diff_drive", "skid_steer"]
    for r in rows:
        assert num(r["GT: worst scale err [%]"]) <= 0.05 and num(r["GT: worst track err [%]"]) <= 1.0
        assert num(r["no GT: worst ratio err [%]"]) <= 0.05 and num(r["no GT: worst track/scale err [%]"]) <= 1.0
        assert num(r["no GT, plain LSQ: worst track err [%]"]) > 5.0      # the slip pulls plain least squares


@pytest.mark.skipif(not (ROOT.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42" / "applanix"
                         / "lidar_poses.csv").is_file(), reason="needs the real Boreas sequence in ../shared")
def test_compliance_real_finds_the_real_cars_side_slip_and_the_simulated_one(tmp_path):
    """The real Boreas car's rear wheel slides out of turns (real GT alone, no encoder needed); the same
    estimator returns the simulator's known compliance on the replay of the same route."""
    out = run_script("compliance_real", "--quick", "--out", tmp_path)
    assert "real Boreas car" in out and (tmp_path / "compliance_real.md").is_file()
    mod = load_module("compliance_real")
    from ogfg.drive import Calibration
    from ogfg.readers.boreas import read_boreas_gt
    from ogfg.sim import simulate
    real = mod.lateral_regression(read_boreas_gt(mod.REAL, "lidar")[0], Calibration(), n_boot=100)
    C, sd = real["C [deg per m/s^2]"], real["std [deg per m/s^2]"]
    assert -0.6 < C < -0.1 and abs(C) > 4 * sd, real          # measured: -0.226 +- 0.033 deg per m/s^2
    res = simulate("nominal", f"boreas:{mod.REAL}", 1, preset="realistic")
    sim = mod.lateral_regression(res.drive.gt, res.truth.calib, n_boot=100)
    true_c = np.degrees(res.truth.calib.rear_compliance)
    assert abs(sim["C [deg per m/s^2]"] - true_c) < 3 * sim["std [deg per m/s^2]"] + 0.02, (sim, true_c)


def test_table_robustness_quick(tmp_path):
    """The robustness table runs; its references bracket OG: perfect stops change OG by little on a
    nominal drive, the smoother removes the locked-wheel slides, and OG's bias survives them."""
    run_script("table_robustness", "--quick", "--out", tmp_path)
    rows = {r["scenario"]: r for r in read_csv(tmp_path / "table_robustness.csv")}
    assert set(rows) == {"nominal", "locked_drift", "wheel_spin", "hilly_nominal"}
    runs = read_csv(tmp_path / "table_robustness_runs.csv")
    assert len(runs) == 4 and all(num(r["bias NEES"]) > 0 for r in runs)
    for name in ("nominal", "hilly_nominal"):
        r = rows[name]
        assert 0.7 < num(r["OG [%]"]) / num(r["OG true stops [%]"]) < 1.3
        assert num(r["flagged [%]"]) <= 1.0
    lock = rows["locked_drift"]
    assert num(lock["OG [%]"]) > 1.0 and num(lock["smoothed [%]"]) < 0.3
    assert abs(num(lock["OG [%]"]) / num(lock["OG true bias [%]"]) - 1.0) < 0.05
    assert "detector OG/OG-true-stops" in lock["targets"]


def test_calibration_slip_quick(tmp_path):
    run_script("calibration_slip", "--quick", "--out", tmp_path)
    rows = {r["scenario"]: r for r in read_csv(tmp_path / "calibration_slip.csv")}
    assert num(rows["nominal"]["named"]) == 0 and num(rows["drift"]["named"]) >= 2
    assert abs(num(rows["drift"]["left out: scale err [%]"])) < 0.5 * abs(num(rows["drift"]["kept: scale err [%]"]))


def test_yaw_rate_study_quick(tmp_path):
    """On a hilly, cambered route the heading turns faster than the body z axis (cos grade x cos bank);
    an OG integrating the heading rate does better; a gyro scale asymmetry is measured and named."""
    run_script("yaw_rate_study", "--quick", "--out", tmp_path)
    rows = read_csv(tmp_path / "yaw_rate_study.csv")
    sim = next(r for r in rows if r["what"].startswith("simulated suburbs"))
    assert 1.0001 < num(sim["slope"]) < 1.002
    assert num(sim["og_heading_rate_percent"]) < num(sim["og_percent"])
    real = [r for r in rows if r["what"].startswith("real Boreas")]
    if real:
        assert abs(num(real[0]["slope"]) - 1.0) < 0.003
    asym = [r for r in rows if r["asymmetry"] != ""]
    for r in asym:
        a = num(r["asymmetry"])
        assert abs(num(r["measured"]) - a) < 3 * num(r["measured_std"]) + 5e-4
        if a != 0.003:                                    # 0.3 % sits at the warning threshold
            assert (int(r["warnings"]) > 0) == (a > 0.004), r
