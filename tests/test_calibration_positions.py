"""Wheel calibration from GT positions only (ogfg.calibration_positions, ``ogfg calibrate`` on
bags with NavSatFix GT and with ``--method positions``): recovery of the scale and the lever arm
within the reported std on simulated drives with white fix noise, the model's Jacobian, the
one-step bootstrap against full re-solves, a simulated ROS bag with NavSatFix GT through the CLI,
the real Husky bag, and bad input."""
import dataclasses

import numpy as np
import pytest
import yaml

from ogfg import calibration_positions as CP
from ogfg.calibration_positions import calibrate_positions
from ogfg.cli import main
from ogfg.drive import BOREAS_M_PER_COUNT, Calibration, GroundTruth
from ogfg.errors import InputError
from ogfg.sim import APPLANIX_GT_NOISE, EncoderParams, simulate, simulate_to_folder
from ogfg.trajectory import Trajectory

VEHICLE_MPC = BOREAS_M_PER_COUNT * (1 + 0.0013)


def position_only(res, sigma_m, rate_hz=1.0, seed=0):
    """The simulated drive with its GT replaced by fixes of the GT-frame origin at ``rate_hz``
    with white noise ``sigma_m`` per axis (no velocity, no heading), as a NavSatFix bag reads."""
    d = res.drive
    g = d.gt.trajectory
    idx = np.arange(0, len(g), int(round(200 / rate_hz)))
    xy = g.xy[idx] + sigma_m * np.random.default_rng(seed).standard_normal((len(idx), 2))
    gt = GroundTruth(Trajectory(g.stamps[idx], np.column_stack([xy, np.zeros(len(idx))]), frame="gps", world="enu"),
                     source=f"simulated fixes, {sigma_m} m white noise")
    return dataclasses.replace(d, gt=gt, gt_radar=None, meta={**d.meta, "gt_position_only": True})


def antenna_in_wheel(calib: Calibration) -> np.ndarray:
    """The GT origin in the wheel frame: what positions observe, whatever the held yaw."""
    x, y, yaw = calib.T_gt_wheel
    c, s = np.cos(yaw), np.sin(yaw)
    return -np.array([c * x + s * y, -s * x + c * y])


def errors_over_std(res: CP.PositionCalibrationResult, truth: Calibration) -> dict:
    c = res.calibration
    e_lever = antenna_in_wheel(c) - antenna_in_wheel(truth)
    # the lever arm's std in the wheel frame: rotate the reported GT-frame std (axes differ by yaw)
    yaw = c.T_gt_wheel[2]
    sx, sy = res.std["x"], res.std["y"]
    s_wheel = np.sqrt([(np.cos(yaw) * sx) ** 2 + (np.sin(yaw) * sy) ** 2, (np.sin(yaw) * sx) ** 2 + (np.cos(yaw) * sy) ** 2])
    return {"scale": (c.m_per_count / truth.m_per_count - 1) / (res.std["m_per_count"] / c.m_per_count),
            "lever_fwd": e_lever[0] / s_wheel[0], "lever_lat": e_lever[1] / s_wheel[1],
            "scale_percent": 100 * (c.m_per_count / truth.m_per_count - 1),
            "scale_std_percent": 100 * res.std["m_per_count"] / c.m_per_count,
            "lever_cm": 100 * float(np.hypot(*e_lever)), "lever_std_cm": 100 * float(np.hypot(*s_wheel))}


@pytest.fixture(scope="module")
def drives():
    """Three 900 s nominal suburbs drives of one vehicle (true scale 0.13 % above the Boreas
    default, wheel yaw 1.7 deg off it), with 0.5, 1 and 2 m fixes at 1 Hz."""
    out = []
    for seed, sigma in ((41, 0.5), (42, 1.0), (43, 2.0)):
        res = simulate("nominal", "suburbs", seed, duration_s=900, gt_noise=APPLANIX_GT_NOISE,
                       encoder=EncoderParams(m_per_count=VEHICLE_MPC))
        out.append((res, position_only(res, sigma, 1.0, seed), sigma))
    return out


def _start(truth):
    """Boreas default scale, lever arm 0, the true yaw (held: positions cannot see it)."""
    return Calibration(BOREAS_M_PER_COUNT, (0.0, 0.0, truth.T_gt_wheel[2]))


