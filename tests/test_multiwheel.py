"""Several wheels (issue 10, items 1 and 4): the data model, the simulator's diff-drive / skid-steer
kinematics and single-wheel slip, and every reader path (Boreas-style wheels.csv, JointState with
several joints, CAN Float64MultiArray speeds, CSV + column map), OG's wheel unchanged."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ogfg.drive import (Calibration, Drive, EncoderData, ImuData, WheelCalibration, mean_pose, mean_wheel)
from ogfg.errors import InputError
from ogfg.og import run_og
from ogfg.readers import open_drive
from ogfg.sim import SLIP_KINDS, WheelSetParams, simulate, write_boreas
from ogfg.sim.bag_writer import write_bag

DT = 0.005


@pytest.fixture(scope="module")
def car():
    """A car with both rear wheels counting, one of them on ice now and then."""
    return simulate("nominal", "suburbs", seed=5, duration_s=150, wheels=WheelSetParams("rear_axle", slip=("ice",)))


@pytest.fixture(scope="module")
def short():
    """40 s of a car with both rear wheels counting (for the bag round trips)."""
    return simulate("nominal", "suburbs", seed=7, duration_s=40, wheels=WheelSetParams("rear_axle"))


@pytest.fixture(scope="module")
def skid():
    return simulate("nominal", "suburbs", seed=6, duration_s=150,
                    wheels=WheelSetParams("skid_steer", slip=("ice", "inner_spin")))


# ---- data model --------------------------------------------------------------------------------
def test_calibration_wheels_round_trip_yaml_and_json(tmp_path):
    c = Calibration(2.5e-4, (0.0, 0.0, 0.0), wheels={"left": WheelCalibration(5e-4, (0.0, 0.28, 0.0)),
                                                    "right": WheelCalibration(5.01e-4, None)})
    for name in ("c.yaml", "c.json"):
        back = Calibration.load(c.save(tmp_path / name))
        assert back.wheels == c.wheels and back.m_per_count == c.m_per_count
    assert "wheels" not in Calibration().to_dict()               # one-wheel files as before


@pytest.mark.parametrize("wheels, msg", [
    ({"left": {"x": 0, "y": 1, "yaw": 0}}, r"wheels\.left: missing m_per_count"),
    ({"left": {"m_per_count": 1e-3, "x": 0}}, r"wheels\.left: give all of x, y, yaw"),
    ({"left": {"m_per_count": 1e-3, "z": 0}}, r"wheels\.left: unknown key\(s\) \['z'\]"),
    ({"left": {"m_per_count": 5.0}}, r"wheels\.left: m_per_count = 5.0 is not in metres per count"),
    (["left"], r"'wheels' must map wheel names"),
])
def test_calibration_wheels_bad_entries_name_the_wheel_and_key(tmp_path, wheels, msg):
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"m_per_count": 1e-3, "wheel": {"x": 0, "y": 0, "yaw": 0}, "wheels": wheels}))
    with pytest.raises(ValueError, match=str(f) + ": " + msg):
        Calibration.load(f)


def test_mean_wheel_is_exact_for_equal_scales_and_refuses_non_parallel_wheels():
    st = np.arange(5) * 10_000_000
    a, b = EncoderData(st, [0, 3, 7, 9, 20], name="l"), EncoderData(st, [0, 1, 2, 4, 9], name="r")
    enc, cal = mean_wheel([a, b], [WheelCalibration(1e-3, (0, 1, 0)), WheelCalibration(1e-3, (0, -1, 0))])
    assert enc.counts.tolist() == [0, 1024, 2304, 3328, 7424] and cal.T_gt_wheel == (0, 0, 0)   # 256 x the sum
    assert cal.m_per_count == 1e-3 / 512 and enc.unit == "1/512 x tick"
    assert mean_pose([(0, 1, 0.1), None]) is None
    with pytest.raises(ValueError, match="do not roll in parallel"):
        mean_pose([(0, 1, 0.0), (0, -1, 0.5)])


def test_drive_validates_its_wheels():
    st = np.arange(3) * 10_000_000
    imu = ImuData(st, np.zeros((3, 3)))
    e = [EncoderData(st, [0, 1, 2], name="l"), EncoderData(st, [0, 1, 2], name="r")]
    cal = Calibration(1e-3, (0, 0, 0), wheels={"l": WheelCalibration(1e-3)})
    with pytest.raises(ValueError, match=r"wheel\(s\) \['r'\] have no entry in calib.wheels"):
        Drive(e[0], imu, cal, encoders=e, og_wheels=("l",))
    d = Drive(e[0], imu, Calibration(1e-3, (0, 0, 0)))
    assert [w.name for w in d.wheels] == ["l"] and d.wheels[0].encoder is d.encoder


# ---- simulator ---------------------------------------------------------------------------------
def test_rear_left_of_a_two_wheel_car_is_the_one_wheel_encoder():
    """New random streams are appended: wheel 0 takes the one-wheel encoder's draws, and OG on it is
    bit for bit OG on the one-wheel drive (same route, IMU, GT)."""
    one = simulate("nominal", "suburbs", seed=3, duration_s=60)
    two = simulate("nominal", "suburbs", seed=3, duration_s=60,
                   wheels=WheelSetParams("rear_axle", og_wheel="rear_left"))
    rl = two.drive.wheels[0]
    assert rl.name == "rear_left" and np.array_equal(rl.encoder.counts, one.drive.encoder.counts)
    assert rl.m_per_count == one.drive.calib.m_per_count
    assert np.allclose(rl.T_gt_wheel, one.drive.calib.T_gt_wheel, atol=1e-12)
    assert np.array_equal(two.drive.imu.gyro, one.drive.imu.gyro)
    a, b = run_og(one.drive).trajectory.poses, run_og(two.drive).trajectory.poses
    assert np.abs(a - b).max() < 1e-9


def _lever_check(res, chi):
    """Per-wheel rolling / ground speeds against the body motion and the lever arm (ICR model)."""
    tr, geo = res.truth, res.config.wheels.geometry(res.config.vehicle)
    # V's body velocity and yaw rate from the GT frame's: v_V = v_A - w x r_A (r_A: A's origin in V)
    T_V_A = res.config.vehicle.T_V_A
    c, s = np.cos(T_V_A[2]), np.sin(T_V_A[2])
    vA = np.column_stack([c * tr.body_velocity[:, 0] - s * tr.body_velocity[:, 1],
                          s * tr.body_velocity[:, 0] + c * tr.body_velocity[:, 1]])       # in V's axes
    w = tr.yaw_rate
    vV = vA - w[:, None] * np.array([-T_V_A[1], T_V_A[0]])
    clean = tr.slip_kind == 0
    for name, x, y in geo:
        wt = tr.wheels[name]
        quiet = wt["slip_kind"] == 0
        assert np.allclose(wt["ground_speed"], vV[:, 0] - w * y, atol=1e-9)
        assert np.allclose(wt["slip_lat"], vV[:, 1] + w * x, atol=1e-9)
        assert np.allclose(wt["rolling_speed"][quiet & clean], (vV[:, 0] - w * chi * y)[quiet & clean], atol=1e-9)
    return geo


def test_diff_drive_wheels_roll_the_body_motion_plus_the_lever_arm(car):
    _lever_check(car, 1.0)
    tr = car.truth
    l, r = tr.wheels["rear_left"], tr.wheels["rear_right"]
    quiet = (l["slip_kind"] == 0) & (r["slip_kind"] == 0)
    # differential drive: (v_R - v_L) / B is the yaw rate, the mean the axle-centre speed; no sliding
    assert np.allclose(((r["rolling_speed"] - l["rolling_speed"]) / 1.6)[quiet], tr.yaw_rate[quiet], atol=1e-9)
    assert np.abs(l["slip_lat"]).max() < 1e-9


def test_skid_steer_turns_with_the_effective_track_and_slides_sideways(skid):
    geo = _lever_check(skid, 1.5)
    tr = skid.truth
    fl, rl, fr = tr.wheels["front_left"], tr.wheels["rear_left"], tr.wheels["front_right"]
    quiet = (fl["slip_kind"] == 0) & (fr["slip_kind"] == 0) & (tr.slip_kind == 0)
    B = 2 * geo[0][2]
    w_wheels = (fr["rolling_speed"] - fl["rolling_speed"]) / B          # geometric track: 1.5 x the yaw rate
    assert np.allclose(w_wheels[quiet], 1.5 * tr.yaw_rate[quiet], atol=1e-9)
    turning = np.abs(tr.yaw_rate) > 0.1
    assert np.abs(fl["slip_lat"][turning]).min() > 0.1 * geo[0][1]      # front wheels slide in every turn
    assert np.allclose(fl["slip_lat"], -rl["slip_lat"], atol=1e-9)      # front and rear slide opposite ways


def test_single_wheel_slip_touches_one_wheel_and_is_labelled(car, skid):
    for res in (car, skid):
        eps = [e for e in res.episodes if e["kind"] in ("ice", "inner_spin")]
        assert len(eps) >= 2
        t = (res.truth.stamps - res.truth.stamps[0]) * 1e-9
        for e in eps:
            inside = (t > e["t_start"] + 0.05) & (t < e["t_end"] - 0.05)
            kind = SLIP_KINDS.index("longitudinal" if e["kind"] == "ice" else "spin")
            for name, wt in res.truth.wheels.items():
                if name == e["wheel"]:
                    assert np.all(wt["slip_kind"][inside] == kind) and np.abs(wt["slip_long"][inside]).max() > 0.01
                else:
                    assert np.all(wt["slip_kind"][inside] == 0)
            assert np.all(res.truth.slip_kind[inside] == kind)           # the drive's label: any wheel
    assert any(e["kind"] == "inner_spin" for e in skid.episodes)


# ---- readers: Boreas-style folder --------------------------------------------------------------
def test_boreas_folder_with_wheels_csv_reads_back_equal(skid, tmp_path):
    seq = write_boreas(skid, tmp_path / "skid")
    assert not (seq / "applanix" / "dmi.csv").exists()
    d, s = open_drive(seq), skid.drive
    assert d.og_wheels == s.og_wheels and d.calib.wheels == s.calib.wheels
    for a, b in zip(s.wheels, d.wheels):
        assert a.name == b.name and np.array_equal(a.encoder.counts, b.encoder.counts)
        assert np.array_equal(a.encoder.stamps, b.encoder.stamps) and a.T_gt_wheel == b.T_gt_wheel
    assert np.array_equal(d.encoder.counts, s.encoder.counts) and d.calib.m_per_count == s.calib.m_per_count
    for name, wt in s.truth["wheels"].items():
        assert np.array_equal(d.truth["wheels"][name]["slip_kind"], wt["slip_kind"])
        assert np.allclose(d.truth["wheels"][name]["rolling_speed"], wt["rolling_speed"], rtol=1e-9, atol=1e-9)
    one = open_drive(seq, og_wheel="rear_left")
    assert one.encoder is one.encoders[1] and one.calib.T_gt_wheel == s.calib.wheels["rear_left"].T_gt_wheel


def test_three_d_drive_with_several_wheels_rolls_the_road_surface():
    flat = simulate("nominal", "suburbs", seed=8, duration_s=60, wheels=WheelSetParams("diff_drive"))
    hilly = simulate("nominal", "suburbs", seed=8, duration_s=60, preset="hilly", wheels=WheelSetParams("diff_drive"))
    for name in ("left", "right"):
        f, h = flat.truth.wheels[name]["distance"][-1], hilly.truth.wheels[name]["distance"][-1]
        assert np.isfinite(h) and h > f            # the 3-D path over hills is longer than its plan view
        assert abs(h / f - 1) < 0.01


def test_boreas_folder_wheel_errors(car, tmp_path):
    seq = write_boreas(car, tmp_path / "car")
    f = seq / "applanix" / "wheels.csv"
    text = f.read_text()
    with pytest.raises(InputError, match=r"wheels\.csv: og_wheel 'front': \['front'\] not among the wheels"):
        open_drive(seq, og_wheel="front")
    lines = text.splitlines()
    lines[7] = lines[7] + ".5"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"wheels\.csv: row 8: rear_right .* is not an integer count"):
        open_drive(seq)
    (seq / "applanix" / "dmi.csv").write_text("GPSTime,pulse_count\n")
    with pytest.raises(InputError, match="both applanix/dmi.csv and applanix/wheels.csv"):
        open_drive(seq)


# ---- readers: ROS bags -------------------------------------------------------------------------
@pytest.mark.parametrize("wheel, position", [("joint_state", "angle"), ("joint_state", "ticks"),
                                             ("joint_state", "speed"), ("can", "angle")])
def test_bag_with_several_wheels_reads_back_equal(short, tmp_path, wheel, position):
    p, cfg = write_bag(short, tmp_path / "car.bag", wheel=wheel, joint_position="angle" if position == "speed"
                       else position)
    d, s = open_drive(p, config=str(p.with_suffix(".yaml")), wheel_mode="speed" if position == "speed" else None), \
        short.drive
    assert d.og_wheels == s.og_wheels == ("rear_left", "rear_right")
    tol = 0.0 if position == "ticks" else 0.35 * 1e-6 + 0.5e-6          # 1e-6 rad x r / 1e-6 m count units
    for a, b in zip(s.wheels, d.wheels):
        assert a.name == b.name and np.array_equal(a.encoder.stamps, b.encoder.stamps) and a.T_gt_wheel == b.T_gt_wheel
        da = (a.encoder.counts - a.encoder.counts[0]) * a.m_per_count
        db = (b.encoder.counts - b.encoder.counts[0]) * b.m_per_count
        assert np.abs(da - db).max() <= tol + 1e-12
    mean = (d.encoder.counts - d.encoder.counts[0]) * d.calib.m_per_count
    sim = (s.encoder.counts - s.encoder.counts[0]) * s.calib.m_per_count       # the simulator's mean wheel
    assert np.abs(mean - sim).max() <= tol + s.calib.m_per_count + 1e-12      # + its rounding (m_0 / 512)
    if position == "ticks":
        assert np.array_equal(d.encoder.counts, s.encoder.counts) and d.calib.m_per_count == s.calib.m_per_count
    assert np.allclose(d.calib.T_gt_wheel, s.calib.T_gt_wheel, atol=1e-12)


def test_bag_array_wheels_need_names_and_signs_apply(short, tmp_path):
    p, cfg = write_bag(short, tmp_path / "can.bag", wheel="can", write_config=False)
    base = {k: v for k, v in cfg.items() if k not in ("wheels", "og_wheel")}
    with pytest.raises(InputError, match=r"topic /wheel_speeds .*2 elements\): name the wheels"):
        open_drive(p, config=base)
    with pytest.raises(InputError, match=r"topic /wheel_speeds \(wheel b\): the wheel travels .* sign: -1"):
        open_drive(p, config={**base, "wheels": [{"name": "a"}, {"name": "b", "sign": -1}]})
    d = open_drive(p, config=base, wheel_joint="a,b", og_wheel="b")
    assert d.og_wheels == ("b",) and d.wheels[0].T_gt_wheel is None
    with pytest.raises(InputError, match=r"wheels\[1\] \(b\): unknown key\(s\) \['radius_m'\]"):
        open_drive(p, config={**base, "wheels": [{"name": "a"}, {"name": "b", "radius_m": 0.3}]})


# ---- readers: CSV + column map -----------------------------------------------------------------
def test_nanosecond_stamps_take_the_fast_csv_path(tmp_path, monkeypatch):
    """19-digit ns stamps (truth.csv, users' logs) are parsed by the vectorised path, equal to the
    per-row one; from 9e18 on the precise path decides."""
    import ogfg.readers.csvtable as C
    f = tmp_path / "t.csv"
    st = 1630597331000000000 + np.arange(1000) * 5_000_017
    f.write_text("t_ns,v\n" + "".join(f"{t},{k * 0.5}\n" for k, t in enumerate(st)))
    fast = C.read_table(f, ["v"], stamp_column="t_ns", stamp_unit="ns")
    monkeypatch.setattr(C, "_fast_parse", lambda *a: (_ for _ in ()).throw(C._Refused()))
    slow = C.read_table(f, ["v"], stamp_column="t_ns", stamp_unit="ns")
    assert np.array_equal(fast.stamps, st) and np.array_equal(slow.stamps, st) and np.array_equal(fast["v"], slow["v"])
    monkeypatch.undo()
    buf = np.frombuffer(b"9300000000000000000", np.uint8)
    with pytest.raises(C._Refused):
        C._fast_stamps(buf, np.array([0]), np.array([19]), "ns")



def _csv_logs(folder, car):
    """The simulated car as a user's CSV logs: ticks per wheel (100 Hz), a yaw gyro in deg/s (200 Hz), GT."""
    d = car.drive
    folder.mkdir()
    with open(folder / "wheels.csv", "w") as f:
        f.write("t_ns,rl,rr\n")
        f.writelines(f"{t},{a},{b}\n" for t, a, b in zip(d.encoder.stamps, d.encoders[0].counts, d.encoders[1].counts))
    with open(folder / "imu.csv", "w") as f:
        f.write("t_ns,wz\n")
        f.writelines(f"{t},{float(np.degrees(w))!r}\n" for t, w in zip(d.imu.stamps, d.imu.gyro[:, 2]))
    g = d.gt
    with open(folder / "gt.csv", "w") as f:
        f.write("t_ns,x,y,yaw\n")
        f.writelines(f"{t},{float(p[0])!r},{float(p[1])!r},{float(p[2])!r}\n" for t, p in zip(g.stamps[::20], g.trajectory.poses[::20]))
    w = d.calib.wheels
    (folder / "ogfg_columns.yaml").write_text(f"""
time: t_ns
time_unit: ns
wheels:
  - {{name: rear_left, file: wheels.csv, ticks: rl, m_per_count: {w['rear_left'].m_per_count!r}, pose: {list(w['rear_left'].T_gt_wheel)}}}
  - {{name: rear_right, file: wheels.csv, ticks: rr, m_per_count: {w['rear_right'].m_per_count!r}, pose: {list(w['rear_right'].T_gt_wheel)}}}
imu: {{file: imu.csv, gyro_z: wz, gyro_unit: deg/s}}
gt: {{file: gt.csv, x: x, y: y, yaw: yaw}}
""")
    return folder


def test_csv_logs_with_a_column_map_read_back_and_og_matches(car, tmp_path):
    folder = _csv_logs(tmp_path / "logs", car)
    d, s = open_drive(folder), car.drive
    assert d.og_wheels == s.og_wheels and np.array_equal(d.encoder.counts, s.encoder.counts)
    assert d.calib.m_per_count == s.calib.m_per_count and np.allclose(d.calib.T_gt_wheel, s.calib.T_gt_wheel)
    assert np.allclose(d.imu.yaw_rate, s.imu.yaw_rate, rtol=1e-12, atol=1e-15)
    sim = dict(s.__dict__, imu=ImuData(s.imu.stamps, np.column_stack([0 * s.imu.yaw_rate] * 2 + [s.imu.yaw_rate])))
    a = run_og(Drive(**{k: sim[k] for k in ("encoder", "imu", "calib")})).trajectory.poses
    b = run_og(d).trajectory.poses
    assert np.abs(a - b).max() < 1e-9
    same = open_drive(folder / "wheels.csv", columns=folder / "ogfg_columns.yaml")
    assert np.array_equal(same.encoder.counts, d.encoder.counts)


@pytest.mark.parametrize("edit, msg", [
    (lambda f: f.with_name("ogfg_columns.yaml").write_text(f.with_name("ogfg_columns.yaml").read_text()
                                                           .replace("gyro_z: wz", "gyro_z: wz, gyro_scale: 2")),
     r"ogfg_columns\.yaml: imu: unknown key\(s\) \['gyro_scale'\]"),
    (lambda f: f.write_text(f.read_text().replace("t_ns,rl,rr", "t_ns,rl,rx")),
     r"wheels\.csv: row 1: missing column\(s\) \['rr'\]"),
    (lambda f: f.write_text("\n".join(L if i != 9 else L.rsplit(",", 1)[0] + ",nan"
                                      for i, L in enumerate(f.read_text().splitlines())) + "\n"),
     r"wheels\.csv: row 10: column 'rr' is nan"),
    (lambda f: f.write_text("\n".join(L if i != 4 else L + ".25" for i, L in enumerate(f.read_text().splitlines())) + "\n"),
     r"wheels\.csv: row 5: column 'rr' \(rear_right\): .* is not an integer tick count"),
    (lambda f: f.with_name("ogfg_columns.yaml").write_text(f.with_name("ogfg_columns.yaml").read_text()
                                                           .replace("ticks: rl,", "ticks: rl, sign: -1,")),
     r"wheels\.csv: rows 2-\d+: column 'rl' \(rear_left\): the wheel travels -\d+\.\d m \(backwards\); .*"
     r"flip its sign .* in ogfg_columns\.yaml wheels\[0\]"),
])
def test_csv_bad_input_names_file_row_and_column(car, tmp_path, edit, msg):
    folder = _csv_logs(tmp_path / "logs", car)
    edit(folder / "wheels.csv")
    with pytest.raises(InputError, match=msg):
        open_drive(folder)


def test_cli_og_on_multi_wheel_folder_and_csv(short, tmp_path):
    from ogfg.cli import main
    seq = write_boreas(short, tmp_path / "car")
    assert main(["-q", "og", str(seq), "--out", str(tmp_path / "o1"), "--no-plots"]) == 0
    assert main(["-q", "og", str(seq), "--og-wheel", "rear_left", "--out", str(tmp_path / "o2"), "--no-plots"]) == 0
    m1, m2 = (json.loads((tmp_path / o / "metrics.json").read_text()) for o in ("o1", "o2"))
    assert m1["t_err_percent"] != m2["t_err_percent"]
    logs = _csv_logs(tmp_path / "logs", short)
    assert main(["-q", "og", str(logs / "wheels.csv"), "--columns", str(logs / "ogfg_columns.yaml"),
                 "--out", str(tmp_path / "o3"), "--no-plots"]) == 0
    assert main(["-q", "og", str(logs / "wheels.csv"), "--out", str(tmp_path / "o4")]) == 2
    with pytest.raises(InputError, match=r"nomap\.yaml: column map not found"):
        open_drive(logs / "wheels.csv", columns=logs / "nomap.yaml")


# ---- the real Husky bag ------------------------------------------------------------------------
def test_real_husky_bag_og_unchanged_and_its_wheels(husky_bag):
    """The shared Husky bag carries the wheel odometry as nav_msgs/Odometry (no JointState): a one-wheel
    drive, OG 4.27 % / ATE 4.59 m as measured before the multi-wheel model; a JointState with several
    joints would be read as several wheels (skipped: the bag has none)."""
    from ogfg.pipeline import evaluate
    d = open_drive(husky_bag, wheel_topic="/husky_velocity_controller/odom", imu_up="y", gt_topic="/fix")
    assert d.encoders == () and d.og_wheels == () and [w.name for w in d.wheels] == ["wheel"]
    m = evaluate(d, run_og(d).trajectory)[3]
    assert m["t_err_percent"] == pytest.approx(4.2699, abs=5e-4) and m["ate_rmse_m"] == pytest.approx(4.5916, abs=5e-4)


def test_real_husky_bag_joint_states_become_wheels(husky_bag):
    from ogfg.readers.rosbag import bag_info
    joints = [t["topic"] for t in bag_info(husky_bag)["topics"] if t["type"] == "sensor_msgs/msg/JointState"]
    if not joints:
        pytest.skip("the shared Husky bag has no JointState topic (wheel odometry twist only)")
    d = open_drive(husky_bag, wheel_topic=joints[0], wheel_mode="angle", wheel_radius=0.165, imu_up="y")
    assert len(d.encoders) >= 2


def test_cli_smooth_and_calibrate_take_joint_state_bags_and_csv_logs(car, tmp_path):
    """Done-when of issue 10: ``ogfg smooth`` and ``ogfg calibrate`` on several wheels from a JointState
    bag and from CSV logs + column map: the wheels reach the smoother (a slip flag per wheel) and the
    calibration (one entry per wheel, scales near the truth; the CSV's GT has positions only: OG's
    wheel from positions, the wheels following it)."""
    import csv

    import yaml

    from ogfg.cli import main
    p, _ = write_bag(car, tmp_path / "car.bag", wheel="joint_state", joint_position="ticks")
    logs = _csv_logs(tmp_path / "logs", car)
    truth = car.drive.calib.wheels
    for name, src, extra in (("bag", p, ["--config", str(p.with_suffix(".yaml"))]),
                             ("csv", logs / "wheels.csv", ["--columns", str(logs / "ogfg_columns.yaml")])):
        out = tmp_path / f"smooth_{name}"
        assert main(["-q", "smooth", str(src), *extra, "--out", str(out), "--no-plots"]) == 0, name
        header = set(next(csv.reader(open(out / "slip.csv"))))
        assert {"flag_rear_left", "flag_rear_right"} <= header, name
        # a slip state per wheel where the accelerometer says which one slips (the bag has one, the CSV not)
        assert ("slip_rear_left_mps" in header) == (name == "bag"), (name, header)
        cal = tmp_path / f"calib_{name}.yaml"
        assert main(["-q", "calibrate", str(src), *extra, "--out", str(cal), "--n-boot", "10"]) == 0, name
        got = yaml.safe_load(cal.read_text())["wheels"]            # {name: {m_per_count, T_gt_wheel}}
        assert set(got) == {"rear_left", "rear_right"}, (name, got)
        for wn, entry in got.items():
            assert abs(entry["m_per_count"] / truth[wn].m_per_count - 1) < 2e-3, (name, wn, entry)
