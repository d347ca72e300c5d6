"""``simulate(...)``: route -> slip scenario -> kinematics -> sensors -> an in-memory :class:`Drive`.

Deterministic from ``seed``: independent numpy Generators (``SeedSequence(seed).spawn``) for the
route, the slip episodes, the IMU, the encoder, the pose stamps, the GT noise, the terrain, the IMU
scale / misalignment errors, the vibration, the extra wheels' encoders and the single-wheel slip, so changing one model does not reshuffle the others'
random numbers (the later streams are spawned after the older ones: the defaults draw exactly what
they drew before those options existed).

Flat by default: planar kinematics, a z-axis gyro and a planar accelerometer. ``terrain`` and / or
``suspension`` make the drive 3-D (:mod:`.terrain`, :func:`.vehicle.tilted_motion`): the GT pose has
altitude, roll and pitch, the gyro measures the 3-axis body rate, the accelerometer the 3-D
specific force, the wheel rolls the 3-D path. ``Drive.gt`` is then the planar projection exactly as
the Boreas reader computes it from the written files (x, y, the yaw of the GT frame's projected x
axis, the first two components of ``C_enu_gt^T v``, the body-z rate).

Time base: the 200 Hz grid ``t0_ns + k * 5 ms`` (GT and IMU stamps; the IMU stamps plus
``ImuParams.time_offset_s``). The encoder (~100 Hz, jittered), radar (4 Hz) and lidar (10 Hz)
stamps lie between grid points; their values come from cubic Hermite interpolation of the grid with
the exact derivatives (distance with the rolling speed, position with the velocity, heading with
the yaw rate), i.e. O(dt^4) errors.

Several encoder wheels: ``SimConfig.wheels`` (:class:`.vehicle.WheelSetParams`: a car's rear axle,
a differential drive, a skid-steer; single-wheel slip :func:`.scenarios.wheel_slip`). Every wheel
counts on the common encoder stamps (``Drive.encoders``, true scales and poses in
``Calibration.wheels``), ``Drive.encoder`` is OG's wheel (``og_wheel``: one of them or their mean,
:func:`ogfg.drive.mean_wheel`), ``Truth.wheels`` the per-wheel labels; the one-wheel truth fields
describe OG's wheel, ``slip_kind`` the most severe over all wheels.

Presets: :meth:`SimConfig.preset` / ``simulate(..., preset=NAME)`` (:mod:`.presets`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from factors import se2

from ..drive import Calibration, Drive, EncoderData, GroundTruth, ImuData, WheelCalibration, mean_wheel
from ..readers.boreas_poses import planar_extrinsic
from ..trajectory import Trajectory
from . import routes as routes_mod
from .scenarios import (DriftParams, LockParams, Slip, SnowParams, SpinParams, WheelSlipParams, make_slip,
                        most_severe, wheel_slip)
from .sensors import (COUNTER_MODULUS, G0, EncoderParams, GtNoiseParams, ImuParams, encoder_counts, gt_noise,
                      imu_measurements, jittered_stamps, true_m_per_count)
from .terrain import SuspensionParams, TerrainParams, body_tilt, road_profile
from .vehicle import (Frame3D, PathState, VehicleParams, WheelSetParams, cumtrapz, flat_frame, gt_rotation,
                      kinematics, path_state, rpy_matrix, tilted_motion, wheel_motion)


def _yaw4(yaw, t=(0.0, 0.0, 0.0)):
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = t
    return T


# Boreas-like extrinsics (pose of the lidar in the Applanix frame, of the lidar in the radar frame)
# from the real boreas-2021-09-02-11-42 calibration and the Boreas rig: lidar 0.32 m above the
# Applanix origin and rotated ~42.7 deg; the radar (x forward, y right, z down) 0.21 m above the
# lidar. Kept exactly planar (pure yaw / yaw + flip) because the simulated world is flat.
DEFAULT_T_APPLANIX_LIDAR = _yaw4(np.arctan2(0.6776720285415649, 0.7353640198707581),
                                 (0.02491541951894760, -0.01343978010118008, 0.3160137534141541))
_C, _S = 0.6861993968675010, 0.7274135693507481
DEFAULT_T_RADAR_LIDAR = np.array([[_C, _S, 0.0, 0.0], [_S, -_C, 0.0, 0.0], [0.0, 0.0, -1.0, 0.21],
                                  [0.0, 0.0, 0.0, 1.0]])
DEFAULT_T_RADAR_LIDAR[:2, :2] /= np.hypot(_C, _S)


@dataclass
class SimConfig:
    """Everything that defines a simulated drive (with ``seed``, it is reproducible)."""
    scenario: str = "nominal"
    route: str = "suburbs"
    seed: int = 0
    duration_s: float | None = None
    length_m: float | None = None
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    imu: ImuParams = field(default_factory=ImuParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    drift: DriftParams = field(default_factory=DriftParams)
    snow: SnowParams = field(default_factory=SnowParams)
    lock: LockParams = field(default_factory=LockParams)             # scenario locked_drift
    spin: SpinParams = field(default_factory=SpinParams)             # scenario wheel_spin
    gt_noise: GtNoiseParams = field(default_factory=GtNoiseParams)   # GT velocity / yaw-rate errors (default none)
    terrain: TerrainParams | None = None                             # None: flat ground
    suspension: SuspensionParams | None = None                       # None: no body pitch / roll
    preset_name: str | None = None                                   # the preset this config came from
    route_options: dict = field(default_factory=dict)
    radar_rate_hz: float = 4.0
    lidar_rate_hz: float = 10.0
    pose_jitter_s: float = 0.0003
    T_applanix_lidar: np.ndarray = field(default_factory=lambda: DEFAULT_T_APPLANIX_LIDAR.copy())
    T_radar_lidar: np.ndarray = field(default_factory=lambda: DEFAULT_T_RADAR_LIDAR.copy())
    wheels: WheelSetParams | None = None                             # None: the one rear-left encoder wheel
    wheel_slip: WheelSlipParams = field(default_factory=WheelSlipParams)   # with wheels.slip

    @property
    def T_applanix_radar(self) -> np.ndarray:
        return self.T_applanix_lidar @ np.linalg.inv(self.T_radar_lidar)

    @property
    def flat(self) -> bool:
        return self.terrain is None and self.suspension is None

    @classmethod
    def preset(cls, name: str, **overrides) -> "SimConfig":
        """A named configuration (:data:`ogfg.sim.presets.PRESETS`), ``overrides`` replacing fields."""
        from .presets import preset_fields
        return cls(**{**preset_fields(name), "preset_name": name, **overrides})

    def to_dict(self) -> dict:
        d = asdict(self)
        d["T_applanix_lidar"] = np.asarray(self.T_applanix_lidar).tolist()
        d["T_radar_lidar"] = np.asarray(self.T_radar_lidar).tolist()
        if self.wheels is None:            # one-wheel drives: meta.yaml as before the multi-wheel options
            del d["wheels"], d["wheel_slip"]
        return _plain(d)


def _plain(x):
    """numpy scalars / tuples -> plain Python for YAML."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