def test_recovers_scale_and_lever_arm_within_two_sigma(drives):
    for res, d, sigma in drives:
        truth = res.truth.calib
        r = calibrate_positions([d], initial=_start(truth))
        z = errors_over_std(r, truth)
        print(f"\n{sigma} m fixes: scale {z['scale_percent']:+.4f} % (std {z['scale_std_percent']:.4f} %), lever "
              f"{z['lever_cm']:.1f} cm (std {z['lever_std_cm']:.1f} cm), gyro scale {100 * r.gyro_scale:+.3f} % "
              f"+- {100 * r.gyro_scale_std:.3f} %, fix sigma {r.residual_sigma:.2f} m, {r.n_segments} segments")
        assert abs(z["scale"]) < 2 and abs(z["lever_fwd"]) < 2 and abs(z["lever_lat"]) < 2, z
        assert r.residual_sigma == pytest.approx(sigma, rel=0.15)          # the fixes' noise level, found
        assert r.f_scale == pytest.approx(3 * r.residual_sigma)
        # 7 km of 1 Hz fixes pin the scale to a few 0.01 % (per metre of noise) and the lever arm to
        # 1-2 dm (the cornering compliance, fitted as a nuisance, trades with the forward lever arm)
        assert z["scale_std_percent"] < 0.03 + 0.02 * sigma and z["lever_std_cm"] < 15 + 5 * sigma
        assert abs(r.gyro_scale) < 2.5 * r.gyro_scale_std + 1e-4          # the simulated gyro has no scale error
        assert r.calibration.T_gt_wheel[2] == truth.T_gt_wheel[2]          # the yaw is held, not estimated
        # rigid tyres: the compliance is held at its bound or insignificant, and rigid tyres are written
        assert r.calibration.rear_compliance == 0.0
        if r.compliance:
            assert abs(r.compliance) < 2 * r.compliance_std and "not significant" in r.summary()
        assert all(1.1 < r.inflation[k] < 2.0 for k in ("m_per_count", "x", "y")) and r.std["m_per_count"] > 0


def test_pooled_drives_tighten_the_std(drives):
    truth = drives[0][0].truth.calib
    singles = [calibrate_positions([d], initial=_start(truth)) for _, d, _ in drives]
    both = calibrate_positions([d for _, d, _ in drives], initial=_start(truth))
    assert both.n_segments == sum(s.n_segments for s in singles)
    assert both.std["m_per_count"] < min(s.std["m_per_count"] for s in singles)
    z = errors_over_std(both, truth)
    assert abs(z["scale"]) < 2 and abs(z["lever_fwd"]) < 2 and abs(z["lever_lat"]) < 2, z
    assert [p["sequence"] for p in both.per_drive] == [d.sequence for _, d, _ in drives]


def test_noise_free_positions_give_the_truth():
    res = simulate("nominal", "suburbs", 5, duration_s=600)
    truth = res.truth.calib
    r = calibrate_positions([position_only(res, 0.0, 5.0)], initial=_start(truth), std_method="formal")
    z = errors_over_std(r, truth)
    assert abs(z["scale_percent"]) < 0.002 and z["lever_cm"] < 1.0, z
    assert r.residual_rms < 0.02
    assert r.std_method.startswith("formal")


def test_cornering_compliance_is_not_taken_for_a_forward_lever_arm():
    """A rear axle that slides out of turns (0.45 deg per m/s^2) moves the wheel sideways by
    C u^2 omega, which a rigid model can only explain by a forward lever arm C E[u^2]: fitted as a
    nuisance (default) the lever arm stays within cm of the truth on noise-free fixes."""
    from ogfg.sim.vehicle import VehicleParams
    res = simulate("nominal", "suburbs", 5, duration_s=600, vehicle=VehicleParams(rear_compliance=np.radians(0.45)))
    truth = res.truth.calib
    d = position_only(res, 0.0, 5.0)
    fitted = calibrate_positions([d], initial=_start(truth), std_method="formal")
    rigid = calibrate_positions([d], initial=_start(truth), std_method="formal", fit_compliance=False)
    zf, zr = errors_over_std(fitted, truth), errors_over_std(rigid, truth)
    print(f"\ncompliance fitted: lever {zf['lever_cm']:.1f} cm, C {np.degrees(fitted.compliance):+.3f} deg per m/s^2; "
          f"rigid: lever {zr['lever_cm']:.1f} cm")
    assert zf["lever_cm"] < 4.0 and zr["lever_cm"] > 15.0
    assert -0.55 < np.degrees(fitted.compliance) < -0.3 and rigid.compliance is None
    assert fitted.residual_rms < 0.5 * rigid.residual_rms
    assert "cornering compliance" in fitted.summary()


