"""Simulator physics options (issue 8): locked wheel, wheel spin at standstill, slip kinds, terrain
and body tilt (3-D GT, 3-axis gyro, 3-D specific force, 3-D wheel path), IMU gravity / mounting /
scale errors / vibration / clock offset, tyre growth, cornering compliance, presets, both writers.
Every test uses a short drive and fails without its effect."""
import numpy as np
import pytest

from factors import se2
from ogfg.readers.boreas import read_boreas
from ogfg.readers.boreas_poses import PoseFile
from ogfg.sim import (SLIP_KINDS, EncoderParams, ImuParams, SimConfig, SuspensionParams, TerrainParams,
                      VehicleParams, VibrationParams, simulate, write_boreas)
from ogfg.sim.sensors import G0
from ogfg.sim.vehicle import rpy_matrix, rot_z

LOCK, SPIN = SLIP_KINDS.index("lock"), SLIP_KINDS.index("spin")
DT = 0.005


def counts_at(res, mask):
    """Encoder counts at the encoder samples whose (true) time lies where ``mask`` (truth grid) holds."""
    enc, tr = res.drive.encoder, res.truth
    i = np.clip(np.searchsorted(tr.stamps, enc.stamps), 0, len(tr.stamps) - 1)
    return enc.counts[mask[i]], i[mask[i]]


# --------------------------------------------------------------------------------------------
# slip scenarios

@pytest.fixture(scope="module")
def locked():
    return simulate("locked_drift", "suburbs", seed=1, duration_s=300)


def test_locked_wheel_frozen_count_while_sliding(locked):
    r, tr = locked, locked.truth
    drifts = [e for e in r.episodes if e["kind"] == "lock_drift"]
    assert len(drifts) >= 2 and any(e["kind"] == "lock_brake" for e in r.episodes)
    t = (tr.stamps - tr.stamps[0]) * 1e-9
    for e in drifts:
        plateau = (t >= e["lock_start"] + e["edge_on_s"]) & (t <= e["lock_end"] - e["edge_off_s"])
        assert 0.5 - 1e-9 <= e["lock_end"] - e["lock_start"] <= 2.0 + 1e-9
        assert np.all(tr.slip_kind[plateau] == LOCK)
        assert np.all(tr.wheel_rolling_speed[plateau] == 0.0)                       # exactly locked
        assert np.all(np.hypot(*tr.body_velocity[plateau].T) > 5.0)                 # ... while the car slides
        c, _ = counts_at(r, plateau)
        assert len(c) > 20 and np.all(c == c[0])                                     # the count is frozen
        # abrupt onset: the wheel loses its ground speed within the edge (far beyond a car's braking)
        onset = (t >= e["lock_start"]) & (t <= e["lock_start"] + e["edge_on_s"])
        decel = -np.gradient(tr.wheel_rolling_speed, DT)[onset].min()
        assert decel > 20.0
        assert np.abs(tr.yaw_rate[(t >= e["t_start"]) & (t <= e["t_end"])]).max() <= r.config.lock.max_yaw_rate + 1e-6
    assert tr.slip_flag.sum() > 0 and np.array_equal(tr.slip_flag, tr.slip_kind != 0)


def test_lock_brake_straight_and_both_endings():
    ends = set()
    for seed in range(6):                         # ~0.5 per km: one or two per drive
        r = simulate("locked_drift", "suburbs", seed=seed, duration_s=240)
        tr = r.truth
        t = (tr.stamps - tr.stamps[0]) * 1e-9
        for e in (e for e in r.episodes if e["kind"] == "lock_brake"):
            ends.add(e["ends"])
            m = (t >= e["lock_start"] + e["edge_on_s"]) & (t <= e["lock_end"] - e["edge_off_s"])
            assert np.all(tr.wheel_rolling_speed[m] == 0.0) and np.all(tr.slip_kind[m] == LOCK)
            assert 1.0 <= e["mean_decel_mps2"] <= 3.0
            assert np.abs(tr.yaw_rate[m]).max() < 0.1                                 # little yaw
            if e["ends"] == "rest":
                assert e["speed_end_mps"] == 0.0
            else:
                assert e["speed_end_mps"] > 0.5
    assert ends == {"rest", "rolling"}


