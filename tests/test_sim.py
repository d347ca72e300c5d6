"""Simulator (ogfg.sim): file round trip through the Boreas reader, OG accuracy, determinism,
physical consistency of the truth, and the Boreas file conventions."""
import hashlib
from pathlib import Path

import numpy as np
import pytest

from factors import se2
from ogfg.og import run_og
from ogfg.readers.boreas_poses import PoseFile, rot_enu_sensor
from ogfg.sim import DEMO_DEFAULTS, EncoderParams, simulate, simulate_to_folder, write_boreas
from ogfg.sim.boreas_writer import utm_to_latlon
from ogfg.sim.sensors import COUNTER_MODULUS

read_boreas = pytest.importorskip("ogfg.readers.boreas").read_boreas
BOREAS_SEQ = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"


def og_error(drive):
    """OG with the drive's calibration, moved to the GT frame (T_odom_gt = T_odom_wheel
    T_gt_wheel^-1), Boreas SE(2) KITTI metric at the output (radar) stamps. Returns (t %, r deg/100m)."""
    og = run_og(drive)
    traj = og.trajectory.compose_right(se2.inverse(np.asarray(drive.calib.T_gt_wheel)), new_frame="gt")
    st = drive.output_stamps
    gt, pred = drive.gt.trajectory.interpolate(st), traj.interpolate(st)
    try:
        from ogfg.metrics import odometry_metrics
    except ImportError:                       # pragma: no cover - local fallback
        return _kitti_t_err(gt.poses, pred.poses), float("nan")
    m = odometry_metrics(gt, pred)
    return m.t_err_percent, m.r_err_deg_per_100m


def _kitti_t_err(gt, pred, step=4, lengths=range(100, 900, 100)):
    d = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(gt[:, :2], axis=0), axis=1))])
    errs = []
    for f in range(0, len(gt), step):
        for L in lengths:
            l = int(np.searchsorted(d, d[f] + L, side="right"))
            if l >= len(gt):
                continue
            E = se2.between(se2.between(gt[f], gt[l]), se2.between(pred[f], pred[l]))
            errs.append(np.hypot(E[0], E[1]) / L)
    return 100 * float(np.mean(errs))


def folder_hash(path):
    h = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(path)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# round trips

@pytest.fixture(scope="module")
def boreas_nominal(tmp_path_factory):
    if not (BOREAS_SEQ / "applanix" / "radar_poses.csv").is_file():
        pytest.skip(f"shared Boreas sequence not found at {BOREAS_SEQ}")
    res = simulate("nominal", f"boreas:{BOREAS_SEQ}", seed=3)
    out = write_boreas(res, tmp_path_factory.mktemp("sim") / "sim-nominal")
    return res, read_boreas(out), out


def test_roundtrip_nominal_boreas_route(boreas_nominal):
    res, drive, _ = boreas_nominal
    assert drive.gt.trajectory.path_length() > 7800          # the full 7.96 km route
    t_err, r_err = og_error(drive)
    print(f"\nnominal, replayed Boreas route, via files: OG {t_err:.4f} %, {r_err:.4f} deg/100 m")
    assert t_err <= 0.3
    assert drive.meta["warnings"] == []
    assert drive.meta["encoder"]["roll_overs"] >= 0