def test_robust_loss_ignores_gnss_outliers(drives):
    res, d, _ = drives[1]
    truth = res.truth.calib
    g = d.gt.trajectory
    xy = g.xy.copy()
    rng = np.random.default_rng(7)
    bad = rng.random(len(xy)) < 0.05                          # 5 % multipath jumps of 10-30 m
    xy[bad] += rng.uniform(10, 30, (bad.sum(), 1)) * rng.standard_normal((bad.sum(), 2))
    d_bad = dataclasses.replace(d, gt=GroundTruth(Trajectory(g.stamps, np.column_stack([xy, g.theta]))))
    robust = calibrate_positions([d_bad], initial=_start(truth))
    plain = calibrate_positions([d_bad], initial=_start(truth), loss="linear")
    zr, zp = errors_over_std(robust, truth), errors_over_std(plain, truth)
    print(f"\noutliers: cauchy scale {zr['scale_percent']:+.4f} % lever {zr['lever_cm']:.1f} cm; "
          f"linear {zp['scale_percent']:+.4f} % lever {zp['lever_cm']:.1f} cm")
    assert abs(zr["scale"]) < 2 and zr["lever_cm"] < 30
    assert 0.9 < robust.inlier_fraction < 0.97
    assert zp["lever_cm"] > 2 * zr["lever_cm"] or abs(zp["scale_percent"]) > 2 * abs(zr["scale_percent"])


def test_segments_with_wheel_slip_are_named_and_left_out():
    """Drifts: OG's shape over a segment breaks where the wheel slides, and the fixes say so. The
    segments whose residuals exceed 1.5x the cleanest quarter's are named (by default kept, "biased");
    left out on request, the scale comes from the slip-free ones (measured: 0.25 % -> 0.05 % off).
    Nominal drives have none."""
    res = simulate("drift", "suburbs", 2, duration_s=600, preset="realistic")
    d = position_only(res, 1.0, 1.0, 2)
    truth = res.truth.calib
    m_ref = res.horizontal_m_per_count()              # slides are not rolled distance
    kept = calibrate_positions([d], initial=_start(truth))                  # the default: named, kept
    dropped = calibrate_positions([d], initial=_start(truth), drop_inconsistent=True)
    e_kept, e_drop = (100 * abs(r.calibration.m_per_count / m_ref - 1) for r in (kept, dropped))
    print(f"\ndrift drive: scale error kept {e_kept:.3f} %, left out {e_drop:.3f} % "
          f"({dropped.segments_left_out} of {kept.n_segments} segments)")
    msg = [w for w in dropped.warnings if "do not follow OG" in w]
    assert len(msg) == 1 and "left out of the fit" in msg[0] and "sim-drift" in msg[0] and " s (" in msg[0]
    assert any("they are kept, so the result is biased" in w for w in kept.warnings) and kept.segments_left_out == 0
    assert 2 <= dropped.segments_left_out <= kept.n_segments - CP.MIN_SEGMENTS
    assert dropped.n_segments == kept.n_segments - dropped.segments_left_out
    assert e_drop < 0.1 and e_drop < 0.5 * e_kept
    assert e_drop < 2 * 100 * dropped.std["m_per_count"] / dropped.calibration.m_per_count
    assert "do not follow OG" in dropped.summary()
    nominal = simulate("nominal", "suburbs", 2, duration_s=600, preset="realistic")
    rn = calibrate_positions([position_only(nominal, 1.0, 1.0, 2)], initial=_start(nominal.truth.calib),
                             drop_inconsistent=True)
    assert rn.segments_left_out == 0 and not any("do not follow OG" in w for w in rn.warnings)


