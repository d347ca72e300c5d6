"""ROS bags: the real Husky bag (info, twist + gyro input, IMU up-axis checks, OG vs GPS), simulated
ROS1 / ROS2 bags in every wheel mode read back exactly (Drive and OG result), the dispatcher, the CLI
and clean errors on bad input."""
import json

import numpy as np
import pytest

from ogfg.errors import InputError
from ogfg.og import run_og
from ogfg.readers import drive_kind, open_drive
from ogfg.readers.rosbag import (COUNT_RESOLUTION, G0, bag_info, format_info, geodetic_to_enu, heading_from_motion,
                                 imu_rotation, integrate_speed, read_rosbag)
from ogfg.sim import EncoderParams, simulate
from ogfg.sim.bag_writer import config_path, typestore, write_bag, write_messages

HUSKY_WHEEL = "/husky_velocity_controller/odom"


# --------------------------------------------------------------------------------------------
# the real Husky bag
@pytest.fixture(scope="module")
def husky(request):
    from conftest import HUSKY_BAG
    if not HUSKY_BAG.is_file():
        pytest.skip(f"shared ROS bag not found at {HUSKY_BAG}")
    d = read_rosbag(HUSKY_BAG, wheel_topic=HUSKY_WHEEL, imu_up="y", gt_topic="/fix")
    return HUSKY_BAG, d


def test_husky_info(husky_bag, capsys):
    info = bag_info(husky_bag)
    assert info["format"] == "ROS1 bag" and info["message_count"] == 16806
    assert info["duration_s"] == pytest.approx(395.3, abs=0.1)
    t = {r["topic"]: r for r in info["topics"]}
    assert {k: (v["type"], v["count"]) for k, v in t.items()} == {
        "/imu/data": ("sensor_msgs/msg/Imu", 11865), HUSKY_WHEEL: ("nav_msgs/msg/Odometry", 3952),
        "/fix": ("sensor_msgs/msg/NavSatFix", 989)}
    for topic, hz in (("/imu/data", 30.0), (HUSKY_WHEEL, 10.0), ("/fix", 2.5)):
        assert t[topic]["rate_hz"] == pytest.approx(hz, rel=0.01)
        assert t[topic]["span_s"] == pytest.approx(395.2, abs=0.15)
    from ogfg.cli import main
    assert main(["info", str(husky_bag)]) == 0
    out = capsys.readouterr().out
    assert "ROS1 bag, 16806 messages, 395.3 s" in out and "2015-05-21T19:11:38" in out
    line = next(l for l in out.splitlines() if l.startswith("/imu/data"))
    assert line.split()[1:4] == ["sensor_msgs/msg/Imu", "11865", "30.01"]
    assert out == format_info(info) + "\n"


def test_husky_reads_twist_and_y_up_gyro(husky):
    _, d = husky
    e = d.encoder
    assert len(e) == 3952 and e.unit == "1e-06 m" and d.calib.m_per_count == COUNT_RESOLUTION
    assert d.meta["wheel_mode"] == "twist" and d.meta["stamps"][HUSKY_WHEEL] == "header"
    assert e.stamps[0] == 1432235498027976030                      # header stamp, not the receive time
    assert (e.counts[-1] - e.counts[0]) * d.calib.m_per_count == pytest.approx(358.86, abs=0.01)
    assert d.meta["encoder"]["quantisation_max_m"] <= 0.5e-6
    assert len(d.imu) == 11865 and d.imu.accel is not None and not d.meta["accel_gravity_removed"]
    # up = IMU +y: the gravity check and the gyro vs wheel-odometry yaw rate agree
    assert d.meta["imu_gravity_axis"] == "y"
    assert d.meta["imu_accel_mean"]["y"] == pytest.approx(9.79, abs=0.05)
    assert d.imu.accel[:, 2].mean() == pytest.approx(9.79, abs=0.05)
    assert d.meta["gyro_ref_yaw_source"] == f"{HUSKY_WHEEL} twist angular.z"
    assert d.meta["gyro_ref_yaw_corr"] > 0.8
    c = d.meta["gyro_axis_corr"]
    assert c["y"] > 0.8 and abs(c["x"]) < 0.1 and abs(c["z"]) < 0.1
    # integrated gyro yaw vs the wheel odometry's yaw: same sign, skid-steer loses a little
    w = d.imu.yaw_rate
    assert np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(d.imu.stamps) * 1e-9) == pytest.approx(-3.60, abs=0.02)
    # GPS ground truth: positions only
    assert d.meta["gt_position_only"] is True and d.gt.body_velocity is None and d.gt.yaw_rate is None
    assert len(d.gt.trajectory) == 989 and np.allclose(d.gt.trajectory.xy[0], 0.0)
    assert d.meta["enu_origin"][:2] == pytest.approx((42.375812, -71.1473947), abs=1e-7)


