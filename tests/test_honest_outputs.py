"""Honest outputs: OG and smoothed scored alike, sensor checks against GT (gyro units, clocks),
consistency warnings when the smoother contradicts itself."""
import dataclasses
import json

import numpy as np
import pytest

from ogfg import checks
from ogfg.errors import InputError
from ogfg.sim import simulate


@pytest.fixture(scope="module")
def nominal():
    return simulate("nominal", "suburbs", seed=4, duration_s=200).drive


def test_gyro_logged_in_degrees_is_refused_with_the_measured_scale(nominal):
    d = dataclasses.replace(nominal, imu=dataclasses.replace(nominal.imu, gyro=np.degrees(nominal.imu.gyro)))
    with pytest.raises(InputError, match=r"57\.\d+ x the ground truth's \(logged in deg/s\?\); pass --gyro-scale 0\.0174"):
        checks.check_drive(d)
    fixed = checks.apply_corrections(d, gyro_scale=np.radians(1.0))
    vals, warns = checks.check_drive(fixed)
    assert abs(vals["gyro_scale"] - 1) < 0.005 and not warns


def test_a_late_imu_clock_is_refused_and_a_small_one_warned(nominal):
    late = dataclasses.replace(nominal, imu=dataclasses.replace(nominal.imu, stamps=nominal.imu.stamps + 500_000_000))
    with pytest.raises(InputError, match=r"IMU stamps are 0\.500 s late .* --imu-time-offset 0\.5"):
        checks.check_drive(late)
    vals, warns = checks.check_drive(checks.apply_corrections(late, imu_time_offset_s=0.5))
    assert abs(vals["imu_lag_s"]) <= 0.01 and not warns
    slight = dataclasses.replace(nominal, encoder=dataclasses.replace(nominal.encoder,
                                                                      stamps=nominal.encoder.stamps + 40_000_000))
    vals, warns = checks.check_drive(slight)
    assert vals["encoder_lag_s"] == pytest.approx(0.04, abs=0.011)
    assert any("encoder stamps are 0.04" in w for w in warns)


def test_clean_drive_passes_the_checks(nominal):
    vals, warns = checks.check_drive(nominal)
    assert abs(vals["gyro_scale"] - 1) < 0.005 and abs(vals["imu_lag_s"]) <= 0.01
    assert abs(vals["encoder_lag_s"]) <= 0.01 and warns == []


def test_a_wrong_wheel_yaw_is_measured_against_gt_and_warned(nominal):
    """Half a degree of wheel yaw costs ~0.8 % on the leaderboard: the GT's wheel-point velocity
    direction measures it, a clean drive gives 0 (test_clean_drive_passes_the_checks: no warning)."""
    c = nominal.calib
    off = dataclasses.replace(nominal, calib=dataclasses.replace(c, T_gt_wheel=(*c.T_gt_wheel[:2], c.T_gt_wheel[2] + np.radians(0.5))))
    vals, warns = checks.check_drive(off)
    assert vals["wheel_yaw_error_deg"] == pytest.approx(-0.5, abs=0.02)
    assert any("-0.50 deg off the calibration's rolling axis" in w and "ogfg calibrate" in w for w in warns)
    assert abs(checks.check_drive(nominal)[0]["wheel_yaw_error_deg"]) < 0.02
    # the check assumes the wheel point moves along its axis on straights: locked-wheel braking slides
    # on ice, drifts, camber and a compliant axle (realistic preset) must not fake a yaw error
    slides = simulate("locked_drift", "suburbs", seed=1, duration_s=300, preset="realistic").drive
    vals, warns = checks.check_drive(slides)
    assert abs(vals["wheel_yaw_error_deg"]) < 0.05 and not any("rolling axis" in w for w in warns)


def test_real_boreas_gt_says_the_default_wheel_yaw_is_half_a_degree_off():
    """Real data: on the shared Boreas sequence the rear-left wheel point's GT velocity runs ~0.4-0.55
    deg clockwise of the Boreas default rolling axis (Applanix +y): OG with the defaults would pay
    ~0.7 % on the leaderboard for it."""
    from conftest import BOREAS_SEQ
    from ogfg.drive import Calibration
    from ogfg.readers.boreas import read_boreas_gt
    if not (BOREAS_SEQ / "applanix" / "lidar_poses.csv").is_file():
        pytest.skip("needs the real Boreas sequence in ../shared")
    gt = read_boreas_gt(BOREAS_SEQ, "lidar")[0]
    assert -0.7 < np.degrees(checks.wheel_yaw_error(gt, Calibration())) < -0.3


