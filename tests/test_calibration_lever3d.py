"""The velocity calibration's 3-D lever arm (issue 8, item 8): a GT origin 1.6 m above the rear
axle moves with the body's pitch and roll, which the planar model ``omega x p`` cannot see; with
the GT's roll / pitch rates (``GroundTruth.body_rates``) and the wheel's height (``wheel_z``) the
fit takes ``w x (x, y, z)``. Also: the cornering-compliance term driven by the axle's speed, the
Boreas reader's body rates and wheel height, and the formulas themselves."""
import dataclasses

import numpy as np
import pytest
import yaml

from ogfg.calibration import (CalibrationSamples, calibrate, calibration_samples, gt_velocity_at_wheel_height,
                              jacobian, residuals, window_mean)
from ogfg.drive import GroundTruth
from ogfg.errors import InputError
from ogfg.readers.boreas import BOREAS_WHEEL_Z, boreas_wheel_z, read_boreas, read_boreas_gt
from ogfg.sim import GtNoiseParams, SuspensionParams, TerrainParams, VehicleParams, simulate, write_boreas


def _effective_scale(res, s):
    """True ground distance of the wheel along its axis / encoder counts over the windows."""
    tr = res.drive.truth
    ground = window_mean(tr["stamps"], tr["wheel_ground_speed"], s.lo, s.hi) * (s.hi - s.lo)
    return float(np.sum(ground) / np.sum(s.count_rate * (s.hi - s.lo)))


@pytest.fixture(scope="module")
def tilted():
    """A Boreas-like car with the GT origin 1.6 m above the rear axle, suspension pitch / roll and
    2 % camber, perfect GT (so any bias shows plainly), rigid tyres, 400 s of suburbs."""
    return simulate("nominal", "suburbs", 7101, duration_s=400, terrain=TerrainParams(max_grade=0.0, camber=0.02),
                    suspension=SuspensionParams(), vehicle=VehicleParams(gt_height_m=1.6))


def _errors(res, wheel_z):
    cr = calibrate([res.drive], time_offsets=False, std_method="formal", wheel_z=wheel_z)
    c, t = cr.calibration, res.truth.calib
    m_eff = _effective_scale(res, calibration_samples(res.drive, wheel_z=wheel_z))
    return cr, (100 * (c.m_per_count / m_eff - 1), 100 * (c.T_gt_wheel[0] - t.T_gt_wheel[0]),
                100 * (c.T_gt_wheel[1] - t.T_gt_wheel[1]), np.degrees(c.T_gt_wheel[2] - t.T_gt_wheel[2]))


def test_3d_lever_arm_removes_the_pitch_roll_bias(tilted):
    """Planar: the scale is biased by ~+0.02 % (the lean in turns, h omega sin(roll) ~ u omega^2)
    and the lateral lever arm (Applanix x) by ~h sin(camber) = 3 cm; 3-D (the default, from the
    drive's own GT rates and wheel height): both gone."""
    assert tilted.drive.gt.wheel_z == -1.6 and tilted.drive.gt.body_rates.shape == (len(tilted.drive.gt.stamps), 3)
    planar, e_p = _errors(tilted, 0.0)
    full, e_3 = _errors(tilted, None)
    print(f"\nplanar: scale {e_p[0]:+.4f} %, x {e_p[1]:+.2f} cm, y {e_p[2]:+.2f} cm, yaw {e_p[3]:+.4f} deg; "
          f"residual {planar.residual_rms:.4f} m/s\n3-D:    scale {e_3[0]:+.4f} %, x {e_3[1]:+.2f} cm, "
          f"y {e_3[2]:+.2f} cm, yaw {e_3[3]:+.4f} deg; residual {full.residual_rms:.4f} m/s")
    assert e_p[0] > 0.012 and e_p[1] < -2.0
    assert abs(e_3[0]) < 0.003 and abs(e_3[1]) < 0.3 and abs(e_3[2]) < 0.3 and abs(e_3[3]) < 0.001
    assert full.residual_rms < 0.6 * planar.residual_rms
    assert full.wheel_z == {tilted.drive.sequence: -1.6} and planar.wheel_z == {tilted.drive.sequence: 0.0}
    assert "3-D lever arm (wheel z -1.60 m)" in full.calibration.notes and "planar" in planar.calibration.notes
    assert "lever arm 3-D" in full.summary() and "lever arm 3-D" not in planar.summary()
    assert full.fit_dict()["wheel_z_m"] == {tilted.drive.sequence: -1.6}


