"""Calibration of several wheels (issue 10, item 3; ogfg.calibration_wheels): per-wheel scale and pose
and the effective track from GT velocities, scale ratios and track from the wheels and the gyro (no
GT), on simulated car rear pairs, differential drives and skid-steers with single-wheel slip; the
YAML round trip through the readers, the CLI, bad input."""
import numpy as np
import pytest

from ogfg.calibration import save_result
from ogfg.calibration_wheels import (calibrate_wheels, calibrate_wheels_gyro, geometric_track, lateral_offset)
from ogfg.cli import main
from ogfg.drive import Calibration, WheelCalibration
from ogfg.errors import InputError
from ogfg.readers import open_drive
from ogfg.sim import APPLANIX_GT_NOISE, WheelSetParams, simulate, write_boreas

LAYOUTS = {"rear_axle": {}, "diff_drive": {"track_m": 0.55}, "skid_steer": {"track_m": 0.6, "wheelbase_m": 0.5}}


@pytest.fixture(scope="module", params=list(LAYOUTS))
def sim(request):
    """Two campus laps (625 s, 4 full turns) with Applanix-like GT noise, one wheel on ice now and then
    and the inner rear wheel spinning in some turns."""
    return simulate("nominal", "campus", seed=4, gt_noise=APPLANIX_GT_NOISE,
                    wheels=WheelSetParams(request.param, slip=("ice", "inner_spin"), **LAYOUTS[request.param]))


def _truth(sim):
    d = sim.drive
    chi = sim.meta["wheels"]["track_scale"]
    scales = {n: w.m_per_count for n, w in d.calib.wheels.items()}
    return scales, chi * geometric_track({n: w.T_gt_wheel for n, w in d.calib.wheels.items()}), chi


def test_with_gt_recovers_scales_poses_and_effective_track(sim):
    d = sim.drive
    scales, track, chi = _truth(sim)
    res = calibrate_wheels([d])                     # starts from the linear fit, not from the truth
    print("\n" + res.summary(truth=d.calib, truth_track_scale=chi))
    for n, s in scales.items():
        err = res.calibration.wheels[n].m_per_count / s - 1
        assert abs(err) <= 5e-4 and abs(err) < 3 * res.std[n]["m_per_count"] / s
    assert abs(res.track / track - 1) <= 0.01
    assert abs(res.track - track) < 3 * res.track_std
    assert res.track_scale == pytest.approx(chi, rel=0.01)
    mid = np.mean([lateral_offset(w.T_gt_wheel) for w in d.calib.wheels.values()])
    for n, w in d.calib.wheels.items():          # the effective pose: chi x the offset from the centre line
        est = res.calibration.wheels[n].T_gt_wheel
        assert lateral_offset(est) == pytest.approx(mid + chi * (lateral_offset(w.T_gt_wheel) - mid), abs=0.01)
        assert est[2] == pytest.approx(w.T_gt_wheel[2], abs=np.radians(0.05))
        if chi == 1:                              # wheels that roll without sliding: the pose itself
            assert np.hypot(*np.subtract(est[:2], w.T_gt_wheel[:2])) < 0.03
    # OG's wheel (the mean of all) follows from the wheels
    assert res.calibration.m_per_count == pytest.approx(res.calibration.wheels[d.og_wheels[0]].m_per_count
                                                        / (256 * len(d.og_wheels)))


def test_without_gt_recovers_ratios_and_track_in_units_of_the_held_scale(sim):
    d = sim.drive
    scales, track, chi = _truth(sim)
    # the initial calibration: every wheel 0.7 % too large plus up to 0.6 % of spread between them
    init = Calibration(wheels={n: WheelCalibration(w.m_per_count * (1.007 + 0.002 * k), w.T_gt_wheel)
                               for k, (n, w) in enumerate(d.calib.wheels.items())})
    res = calibrate_wheels_gyro([d], initial=init)
    print("\n" + res.summary(truth=d.calib, truth_track_scale=chi))
    mean_true = np.mean(list(scales.values()))
    for n, s in scales.items():
        err = res.ratios[n] / (s / mean_true) - 1
        assert abs(err) <= 5e-4 and abs(err) < 3 * res.ratio_std[n] + 1e-6
    held = np.mean([w.m_per_count for w in res.calibration.wheels.values()]) / mean_true   # the unobservable scale
    assert held == pytest.approx(1.007 + 0.001 * (len(scales) - 1), abs=3e-4)
    assert abs(res.track / held / track - 1) <= 0.01          # the track in units of the scale is observed ...
    assert res.track / track == pytest.approx(held, rel=2e-3)   # ... in metres it is as good as the held scale
    assert abs(res.track / held - track) < 3 * res.track_std / held + 1e-5
    assert res.track_scale == pytest.approx(chi * held, rel=0.01)


def test_single_wheel_slip_does_not_pull_the_fit(sim):
    """Plain least squares takes the spinning / icy wheel's speed for track and scale; the robust fit
    with the slip windows left out does not."""
    d = sim.drive
    scales, track, _ = _truth(sim)
    robust, plain = calibrate_wheels_gyro([d], n_boot=10), calibrate_wheels_gyro([d], loss="linear", n_boot=10)
    assert abs(robust.track / track - 1) < 1e-3 < 0.05 < abs(plain.track / track - 1)
    assert any("left out" in w for w in robust.warnings)