@dataclass
class PoseSamples:
    """The GT (Applanix) frame at arbitrary stamps: absolute ENU / UTM position ``en`` (N, 2),
    altitude ``alt`` (N,), planar yaw (N,), the vehicle's tilt ``pitch`` / ``roll`` (N,) (None: flat)
    with the GT frame's yaw offset in the vehicle, ENU velocity (N, 3), body rates (N, 3) about the
    frame's axes, kinematic body acceleration (N, 3)."""
    stamps: np.ndarray
    en: np.ndarray
    alt: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray | None
    roll: np.ndarray | None
    yaw_off: float
    v_world: np.ndarray
    w_body: np.ndarray
    a_body: np.ndarray

    def rotation(self) -> np.ndarray:
        """C_enu_gt (N, 3, 3)."""
        return gt_rotation(self.yaw, self.pitch, self.roll, self.yaw_off)


@dataclass
class Truth:
    """Per-sample truth on the 200 Hz grid (see ``boreas_writer.TRUTH_COLUMNS``) and the true
    constants. Planar quantities (pose, body velocity, yaw rate = the GT frame's body-z rate) are what
    the Boreas reader makes of the written files; ``gyro_bias`` / ``accel_bias`` are in the IMU frame."""
    stamps: np.ndarray            # int64 ns
    pose: np.ndarray              # (N, 3) GT frame in the local ENU plane (origin enu_origin)
    body_velocity: np.ndarray     # (N, 2) GT frame
    yaw_rate: np.ndarray          # (N,) rad/s
    accel_body: np.ndarray        # (N, 2) true kinematic acceleration of the GT frame, m/s^2
    gyro_bias: np.ndarray         # (N, 3) rad/s
    accel_bias: np.ndarray        # (N, 3) m/s^2
    slip_flag: np.ndarray         # (N,) bool: a slip episode is active
    slip_long: np.ndarray         # (N,) m/s: wheel rolling speed - ground speed along the wheel axis
    slip_lat: np.ndarray          # (N,) m/s: lateral ground velocity of the wheel
    side_slip: np.ndarray         # (N,) rad: rear-axle side-slip angle beta
    wheel_ground_speed: np.ndarray   # (N,) m/s: ground speed of the wheel along its rolling axis
    wheel_rolling_speed: np.ndarray  # (N,) m/s: what the encoder measures
    wheel_distance: np.ndarray       # (N,) m: integral of the rolling speed (what the encoder counts)
    gt_distance: np.ndarray          # (N,) m: path length of the GT frame origin
    enu_origin: tuple
    utm_origin_en: tuple             # UTM (easting, northing) of the route's start point
    calib: Calibration
    start_count: int
    slip_kind: np.ndarray            # (N,) int8: index into ogfg.sim.SLIP_KINDS (slip_flag = slip_kind != 0)
    altitude: np.ndarray             # (N,) m: absolute altitude of the GT frame origin
    pitch: np.ndarray                # (N,) rad: the vehicle body's pitch, nose up (0 when flat)
    roll: np.ndarray                 # (N,) rad: the vehicle body's roll, left side up (0 when flat)
    grade: np.ndarray                # (N,) road grade along the direction of travel (rise per metre)
    body_rate: np.ndarray            # (N, 3) rad/s: true angular rate of the GT frame about its axes
    wheels: dict | None = None       # several wheels: name -> {slip_kind, slip_long, slip_lat, rolling_speed,
    #                                  ground_speed, distance} (N,) each (the one-wheel fields: OG's wheel)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class SimResult:
    """Simulator output: the in-memory :class:`Drive` (as ``read_boreas`` would read the written
    folder back), the truth, the raw streams the writer puts in the files, and the config."""
    drive: Drive
    truth: Truth
    config: SimConfig
    route: routes_mod.Route
    episodes: list
    streams: dict
    meta: dict

    @property
    def calib(self) -> Calibration:
        return self.truth.calib

    def horizontal_m_per_count(self, slip_free: bool = True) -> float:
        """Horizontal ground distance of OG's wheel per encoder count [m]: the scale a calibration from
        positions should find (fixes are planar; tyre growth included). ``slip_free``: over the samples
        without slip only (over a drift drive's slides the ground distance is not rolled)."""
        tr, enc = self.drive.truth, self.drive.encoder
        ts = np.asarray(tr["stamps"], np.int64)
        v = np.asarray(tr["wheel_ground_speed"], float)
        if "grade" in tr:
            v = v / np.sqrt(1 + np.asarray(tr["grade"], float) ** 2)
        ok = np.ones(len(ts) - 1, bool)
        if slip_free:
            f = ~np.asarray(tr["slip_flag"], bool)
            ok = f[1:] & f[:-1]
        c = np.interp(ts.astype(float), enc.stamps.astype(float), enc.counts.astype(float))
        return float(np.sum((0.5 * (v[1:] + v[:-1]) * np.diff(ts) * 1e-9)[ok]) / np.sum(np.diff(c)[ok]))