def test_wheel_spin_while_standing_still():
    r = simulate("wheel_spin", "suburbs", seed=2, duration_s=300)
    tr = r.truth
    kinds = [e["kind"] for e in r.episodes]
    assert kinds.count("spin_still") >= 3 and kinds.count("spin_pullaway") >= 2
    still = np.all(tr.body_velocity == 0.0, axis=1) & (tr.yaw_rate == 0.0)
    spinning = still & (tr.wheel_rolling_speed > 0.5)
    assert np.all(tr.slip_kind[spinning] == SPIN)
    t = (tr.stamps - tr.stamps[0]) * 1e-9
    for e in (e for e in r.episodes if e["kind"] == "spin_still"):
        m = (t >= e["t_start"]) & (t <= e["t_end"])
        assert np.all(still[m])                                                      # the car does not move
        c, _ = counts_at(r, m)
        assert c[-1] - c[0] > 0.3 * (e["t_end"] - e["t_start"]) / r.calib.m_per_count   # ... the count runs
        assert 0.5 - 1e-9 <= e["t_end"] - e["t_start"] <= 2.0 + 1e-9 and 0.5 <= e["peak_mps"] <= 3.0


@pytest.mark.parametrize("scenario,kinds", [("nominal", {0}), ("snow", {0, 1, 4}), ("drift", {0, 2}),
                                            ("locked_drift", {0, 2, 3}), ("wheel_spin", {0, 4})])
def test_slip_kind_codes(scenario, kinds):
    tr = simulate(scenario, "suburbs", seed=3, duration_s=240).truth
    assert tr.slip_kind.dtype == np.int8 and set(np.unique(tr.slip_kind)) == kinds
    assert np.array_equal(tr.slip_flag, tr.slip_kind != 0)


def test_slip_kind_roundtrip_truth_csv(tmp_path, locked):
    d = read_boreas(write_boreas(locked, tmp_path / "s"))
    assert d.truth["slip_kind"].dtype == np.int8
    assert np.array_equal(d.truth["slip_kind"], locked.truth.slip_kind)
    assert np.array_equal(d.truth["slip_flag"], locked.truth.slip_flag)


# --------------------------------------------------------------------------------------------
# terrain, tilt, 3-D

@pytest.fixture(scope="module")
def hills(tmp_path_factory):
    """The same route flat, on hills (no suspension, no camber: pitch = grade exactly), and on hills
    with camber + suspension (the ``hilly`` preset)."""
    kw = dict(scenario="nominal", route="suburbs", seed=4, duration_s=200)
    flat = simulate(**kw)
    grade = simulate(**kw, terrain=TerrainParams(max_grade=0.08))
    hilly = simulate(**kw, preset="hilly")
    out = write_boreas(hilly, tmp_path_factory.mktemp("sim") / "hilly")
    return flat, grade, hilly, out


def test_wheel_rolls_the_3d_path(hills):
    flat, grade, _, _ = hills
    assert np.abs(grade.truth.grade).max() == pytest.approx(0.08, abs=1e-3)
    # the same horizontal motion (up to the tilt of the GT frame's lever arm, < 1 mm)
    assert np.abs(flat.truth.pose[:, :2] - grade.truth.pose[:, :2]).max() < 5e-3
    d_flat, d_3d = flat.truth.wheel_distance[-1], grade.truth.wheel_distance[-1]
    expect = np.sum(np.abs(flat.truth.wheel_rolling_speed) * (np.sqrt(1 + grade.truth.grade ** 2) - 1)) * DT
    assert d_3d - d_flat > 0.5 and d_3d - d_flat == pytest.approx(expect, rel=0.02)
    # the encoder counts the 3-D distance
    enc, tr = grade.drive.encoder, grade.truth
    d_at = np.interp(enc.stamps.astype(float), tr.stamps.astype(float), tr.wheel_distance)
    assert np.abs((enc.counts - enc.counts[0]) * grade.calib.m_per_count - (d_at - d_at[0])).max() < 2e-3
    assert grade.meta["terrain"]["path_length_3d_m"] > grade.meta["terrain"]["path_length_2d_m"]