def test_without_body_rates_the_model_is_planar(tilted):
    d = tilted.drive
    bare = dataclasses.replace(d, gt=dataclasses.replace(d.gt, body_rates=None))
    a = calibrate([bare], time_offsets=False, std_method="formal")
    b = calibrate([d], time_offsets=False, std_method="formal", wheel_z=0.0)
    assert a.calibration.m_per_count == b.calibration.m_per_count and a.calibration.T_gt_wheel == b.calibration.T_gt_wheel
    assert a.wheel_z == {d.sequence: None} and a.warnings == []
    c = calibrate([bare], time_offsets=False, std_method="formal", wheel_z=-1.6)
    assert any("no roll / pitch rates" in w for w in c.warnings)
    with pytest.raises(InputError, match="wheel_z"):
        calibrate([d], wheel_z=float("nan"))
    broken = dataclasses.replace(d, gt=dataclasses.replace(d.gt, body_rates=d.gt.body_rates[:10]))
    with pytest.raises(InputError, match="body_rates"):
        calibrate([broken], std_method="formal")


def test_compliance_term_uses_the_axle_speed():
    """A flat car whose rear axle slips 0.45 deg per m/s^2 in turns, perfect GT: the side slip
    C u^2 omega with u the axle centre's speed (|v_GT|, the Applanix sits on the centre line) fits
    nearly exactly; with the wheel's own speed d = u - omega h in its place the leftover
    2 C h d omega^2 put the forward lever arm 2.1 cm and the yaw -0.0017 deg off on this drive."""
    res = simulate("nominal", "suburbs", 7102, duration_s=400, vehicle=VehicleParams(rear_compliance=np.radians(0.45)))
    cr, e = _errors(res, None)
    print(f"\ncompliance only: scale {e[0]:+.5f} %, x {e[1]:+.3f} cm, y {e[2]:+.3f} cm, yaw {e[3]:+.5f} deg, "
          f"C {np.degrees(cr.compliance):+.4f} deg per m/s^2")
    assert abs(e[3]) < 6e-4 and abs(e[2]) < 0.4 and abs(e[0]) < 5e-4
    assert abs(np.degrees(cr.compliance)) == pytest.approx(0.45, abs=0.01)


def test_wheel_height_velocity_and_jacobian():
    rng = np.random.default_rng(0)
    n = 50
    w = rng.normal(0, 0.1, (n, 3))
    v = rng.normal(5, 1, (n, 2))
    gt = GroundTruth(None, v, w[:, 2], body_rates=w, wheel_z=-1.6)
    expect = v + np.cross(w, [0.0, 0.0, -1.6])[:, :2]
    assert np.allclose(gt_velocity_at_wheel_height(gt, -1.6), expect, rtol=0, atol=1e-15)
    assert gt_velocity_at_wheel_height(gt, 0.0) is v and gt_velocity_at_wheel_height(gt, None) is v
    # the full 3-D lever arm w x (x, y, z): the wheel-height velocity plus the planar omega x (x, y)
    p = np.array([-0.81, -0.46, -1.6])
    planar = gt_velocity_at_wheel_height(gt, p[2]) + w[:, 2:3] * np.array([-p[1], p[0]])
    assert np.allclose(planar, v + np.cross(w, p)[:, :2], rtol=0, atol=1e-15)
    # analytic Jacobian of the model (with the compliance driven by s.speed) vs central differences
    s = CalibrationSamples(np.arange(n, dtype=np.int64), rng.normal(1900 * 8, 2000, n), v, w[:, 2], np.zeros(n, int))
    assert np.allclose(s.speed, np.linalg.norm(v, axis=1))
    x = np.array([5.2e-4, -0.8, -0.45, 1.6, 0.006])
    J = jacobian(x, s)
    h = np.array([1e-9, 1e-6, 1e-6, 1e-7, 1e-6])
    num = np.column_stack([(residuals(x + h[k] * np.eye(5)[k], s) - residuals(x - h[k] * np.eye(5)[k], s)) / (2 * h[k])
                           for k in range(5)])
    assert np.allclose(J, num, rtol=1e-6, atol=1e-7)


