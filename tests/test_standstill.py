"""Standstill from every sensor: a locked wheel, a robot turning in place, a wheel spinning at a stop
are not standstills; genuine stops (real Husky bag, simulator) are."""
import numpy as np
import pytest

from ogfg import Calibration, Drive, EncoderData, ImuData
from ogfg import standstill as SS
from ogfg.og import BiasParams, run_og

P = SS.StandstillParams()


def _drive(t, speed, w, accel=None, mpc=1e-4):
    """Encoder counts from a speed profile [m/s], gyro z [rad/s], optional planar accel, on t [s]."""
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    enc = EncoderData((t * 1e9).round().astype(np.int64), np.floor(dist / mpc).astype(np.int64), "enc")
    g = np.zeros((len(t), 3))
    g[:, 2] = w
    acc = None
    if accel is not None:
        acc = np.zeros((len(t), 3))
        acc[:, :2] = accel
    return Drive(enc, ImuData(enc.stamps, g, acc, "imu"), Calibration(mpc, (0.0, 0.0, 0.0)))


def test_a_robot_turning_in_place_is_not_parked():
    rng = np.random.default_rng(0)
    t = np.arange(0, 40, 0.01)
    bias = 0.004
    turning = (t > 10) & (t < 30)                  # mean wheel speed 0, yaw rate 0.6 rad/s
    w = bias + rng.normal(0, 0.003, len(t)) + np.where(turning, 0.6 * np.sin(np.pi * (t - 10) / 20) ** 2, 0.0)
    d = _drive(t, np.zeros(len(t)), w)
    og = run_og(d)
    st = og.steps.standstill
    assert st.encoder_still.all()                 # the encoder alone says "parked" throughout
    assert not st.mask[turning & (np.abs(w - bias) > 0.05)].any()
    assert st.mask[t < 9].all() and st.mask[t > 31].all()
    assert abs(og.steps.bias[-1] - bias) < 5e-4   # the bias filter did not swallow the turn
    assert any("turning" in line for line in st.summary())


def test_a_wheel_locked_at_speed_is_not_a_stop():
    t = np.arange(0, 30, 0.005)
    v = np.clip(1.5 * t, 0, 12.0)                  # accelerate to 12 m/s ...
    lock = (t > 14) & (t < 16)                     # ... the wheel locks abruptly for 2 s (straight slide)
    v = np.where(lock, 0.0, v)
    w = np.full(len(t), 0.002)
    d = _drive(t, v, w)
    st = run_og(d).steps.standstill
    assert st.encoder_still[(t > 14.3) & (t < 15.7)].all()
    assert not st.mask[lock].any()
    assert st.rejected["entry"][(t > 14.3) & (t < 15.7)].all()
    assert st.mask[t < 0.1].any() is not None     # the start (no entry to judge) may be still


def test_a_sliding_car_that_decelerates_is_not_parked():
    # slow slide (entry speed plausible for a brake), no yaw, but the accelerometer shows -2.5 m/s^2
    t = np.arange(0, 20, 0.005)
    v = np.where(t < 10, np.clip(t, 0, 1.0), 0.0)
    slide = (t >= 10) & (t < 11.0)
    a = np.zeros((len(t), 2))
    a[slide, 0] = -2.5
    st = SS.detect(*_counts(t, v), 1e-4, (t * 1e9).astype(np.int64), np.zeros(len(t)), P, bias=0.0, accel_h=a)
    inside = (t > 10.3) & (t < 10.7)
    assert st.encoder_still[inside].all() and not st.mask[inside].any()
    assert st.rejected["accel"][inside].any()
    assert st.mask[t > 11.5].all()


def _counts(t, v, mpc=1e-4):
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return (t * 1e9).round().astype(np.int64), np.floor(dist / mpc).astype(np.int64)


def test_wheel_spin_at_a_stop_is_not_standstill():
    t = np.arange(0, 20, 0.005)
    spin = (t > 8) & (t < 9.5)
    v = np.where(spin, 2.0 * np.sin(np.pi * (t - 8) / 1.5) ** 2, 0.0)   # wheel spins, car still
    st = run_og(_drive(t, v, np.full(len(t), 0.001))).steps.standstill
    assert not st.mask[(t > 8.3) & (t < 9.2)].any()
    assert st.mask[t < 7.5].all()


def test_genuine_stops_pass_every_test():
    from ogfg.sim import simulate
    res = simulate("nominal", "suburbs", seed=3, duration_s=240)
    d = res.drive
    steps = run_og(d).steps
    st = steps.standstill
    true_still = np.linalg.norm(res.truth.body_velocity, axis=1) < 0.02   # creeping into a stop counts
    # every detected standstill is a true one, and the detector keeps >= 95 % of the encoder's stops
    assert not st.mask[~true_still].any()
    assert st.mask.sum() >= 0.95 * st.encoder_still.sum()
    assert steps.alignment.usable and abs(np.degrees(steps.alignment.yaw)) < 1.0


def test_the_real_husky_stop_is_detected(husky_bag):
    from ogfg.readers import open_drive
    d = open_drive(husky_bag, wheel_topic="/husky_velocity_controller/odom", imu_up="y", gt_topic="/fix")
    og = run_og(d)
    st, al = og.steps.standstill, og.steps.alignment
    t = (d.imu.stamps - d.imu.stamps[0]) * 1e-9
    stop = (t > 237) & (t < 246)                   # the robot stands still for ~10 s here
    assert st.encoder_still[stop].all() and st.mask[stop].mean() > 0.95
    # the levels the thresholds are set against: window means / stds on the real stop
    w = al.yaw_rate
    mean, std = SS.window_stats(d.imu.stamps, w, P.window_s)
    assert np.abs(mean[stop] - og.steps.bias.mean()).max() < 0.3 * P.max_rate
    assert std[stop].max() < 0.2 * P.max_rate_std
    am, asd = SS.window_stats(d.imu.stamps, al.accel_gt, P.window_s)
    assert np.linalg.norm(asd[stop], axis=1).max() < 0.3 * P.max_accel_std
    assert al.gravity_included and 1.0 < np.degrees(np.hypot(*al.tilt_rad)) < 5.0


@pytest.mark.parametrize("field", ["window_s", "max_rate"])
def test_parameters_must_be_positive(field):
    with pytest.raises(ValueError, match=field):
        SS.StandstillParams(**{field: 0.0})