def rpy_from_rotation(C: np.ndarray):
    """(roll, pitch, heading) with ``rot_enu_sensor(roll, pitch, heading) == C`` (N, 3, 3) (the
    devkit's convention, pyboreas ``rotToYawPitchRoll``)."""
    roll = np.arctan2(C[:, 1, 2], C[:, 2, 2])
    pitch = np.arctan2(-C[:, 0, 2], np.hypot(C[:, 1, 2], C[:, 2, 2]))
    heading = np.arctan2(C[:, 0, 1], C[:, 0, 0])
    roll = np.where(np.abs(roll) > np.pi - 1e-12, np.pi, roll)       # +pi, never -pi
    return roll, pitch + 0.0, heading


def sensor_poses(ps: PoseSamples, T_A_S: np.ndarray) -> np.ndarray:
    """(N, 12) Boreas pose columns (easting, northing, altitude, vel_east, vel_north, vel_up, roll,
    pitch, heading, angvel_z, angvel_y, angvel_x) of a sensor rigidly attached to the GT frame
    (``T_A_S`` 4x4, its pose in the GT frame): ``C_enu_S = C_enu_A R``, position + ``C_enu_A t``,
    velocity + ``w x (C_enu_A t)``, body rates ``R^T w_A``."""
    C_A = ps.rotation()
    R, t = np.asarray(T_A_S[:3, :3], float), np.asarray(T_A_S[:3, 3], float)
    C = C_A @ R
    lever = C_A @ t
    pos = np.column_stack([ps.en, ps.alt]) + lever
    w_world = np.einsum("nij,nj->ni", C_A, ps.w_body)
    vel = ps.v_world + np.cross(w_world, lever)
    angvel = ps.w_body @ R              # R^T w for each row: body rates about the sensor's axes
    roll, pitch, heading = rpy_from_rotation(C)
    return np.column_stack([pos, vel, roll, pitch, heading, angvel[:, 2], angvel[:, 1], angvel[:, 0]])