def test_gt_pitch_is_the_grade_and_files_carry_3d(hills, tmp_path):
    _, grade, hilly, out = hills
    g_out = write_boreas(grade, tmp_path / "grade")
    gps = PoseFile(g_out / "applanix" / "gps_post_process.csv")
    fwd = gps.C @ rot_z(-grade.streams["gt"].yaw_off)[:, 0]                      # the vehicle's forward axis
    moving = np.abs(grade.truth.wheel_ground_speed) > 1.0
    np.testing.assert_allclose(np.arcsin(fwd[moving, 2]), np.arctan(grade.truth.grade[moving]), atol=1e-9)
    vh = np.hypot(gps.velocity_enu[:, 0], gps.velocity_enu[:, 1])
    np.testing.assert_allclose(gps.velocity_enu[moving, 2] / vh[moving], grade.truth.grade[moving], atol=2e-3)
    # every pose file of the hilly drive carries altitude, roll, pitch, vel_up ...
    for f in ("gps_post_process.csv", "radar_poses.csv", "lidar_poses.csv"):
        t = PoseFile(out / "applanix" / f).table
        assert np.ptp(t["altitude"]) > 5.0 and t["vel_up"].std() > 0.1 and t["pitch"].std() > 0.005, f
    assert np.abs(hilly.truth.roll).max() > np.radians(0.5)
    # ... and reads back planar, equal to the in-memory drive and the truth
    d = read_boreas(out)
    assert d.gt.trajectory.poses.shape[1] == 3
    np.testing.assert_allclose(d.gt.trajectory.xy, hilly.drive.gt.trajectory.xy, atol=2e-6)
    assert np.abs(se2.wrap(d.gt.trajectory.theta - hilly.truth.pose[:, 2])).max() < 1e-9
    np.testing.assert_allclose(d.gt.body_velocity, hilly.drive.gt.body_velocity, atol=1e-9)
    np.testing.assert_allclose(d.gt.yaw_rate, hilly.truth.yaw_rate, atol=1e-9)
    np.testing.assert_allclose(d.gt_radar.xy, hilly.drive.gt_radar.xy, atol=2e-6)
    assert np.abs(se2.wrap(d.gt_radar.theta - hilly.drive.gt_radar.theta)).max() < 1e-9
    np.testing.assert_allclose(d.truth["altitude"], hilly.truth.altitude, atol=1e-5)
    np.testing.assert_allclose(d.truth["pitch"], hilly.truth.pitch, atol=1e-9)


def test_3d_gyro_and_accelerometer(hills):
    _, _, r, out = hills
    tr, imu, p = r.truth, r.drive.imu, r.config.imu
    # gyro: the 3-axis body rate (+ bias + white noise); on slopes / with roll not the heading rate
    res = imu.gyro - tr.gyro_bias - tr.body_rate
    assert np.all(np.abs(res.std(axis=0) / (p.gyro_noise_density / np.sqrt(DT)) - 1) < 0.05)
    heading_rate = np.gradient(np.unwrap(tr.pose[:, 2]), DT)
    assert np.abs(tr.body_rate[:, 2] - heading_rate).max() > 1e-3
    assert np.abs(tr.body_rate[:, :2]).std() > 1e-3
    # accelerometer: C^T dv/dt of the GT frame (gravity removed), from the written pose file
    gps = PoseFile(out / "applanix" / "gps_post_process.csv")
    t = (gps.stamps - gps.stamps[0]) * 1e-9
    a_body = np.einsum("nji,nj->ni", gps.C, np.gradient(gps.velocity_enu, t, axis=0))
    res = (imu.accel - tr.accel_bias - a_body)[10:-10]
    sig = p.accel_noise_density / np.sqrt(DT)
    assert np.all(np.abs(res.std(axis=0) / sig - 1) < 0.1), res.std(axis=0) / sig
    assert np.abs(a_body[:, 2]).max() > 0.05                                     # vertical acceleration exists