def test_yaml_round_trip_through_the_reader_and_the_cli(tmp_path, capsys):
    sim = simulate("nominal", "campus", seed=2, duration_s=300,
                   wheels=WheelSetParams("skid_steer", slip=("ice",), **LAYOUTS["skid_steer"]))
    folder = write_boreas(sim, tmp_path / "robot")
    f = tmp_path / "wheels.yaml"
    assert main(["-q", "calibrate", str(folder), "--out", str(f), "--n-boot", "20"]) == 0
    out = capsys.readouterr().out
    for n in sim.drive.calib.wheels:
        assert f"  {n} " in out
    import re
    assert float(re.search(r"effective track (\S+) m", out).group(1)) == pytest.approx(0.9, rel=1e-3)
    assert "vs truth (simulator): effective track" in out
    cal = Calibration.load(f)
    assert sorted(cal.wheels) == sorted(sim.drive.calib.wheels)
    d = open_drive(folder, calib=f)
    assert d.calib.wheels == cal.wheels                         # the reader takes the per-wheel entries
    assert d.calib.m_per_count == pytest.approx(cal.m_per_count, rel=1e-12)   # and OG's wheel follows from them
    assert d.calib.T_gt_wheel == pytest.approx(cal.T_gt_wheel, abs=1e-12)
    res = calibrate_wheels_gyro([d])                            # from the calibrated file: already consistent
    assert res.track == pytest.approx(0.9, rel=1e-3)
    g = tmp_path / "gyro.json"
    assert main(["-q", "calibrate", str(folder), "--method", "gyro", "--out", str(g), "--n-boot", "20"]) == 0
    assert "from the wheels and the gyro (no GT)" in capsys.readouterr().out
    assert Calibration.load(g).wheels.keys() == cal.wheels.keys()


def test_one_wheel_cli_output_unchanged_in_form(tmp_path, capsys):
    folder = write_boreas(simulate("nominal", "suburbs", seed=5, duration_s=60), tmp_path / "car")
    assert main(["-q", "calibrate", str(folder), "--out", str(tmp_path / "c.yaml"), "--n-boot", "20"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("calibration from 1 sequence(s)") and "effective track" not in out
    assert "wheels" not in Calibration.load(tmp_path / "c.yaml").to_dict()


def test_bad_input_errors():
    one = simulate("nominal", "suburbs", seed=5, duration_s=30)
    with pytest.raises(InputError, match="has 0 individual wheel.*needs two or more"):
        calibrate_wheels([one.drive])
    with pytest.raises(InputError, match="needs two or more"):
        calibrate_wheels_gyro([one.drive])
    car = simulate("nominal", "suburbs", seed=5, duration_s=30, wheels=WheelSetParams("rear_axle")).drive
    robot = simulate("nominal", "suburbs", seed=5, duration_s=30, wheels=WheelSetParams("diff_drive")).drive
    with pytest.raises(InputError, match="need the same wheels"):
        calibrate_wheels_gyro([car, robot])
    with pytest.raises(InputError, match="loss must be"):
        calibrate_wheels_gyro([car], loss="l2")
    car.gt = None
    with pytest.raises(InputError, match="wheel rear_left: .*needs ground truth"):
        calibrate_wheels([car])
    with pytest.raises(InputError, match="no drives given"):
        calibrate_wheels_gyro([])


def test_wheels_follow_a_calibration_of_ogs_wheel_alone():
    """The position method calibrates OG's (mean) wheel only: the wheels' entries written with it must
    make the readers' mean wheel that calibration again (a file without them would give every wheel
    the mean wheel's m_per_count)."""
    from ogfg.calibration_wheels import og_calibration, wheels_following_og
    d = simulate("nominal", "suburbs", seed=5, duration_s=30, wheels=WheelSetParams("diff_drive")).drive
    x, y, yaw = d.calib.T_gt_wheel
    og = Calibration(d.calib.m_per_count * 1.01, (x + 0.1, y - 0.2, yaw + 0.01))
    wheels = wheels_following_og(d, og)
    for n, w in d.calib.wheels.items():
        assert wheels[n].m_per_count == pytest.approx(1.01 * w.m_per_count, rel=1e-12)
    m, pose = og_calibration(d, wheels)
    assert m == pytest.approx(og.m_per_count, rel=1e-12) and pose == pytest.approx(og.T_gt_wheel, abs=1e-12)


def test_calibration_file_of_joint_state_wheels_loads(tmp_path):
    """JointState wheels count 1e-6 rad (~3.5e-7 m); their mean wheel (OG's, the top level) counts
    1/(256 N) of that, below the one-wheel files' 1e-9 m bound: such a file loads, a one-wheel one not."""
    w = {n: WheelCalibration(3.5e-7, (0.0, y, 0.0)) for n, y in (("left", 0.28), ("right", -0.28))}
    c = Calibration(3.5e-7 / 512, (0.0, 0.0, 0.0), wheels=w)
    assert Calibration.load(c.save(tmp_path / "c.yaml")).wheels == w
    with pytest.raises(ValueError, match=r"m_per_count = 6\.8\d*e-10 is not in metres per count"):
        Calibration.load(Calibration(3.5e-7 / 512, (0.0, 0.0, 0.0)).save(tmp_path / "one.yaml"))