def _hermite(t, y, dy, tq):
    return CubicHermiteSpline(t, y, dy, axis=0)(tq)


def sample_gt(t_rel, g3: Frame3D, omega, en0, stamps, t0_ns) -> PoseSamples:
    """GT frame at arbitrary stamps inside the grid (cubic Hermite with the exact derivatives for
    position, yaw (``omega`` = its rate), altitude, pitch and roll; linear for the rates)."""
    tq = (np.asarray(stamps, np.int64) - t0_ns) * 1e-9
    xy = _hermite(t_rel, g3.xyz[:, :2], g3.v_world[:, :2], tq)
    yaw = _hermite(t_rel, g3.yaw, omega, tq)

    def lin(a):
        return np.column_stack([np.interp(tq, t_rel, a[:, k]) for k in range(a.shape[1])])
    if g3.flat:
        alt, pitch, roll = np.full(len(tq), g3.xyz[0, 2]), None, None
    else:
        alt = _hermite(t_rel, g3.xyz[:, 2], g3.v_world[:, 2], tq)
        pitch = _hermite(t_rel, g3.pitch, g3.pitch_rate, tq)
        roll = _hermite(t_rel, g3.roll, g3.roll_rate, tq)
    return PoseSamples(np.asarray(stamps, np.int64), np.asarray(en0, float) + xy, alt, yaw, pitch, roll,
                       g3.yaw_off, lin(g3.v_world), lin(g3.w_body), lin(g3.a_body))


def _wheels(cfg: SimConfig, ps, mo, tilt, slip: Slip, dt, t_rel, t0_ns, enc_true, enc_stamps, mpc0, r_enc, r_wheels,
            r_wheel_slip) -> dict:
    """Several encoder wheels (:class:`WheelSetParams`): per-wheel motion (ICR model), the scenario's
    longitudinal slip on every wheel plus single-wheel slip, encoders on the common stamps (wheel 0:
    the one-wheel encoder's draws), OG's wheel (:func:`ogfg.drive.mean_wheel` of ``og_wheel``), truth."""
    ws = cfg.wheels
    geo = ws.geometry(cfg.vehicle)
    names = [g[0] for g in geo]
    motion = wheel_motion(mo, geo, ws.chi(), ps, tilt)
    side = {n: (1 if y > 0 else -1) for n, _, y in geo}
    rear = [n for n, x, _ in geo if x <= min(g[1] for g in geo)]          # the rearmost wheels
    inner = {s_: next(n for n in rear if side[n] == s_) for s_ in (1, -1)}
    ws_slip = wheel_slip(ps, r_wheel_slip, names, inner, ws.slip, cfg.wheel_slip)
    poses = ws.poses_in_gt(cfg.vehicle)
    encoders, calibs, truth = [], {}, {}
    k = cfg.encoder.tyre_growth
    tq = (enc_true - t0_ns) * 1e-9
    for i, name in enumerate(names):            # loop over wheels (2 or 4)
        ground, nominal = motion[name]
        rolling = (1.0 + slip.long_ratio + ws_slip.long_ratio[name]) * nominal + slip.long_add + ws_slip.long_add[name]
        rolling_enc = rolling / (1.0 + k * (rolling / 30.0) ** 2) if k else rolling
        rng = r_enc if i == 0 else r_wheels
        m = mpc0 if i == 0 else true_m_per_count(r_wheels, cfg.encoder)
        c = encoder_counts(rng, _hermite(t_rel, cumtrapz(rolling_enc, dt), rolling_enc, tq), m, cfg.encoder)
        encoders.append(EncoderData(enc_stamps, c, source=f"simulator: encoder {name}", name=name))
        calibs[name] = WheelCalibration(m, poses[name])
        truth[name] = {"slip_kind": most_severe([slip.kind, ws_slip.kind[name]]), "slip_long": rolling - ground[:, 0],
                       "slip_lat": ground[:, 1].copy(), "rolling_speed": rolling, "ground_speed": ground[:, 0].copy(),
                       "distance": cumtrapz(rolling, dt)}
    og = ws.og_names(names)
    idx = [names.index(n) for n in og]
    og_enc, og_cal = mean_wheel([encoders[i] for i in idx], [calibs[n] for n in og])
    og_ground = np.mean([motion[n][0] for n in og], axis=0)
    og_rolling = np.mean([truth[n]["rolling_speed"] for n in og], axis=0)
    return {"encoders": tuple(encoders), "calib": calibs, "og_wheels": og, "og_encoder": og_enc, "og_calib": og_cal,
            "og_rolling": og_rolling, "og_ground": og_ground, "og_distance": cumtrapz(og_rolling, dt), "truth": truth,
            "episodes": ws_slip.episodes,
            "meta": {"layout": ws.layout, "names": names, "og_wheels": list(og), "track_scale": ws.chi(),
                     "positions_in_vehicle": {n: [x, y] for n, x, y in geo}, "slip": list(ws.slip)}}


