"""Calibration of several wheels (issue 10, item 3; ogfg.calibration_wheels): per-wheel scale and pose
and the effective track from GT velocities, scale ratios and track from the wheels and the gyro (no
GT), on simulated car rear pairs, differential drives and skid-steers with single-wheel slip; bad
input."""
import numpy as np
import pytest

from ogfg.calibration_wheels import (calibrate_wheels, calibrate_wheels_gyro, geometric_track, lateral_offset)
from ogfg.drive import Calibration, WheelCalibration
from ogfg.errors import InputError
from ogfg.sim import APPLANIX_GT_NOISE, WheelSetParams, simulate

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