def test_husky_wrong_up_axis_is_caught(husky_bag):
    for up in ("z", "-y"):
        with pytest.raises(InputError, match=r"/imu/data.*IMU y points up.*pass --imu-up y"):
            read_rosbag(husky_bag, wheel_topic=HUSKY_WHEEL, imu_up=up)
    d = read_rosbag(husky_bag, wheel_topic=HUSKY_WHEEL, imu_up="-y", check_imu_axes=False)
    assert d.meta["gyro_ref_yaw_corr"] < -0.8           # recorded, not raised


def test_husky_og_vs_gps(husky):
    """OG (wheel odometry twist + the y-up gyro) against the ~1 m GPS: position-only metrics after a
    least-squares SE(2) fit (the GPS gives no heading). Measured: 4.27 %, ATE 4.59 m over 359 m."""
    from ogfg import metrics as M
    from ogfg.pipeline import reference_and_estimate
    _, d = husky
    og = run_og(d)
    assert not og.warnings                               # the 10 s stop at t = 236 s gives the gyro bias
    ref, est, _ = reference_and_estimate(d, og.trajectory)   # least-squares aligned (position-only GT)
    pm = M.position_metrics(ref, est).to_dict()
    assert pm["n_segments"] == 344 and pm["path_length_m"] == pytest.approx(395.2, abs=0.5)
    assert 3.0 < pm["t_err_percent"] < 6.0
    assert 3.0 < pm["ate_rmse_m"] < 6.5 and pm["end_error_m"] < 12.0
    assert M.ate(ref.xy, est.xy)[0] == pytest.approx(pm["ate_rmse_m"], rel=1e-9)
    # the first-pose alignment inherits the noisy GPS motion heading at the start: much worse
    first = est.align_to(ref)
    assert M.position_metrics(ref, first).t_err_percent > 3 * pm["t_err_percent"]