#: the simulator's independent random streams, in spawn order (append new ones at the end:
#: ``spawn(n)[:m] == spawn(m)``, so the older streams and every default drive stay unchanged)
STREAMS = ("route", "slip", "imu", "enc", "stamps", "gt", "terrain", "imu_err", "vib", "wheels", "wheel_slip")


def random_streams(seed: int) -> list:
    """One numpy Generator per :data:`STREAMS` entry, from ``SeedSequence(seed).spawn``."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(STREAMS))]


def simulate(scenario: str | None = None, route: str | None = None, seed: int | None = None,
             duration_s: float | None = None, length_m: float | None = None,
             config: SimConfig | None = None, preset: str | None = None, **overrides) -> SimResult:
    """Simulate one drive. ``scenario``: one of :data:`ogfg.sim.SCENARIOS`; ``route``: 'suburbs' |
    'campus' | 'boreas:SEQ_DIR' (or a pose file); ``duration_s`` / ``length_m`` crop the route
    (default: suburbs 600 s, campus two laps, Boreas the whole sequence). Everything else comes
    from ``config`` (a :class:`SimConfig`, default ``SimConfig()``) or ``preset`` (a name of
    :data:`ogfg.sim.presets.PRESETS`: ``SimConfig.preset(name)``); arguments that are not None and
    ``overrides`` (SimConfig field names, e.g. ``encoder=EncoderParams(...)``) replace its fields."""
    if config is not None and preset is not None:
        raise TypeError("simulate: pass config or preset, not both")
    cfg = config or (SimConfig.preset(preset) if preset is not None else SimConfig())
    given = {k: v for k, v in (("scenario", scenario), ("route", route), ("seed", seed),
                               ("duration_s", duration_s), ("length_m", length_m)) if v is not None}
    unknown = set(overrides) - set(SimConfig.__dataclass_fields__)
    if unknown:
        raise TypeError(f"simulate: unknown option(s) {sorted(unknown)}; SimConfig fields are "
                        f"{sorted(SimConfig.__dataclass_fields__)}")
    cfg = SimConfig(**{**{k: getattr(cfg, k) for k in cfg.__dataclass_fields__}, **given, **overrides})
    cfg.seed = int(cfg.seed)
    dt = 1.0 / cfg.imu.rate_hz
    dt_ns = int(round(dt * 1e9))
    (r_route, r_slip, r_imu, r_enc, r_stamps, r_gt, r_terrain, r_imu_err, r_vib, r_wheels,
     r_wheel_slip) = random_streams(cfg.seed)
    rt = routes_mod.make_route(cfg.route, r_route, cfg.duration_s, cfg.length_m, dt=dt, **cfg.route_options)
    ps: PathState = path_state(rt)
    slip: Slip = make_slip(cfg.scenario, ps, r_slip, cfg.drift, cfg.snow, cfg.lock, cfg.spin)
    beta_dot = slip.beta_dot
    if cfg.vehicle.rear_compliance:            # tyre cornering compliance: beta = c * lateral acceleration
        beta_dot = beta_dot + np.gradient(cfg.vehicle.rear_compliance * ps.u * ps.omega_path, dt)
    mo = kinematics(ps, cfg.vehicle, beta_dot)
    n = len(rt.t)
    t_rel = rt.t
    stamps = rt.t0_ns + np.arange(n, dtype=np.int64) * dt_ns
    yaw_off = float(cfg.vehicle.T_V_A[2])
    if cfg.flat:
        tilt = None
        g3, wheel_ground = flat_frame(mo, rt.altitude, yaw_off), mo.wheel_ground
    else:
        tilt = body_tilt(ps, mo.psi, road_profile(rt, cfg.terrain, r_terrain), cfg.terrain, cfg.suspension,
                         rt.altitude)
        g3, wheel_ground = tilted_motion(ps, mo, cfg.vehicle, tilt)

    # wheel: rolling speed = (1 + ratio) ground + add; distance rolled
    g_long = wheel_ground[:, 0]
    rolling = (1.0 + slip.long_ratio) * g_long + slip.long_add
    wheel_dist = cumtrapz(rolling, dt)

    # IMU (the GT stamps, late by time_offset_s)
    f_true = g3.a_body + G0 * g3.C[:, 2, :] if cfg.imu.gravity else g3.a_body       # C^T [0, 0, g] = g C[2, :]
    if cfg.imu.hardware_seed is not None:     # the same physical gyro as other drives with this seed
        r_imu_err = random_streams(int(cfg.imu.hardware_seed))[STREAMS.index("imu_err")]
    gyro, accel, bg, ba, M_gyro = imu_measurements(r_imu, g3.w_body, f_true, dt, cfg.imu, r_imu_err, r_vib,
                                                   np.abs(ps.u))
    gravity_imu = G0 * g3.C[:, 2, :]
    if cfg.imu.mounted:
        gravity_imu = gravity_imu @ rpy_matrix(cfg.imu.mount_rpy)
    imu_stamps = stamps + int(round(cfg.imu.time_offset_s * 1e9))

    # encoder (counts at the true sample times; stamps late by time_offset_s)
    mpc = true_m_per_count(r_enc, cfg.encoder)
    enc_true = jittered_stamps(r_stamps, stamps[0], stamps[-1], cfg.encoder.rate_hz, cfg.encoder.jitter_s,
                               offset_s=0.5 / cfg.encoder.rate_hz)
    k = cfg.encoder.tyre_growth
    if k:       # centrifugal tyre growth: the wheel turns less per metre at speed
        rolling_enc = rolling / (1.0 + k * (rolling / 30.0) ** 2)
        dist_enc = cumtrapz(rolling_enc, dt)
    else:
        rolling_enc, dist_enc = rolling, wheel_dist
    d_enc = _hermite(t_rel, dist_enc, rolling_enc, (enc_true - rt.t0_ns) * 1e-9)
    enc_stamps = enc_true + int(round(cfg.encoder.time_offset_s * 1e9))
    if cfg.wheels is None:
        counts = encoder_counts(r_enc, d_enc, mpc, cfg.encoder)
        multi = None
    else:       # several wheels: OG's wheel (rolling, g_long, wheel_ground, counts, mpc) from them
        multi = _wheels(cfg, ps, mo, tilt, slip, dt, t_rel, rt.t0_ns, enc_true, enc_stamps, mpc, r_enc, r_wheels,
                        r_wheel_slip)
        rolling, g_long, wheel_ground, wheel_dist = multi["og_rolling"], multi["og_ground"][:, 0], \
            multi["og_ground"], multi["og_distance"]
        counts, mpc = multi["og_encoder"].counts, multi["og_calib"].m_per_count

    # pose files' stamps (integer microseconds), inside the (true) encoder span
    lo = (int(enc_true[0]) // 1000 + 1) * 1000
    hi = (int(enc_true[-1]) // 1000) * 1000
    radar_st = jittered_stamps(r_stamps, lo, hi, cfg.radar_rate_hz, cfg.pose_jitter_s, 0.06, unit_ns=1000)
    lidar_st = jittered_stamps(r_stamps, lo, hi, cfg.lidar_rate_hz, cfg.pose_jitter_s, 0.02, unit_ns=1000)

    # absolute positions and the local ENU origin (as the reader picks it: the first GT row, rounded)
    en_grid = np.asarray(rt.origin_en, float) + g3.xyz[:, :2]
    origin = tuple(float(v) for v in np.round(en_grid[0]))
    xy_local = en_grid - np.asarray(origin)
    if cfg.flat:
        theta, v_body, yaw_rate, a_body2 = se2.wrap(mo.gt.yaw), mo.gt.v_body, mo.omega, mo.gt.a_body
    else:       # the planar projection the Boreas reader makes of the files
        theta = np.arctan2(g3.C[:, 1, 0], g3.C[:, 0, 0])
        v_body = np.einsum("nji,nj->ni", g3.C, g3.v_world)[:, :2]
        yaw_rate, a_body2 = g3.w_body[:, 2], g3.a_body[:, :2]
    gt_traj = Trajectory(stamps, np.column_stack([xy_local, theta]), frame="applanix", world="enu",
                         meta={"enu_origin": origin, "source": "simulator"})
    # GT velocity / yaw-rate errors (zero by default: then the arrays are the exact ones, bit for bit)
    dv, dw = gt_noise(r_gt, n, dt, cfg.gt_noise)
    gt_v_body, gt_omega = v_body + dv, yaw_rate + dw
    if cfg.flat:
        gt_v_world = np.column_stack([mo.gt.v_world + se2.rotate(mo.gt.yaw, dv), np.zeros(n)])
    else:
        gt_v_world = g3.v_world + g3.C[:, :, 0] * dv[:, :1] + g3.C[:, :, 1] * dv[:, 1:]
    gt_w_body = np.column_stack([g3.w_body[:, :2], gt_omega])
    gt = GroundTruth(gt_traj, gt_v_body, gt_omega,
                     source="simulator" + (" (with GT velocity / yaw-rate noise)" if cfg.gt_noise.enabled else ""),
                     body_rates=gt_w_body, wheel_z=-float(cfg.vehicle.gt_height_m))

    T_A_R = cfg.T_applanix_radar
    T_gt_radar = planar_extrinsic(T_A_R)
    calib = Calibration(mpc, tuple(cfg.vehicle.T_gt_wheel) if multi is None else multi["og_calib"].T_gt_wheel,
                        T_gt_radar, notes=f"TRUE calibration of the simulated vehicle (seed {cfg.seed})",
                        wheels={} if multi is None else multi["calib"],
                        rear_compliance=-float(cfg.vehicle.rear_compliance),    # the estimators' sign (VehicleParams)
                        gyro_scale=1.0 if M_gyro is None else 1.0 / float(M_gyro[2, 2]))  # undoes the yaw-rate scale
    radar = sample_gt(t_rel, g3, mo.omega, rt.origin_en, radar_st, rt.t0_ns)
    lidar = sample_gt(t_rel, g3, mo.omega, rt.origin_en, lidar_st, rt.t0_ns)
    if cfg.flat:
        radar_twin = se2.compose(np.column_stack([radar.en - np.asarray(origin), radar.yaw]), np.asarray(T_gt_radar))
    else:       # as the reader makes it of radar_poses.csv: sensor position, devkit yaw (= heading)
        P = sensor_poses(radar, T_A_R)
        radar_twin = np.column_stack([P[:, :2] - np.asarray(origin), P[:, 8]])
    gt_radar = Trajectory(radar_st, radar_twin, frame="radar", world="enu", meta={"enu_origin": origin})

    gt_dist = cumtrapz(np.linalg.norm(mo.gt.v_world if cfg.flat else g3.v_world, axis=1), dt)
    zeros = np.zeros(n)
    truth = Truth(stamps, gt_traj.poses.copy(), v_body.copy(), yaw_rate.copy(), a_body2.copy(),
                  bg, ba, slip.flag.copy(), rolling - g_long, wheel_ground[:, 1].copy(), mo.beta.copy(),
                  g_long.copy(), rolling, wheel_dist, gt_dist, origin, tuple(rt.origin_en), calib, int(counts[0]),
                  slip.kind.copy(), g3.xyz[:, 2].copy(), zeros if tilt is None else tilt.pitch.copy(),
                  zeros.copy() if tilt is None else tilt.roll.copy(), zeros.copy() if tilt is None else tilt.grade.copy(),
                  g3.w_body.copy(), None if multi is None else multi["truth"])
    if multi is not None:       # any wheel's slip labels the drive; the episodes of every wheel
        truth.slip_kind = most_severe([truth.slip_kind] + [w["slip_kind"] for w in multi["truth"].values()])
        truth.slip_flag = truth.slip_flag | (truth.slip_kind != 0)
        slip.episodes = sorted(slip.episodes + multi["episodes"], key=lambda e: e["t_start"] or 0.0)

    name = f"sim-{cfg.scenario}-{cfg.route.split(':')[0]}-seed{cfg.seed}"
    enc = EncoderData(enc_stamps, counts, source="simulator: encoder") if multi is None else multi["og_encoder"]
    imu = ImuData(imu_stamps, gyro, accel, source="simulator: imu")
    imu_meta = {"gravity_included": bool(cfg.imu.gravity), "mount_rpy_rad": [float(v) for v in cfg.imu.mount_rpy],
                "time_offset_s": float(cfg.imu.time_offset_s),
                "frame": "the GT (Applanix) frame" if not cfg.imu.mounted else
                         "the GT frame rotated by mount_rpy: v_imu = C_gt_imu^T v_gt, C_gt_imu = Rz(y) Ry(p) Rx(r)"}
    drive = Drive(enc, imu, calib, gt, name, radar_st.copy(), gt_radar, truth.as_dict(),
                  {"encoder": "simulator", "gyro": "simulator", "gt": "simulator", "calibration": "true (simulator)"},
                  {"enu_origin": origin, "simulated": True, "scenario": cfg.scenario, "route": cfg.route,
                   "seed": cfg.seed, "episodes": slip.episodes, "accel_gravity_removed": not cfg.imu.gravity},
                  () if multi is None else multi["encoders"], () if multi is None else multi["og_wheels"])
    streams = {"imu_stamps": imu_stamps, "gyro": gyro, "accel": accel, "gravity_imu": gravity_imu,
               "enc_stamps": enc_stamps, "counts_raw": np.mod(counts, COUNTER_MODULUS),
               "wheel_counts_raw": None if multi is None else {e.name: np.mod(e.counts, COUNTER_MODULUS)
                                                               for e in multi["encoders"]},
               "gt": PoseSamples(stamps, en_grid, g3.xyz[:, 2], g3.yaw, g3.pitch, g3.roll, yaw_off, gt_v_world,
                                 gt_w_body, g3.a_body),
               "radar": radar, "lidar": lidar}
    meta = {"scenario": cfg.scenario, "route": cfg.route, "seed": cfg.seed, "name": name, "preset": cfg.preset_name,
            "duration_s": float(rt.duration_s), "length_m": float(ps.sigma[-1]),
            "gt_length_m": float(gt_dist[-1]), "route_meta": _plain(rt.meta), "flat": cfg.flat,
            "n_episodes": len(slip.episodes), "true_calibration": calib.to_dict(),
            "start_count": int(counts[0]), "enu_origin": list(origin), "t0_ns": int(stamps[0]),
            "imu": imu_meta, "encoder": {"time_offset_s": float(cfg.encoder.time_offset_s),
                                         "tyre_growth": float(cfg.encoder.tyre_growth)},
            "episode_times": "t_start / t_end in seconds since t0_ns (the first GT stamp)"}
    if multi is not None:
        meta["wheels"] = multi["meta"]
    if tilt is not None:
        meta["terrain"] = {"altitude_range_m": [float(tilt.altitude.min()), float(tilt.altitude.max())],
                           "max_abs_grade": float(np.abs(tilt.grade).max()),
                           "max_abs_pitch_deg": float(np.degrees(np.abs(tilt.pitch).max())),
                           "max_abs_roll_deg": float(np.degrees(np.abs(tilt.roll).max())),
                           "path_length_3d_m": float(cumtrapz(np.linalg.norm(g3.v_world, axis=1), dt)[-1]),
                           "path_length_2d_m": float(cumtrapz(np.linalg.norm(g3.v_world[:, :2], axis=1), dt)[-1])}
    return SimResult(drive, truth, cfg, rt, slip.episodes, streams, meta)