def test_boreas_reader_body_rates_and_wheel_height(tmp_path):
    """A simulated realistic drive written as a Boreas folder reads back with the Applanix body
    rates (angvel_x/y/z of gps_post_process.csv) and the wheel height from truth/meta.yaml; the
    calibration of the folder equals the in-memory one; Boreas-RT's T_applanix_wheel.txt wins."""
    res = simulate("nominal", "suburbs", 3, duration_s=120, preset="realistic")
    seq = write_boreas(res, tmp_path / "seq")
    d = read_boreas(seq)
    g = res.drive.gt
    assert d.gt.wheel_z == pytest.approx(-1.6) and "truth/meta.yaml" in d.sources["wheel_z"]
    assert d.gt.body_rates.shape == (len(d.gt.stamps), 3)
    assert np.abs(d.gt.body_rates[:, :2] - g.body_rates[:, :2]).max() < 1e-9
    assert np.array_equal(d.gt.body_rates[:, 2], d.gt.yaw_rate)
    assert np.abs(d.gt.body_rates[:, :2]).max() > 0.01                    # real roll / pitch motion
    a = calibrate([d], time_offsets=False, std_method="formal")
    b = calibrate([res.drive], time_offsets=False, std_method="formal")
    assert a.calibration.m_per_count == pytest.approx(b.calibration.m_per_count, rel=1e-7)
    assert np.allclose(a.calibration.T_gt_wheel, b.calibration.T_gt_wheel, atol=1e-4)
    # precedence: T_applanix_wheel.txt (Boreas-RT) > the simulator's meta > the Boreas rig
    T = np.eye(4)
    T[:3, 3] = (-0.8, -0.5, -1.55)
    np.savetxt(seq / "calib" / "T_applanix_wheel.txt", T)
    assert boreas_wheel_z(seq) == (-1.55, "calib/T_applanix_wheel.txt")
    (seq / "calib" / "T_applanix_wheel.txt").unlink()
    meta = seq / "truth" / "meta.yaml"
    m = yaml.safe_load(meta.read_text())
    m["parameters"]["vehicle"]["gt_height_m"] = "high"
    meta.write_text(yaml.safe_dump(m))
    with pytest.raises(InputError, match="meta.yaml.*gt_height_m"):
        boreas_wheel_z(seq)
    meta.unlink()
    assert boreas_wheel_z(seq)[0] == BOREAS_WHEEL_Z


def test_real_boreas_gt_has_body_rates(boreas_seq):
    """The real sequence's lidar poses through T_applanix_lidar: Applanix-frame body rates whose z is
    the GT yaw rate, the Boreas wheel height, and x / y rates of a few deg/s."""
    gt, pf, kind, _ = read_boreas_gt(boreas_seq, "lidar")
    assert gt.wheel_z == BOREAS_WHEEL_Z
    assert np.array_equal(gt.body_rates[:, 2], gt.yaw_rate)
    sd = gt.body_rates[:, :2].std(axis=0)
    assert np.all((sd > 0.005) & (sd < 0.2)), sd
    # the lidar file's own rates rotated into the Applanix frame: C_applanix_lidar angvel_lidar
    raw = type(pf)(boreas_seq / "applanix" / "lidar_poses.csv")
    C_al = np.loadtxt(boreas_seq / "calib" / "T_applanix_lidar.txt")[:3, :3]
    assert np.allclose(gt.body_rates, raw.angvel @ C_al.T, atol=1e-12)