def test_suspension_dives_when_braking():
    kw = dict(scenario="nominal", route="suburbs", seed=5, duration_s=150)
    r = simulate(**kw, suspension=SuspensionParams())
    tr = r.truth
    ax = np.gradient(tr.wheel_ground_speed, DT)
    braking, accel = ax < -1.5, ax > 1.0
    assert tr.pitch[braking].mean() < -np.radians(0.3) and tr.pitch[accel].mean() > np.radians(0.2)
    k = np.radians(r.config.suspension.pitch_gain_deg)
    assert tr.pitch[braking].mean() == pytest.approx(k * ax[braking].mean(), rel=0.3)


def test_boreas_replay_real_altitude(boreas_seq):
    r = simulate("nominal", f"boreas:{boreas_seq}", seed=1, duration_s=400, terrain=TerrainParams())
    real = PoseFile(boreas_seq / "applanix" / "lidar_poses.csv")
    tr = r.truth
    assert 0.02 < np.abs(tr.grade).max() < 0.06                                  # the real route: <= ~4 %
    st = (tr.stamps - tr.stamps[0]) * 1e-9
    tq = (real.stamps - real.stamps[0]) * 1e-9
    m = tq < 350
    alt = np.interp(tq[m], st, tr.altitude)
    assert np.abs(alt - real.position[m, 2]).max() < 1.5                         # follows the real profile


# --------------------------------------------------------------------------------------------
# IMU options

GRAVITY_CASES = [(g, f) for g in (False, True) for f in ("applanix/imu.csv", "applanix/imu_raw.csv", "imu/dmu_imu.csv")]


@pytest.mark.parametrize("gravity,imu_file", GRAVITY_CASES)
def test_gravity_follows_the_config_not_the_file_name(tmp_path, gravity, imu_file):
    r = simulate("nominal", "suburbs", seed=6, duration_s=60, imu=ImuParams(gravity=gravity),
                 terrain=TerrainParams(max_grade=0.05))
    out = write_boreas(r, tmp_path / "s", imu_file=imu_file)
    assert (out / imu_file).is_file()
    assert (out / "applanix" / "imu.csv").is_file() == (imu_file == "applanix/imu.csv")
    kind = {"applanix/imu.csv": "imu", "applanix/imu_raw.csv": "imu_raw", "imu/dmu_imu.csv": "dmu"}[imu_file]
    d = read_boreas(out, gyro=kind)
    np.testing.assert_allclose(d.imu.accel, r.drive.imu.accel, rtol=1e-11, atol=1e-12)
    still = np.interp(d.imu.stamps, r.truth.stamps, np.hypot(*r.truth.body_velocity.T)) == 0
    up = d.imu.accel[still, 2].mean()
    assert up == pytest.approx(G0 if gravity else 0.0, abs=0.2)
    import yaml
    meta = yaml.safe_load((out / "truth" / "meta.yaml").read_text())
    assert meta["imu"]["gravity_included"] is gravity and meta["imu"]["file"] == imu_file
    assert imu_file in meta["files"]


@pytest.mark.parametrize("gravity", [False, True])
def test_bag_gravity_from_the_attitude(tmp_path, gravity):
    pytest.importorskip("rosbags")
    from ogfg.readers.rosbag import read_rosbag
    from ogfg.sim.bag_writer import write_bag
    r = simulate("nominal", "suburbs", seed=6, duration_s=60, imu=ImuParams(gravity=gravity),
                 terrain=TerrainParams(max_grade=0.08))
    for with_g in (True, False):
        path, cfg = write_bag(r, tmp_path / f"g{with_g}.bag", accel_gravity=with_g, gt_every=20)
        d = read_rosbag(path, config=cfg, check_imu_axes=False)
        g_true = r.streams["gravity_imu"]
        expect = r.drive.imu.accel + (g_true if with_g and not gravity else -g_true if gravity and not with_g else 0)
        np.testing.assert_allclose(d.imu.accel, expect, atol=1e-9)
        still = np.interp(d.imu.stamps, r.truth.stamps, np.hypot(*r.truth.body_velocity.T)) == 0
        assert d.imu.accel[still, 2].mean() == pytest.approx(G0 if with_g else 0.0, abs=0.2)
    # on a slope gravity is not "+9.8 on the up axis": it has a horizontal part
    assert np.abs(r.streams["gravity_imu"][:, :2]).max() > 0.3