def test_gnss_noise_that_changes_within_a_recording_is_named_too():
    """The slip check assumes one noise level per recording. Where the fixes turn noisy (1 m fixes,
    then 3 m ones: an urban canyon) on a slip-free drive, those segments are named as well -- the
    warning says "or GNSS jumps" -- and leaving them out keeps the scale (less data, not a bias)."""
    res = simulate("nominal", "suburbs", 3, duration_s=600, preset="realistic")
    d = position_only(res, 1.0, 1.0, 3)
    g = d.gt.trajectory
    late = g.stamps > g.stamps[0] + 300_000_000_000
    xy = g.xy + np.where(late[:, None], 2.0, 0.0) * np.random.default_rng(5).standard_normal(g.xy.shape)
    noisy = dataclasses.replace(d, gt=GroundTruth(Trajectory(g.stamps, np.column_stack([xy, g.theta]))))
    truth = res.truth.calib
    kept = calibrate_positions([noisy], initial=_start(truth))
    dropped = calibrate_positions([noisy], initial=_start(truth), drop_inconsistent=True)
    msg = next(w for w in kept.warnings if "do not follow OG" in w)
    assert "GNSS jumps" in msg and dropped.segments_left_out >= 3
    assert kept.segments_named <= 6 and msg.startswith(f"{kept.segments_named} of ")   # the noisy half, not the clean one
    m_ref = res.horizontal_m_per_count()
    for r in (kept, dropped):
        e = r.calibration.m_per_count / m_ref - 1
        assert abs(e) < 2 * r.std["m_per_count"] / r.calibration.m_per_count + 1e-4


def test_keep_segments_of_all_is_the_same_problem(drives):
    _, d, _ = drives[0]
    data, _, _ = CP.position_data([d], BOREAS_M_PER_COUNT, d.calib.T_gt_wheel[2], 60.0)
    sub = CP.keep_segments(data, np.ones(data.n_segments, bool))
    g = np.array([1.0, 0.1, -0.2, 0.0, 0.0])
    r_full = CP.model(data, g, CP._init_locals(data, g), jac=False)
    assert np.allclose(CP.model(sub, g, CP._init_locals(sub, g), jac=False), r_full)
    half = np.arange(data.n_segments) % 2 == 0
    sh = CP.keep_segments(data, half)
    assert sh.n_segments == half.sum() and len(sh.fix_xy) == int(np.isin(data.fix_seg, np.flatnonzero(half)).sum())
    r_half = CP.model(sh, g, CP._init_locals(sh, g), jac=False)
    assert np.allclose(r_half, r_full[np.isin(data.fix_seg, np.flatnonzero(half))])


def test_model_jacobian_matches_finite_differences(drives):
    _, d, _ = drives[0]
    data, _, _ = CP.position_data([d], BOREAS_M_PER_COUNT, d.calib.T_gt_wheel[2], 60.0)
    g = np.array([1.001, -0.8, -0.4, 2e-3, -6e-3])
    L = CP._init_locals(data, g)
    L[:, 3] = 3e-4
    r, Jg, Jl = CP.model(data, g, L)
    assert np.any(np.abs(Jg[:, :, 4]) > 1.0)               # the compliance moves the fixes (m per rad/(m/s^2))
    for i, h in enumerate((1e-7, 1e-6, 1e-6, 1e-7, 1e-7)):
        gp = g.copy()
        gp[i] += h
        num = (CP.model(data, gp, L, jac=False) - r) / h
        assert np.max(np.abs(num - Jg[:, :, i])) < 1e-4 * max(1.0, np.max(np.abs(Jg[:, :, i]))), i
    for i, h in enumerate((1e-7, 1e-6, 1e-6, 1e-9)):
        Lp = L.copy()
        Lp[:, i] += h
        num = (CP.model(data, g, Lp, jac=False) - r) / h
        assert np.max(np.abs(num - Jl[:, :, i])) < 1e-4 * max(1.0, np.max(np.abs(Jl[:, :, i]))), i


def test_one_step_bootstrap_equals_full_refits(drives):
    """Each bootstrap replicate is one Newton step with the robust cost's own Hessian: it matches
    re-solving the resampled segments with the full IRLS to < 2 % of the replicates' spread."""
    res, d, _ = drives[1]
    r = calibrate_positions([d], initial=_start(res.truth.calib), n_boot=6, seed=3)
    data, _, _ = CP.position_data([d], BOREAS_M_PER_COUNT, d.calib.T_gt_wheel[2], r.segment_s)
    g = np.array([r.calibration.m_per_count / BOREAS_M_PER_COUNT, *r.calibration.T_gt_wheel[:2], r.gyro_scale,
                  r.compliance or 0.0])
    L = CP._init_locals(data, g)
    g, L, _ = CP.solve(data, g, L, "cauchy", r.f_scale)
    reps, M = CP.bootstrap_replicates(data, g, L, "cauchy", r.f_scale, n_boot=6, seed=3)
    spread = np.std(reps, axis=0)
    for b in range(3):
        full, _, ok = CP.solve(data, g, L, "cauchy", r.f_scale, seg_w=M[b])
        assert ok and np.all(np.abs(full - reps[b]) < 0.02 * spread), (full - reps[b]) / spread