def test_og_and_smoothed_share_the_metric_on_position_only_gt(husky_bag, tmp_path):
    """The printout once said 'OG 6.16 % -> smoothed 1.76 %' where OG really was 0.73 %: OG was scored
    with the full SE(2) metric on a heading-from-motion, the smoothed estimate position-only."""
    from ogfg.cli import main
    a = ["--wheel-topic", "/husky_velocity_controller/odom", "--imu-up", "y", "--gt-topic", "/fix", "--no-plots"]
    assert main(["-q", "og", str(husky_bag), "--out", str(tmp_path / "og")] + a) == 0
    assert main(["-q", "smooth", str(husky_bag), "--out", str(tmp_path / "sm")] + a) == 0
    og = json.loads((tmp_path / "og" / "metrics.json").read_text())
    sm = json.loads((tmp_path / "sm" / "metrics.json").read_text())
    assert og["position_only"] and sm["position_only"] and sm["og"]["position_only"]
    assert sm["og"]["t_err_percent"] == pytest.approx(og["t_err_percent"], rel=1e-12)
    assert sm["og"]["ate_rmse_m"] == pytest.approx(og["ate_rmse_m"], rel=1e-12)
    assert "r_err_deg_per_100m" not in sm["og"]
    # the default smoother is no worse than OG on this real recording (ATE vs GPS)
    assert sm["ate_rmse_m"] <= og["ate_rmse_m"]
    assert any("not checked" in w for w in sm["warnings"])          # the checks say what they could not do


def test_consistency_warnings_speak_up():
    from types import SimpleNamespace

    from ogfg.smoother.outputs import consistency_warnings
    res = SimpleNamespace(model=SimpleNamespace(drive=SimpleNamespace(meta={})))
    m = {"nees": {"nees_mean": 441.0}}
    w = consistency_warnings(res, (None, None, "gt", {"t_err_percent": 0.73}),
                             (None, None, "gt", {"t_err_percent": 1.76}), m)
    assert any("worse than OG" in x and "1.760 % vs 0.730 %" in x for x in w)
    assert any("overconfident" in x for x in w)


def _tilted(scale_z, tilt_deg, seed=3, scenario="nominal"):
    """A consumer-preset drive whose gravity-including IMU is mounted ``tilt_deg`` nose-up, its gyro
    scale-factor error ``scale_z`` on the vertical axis only (no other scale or axis errors)."""
    from ogfg.sim.presets import preset_fields
    imu = dataclasses.replace(preset_fields("consumer")["imu"], gyro_scale=(0.0, 0.0, scale_z), gyro_scale_sigma=0.0,
                              gyro_misalignment_sigma=0.0, mount_rpy=(np.radians(tilt_deg), 0.0, 0.0))
    return simulate(scenario, "suburbs", seed=seed, duration_s=300, preset="consumer", imu=imu)


@pytest.fixture(scope="module")
def tilted15():
    """A consumer drive with its IMU mounted 15 deg nose-up and no gyro scale error."""
    return _tilted(0.0, 15.0).drive


def test_gyro_scale_is_measured_on_the_yaw_rate_og_integrates(tilted15):
    """A tilted IMU's z axis sees cos(tilt) of the yaw rate; OG levels the gyro (ogfg.imu_alignment), so
    the scale that matters -- and that --gyro-scale / the calibration correct -- is the levelled one.
    On the raw z axis a 15 deg mount reads 3.4 % low and would be 'corrected' twice."""
    d = tilted15
    vals, warns = checks.check_drive(d)
    assert abs(vals["gyro_scale"] - 1) < 0.001 and not any("gyro scale" in w for w in warns)
    res = _tilted(0.005, 6.0)
    assert res.truth.calib.gyro_scale == pytest.approx(1 / 1.005)        # the simulator's truth undoes it
    assert checks.check_drive(res.drive)[0]["gyro_scale"] == pytest.approx(1.0, abs=0.001)
    raw = dataclasses.replace(res.drive, calib=dataclasses.replace(res.drive.calib, gyro_scale=1.0))
    assert checks.check_drive(raw)[0]["gyro_scale"] == pytest.approx(1.005, abs=0.001)


def test_the_gyro_check_measures_the_yaw_rate_of_the_user_s_imu_options(tilted15):
    """The check must measure what OG will integrate: with --imu-tilt none on a 15 deg mount OG
    integrates the raw z axis (cos 15 deg = 3.4 % low), and the check has to say so instead of
    measuring its own auto-levelled rate."""
    from ogfg.imu_alignment import AlignmentOptions
    from ogfg.og import BiasParams
    d = tilted15
    level = BiasParams(imu=AlignmentOptions(tilt="none"))
    vals, warns = checks.check_drive(d, level)
    assert vals["gyro_scale"] == pytest.approx(np.cos(np.radians(15.0)), abs=0.002)
    assert any("gyro scale" in w for w in warns)
    given = BiasParams(imu=AlignmentOptions(tilt=(np.radians(15.0), 0.0)))
    assert checks.check_drive(d, given)[0]["gyro_scale"] == pytest.approx(1.0, abs=0.001)