def test_bag_mounted_y_forward_and_tilted(tmp_path):
    """y-forward + 6 deg tilt: the messages are R_mount^T times the level IMU's (gyro and specific
    force with gravity); the config names only the up axis."""
    pytest.importorskip("rosbags")
    from ogfg.readers.rosbag import read_rosbag
    from ogfg.sim.bag_writer import write_bag
    mount = (np.radians(6.0), 0.0, 0.0)
    kw = dict(scenario="nominal", route="suburbs", seed=7, duration_s=45, terrain=TerrainParams(max_grade=0.06))
    level, tilted = simulate(**kw), simulate(**kw, imu=ImuParams(mount_rpy=mount))
    R = rpy_matrix(mount)
    np.testing.assert_allclose(tilted.drive.imu.gyro, level.drive.imu.gyro @ R, atol=1e-15)
    reads = {}
    for name, res in (("level", level), ("tilted", tilted)):
        path, cfg = write_bag(res, tmp_path / f"{name}.bag", imu_up="z", imu_forward="y", gt_every=20)
        assert cfg["imu_up"] == "z" and "imu_forward" not in cfg and "mount" not in str(cfg)
        reads[name] = read_rosbag(path, config=cfg, check_imu_axes=False).imu
    np.testing.assert_allclose(reads["tilted"].gyro, reads["level"].gyro @ R, atol=1e-12)
    np.testing.assert_allclose(reads["tilted"].accel, reads["level"].accel @ R, atol=1e-9)
    # x forward instead: message x = the forward (y-forward message's y), message y = -(its x)
    path, cfg = write_bag(tilted, tmp_path / "xfwd.bag", imu_up="z", imu_forward="x", gt_every=20)
    x = read_rosbag(path, config=cfg, check_imu_axes=False).imu
    np.testing.assert_allclose(x.gyro, reads["tilted"].gyro @ rot_z(np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(x.gyro[:, :2], reads["tilted"].gyro[:, [1, 0]] * [1, -1], atol=1e-12)


def test_boreas_imu_mounted(tmp_path):
    mount = (0.02, -0.05, 0.3)
    kw = dict(scenario="nominal", route="suburbs", seed=8, duration_s=40)
    level, m = simulate(**kw), simulate(**kw, imu=ImuParams(mount_rpy=mount, gravity=True))
    R = rpy_matrix(mount)
    np.testing.assert_allclose(m.drive.imu.gyro, level.drive.imu.gyro @ R, atol=1e-15)
    np.testing.assert_allclose(m.drive.imu.accel, (level.drive.imu.accel + [0, 0, G0]) @ R, atol=1e-12)
    np.testing.assert_allclose(m.truth.gyro_bias, level.truth.gyro_bias @ R, atol=1e-15)
    d = read_boreas(write_boreas(m, tmp_path / "m"))
    np.testing.assert_allclose(d.imu.gyro, m.drive.imu.gyro, rtol=1e-11, atol=1e-15)


def test_gyro_scale_and_misalignment():
    kw = dict(scenario="nominal", route="suburbs", seed=9, duration_s=120)
    ideal = simulate(**kw)
    M = np.eye(3) + np.diag([0.004, -0.002, 0.003])
    r = simulate(**kw, imu=ImuParams(gyro_scale=(0.004, -0.002, 0.003)))
    np.testing.assert_allclose(r.drive.imu.gyro - ideal.drive.imu.gyro, ideal.truth.body_rate @ (M - np.eye(3)).T,
                               atol=1e-15)
    drawn = simulate(**kw, imu=ImuParams(gyro_scale_sigma=0.003, gyro_misalignment_sigma=np.radians(0.1)))
    turning = np.abs(ideal.truth.yaw_rate) > 0.2
    ratio = (drawn.drive.imu.gyro[:, 2] - drawn.truth.gyro_bias[:, 2])[turning] / ideal.truth.yaw_rate[turning]
    assert 1e-4 < abs(np.median(ratio) - 1) < 0.02
    # the x / y gyro axes see the yaw rate through the misalignment
    assert np.corrcoef(drawn.drive.imu.gyro[turning, 0], ideal.truth.yaw_rate[turning])[0, 1] ** 2 > 0.01
    assert np.array_equal(drawn.drive.imu.accel, ideal.drive.imu.accel)          # other streams untouched


def test_vibration_idle_and_road():
    kw = dict(scenario="nominal", route="suburbs", seed=10, duration_s=120)
    quiet = simulate(**kw)
    r = simulate(**kw, imu=ImuParams(vibration=VibrationParams()))
    dv = r.drive.imu.accel - quiet.drive.imu.accel
    speed = np.hypot(*r.truth.body_velocity.T)
    still, fast = speed == 0, speed > 10
    idle = np.sqrt(np.mean(dv[still] ** 2, axis=0))
    assert np.all((idle > 0.03) & (idle < 0.2)) and 0.05 < np.sqrt(np.sum(idle ** 2)) < 0.3
    spec = np.abs(np.fft.rfft(dv[still][:4000, 2]))
    f = np.fft.rfftfreq(4000, DT)[np.argmax(spec)]
    assert 24.0 <= f <= 31.0                                                       # engine firing frequency
    road = np.sqrt(np.mean(dv[fast] ** 2, axis=0))
    assert road[2] > 0.25 and road[2] > 1.5 * idle[2]
    assert np.abs(dv.mean(axis=0)).max() < 0.01                                    # zero mean
    assert np.array_equal(r.drive.encoder.counts, quiet.drive.encoder.counts)


def test_clock_offsets():
    kw = dict(scenario="nominal", route="suburbs", seed=11, duration_s=60)
    r0 = simulate(**kw)
    r = simulate(**kw, imu=ImuParams(time_offset_s=0.025), encoder=EncoderParams(time_offset_s=-0.04))
    assert np.all(r.drive.imu.stamps - r0.drive.imu.stamps == 25_000_000)
    assert np.all(r.drive.encoder.stamps - r0.drive.encoder.stamps == -40_000_000)
    assert np.array_equal(r.drive.imu.gyro, r0.drive.imu.gyro)
    assert np.array_equal(r.drive.encoder.counts, r0.drive.encoder.counts)
    assert np.array_equal(r.drive.gt.stamps, r0.drive.gt.stamps)


def test_tyre_growth_changes_scale_at_speed():
    kw = dict(scenario="nominal", route="suburbs", seed=12, duration_s=200, encoder=EncoderParams(m_per_count=5e-4))
    r0 = simulate(**kw)
    k = 3e-3
    r = simulate(**{**kw, "encoder": EncoderParams(m_per_count=5e-4, tyre_growth=k)})
    v = np.interp(r.drive.encoder.stamps, r.truth.stamps, r.truth.wheel_rolling_speed)
    fast = v > 12
    a, b = np.diff(r0.drive.encoder.counts), np.diff(r.drive.encoder.counts)
    ratio = b[fast[1:]].sum() / a[fast[1:]].sum()
    expect = np.mean(1 / (1 + k * (v[fast] / 30) ** 2))
    assert ratio == pytest.approx(expect, abs=1e-4) and ratio < 1 - 4e-4
    slow = (v > 0.5) & (v < 3)
    assert b[slow[1:]].sum() / a[slow[1:]].sum() == pytest.approx(1.0, abs=3e-4)


def test_cornering_compliance_side_slip():
    c = np.radians(0.4)
    r = simulate("nominal", "suburbs", seed=13, duration_s=200, vehicle=VehicleParams(rear_compliance=c))
    tr = r.truth
    a_lat = tr.wheel_ground_speed * tr.yaw_rate
    turning = np.abs(a_lat) > 1.5
    ratio = tr.side_slip[turning] / (c * a_lat[turning])
    assert np.median(ratio) == pytest.approx(1.0, abs=0.03) and np.mean(np.abs(ratio - 1) < 0.1) > 0.9
    assert np.abs(tr.slip_lat[turning]).max() > 0.05 and not tr.slip_flag.any()   # normal tyres, not a slip


# --------------------------------------------------------------------------------------------
# presets and the CLI

def test_presets():
    from ogfg.sim import PRESETS
    assert set(PRESETS) >= {"default", "hilly", "realistic", "consumer"}
    assert SimConfig.preset("default").to_dict() == SimConfig(preset_name="default").to_dict()
    real = simulate("nominal", "suburbs", seed=1, duration_s=60, preset="realistic")
    assert real.config.preset_name == "realistic" and real.meta["preset"] == "realistic"
    assert not real.config.imu.gravity and real.config.terrain is not None and real.config.vehicle.rear_compliance > 0
    cons = simulate("nominal", "suburbs", seed=1, duration_s=60, preset="consumer")
    still = np.hypot(*cons.truth.body_velocity.T) == 0
    f = cons.drive.imu.accel[still].mean(axis=0)
    assert np.linalg.norm(f) == pytest.approx(G0, abs=0.3)
    g_level = G0 * cons.streams["gt"].rotation()[still][:, 2, :].mean(axis=0)      # gravity in the GT frame
    assert np.linalg.norm(f - g_level @ rpy_matrix(cons.config.imu.mount_rpy)) < 0.4
    angle = np.degrees(np.arccos(f @ g_level / np.linalg.norm(f) / np.linalg.norm(g_level)))
    assert angle == pytest.approx(6.0, abs=1.0)                                    # the 6 deg mounting tilt
    with pytest.raises(ValueError, match="unknown preset"):
        SimConfig.preset("nope")
    with pytest.raises(TypeError, match="config or preset"):
        simulate(config=SimConfig(), preset="hilly")


def test_cli_simulate_options(tmp_path):
    import yaml
    from ogfg.cli import main
    out = tmp_path / "s"
    assert main(["simulate", "--scenario", "locked_drift", "--terrain", "hilly", "--imu-gravity", "--duration", "60",
                 "--seed", "2", "--out", str(out)]) == 0
    meta = yaml.safe_load((out / "truth" / "meta.yaml").read_text())
    assert meta["scenario"] == "locked_drift" and meta["imu"]["gravity_included"] is True
    assert meta["parameters"]["terrain"]["max_grade"] == 0.08
    assert main(["simulate", "--preset", "consumer", "--scenario", "wheel_spin", "--duration", "40",
                 "--out", str(tmp_path / "c")]) == 0
    assert yaml.safe_load((tmp_path / "c" / "truth" / "meta.yaml").read_text())["preset"] == "consumer"


def test_cli_choices_match_the_simulator():
    from ogfg import cli
    from ogfg.sim import PRESETS, SCENARIOS
    assert cli.SIM_SCENARIOS == SCENARIOS and cli.SIM_PRESETS == PRESETS


def test_sim_realism_experiment_quick(tmp_path):
    """experiments/sim_realism.py --quick runs and writes its table (the full run's numbers are in
    experiments/results/sim_realism.md)."""
    import csv
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, str(root / "experiments" / "sim_realism.py"), "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, cwd=root)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = list(csv.DictReader(open(tmp_path / "sim_realism.csv")))
    by = {r["configuration"]: r for r in rows}
    assert {"default", "realistic preset"} <= set(by) and (tmp_path / "sim_realism.md").is_file()
    for r in rows:
        assert 0 < float(r["true t_err [%]"]) < 1 and 0 < float(r["user t_err [%]"]) < 2
    assert float(by["realistic preset"]["true t_err [%]"]) > float(by["default"]["true t_err [%]"])