def test_bad_input(drives):
    res, d, _ = drives[0]
    with pytest.raises(InputError, match="positions"):
        calibrate_positions([dataclasses.replace(d, gt=None)])
    with pytest.raises(InputError, match="overlap"):
        calibrate_positions([d], segment_s=2000)
    short = simulate("nominal", "suburbs", 3, duration_s=100)
    with pytest.raises(InputError, match="usable segment"):
        calibrate_positions([position_only(short, 1.0)], segment_s=40)
    with pytest.raises(InputError, match="units"):
        other = dataclasses.replace(d, encoder=dataclasses.replace(d.encoder, unit="1e-06 m"), sequence="bag")
        calibrate_positions([d, other])
    with pytest.raises(InputError, match="segment length"):
        calibrate_positions([d], segment_s=1)


# -- CLI: Boreas folders with --method positions, simulated bags with NavSatFix GT ------------------

def test_cli_boreas_folder_from_positions(tmp_path, capsys):
    seq = simulate_to_folder("nominal", "suburbs", 61, out=tmp_path / "sim-61", duration_s=600,
                             gt_noise=APPLANIX_GT_NOISE, encoder=EncoderParams(m_per_count=VEHICLE_MPC))
    out = tmp_path / "c.yaml"
    assert main(["-q", "calibrate", str(seq), "--out", str(out), "--method", "positions"]) == 0
    text = capsys.readouterr().out
    assert "from GT positions" in text and "not observable" in text and "vs truth" in text
    c = Calibration.load(out)
    truth = Calibration.load(seq / "calib" / "ogfg_calib.yaml")
    fit = yaml.safe_load(out.read_text())["fit"]
    assert fit["method"].startswith("positions") and set(c.std) == {"m_per_count", "x", "y"}
    assert c.T_gt_wheel[2] == pytest.approx(np.pi / 2)                 # the Boreas default yaw, held
    # the Applanix GT positions are cm-level: the scale to ~0.01 %, the wheel-frame lever arm to cm
    assert abs(c.m_per_count / truth.m_per_count - 1) < 2 * c.std["m_per_count"] / c.m_per_count + 1e-5
    assert np.linalg.norm(antenna_in_wheel(c) - antenna_in_wheel(truth)) < 0.05
    # the velocity method stays the default when the GT has velocities
    assert main(["-q", "calibrate", str(seq), "--out", str(tmp_path / "v.yaml"), "--n-boot", "20"]) == 0
    assert "method" not in yaml.safe_load((tmp_path / "v.yaml").read_text())["fit"]


def test_cli_names_slipping_segments_and_drops_them_on_request(tmp_path, capsys):
    seq = simulate_to_folder("drift", "suburbs", 2, out=tmp_path / "sim-drift", duration_s=400, preset="realistic")
    for extra, name in (([], "kept.yaml"), (["--drop-slipping-segments"], "dropped.yaml")):
        assert main(["-q", "calibrate", str(seq), "--out", str(tmp_path / name), "--method", "positions",
                     "--n-boot", "20", *extra]) == 0
        err = capsys.readouterr().err
        assert "do not follow OG" in err and "sim-drift" in err
        fit = yaml.safe_load((tmp_path / name).read_text())["fit"]
        assert any("do not follow OG" in w for w in fit["warnings"])
        if extra:
            assert "left out of the fit" in err and fit["segments_left_out"] >= 1
        else:
            assert "--drop-slipping-segments" in err and fit["segments_left_out"] == 0


def _enu_to_geodetic(enu, origin):
    """Inverse of ``geodetic_to_enu`` by Newton iterations (sub-mm)."""
    from ogfg.readers.rosbag import geodetic_to_enu
    lat0, lon0, alt0 = origin
    lat = lat0 + enu[:, 1] / 6.371e6 * 180 / np.pi
    lon = lon0 + enu[:, 0] / (6.371e6 * np.cos(np.radians(lat0))) * 180 / np.pi
    alt = alt0 + enu[:, 2]
    for _ in range(5):
        e = enu - geodetic_to_enu(lat, lon, alt, origin)
        lat = lat + e[:, 1] / 6.371e6 * 180 / np.pi
        lon = lon + e[:, 0] / (6.371e6 * np.cos(np.radians(lat))) * 180 / np.pi
        alt = alt + e[:, 2]
    return lat, lon, alt