def test_in_memory_drive_equals_files(boreas_nominal):
    res, d, _ = boreas_nominal
    m = res.drive
    assert np.array_equal(m.encoder.stamps, d.encoder.stamps)
    assert np.array_equal(m.encoder.counts, d.encoder.counts)          # unwrapped, same start
    assert np.array_equal(m.imu.stamps, d.imu.stamps)
    np.testing.assert_allclose(d.imu.gyro, m.imu.gyro, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(d.imu.accel, m.imu.accel, rtol=1e-11, atol=1e-15)
    assert np.array_equal(m.output_stamps, d.output_stamps)
    assert np.array_equal(m.gt.stamps, d.gt.stamps)
    assert m.gt.trajectory.meta["enu_origin"] == tuple(d.meta["enu_origin"])
    np.testing.assert_allclose(d.gt.trajectory.xy, m.gt.trajectory.xy, atol=2e-6)
    assert np.abs(se2.wrap(d.gt.trajectory.theta - m.gt.trajectory.theta)).max() < 1e-10
    np.testing.assert_allclose(d.gt.body_velocity, m.gt.body_velocity, atol=1e-9)
    np.testing.assert_allclose(d.gt.yaw_rate, m.gt.yaw_rate, atol=1e-12)
    np.testing.assert_allclose(d.gt_radar.xy, m.gt_radar.xy, atol=2e-6)
    assert np.abs(se2.wrap(d.gt_radar.theta - m.gt_radar.theta)).max() < 1e-10
    assert d.calib.m_per_count == m.calib.m_per_count
    np.testing.assert_allclose(d.calib.T_gt_wheel, m.calib.T_gt_wheel, atol=1e-14)
    np.testing.assert_allclose(d.calib.T_gt_radar, m.calib.T_gt_radar, atol=1e-14)
    # OG on either gives the same trajectory
    a, b = run_og(m).trajectory, run_og(d).trajectory
    assert np.array_equal(a.stamps, b.stamps)
    np.testing.assert_allclose(a.xy, b.xy, atol=1e-6)


def test_boreas_file_conventions(boreas_nominal):
    """Devkit rotation convention, radar z down, heading signs, lever arms, lidar/radar vs GT."""
    res, d, out = boreas_nominal
    radar = PoseFile(out / "applanix" / "radar_poses.csv")
    t = radar.table
    assert np.allclose(np.abs(t["roll"]), np.pi) and np.allclose(t["pitch"], 0)
    assert np.all(radar.stamps % 1000 == 0) and len(radar) == len(d.output_stamps)
    gps = PoseFile(out / "applanix" / "gps_post_process.csv")
    # Applanix (z up): CCW yaw of its x axis = -heading; angvel_z = +yaw rate
    yaw_a = np.arctan2(gps.C[:, 1, 0], gps.C[:, 0, 0])
    assert np.abs(se2.wrap(yaw_a + gps.table["heading"])).max() < 1e-9
    assert np.abs(se2.wrap(yaw_a - res.truth.pose[:, 2])).max() < 1e-9
    np.testing.assert_allclose(gps.table["angvel_z"], res.truth.yaw_rate, atol=1e-12)
    # radar: twin yaw = +heading, angvel_z = -yaw rate, C_enu_radar = C_enu_applanix C_applanix_radar
    assert np.abs(se2.wrap(d.gt_radar.theta - t["heading"])).max() < 1e-9
    w = np.interp(radar.stamps.astype(float), d.gt.stamps.astype(float), d.gt.yaw_rate)
    assert np.abs(t["angvel_z"] + w).max() < 2e-3
    C_ar = res.config.T_applanix_radar[:3, :3]
    gi = d.gt.trajectory.interpolate(radar.stamps)
    c, s = np.cos(gi.theta), np.sin(gi.theta)
    C_ea = np.zeros((len(c), 3, 3))
    C_ea[:, 0, 0], C_ea[:, 0, 1], C_ea[:, 1, 0], C_ea[:, 1, 1], C_ea[:, 2, 2] = c, -s, s, c, 1
    assert np.abs(rot_enu_sensor(t["roll"], t["pitch"], t["heading"]) - C_ea @ C_ar).max() < 1e-4
    # the same (devkit) function as pyboreas, when it is installed
    try:
        from pyboreas.utils.utils import yawPitchRollToRot
        i = len(t["roll"]) // 2
        C = yawPitchRollToRot(t["heading"][i], t["pitch"][i], t["roll"][i])
        assert np.abs(C - rot_enu_sensor(t["roll"][i:i + 1], t["pitch"][i:i + 1], t["heading"][i:i + 1])[0]).max() < 1e-12
    except ImportError:
        pass
    # GT from the lidar and from the radar file through the calib matrices = the 200 Hz GT
    for which in ("lidar", "radar"):
        g2 = read_boreas(out, gt=which).gt
        ref = d.gt.trajectory.interpolate(g2.stamps)
        assert np.abs(g2.trajectory.xy - ref.xy).max() < 2e-3, which
        assert np.abs(se2.wrap(g2.trajectory.theta - ref.theta)).max() < 1e-6, which
        vref = np.column_stack([np.interp(g2.stamps.astype(float), d.gt.stamps.astype(float), d.gt.body_velocity[:, k])
                                for k in range(2)])
        assert np.abs(g2.body_velocity - vref).max() < 0.02, which
    lat, lon = utm_to_latlon(623423.0, 4848821.0)
    assert 43.7 < lat < 43.9 and -79.6 < lon < -79.3                 # North York, Toronto


def test_drift_makes_og_worse_boreas_route(boreas_seq):
    res = simulate("drift", f"boreas:{boreas_seq}", seed=3)
    t_err, r_err = og_error(res.drive)
    n = len(res.episodes)
    print(f"\ndrift ({n} episodes), replayed Boreas route, in memory: OG {t_err:.4f} %, {r_err:.4f} deg/100 m")
    assert t_err >= 1.0           # the factor-graph work needs OG >= 1 % here
    assert n >= 8


def test_roundtrip_suburbs_drift_and_nominal(tmp_path):
    """Without the shared data: a procedural drive through the files; nominal vs drift."""
    res = {}
    for scen in ("nominal", "drift"):
        r = simulate(scen, "suburbs", seed=5, duration_s=420)
        d = read_boreas(write_boreas(r, tmp_path / scen))
        assert np.array_equal(d.encoder.counts, r.drive.encoder.counts)
        res[scen] = og_error(d)
    print(f"\nsuburbs 420 s via files: nominal OG {res['nominal'][0]:.4f} %, drift OG {res['drift'][0]:.4f} %")
    assert res["nominal"][0] <= 0.3
    assert res["drift"][0] >= 0.5


def test_demo_defaults_fast_and_drifting(tmp_path):
    import time
    t0 = time.perf_counter()
    seq = simulate_to_folder(out=tmp_path / "demo", seed=0, **DEMO_DEFAULTS)
    dt = time.perf_counter() - t0
    d = read_boreas(seq)
    t_err, _ = og_error(d)
    print(f"\ndemo drive: simulated + written in {dt:.2f} s, OG {t_err:.3f} %")
    assert 120 <= d.duration_s <= 400
    assert t_err >= 0.5


# --------------------------------------------------------------------------------------------
# properties

def test_ticks_monotonic_modulo_rollover(tmp_path):
    r = simulate("nominal", "suburbs", seed=2, duration_s=120,
                 encoder=EncoderParams(start_count=COUNTER_MODULUS - 30_000))
    out = write_boreas(r, tmp_path / "s")
    raw = np.loadtxt(out / "applanix" / "dmi.csv", delimiter=",", skiprows=1, usecols=1).astype(np.int64)
    assert raw.min() >= 0 and raw.max() < COUNTER_MODULUS
    assert np.any(np.diff(raw) < -COUNTER_MODULUS // 2)                   # it rolled over
    steps = np.mod(np.diff(raw), COUNTER_MODULUS)
    assert np.all(steps < 1000)                                            # never backwards
    c = r.drive.encoder.counts
    assert np.all(np.diff(c) >= 0) and c[-1] > COUNTER_MODULUS
    d = read_boreas(out)
    assert d.meta["encoder"]["roll_overs"] == 1 and np.array_equal(d.encoder.counts, c)


def test_reverse_driving_campus(tmp_path):
    r = simulate("nominal", "campus", seed=1)
    tr = r.truth
    assert r.route.meta["reverse_m"] > 20
    rev = tr.wheel_rolling_speed < -0.5
    assert rev.sum() > 1000
    steps = np.diff(r.drive.encoder.counts)
    assert (steps < 0).sum() > 500
    # the counts go down by the reversed distance
    back = -steps[steps < 0].sum() * r.calib.m_per_count
    true_back = -np.trapezoid(np.minimum(tr.wheel_rolling_speed, 0), dx=0.005)
    assert abs(back - true_back) < 0.01
    d = read_boreas(write_boreas(r, tmp_path / "c"))
    assert d.meta["encoder"]["negative_steps"] == (steps < 0).sum()
    assert og_error(d)[0] <= 0.3


@pytest.mark.parametrize("scen,preset", [("nominal", None), ("snow", None), ("drift", None),
                                         ("locked_drift", "hilly"), ("wheel_spin", "consumer"), ("drift", "realistic")])
def test_no_nan_anywhere(tmp_path, scen, preset):
    r = simulate(scen, "suburbs", seed=4, duration_s=200, preset=preset)
    for k, v in r.truth.as_dict().items():
        if isinstance(v, np.ndarray):
            assert np.all(np.isfinite(v.astype(float))), k
    dr = r.drive
    for a in (dr.encoder.counts, dr.imu.gyro, dr.imu.accel, dr.gt.trajectory.poses, dr.gt.body_velocity,
              dr.gt.yaw_rate, dr.gt_radar.poses):
        assert np.all(np.isfinite(a))
    out = write_boreas(r, tmp_path / scen)
    for f in (out / "applanix").glob("*.csv"):
        assert "nan" not in f.read_text().lower(), f


def test_same_seed_byte_identical_different_seed_differs(tmp_path):
    a = write_boreas(simulate("drift", "suburbs", seed=7, duration_s=90), tmp_path / "a")
    b = write_boreas(simulate("drift", "suburbs", seed=7, duration_s=90), tmp_path / "b")
    c = write_boreas(simulate("drift", "suburbs", seed=8, duration_s=90), tmp_path / "c")
    assert folder_hash(a) == folder_hash(b)
    assert folder_hash(a) != folder_hash(c)
    for f in ("applanix/dmi.csv", "applanix/imu.csv", "applanix/gps_post_process.csv"):
        assert (a / f).read_bytes() != (c / f).read_bytes(), f
    # the truth folder
    from ogfg.sim.boreas_writer import TRUTH_COLUMNS
    import yaml
    lines = (a / "truth" / "truth.csv").read_text().splitlines()
    assert lines[0].split(",") == TRUTH_COLUMNS and len(lines) == 90 * 200 + 2
    meta = yaml.safe_load((a / "truth" / "meta.yaml").read_text())
    assert meta["scenario"] == "drift" and meta["seed"] == 7 and len(meta["episodes"]) >= 1
    assert meta["true_calibration"]["m_per_count"] == pytest.approx(0.00052209, rel=0.01)


# --------------------------------------------------------------------------------------------
# consistency of the truth

@pytest.fixture(scope="module")
def suburbs_files(tmp_path_factory):
    r = simulate("drift", "suburbs", seed=11, duration_s=400)
    out = write_boreas(r, tmp_path_factory.mktemp("sim") / "drift")
    return r, read_boreas(out)


def test_gt_velocity_integrates_to_positions(suburbs_files):
    _, d = suburbs_files          # from the files: body velocity rebuilt by the reader
    tr = d.gt.trajectory
    v_world = se2.rotate(tr.theta, d.gt.body_velocity)
    dt = np.diff(tr.t)
    xy = tr.xy[0] + np.concatenate([[[0, 0]], np.cumsum(0.5 * (v_world[1:] + v_world[:-1]) * dt[:, None], axis=0)])
    assert np.abs(xy - tr.xy).max() < 0.01
    th = tr.theta[0] + np.concatenate([[0], np.cumsum(0.5 * (d.gt.yaw_rate[1:] + d.gt.yaw_rate[:-1]) * dt)])
    assert np.abs(se2.wrap(th - tr.theta)).max() < 1e-4


def test_accelerometer_matches_gt_within_noise(suburbs_files):
    r, d = suburbs_files
    v, w = d.gt.body_velocity, d.gt.yaw_rate
    t = d.gt.trajectory.t
    dv = np.gradient(v, t, axis=0)
    a_gt = np.column_stack([dv[:, 0] - w * v[:, 1], dv[:, 1] + w * v[:, 0]])   # dv/dt + w x v
    res = d.imu.accel[:, :2] - r.truth.accel_bias[:, :2] - a_gt
    sigma = r.config.imu.accel_noise_density / np.sqrt(0.005)
    assert np.abs(res.mean(axis=0)).max() < 3 * sigma / np.sqrt(len(res)) + 1e-3
    assert np.all(np.abs(res.std(axis=0) / sigma - 1) < 0.05)
    # without the bias correction the turn-on bias shows
    assert np.abs(d.imu.accel[:, 2] - r.truth.accel_bias[:, 2]).std() / sigma < 1.05
    # gyro: true rate + labelled bias + white noise
    gres = d.imu.gyro - r.truth.gyro_bias - np.column_stack([0 * w, 0 * w, w])
    gsig = r.config.imu.gyro_noise_density / np.sqrt(0.005)
    assert np.all(np.abs(gres.std(axis=0) / gsig - 1) < 0.05)


def test_slip_labels_zero_in_nominal():
    r = simulate("nominal", "suburbs", seed=1, duration_s=300)
    tr = r.truth
    assert not tr.slip_flag.any() and r.episodes == []
    assert np.abs(tr.slip_long).max() < 1e-12 and np.abs(tr.slip_lat).max() < 1e-12
    assert np.abs(tr.side_slip).max() < 1e-12
    # encoder counts = quantised true distance
    c = r.drive.encoder.counts
    dist = np.interp(r.drive.encoder.stamps.astype(float), tr.stamps.astype(float), tr.wheel_distance)
    assert np.abs((c - c[0]) * r.calib.m_per_count - dist).max() < 2 * r.calib.m_per_count + 1e-4


def test_drift_episodes_in_requested_range(suburbs_files):
    r, _ = suburbs_files
    tr, p = r.truth, r.config.drift
    t = (tr.stamps - tr.stamps[0]) * 1e-9
    assert len(r.episodes) >= 2
    for e in r.episodes:
        assert p.duration_s[0] - 1e-9 <= e["t_end"] - e["t_start"] <= p.duration_s[1] + 1e-9
        m = (t >= e["t_start"]) & (t <= e["t_end"])
        beta = tr.side_slip[m]
        peak = np.degrees(beta[np.argmax(np.abs(beta))])
        assert p.beta_deg[0] - 0.5 <= abs(peak) <= p.beta_deg[1] + 0.5, e
        assert np.sign(peak) == np.sign(e["apex_yaw_rate"])          # nose into the turn
        assert tr.slip_flag[m].mean() > 0.95
        assert np.abs(tr.slip_lat[m]).max() > 1.0                     # m/s sideways at the wheel
        i = np.argmax(np.abs(beta))
        assert tr.wheel_rolling_speed[m][i] < 0.5 * tr.wheel_ground_speed[m][i]
    assert np.abs(tr.side_slip[~tr.slip_flag]).max() < 1e-6


def test_snow_patches():
    r = simulate("snow", "suburbs", seed=3, duration_s=600)
    tr, p = r.truth, r.config.snow
    patches = [e for e in r.episodes if e["kind"] == "snow_patch"]
    assert patches and any(e["kind"] == "wheel_spin" for e in r.episodes)
    for e in patches:
        assert p.ratio[0] <= abs(e["ratio"]) <= p.ratio[1]
        assert p.patch_m[0] <= e["sigma_end_m"] - e["sigma_start_m"] <= p.patch_m[1]
    moving = np.abs(tr.wheel_ground_speed) > 1
    ratio = tr.slip_long[moving] / tr.wheel_ground_speed[moving]
    assert np.abs(ratio).max() > 0.004
    assert np.abs(tr.slip_lat).max() < 1e-12                            # longitudinal only
    assert tr.slip_flag[np.abs(tr.slip_long) > 1e-9].all()                 # labelled where it slips


# --------------------------------------------------------------------------------------------
# physics

def test_rear_wheel_non_holonomic_outside_slip(suburbs_files):
    r, d = suburbs_files          # GT from the files + true calibration: R v_wheel = v_GT + w x p
    px, py, yaw = d.calib.T_gt_wheel
    v = d.gt.body_velocity + d.gt.yaw_rate[:, None] * np.array([-py, px])
    vw = se2.rotate(-yaw, v)
    flag = r.truth.slip_flag
    assert np.abs(vw[~flag, 1]).max() < 1e-6
    assert np.abs(vw[flag, 1]).max() > 1.0
    np.testing.assert_allclose(vw[:, 0], r.truth.wheel_ground_speed, atol=1e-6)
    np.testing.assert_allclose(vw[:, 1], r.truth.slip_lat, atol=1e-6)


def test_lever_arm_effect_in_turns():
    r = simulate("nominal", "suburbs", seed=6, duration_s=600)
    tr = r.truth
    th = np.unwrap(tr.pose[:, 2])
    w = np.abs(tr.yaw_rate) > 0.1
    m = np.concatenate([[0], w.astype(int), [0]])
    starts, ends = np.flatnonzero(np.diff(m) == 1), np.flatnonzero(np.diff(m) == -1) - 1
    lat = -r.calib.T_gt_wheel[0]        # the wheel is 0.81 m left of the GT origin
    n = 0
    for a, b in zip(starts, ends):
        dpsi = th[b] - th[a]
        if abs(dpsi) < 1.0:
            continue
        n += 1
        dw = tr.wheel_distance[b] - tr.wheel_distance[a]
        dg = tr.gt_distance[b] - tr.gt_distance[a]
        assert abs((dw - dg) - (-lat * dpsi)) < 0.15 * lat * abs(dpsi), (dw, dg, dpsi)
    assert n >= 3