def test_husky_cli_og(husky_bag, tmp_path, capsys):
    from ogfg.cli import main
    out = tmp_path / "og"
    assert main(["-q", "og", str(husky_bag), "--wheel-topic", HUSKY_WHEEL, "--imu-up", "y", "--gt-topic", "/fix",
                 "--out", str(out), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "GT has positions only" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["position_only"] and 3.0 < m["t_err_percent"] < 6.0 and m["evaluated_frame"] == "gt"
    tum = np.loadtxt(out / "husky_test1_tum.txt")
    assert len(tum) > 900 and not (out / "husky_test1.txt").exists()     # no radar: no leaderboard file
    assert main(["og", str(husky_bag), "--wheel-topic", "/odom", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "'/odom'" in err and HUSKY_WHEEL in err and "/imu/data" in err and "Traceback" not in err


# --------------------------------------------------------------------------------------------
# simulated bags
@pytest.fixture(scope="module")
def sim():
    # start the counter just below 2^31 so the Int32 counter topic rolls over
    r = simulate("nominal", "suburbs", seed=5, duration_s=40, encoder=EncoderParams(start_count=2 ** 31 - 20000))
    return r, run_og(r.drive)


CASES = {   # name: (write_bag kwargs, wheel modes to read it with)
    "ros1_joint_angle": (dict(ros=1, wheel="joint_state", joint_position="angle", imu_up="y"), ("angle", "speed")),
    "ros1_joint_ticks": (dict(ros=1, wheel="joint_state", joint_position="ticks", imu_up="-x"), ("ticks",)),
    "ros2_db3_counter32": (dict(ros=2, storage="sqlite3", wheel="counter", counter_type="std_msgs/msg/Int32"), ("ticks",)),
    "ros2_mcap_twist": (dict(ros=2, storage="mcap", wheel="odometry", imu_up="-z"), ("twist",)),
    "ros2_mcap_joint": (dict(ros=2, storage="mcap", wheel="joint_state", joint_position="angle", imu_up="-y"), ("speed",)),
}


@pytest.fixture(scope="module")
def bags(sim, tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return {name: write_bag(sim[0], root / (name + (".bag" if kw["ros"] == 1 else "")), **kw)
            for name, (kw, _) in CASES.items()}


@pytest.mark.parametrize("name,mode", [(n, m) for n, (_, modes) in CASES.items() for m in modes])
def test_sim_bag_round_trip(sim, bags, name, mode):
    r, og0 = sim
    d0 = r.drive
    path, cfg = bags[name]
    d = read_rosbag(path, config=config_path(path), wheel_mode=mode)
    assert drive_kind(path) == ("ros1" if path.suffix == ".bag" else "ros2")
    # encoder: stamps exact; distance exact (ticks) or to half a count unit
    assert np.array_equal(d.encoder.stamps, d0.encoder.stamps)
    D0 = (d0.encoder.counts - d0.encoder.counts[0]) * d0.calib.m_per_count
    D = (d.encoder.counts - d.encoder.counts[0]) * d.calib.m_per_count
    if mode == "ticks":
        assert d.encoder.unit == "tick" and np.array_equal(d.encoder.counts, d0.encoder.counts)
        assert d.calib.m_per_count == d0.calib.m_per_count
        if "counter32" in name:
            assert d.meta["encoder"]["roll_overs"] == 1 and d.meta["stamps"][cfg["wheel_topic"]].startswith("receive")
    else:
        res = 0.5 * d.calib.m_per_count                       # half a count, in metres
        assert d.encoder.unit == ("1e-06 m" if mode == "twist" else "1e-06 rad")
        assert np.abs(D - D0).max() <= res + 1e-9
        assert d.meta["encoder"]["quantisation_max_m"] <= res * (1 + 1e-9)
    assert d.calib.T_gt_wheel == d0.calib.T_gt_wheel
    # IMU: stamps and gyro exact (axis permutations), accelerometer + gravity (ROS convention)
    assert np.array_equal(d.imu.stamps, d0.imu.stamps) and np.array_equal(d.imu.gyro, d0.imu.gyro)
    assert np.abs(d.imu.accel - d0.imu.accel - [0.0, 0.0, G0]).max() < 1e-12
    assert d.meta["gyro_ref_yaw_corr"] > 0.99 and d.meta["imu_gravity_axis"] == cfg["imu_up"]
    # GT exact (yaw through a quaternion)
    g, g0 = d.gt, d0.gt
    assert np.array_equal(g.stamps, g0.stamps) and np.abs(g.trajectory.poses - g0.trajectory.poses).max() < 1e-12
    assert np.array_equal(g.body_velocity, g0.body_velocity) and np.array_equal(g.yaw_rate, g0.yaw_rate)
    assert d.meta["gt_position_only"] is False and not d.meta["warnings"]
    # OG on the bag = OG on the in-memory drive
    og = run_og(d)
    assert np.array_equal(og.trajectory.stamps, og0.trajectory.stamps)
    tol = 0.0 if mode == "ticks" else 1e-6
    assert np.abs(og.trajectory.poses - og0.trajectory.poses).max() <= tol
    assert np.array_equal(og.steps.still, og0.steps.still)


def test_trapezoid_on_interval_speeds_is_close_not_exact(sim, bags):
    r, og0 = sim
    path, cfg = bags["ros1_joint_angle"]
    d = read_rosbag(path, config=cfg, wheel_mode="speed", speed_integration="trapezoid")
    D0 = (r.drive.encoder.counts - r.drive.encoder.counts[0]) * r.drive.calib.m_per_count
    err = np.abs((d.encoder.counts - d.encoder.counts[0]) * d.calib.m_per_count - D0).max()
    assert 1e-3 < err < 0.15                     # ~ half a sample of travel (5 ms at <= 20 m/s)
    assert np.abs(run_og(d).trajectory.xy - og0.trajectory.xy).max() < 0.15


def test_cli_og_on_sim_bag_with_config(sim, bags, tmp_path, capsys):
    from ogfg.cli import main
    path, cfg = bags["ros2_mcap_twist"]
    out = tmp_path / "og"
    assert main(["-q", "og", str(path), "--config", str(config_path(path)), "--out", str(out), "--no-plots"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert 0 < m["t_err_percent"] < 0.5 and m["evaluated_frame"] == "gt" and "position_only" not in m
    assert (out / f"{path.name}_tum.txt").is_file() and (out / f"{path.name}_gt_tum.txt").is_file()
    # a command-line value overrides the config: --imu-up=z on a -z IMU is caught
    assert main(["-q", "og", str(path), "--config", str(config_path(path)), "--imu-up=z", "--out", str(out)]) == 2
    assert "pass --imu-up -z" in capsys.readouterr().err


def test_dispatcher(sim, bags, tmp_path):
    from ogfg.sim import write_boreas
    seq = write_boreas(sim[0], tmp_path / "seq")
    assert drive_kind(seq) == "boreas"
    d = open_drive(seq, gyro="auto", wheel_topic=None)
    c0 = sim[0].drive.encoder.counts                      # dmi.csv holds them modulo 2^24
    assert d.gt_radar is not None and np.array_equal(d.encoder.counts - d.encoder.counts[0], c0 - c0[0])
    with pytest.raises(InputError, match=r"\['wheel_topic'\] do not apply to a Boreas folder"):
        open_drive(seq, wheel_topic="/x")
    path, cfg = bags["ros2_db3_counter32"]
    with pytest.raises(InputError, match=r"\['gyro'\] do not apply to a ROS bag"):
        open_drive(path, gyro="imu_raw", config=config_path(path))
    db3 = next(path.glob("*.db3"))
    assert open_drive(db3, config=cfg).meta["bag_format"] == "ros2"         # the storage file -> its folder
    with pytest.raises(InputError, match="a folder of 1 Boreas sequence.s., not one sequence; pass one of them"):
        drive_kind(tmp_path)
    with pytest.raises(InputError, match="not found"):
        open_drive(tmp_path / "missing.bag")


# --------------------------------------------------------------------------------------------
# small helpers and hand-made bags for the error cases
def test_imu_rotation_and_helpers():
    for up in ("x", "y", "z", "-x", "-y", "-z"):
        R = imu_rotation(up)
        assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
        axis = np.zeros(3)
        axis["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
        assert np.array_equal(R @ axis, [0.0, 0.0, 1.0])
    assert np.array_equal(imu_rotation("y"), [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    assert np.array_equal(imu_rotation("y", "z") @ [0, 0, 1.0], [1.0, 0, 0])
    with pytest.raises(InputError, match="perpendicular"):
        imu_rotation("y", "-y")
    with pytest.raises(InputError, match="imu_up must be one of"):
        imu_rotation("up")
    st = np.array([0, 1, 3], np.int64) * 10 ** 9
    assert np.allclose(integrate_speed(st, [1.0, 3.0, 5.0]), [0, 2, 10])
    assert np.allclose(integrate_speed(st, [1.0, 3.0, 5.0], "interval"), [0, 3, 13])
    # ENU: 1e-4 deg of latitude at 45 deg is 11.1 m north (meridian radius of curvature)
    a, e2 = 6378137.0, (1 / 298.257223563) * (2 - 1 / 298.257223563)
    M = a * (1 - e2) / (1 - e2 * np.sin(np.radians(45)) ** 2) ** 1.5 + 100.0       # at 100 m altitude
    enu = geodetic_to_enu([45.0001, 45.0], [7.0, 7.0001], [100.0, 100.0], (45.0, 7.0, 100.0))
    assert enu[0, 1] == pytest.approx(M * np.radians(1e-4), abs=1e-5) and abs(enu[0, 0]) < 1e-9
    N = a / np.sqrt(1 - e2 * np.sin(np.radians(45)) ** 2) + 100.0
    assert enu[1, 0] == pytest.approx(N * np.cos(np.radians(45)) * np.radians(1e-4), abs=1e-4)
    t = np.linspace(0, 1, 50)
    h, ok = heading_from_motion(np.column_stack([np.zeros(50), 10 * t]), 2.0)
    assert np.allclose(h, np.pi / 2) and ok[5:-5].all() and not ok[0]   # one-sided chords at the ends: held


def _stamp(ts, ros, ns, frame="base"):
    T = ts.types
    t = T["builtin_interfaces/msg/Time"](sec=int(ns // 10 ** 9), nanosec=int(ns % 10 ** 9))
    return T["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame) if ros == 1 else T["std_msgs/msg/Header"](stamp=t, frame_id=frame)


def _imu(ts, ros, ns, wz=0.0, g=G0):
    T = ts.types
    V3 = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](header=_stamp(ts, ros, ns), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                                    orientation_covariance=np.zeros(9), angular_velocity=V3(x=0.0, y=0.0, z=float(wz)),
                                    angular_velocity_covariance=np.zeros(9), linear_acceleration=V3(x=0.0, y=0.0, z=g),
                                    linear_acceleration_covariance=np.zeros(9))


def _joint(ts, ros, ns, pos, names=("w",)):
    return ts.types["sensor_msgs/msg/JointState"](header=_stamp(ts, ros, ns), name=list(names),
                                                  position=np.full(len(names), float(pos)),
                                                  velocity=np.zeros(len(names)), effort=np.zeros(0))


T0 = 1_700_000_000 * 10 ** 9


def _tiny(path, ros=1, n=200, imu_stamps=None, joint_stamps=None, joint_pos=None, names=("w",), extra=()):
    """A 10 Hz JointState wheel (1 rad/s) + a 20 Hz IMU, with optional overrides of stamps / values."""
    ts = typestore(ros)
    js = np.asarray(joint_stamps if joint_stamps is not None else T0 + np.arange(n) * 100_000_000, np.int64)
    im = np.asarray(imu_stamps if imu_stamps is not None else T0 + np.arange(2 * n) * 50_000_000, np.int64)
    pos = joint_pos if joint_pos is not None else 0.1 * np.arange(len(js))
    rx_j = T0 + np.arange(len(js)) * 100_000_000
    rx_i = T0 + np.arange(len(im)) * 50_000_000
    streams = [("sensor_msgs/msg/JointState", "/joints", rx_j, lambda i: _joint(ts, ros, js[i], pos[i], names)),
               ("sensor_msgs/msg/Imu", "/imu", rx_i, lambda i: _imu(ts, ros, im[i]))] + list(extra)
    return write_messages(path, streams, ros, "sqlite3", ts)


def test_error_missing_wrong_and_empty_topics(tmp_path):
    typestore(1)
    p = _tiny(tmp_path / "a.bag", extra=[("std_msgs/msg/Int64", "/empty", [], lambda i: None)])
    ok = dict(wheel_topic="/joints", wheel_mode="angle", wheel_radius=0.3)
    d = read_rosbag(p, **ok)
    assert (d.encoder.counts[-1] - d.encoder.counts[0]) * d.calib.m_per_count == pytest.approx(0.3 * 19.9)
    assert d.meta["gyro_ref_yaw_corr"] is None and any("not checked" in w for w in d.meta["warnings"])
    with pytest.raises(InputError, match=r"a\.bag: topic '/wheel' \(wheel input\) not found; available topics: "
                                         r"/empty \[std_msgs/msg/Int64, 0 msgs\], /imu \[sensor_msgs/msg/Imu, 400 msgs\]"):
        read_rosbag(p, **{**ok, "wheel_topic": "/wheel"})
    with pytest.raises(InputError, match=r"topic /imu: message type sensor_msgs/msg/Imu cannot be the wheel input"):
        read_rosbag(p, **{**ok, "wheel_topic": "/imu"})
    with pytest.raises(InputError, match=r"topic /empty \(wheel input\) is empty"):
        read_rosbag(p, wheel_topic="/empty", m_per_count=1e-3)
    with pytest.raises(InputError, match=r"topic /joints: message type sensor_msgs/msg/JointState cannot be the ground truth"):
        read_rosbag(p, **ok, gt_topic="/joints")
    with pytest.raises(InputError, match=r"choose wheel_mode .* \('ticks', 'angle', 'speed'\)"):
        read_rosbag(p, wheel_topic="/joints")
    with pytest.raises(InputError, match="wheel_mode 'twist' does not fit message type sensor_msgs/msg/JointState"):
        read_rosbag(p, wheel_topic="/joints", wheel_mode="twist")
    with pytest.raises(InputError, match=r"'angle' \(radians\) needs wheel_radius"):
        read_rosbag(p, wheel_topic="/joints", wheel_mode="angle")
    with pytest.raises(InputError, match=r"message index 1: value 0.1 is not an integer tick count"):
        read_rosbag(p, wheel_topic="/joints", wheel_mode="ticks", m_per_count=1e-3)
    with pytest.raises(InputError, match="give the wheel topic .*candidates: /empty .*, /joints"):
        read_rosbag(p)
    cfg = tmp_path / "c.yaml"
    cfg.write_text("wheel_topic: /joints\nwheel_radus: 0.3\n")
    with pytest.raises(InputError, match=r"c\.yaml: unknown option\(s\) \['wheel_radus'\]"):
        read_rosbag(p, config=cfg)


def test_error_stamps_and_gaps(tmp_path):
    ok = dict(wheel_topic="/joints", wheel_mode="angle", wheel_radius=0.3)
    js = T0 + np.arange(200) * 100_000_000
    bad = js.copy()
    bad[57], bad[58] = bad[58], bad[57]
    with pytest.raises(InputError, match=r"b\.bag: topic /joints: message index 58: stamp .* earlier than the previous "
                                         r"one .*message index 57\): stamps are not monotonic"):
        read_rosbag(_tiny(tmp_path / "b.bag", joint_stamps=bad), **ok)
    gap = js.copy()
    gap[120:] += 3 * 10 ** 9
    with pytest.raises(InputError, match=r"topic /joints: message index 120: 3.100 s gap after message index 119"):
        read_rosbag(_tiny(tmp_path / "g.bag", joint_stamps=gap), **ok)
    zero = js.copy()
    zero[5] = 0
    with pytest.raises(InputError, match=r"topic /joints: message index 5: header stamp is zero"):
        read_rosbag(_tiny(tmp_path / "z.bag", joint_stamps=zero), **ok)
    d = read_rosbag(_tiny(tmp_path / "z0.bag", joint_stamps=np.zeros(200, np.int64)), **ok)   # all zero: receive time
    assert d.meta["stamps"]["/joints"].startswith("receive time") and np.array_equal(d.encoder.stamps, js)
    dup = np.repeat(js[:100], 2)                          # every message twice: exact duplicates are dropped
    d = read_rosbag(_tiny(tmp_path / "d.bag", joint_stamps=dup, joint_pos=np.repeat(0.1 * np.arange(100), 2)), **ok)
    assert len(d.encoder) == 100 and d.meta["repairs"] == ["/joints: dropped 100 exact duplicate message(s)"]
    short_imu = T0 + np.arange(200) * 50_000_000         # IMU ends halfway through the wheel data
    with pytest.raises(InputError, match=r"topics /imu and /joints: the IMU does not cover the wheel span"):
        read_rosbag(_tiny(tmp_path / "c.bag", imu_stamps=short_imu), **ok)
    with pytest.raises(InputError, match=r"moves \+3.000 m in 0.1000 s = 30.0 m/s .*limit 20 m/s"):
        read_rosbag(_tiny(tmp_path / "s.bag"), **ok, max_speed_mps=20.0, wheel_scale=100.0)


def test_error_joints_imu_axes_and_files(sim, tmp_path):
    p = _tiny(tmp_path / "j.bag", names=("left", "right"))
    with pytest.raises(InputError, match=r"JointState with joints \['left', 'right'\]: choose one with wheel_joint"):
        read_rosbag(p, wheel_topic="/joints", wheel_mode="angle", wheel_radius=0.3)
    d = read_rosbag(p, wheel_topic="/joints", wheel_mode="angle", wheel_radius=0.3, wheel_joint="left,right")
    assert d.sources["wheel_joint"] == ["left", "right"]
    with pytest.raises(InputError, match=r"message index 0: joint\(s\) \['middle'\] not in this JointState"):
        read_rosbag(p, wheel_topic="/joints", wheel_mode="angle", wheel_radius=0.3, wheel_joint="middle")
    # a gyro whose yaw axis is flipped (no gravity in its accelerometer, so only the yaw-rate check can tell)
    path, cfg = write_bag(sim[0], tmp_path / "flip.bag", imu_up="-z", accel_gravity=False, gt_every=10)
    with pytest.raises(InputError, match=r"/imu/data: the yaw axis appears flipped: .* correlates -1.000 with GT "
                                         r"/ground_truth yaw rate \(twist\) .*pass --imu-up -z"):
        read_rosbag(path, config={**cfg, "imu_up": "z"})
    d = read_rosbag(path, config=cfg)
    assert d.meta["imu_gravity_axis"] is None and d.meta["gyro_ref_yaw_corr"] > 0.99
    assert len(d.gt.trajectory) == len(sim[0].drive.gt.trajectory.stamps[::10])
    # not a bag / a corrupt bag
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    with pytest.raises(InputError, match=r"junk\.bag: cannot open as a ROS1 bag"):
        read_rosbag(tmp_path / "junk.bag", wheel_topic="/x")
    tb = tmp_path / "trunc.bag"
    tb.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.raises(InputError, match=r"trunc\.bag: cannot open as a ROS1 bag .*damaged"):
        bag_info(tb)
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(InputError, match="not a ROS bag"):
        read_rosbag(tmp_path / "x.txt")


def test_navsatfix_ground_truth(tmp_path):
    """Fixes along a straight line north-east (with a no-fix message): ENU positions, heading from
    the direction of motion, positions-only flag; the bag's ENU matches the construction to < 1 mm."""
    ros = 2
    ts = typestore(ros)
    n = 200
    lat0, lon0 = 48.0, 11.0
    t = np.arange(n) * 0.1
    e, nn = 0.7 * t, 0.7 * t                               # 1 m/s to the north-east
    a, e2 = 6378137.0, (1 / 298.257223563) * (2 - 1 / 298.257223563)
    s = np.sin(np.radians(lat0))
    M, N = a * (1 - e2) / (1 - e2 * s * s) ** 1.5 + 500.0, a / np.sqrt(1 - e2 * s * s) + 500.0   # at 500 m altitude
    lat = lat0 + np.degrees(nn / M)
    lon = lon0 + np.degrees(e / (N * np.cos(np.radians(lat0))))
    status = np.zeros(n, int)
    status[30] = -1
    T = ts.types

    def fix(i):
        st = T["sensor_msgs/msg/NavSatStatus"](status=int(status[i]), service=1)
        return T["sensor_msgs/msg/NavSatFix"](header=_stamp(ts, ros, T0 + i * 100_000_000), status=st,
                                              latitude=float(lat[i]), longitude=float(lon[i]), altitude=500.0,
                                              position_covariance=np.zeros(9), position_covariance_type=0)
    p = _tiny(tmp_path / "fix", ros=ros, extra=[("sensor_msgs/msg/NavSatFix", "/fix", T0 + np.arange(n) * 100_000_000, fix)])
    d = read_rosbag(p, wheel_topic="/joints", wheel_mode="angle", wheel_radius=0.3, gt_topic="/fix")
    g = d.gt.trajectory
    assert len(g) == n - 1 and d.meta["repairs"] == ["/fix: dropped 1 fix(es) with status < 0 (no fix) or non-finite values"]
    keep = status >= 0
    assert np.abs(g.xy - np.column_stack([e, nn])[keep]).max() < 1e-4     # second-order terms of the construction
    assert np.allclose(g.theta, np.pi / 4, atol=1e-3)
    assert d.meta["gt_position_only"] and d.gt.yaw_rate is None and d.meta["enu_origin"] == (lat0, lon0, 500.0)
    assert np.array_equal(d.output_stamps, g.stamps)
