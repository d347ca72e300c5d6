"""IMU alignment from the data: gravity decided from the samples (not the file name), mounting tilt
and forward axis estimated, road grade tracked, a useless accelerometer refused with a reason."""
import dataclasses

import numpy as np
import pytest

from ogfg import imu_alignment as IA
from ogfg.og import run_og
from ogfg.sim import ImuParams, simulate


@pytest.fixture(scope="module")
def hilly_gravity():
    """Hills up to 8 %, a 6 deg nose-up mounting, gravity included (the consumer preset, 240 s)."""
    return simulate("drift", "suburbs", seed=5, duration_s=240, preset="consumer")


def test_gravity_tilt_and_forward_axis_from_the_data(hilly_gravity):
    res = hilly_gravity
    al = run_og(res.drive).steps.alignment
    assert al.gravity_included and abs(al.gravity_mean - IA.G0) < 0.5   # |mean f|: tilts average it down
    # the mounting is 6 deg about the IMU x axis (plus the route's mean camber / grade: ~1-2 deg)
    roll, pitch = np.degrees(al.tilt_rad)
    assert 4.0 < abs(roll) < 8.0 and abs(pitch) < 3.0
    assert al.gyro_levelled                          # >= 2 deg: the yaw rate is taken about the vertical
    assert abs(np.degrees(al.yaw)) < 1.0 and al.usable and al.fit_r2 > 0.9
    # the kinematic acceleration matches the truth far better than the raw specific force does
    tr = res.truth
    a_true = np.column_stack([np.interp(res.drive.imu.stamps, tr.stamps, tr.accel_body[:, i]) for i in range(2)])
    err = IA.moving_mean(res.drive.imu.stamps, al.accel_gt - a_true, 2.0)
    raw = IA.moving_mean(res.drive.imu.stamps, res.drive.imu.accel[:, :2] - a_true, 2.0)
    assert np.sqrt(np.mean(err ** 2)) < 0.15 < np.sqrt(np.mean(raw ** 2))
    assert al.grade_max > np.radians(3.0)            # the hills were tracked


def test_gravity_is_decided_from_the_data_not_the_file_name(tmp_path):
    from ogfg.readers import open_drive
    from ogfg.sim import write_boreas
    res = simulate("nominal", "suburbs", seed=2, duration_s=120, imu=ImuParams(gravity=True))
    seq = write_boreas(res, tmp_path / "seq", imu_file="applanix/imu.csv")   # documented gravity-free
    d = open_drive(seq)
    assert d.meta["accel_gravity_removed"] is True
    al = run_og(d).steps.alignment
    assert al.gravity_included and al.usable
    assert any("the data win" in n for n in al.notes)


def test_a_useless_accelerometer_is_refused_and_the_smoother_says_so():
    from ogfg.smoother import smooth
    res = simulate("nominal", "suburbs", seed=3, duration_s=120)
    d = res.drive
    broken = np.random.default_rng(0).normal(0, 0.5, d.imu.accel.shape)       # a dead sensor: noise only
    bad = dataclasses.replace(d, imu=dataclasses.replace(d.imu, accel=broken))
    sm = smooth(bad)
    assert not sm.model.options.accel and sm.model.options.motion_prior
    assert any("accelerometer not used" in line for line in sm.report)
    wrong_units = dataclasses.replace(d, imu=dataclasses.replace(d.imu, accel=d.imu.accel + [0.0, 0.0, 30.0]))
    al = run_og(wrong_units).steps.alignment
    assert al.gravity_included is None and not al.usable and "neither" in al.reason


def test_mounting_yaw_is_found_for_any_horizontal_axis():
    res = simulate("nominal", "suburbs", seed=4, duration_s=150)
    d = res.drive
    yaw = np.radians(120.0)                          # the IMU's x axis 120 deg away from the GT x axis
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])     # v_imu = Rz v_gt
    d2 = dataclasses.replace(d, imu=dataclasses.replace(d.imu, accel=d.imu.accel @ Rz.T, gyro=d.imu.gyro @ Rz.T))
    al = run_og(d2).steps.alignment
    assert abs(np.degrees(al.yaw) - 120.0) < 0.5 and al.usable
    a0 = run_og(d).steps.alignment.accel_gt
    assert np.abs(al.accel_gt - a0).max() < 0.05


def test_bag_mounted_y_forward_and_tilted_smooths_like_a_level_x_forward_one(tmp_path):
    """The same drive, once with the IMU level and x forward, once y forward and tilted 6 deg: the
    reader is told only the up axis; the smoothed result must not depend on the mounting."""
    from ogfg.pipeline import evaluate
    from ogfg.readers import open_drive
    from ogfg.sim.bag_writer import write_bag
    from ogfg.smoother import smooth
    out = {}
    for name, mount, fwd in (("level", (0.0, 0.0, 0.0), None), ("tilted", (np.radians(6.0), 0.0, 0.0), "y")):
        res = simulate("drift", "suburbs", seed=6, duration_s=180, imu=ImuParams(gravity=True, mount_rpy=mount))
        path, cfg = write_bag(res, tmp_path / f"{name}.bag", imu_up="z", imu_forward=fwd)
        d = open_drive(path, config=cfg)
        sm = smooth(d)
        out[name] = (evaluate(d, sm.trajectory)[3]["t_err_percent"], sm.slip_flags(), sm, evaluate(d, run_og(d).trajectory)[3])
    (e0, f0, s0, og0), (e1, f1, s1, og1) = out["level"], out["tilted"]
    assert s1.model.steps.alignment.gyro_levelled and s1.model.options.accel
    assert e1 < 0.3 * og1["t_err_percent"] and abs(e1 - e0) < 0.15 * e0 + 0.005
    agree = np.mean(f0 == f1)
    assert agree > 0.995, agree