def write_fix_bag(res, path, sigma_m, rate_hz=2.0, seed=0, wheel="odometry"):
    """A ROS1 bag of the simulated drive whose GT is sensor_msgs/NavSatFix (the GT-frame origin at
    ``rate_hz`` with ``sigma_m`` white noise, origin near Toronto): ``ogfg.sim.write_bag``'s wheel and
    IMU messages are copied, its Odometry GT replaced. Returns the reader options."""
    from rosbags.rosbag1 import Reader, Writer

    from ogfg.sim.bag_writer import typestore, write_bag
    tmp, cfg = write_bag(res, path.with_name(path.stem + "_odom.bag"), wheel=wheel, write_config=False)
    ts = typestore(1)
    T = ts.types
    g = res.drive.gt.trajectory
    idx = np.arange(0, len(g), int(round(200 / rate_hz)))
    xy = g.xy[idx] + sigma_m * np.random.default_rng(seed).standard_normal((len(idx), 2))
    origin = (43.78, -79.47, 150.0)
    lat, lon, alt = _enu_to_geodetic(np.column_stack([xy, np.zeros(len(idx))]), origin)

    def fix(k):
        st = int(g.stamps[idx[k]])
        h = T["std_msgs/msg/Header"](seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=st // 10 ** 9, nanosec=st % 10 ** 9),
                                     frame_id="gps")
        return T["sensor_msgs/msg/NavSatFix"](header=h, status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                                              latitude=float(lat[k]), longitude=float(lon[k]), altitude=float(alt[k]),
                                              position_covariance=np.zeros(9), position_covariance_type=0)
    msgs = []
    with Reader(tmp) as r:
        conns = [c for c in r.connections if c.topic != cfg["gt_topic"]]
        for c, t, raw in r.messages(connections=conns):
            msgs.append((int(t), c.topic, c.msgtype, raw))
    msgs += [(int(g.stamps[i]) + 2_000_000, "/fix", "sensor_msgs/msg/NavSatFix", k) for k, i in enumerate(idx)]
    msgs.sort(key=lambda m: m[0])
    with Writer(path) as w:
        out = {}
        for t, topic, typ, raw in msgs:
            if topic not in out:
                out[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(out[topic], t, raw if topic != "/fix" else ts.serialize_ros1(fix(raw), typ))
    tmp.unlink()
    return {"wheel_topic": cfg["wheel_topic"], "imu_topic": cfg["imu_topic"], "imu_up": cfg["imu_up"], "gt_topic": "/fix"}


@pytest.fixture(scope="module")
def fix_bag(tmp_path_factory):
    res = simulate("nominal", "suburbs", 71, duration_s=600, gt_noise=APPLANIX_GT_NOISE)
    path = tmp_path_factory.mktemp("fixbag") / "sim_fix.bag"
    opts = write_fix_bag(res, path, sigma_m=1.0)
    return res, path, opts


def _bag_args(opts):
    return ["--wheel-topic", opts["wheel_topic"], "--imu-up", opts["imu_up"], "--gt-topic", opts["gt_topic"]]


def test_cli_bag_with_navsatfix_gt(fix_bag, tmp_path, capsys):
    """A wheel-odometry twist bag (count unit 1e-6 m) whose GPS fixes sit at the Applanix origin:
    the scale, the GT origin in the wheel frame, and the calibration feeds ``ogfg og``."""
    res, path, opts = fix_bag
    truth = res.truth.calib
    out = tmp_path / "c.yaml"
    cfg = tmp_path / "scaled.yaml"
    cfg.write_text("wheel_scale: 1.01\n")                  # the bag's wheel odometry reads 1 % long
    assert main(["-q", "calibrate", str(path), "--out", str(out), "--config", str(cfg), *_bag_args(opts)]) == 0
    text = capsys.readouterr().out
    assert "from GT positions" in text
    c = Calibration.load(out)
    scale = c.m_per_count / 1e-6                           # counts of 1e-6 m: the true m_per_count is 1e-6
    sd = c.std["m_per_count"] / 1e-6
    fit = yaml.safe_load(out.read_text())["fit"]
    print(f"\nbag: m_per_count {scale:.5f}e-6 +- {sd:.5f}e-6 (true 1e-6, start {fit['initial']['m_per_count']:.4g});"
          f" wheel in the GT frame {c.T_gt_wheel}")
    assert fit["initial"]["m_per_count"] == pytest.approx(1.01e-6)
    assert abs(scale - 1) < 2 * sd and sd < 0.001
    assert c.T_gt_wheel[2] == 0.0                          # GT frame = antenna, axes parallel to the wheel
    # the wheel in the GT frame (axes of the wheel) = minus the antenna in the wheel frame
    lever = -antenna_in_wheel(truth)
    assert np.all(np.abs(np.array(c.T_gt_wheel[:2]) - lever) < 2 * np.array([c.std["x"], c.std["y"]]) + 0.02)
    # OG with the calibration: reads the m_per_count in the 1e-6 m count unit
    assert main(["-q", "og", str(path), "--out", str(tmp_path / "og"), "--calib", str(out), "--no-plots",
                 *_bag_args(opts)]) == 0
    assert main(["-q", "og", str(path), "--out", str(tmp_path / "og0"), "--no-plots", "--config", str(cfg),
                 *_bag_args(opts)]) == 0
    import json
    ate = [json.loads((tmp_path / f / "metrics.json").read_text())["ate_rmse_m"] for f in ("og", "og0")]
    assert ate[0] < 0.5 * ate[1]                            # 1 % scale error removed


def test_cli_calibrate_errors(fix_bag, tmp_path, capsys):
    res, path, opts = fix_bag
    out = str(tmp_path / "c.yaml")
    assert main(["-q", "calibrate", str(path), "--out", out, "--method", "velocity", *_bag_args(opts)]) == 2
    assert "positions only" in capsys.readouterr().err
    assert main(["-q", "calibrate", str(path), "--out", out, "--wheel-topic", opts["wheel_topic"],
                 "--imu-up", opts["imu_up"]]) == 2
    err = capsys.readouterr().err
    assert "no ground truth" in err and "--gt-topic" in err and str(path) in err
    seq = simulate_to_folder("nominal", "suburbs", 3, out=tmp_path / "sim", duration_s=100)
    assert main(["-q", "calibrate", str(seq), str(path), "--out", out, *_bag_args(opts)]) == 2
    assert "cannot share" in capsys.readouterr().err
    assert main(["-q", "calibrate", str(path), "--out", out, "--segment", "400", *_bag_args(opts)]) == 2
    assert "usable segment" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()


def test_real_husky_bag(husky_bag, tmp_path, capsys):
    """The real Husky bag (skid-steer, ~1 m non-RTK GPS, 395 s, 359 m): the calibration runs, says
    how little 6 minutes of 1 m fixes at 1 m/s determine, and OG with it fits the GPS better."""
    import json
    args = ["--wheel-topic", "/husky_velocity_controller/odom", "--imu-up", "y", "--gt-topic", "/fix"]
    out = tmp_path / "husky.yaml"
    assert main(["-q", "calibrate", str(husky_bag), "--out", str(out), *args]) == 0
    print("\n" + capsys.readouterr().out)
    c = Calibration.load(out)
    fit = yaml.safe_load(out.read_text())["fit"]
    assert 0.8 < c.m_per_count / 1e-6 < 1.2 and fit["n_segments"] >= 8
    # segments disagree far more than white noise would say: the bootstrap std >> the formal one
    assert c.std["m_per_count"] > 3 * fit["std_formal"]["m_per_count"]
    assert 0.5 < fit["residual_sigma_m"] < 2.0
    # a skid-steer slides in its turns: the segments with them do not follow OG, and the user is told
    assert any("do not follow OG" in w and "they are kept" in w for w in fit["warnings"])
    ate = []
    for name, extra in (("with", ["--calib", str(out)]), ("without", [])):
        assert main(["-q", "og", str(husky_bag), "--out", str(tmp_path / name), "--no-plots", *args, *extra]) == 0
        ate.append(json.loads((tmp_path / name / "metrics.json").read_text())["ate_rmse_m"])
    print(f"OG ATE vs GPS: {ate[0]:.2f} m with the fitted calibration, {ate[1]:.2f} m without")
    assert ate[0] < ate[1]
