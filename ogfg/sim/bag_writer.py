"""Write a simulated drive (``ogfg.sim.simulate(...)``) as a ROS1 ``.bag`` or a ROS2 bag folder
(sqlite3 ``.db3`` or ``.mcap``) with the rosbags writers, plus the reader config that reads it back.

Topics (names in ``topics``; defaults below):

* wheel (``wheel``):
  - ``'joint_state'`` sensor_msgs/JointState ``/joint_states``, one joint ``rear_left_wheel``:
    ``joint_position='angle'``: position = wheel angle (c - c_0) m_per_count / r [rad] and velocity
    = the interval-mean angular speed over (t_{k-1}, t_k] [rad/s] (the first message repeats the
    second's); ``joint_position='ticks'``: position = the cumulative tick count (float64),
    velocity = ticks/s.
  - ``'counter'`` a std_msgs integer counter ``/wheel_ticks`` (``counter_type``; 8/16/32-bit types
    carry the count modulo 2^bits, as a rolling-over hardware counter), no header: bag time = stamp.
  - ``'odometry'`` nav_msgs/Odometry ``/wheel_odom`` of the wheel frame: twist.linear.x = the
    interval-mean speed [m/s], angular.z = the true yaw rate (pose zero).
  - several wheels (``SimConfig.wheels``): ``'joint_state'`` has one joint per wheel, named as the
    wheel (position / velocity as above, per wheel); ``'can'`` is a std_msgs/Float64MultiArray
    ``/wheel_speeds`` without header (bag time = stamp), element k = the interval-mean rolling
    speed of wheel k [m/s] (CAN wheel-speed sensors). The config lists the wheels (``wheels:``
    name, index, pose in the GT frame) and ``og_wheel``; ``counter`` / ``odometry`` carry OG's wheel only.
* sensor_msgs/Imu ``/imu/data``: the simulated IMU (its frame I: the GT frame, or the GT frame
  tilted by ``ImuParams.mount_rpy``) with its axes relabelled: ``imu_up`` is the message axis along
  I's z (up), ``imu_forward`` the message axis along I's forward direction (+y: the Applanix
  frame's forward axis); ``imu_forward=None`` completes x/y cyclically as the reader does
  (:func:`ogfg.readers.rosbag.imu_rotation`; then the reader given only ``imu_up`` returns I
  exactly). ``v_msg = R^T F v_I`` with ``R = imu_rotation(imu_up, imu_forward)`` and ``F`` the
  z-up frame with x = I's +y (identity without ``imu_forward``). The accelerometer carries the
  specific force **with** gravity (the ROS convention) unless ``accel_gravity=False``: gravity
  ``C_enu_I^T [0, 0, g]`` from the simulated 3-D attitude and mounting (on flat ground and level:
  +9.80665 m/s^2 along up), added or removed as ``ImuParams.gravity`` requires; orientation not
  provided (covariance[0] = -1). The returned config names only ``imu_up`` (what a user would
  know), never the forward axis or the tilt.
* nav_msgs/Odometry ``/ground_truth`` (frame ``enu`` -> ``gt``): the GT pose (local ENU), body
  velocity and yaw rate, every ``gt_every``-th GT sample.

Header stamps are the simulated stamps (exact int ns); messages with a header are received
``receive_lag_ns`` later (to prove the reader uses the header). Read back with the returned config,
:func:`ogfg.readers.rosbag.read_rosbag` gives the simulated Drive: stamps exact, gyro exact,
accelerometer + gravity, GT exact, encoder: ticks exact; angle / speed / twist distances to the
1e-6 count unit (``speed_integration='interval'`` for the speed modes).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..drive import Wheel
from ..readers.rosbag import imu_rotation
from .simulate import SimResult

DEFAULT_TOPICS = {"joint_state": "/joint_states", "counter": "/wheel_ticks", "odometry": "/wheel_odom",
                  "can": "/wheel_speeds",
                  "imu": "/imu/data", "gt": "/ground_truth"}
JOINT = "rear_left_wheel"
_BITS = {"Int8": 8, "UInt8": 8, "Int16": 16, "UInt16": 16, "Int32": 32, "UInt32": 32}


def _interval_speed(stamps, q):
    """Mean rate of ``q`` (N,) or (N, W) over (t_{k-1}, t_k], stamped t_k; the first repeats the second."""
    dt = np.diff(stamps) * 1e-9
    v = np.diff(q, axis=0) / (dt if np.ndim(q) == 1 else dt[:, None])
    return np.concatenate([v[:1], v])


def typestore(ros: int = 1):
    """The rosbags typestore the writers use (ROS1 Noetic / ROS2 Humble message definitions)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)


def write_messages(path, streams, ros: int = 1, storage: str = "sqlite3", ts=None) -> Path:
    """Low-level writer: ``streams`` = [(msgtype, topic, receive stamps (N,) int ns, make(i) -> message)];
    all messages go out in receive-time order (stable: the given order within a stamp), one rosbags
    call per message. Topics with no stamps get a connection and no messages."""
    ts = ts or typestore(ros)
    path = Path(path)
    rx = np.concatenate([np.asarray(s[2], np.int64) for s in streams])
    which = np.concatenate([np.full(len(s[2]), j) for j, s in enumerate(streams)])
    index = np.concatenate([np.arange(len(s[2])) for s in streams])
    order = np.lexsort((index, which, rx))
    if ros == 1:
        from rosbags.rosbag1 import Writer
        writer, ser = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer, ser = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer:
        conns = [writer.add_connection(topic, typ, typestore=ts) for typ, topic, _, _ in streams]
        for k in order:
            typ, _, _, make = streams[which[k]]
            writer.write(conns[which[k]], int(rx[k]), ser(make(int(index[k])), typ))
    return path


def config_path(path) -> Path:
    """Where :func:`write_bag` puts the reader config: ``x.bag`` -> ``x.yaml``, folder ``x`` -> ``x.yaml``."""
    p = Path(path)
    return p.with_suffix(".yaml") if p.suffix == ".bag" else p.parent / (p.name + ".yaml")


def write_bag(result: SimResult, path, ros: int = 1, storage: str = "sqlite3", wheel: str = "joint_state",
              joint_position: str = "angle", wheel_radius: float = 0.35, counter_type: str = "std_msgs/msg/Int64",
              imu_up: str = "z", imu_forward: str | None = None, accel_gravity: bool = True, gt_every: int = 1,
              receive_lag_ns: int = 2_000_000,
              topics: dict | None = None, write_config: bool = True) -> tuple[Path, dict]:
    """Write ``result`` to ``path`` (``ros=1``: a .bag file; ``ros=2``: a bag folder, ``storage``
    'sqlite3' | 'mcap'). Returns (path, reader config dict); with ``write_config`` the config is
    also saved as YAML at :func:`config_path` (``ogfg og BAG --config FILE``)."""
    if wheel not in ("joint_state", "counter", "odometry", "can"):
        raise ValueError(f"wheel must be 'joint_state', 'counter', 'odometry' or 'can', got {wheel!r}")
    if wheel == "can" and not result.drive.encoders:
        raise ValueError("wheel='can' needs a drive with several wheels (SimConfig.wheels)")
    if joint_position not in ("angle", "ticks"):
        raise ValueError(f"joint_position must be 'angle' or 'ticks', got {joint_position!r}")
    path = Path(path)
    tp = {**DEFAULT_TOPICS, **(topics or {})}
    d = result.drive
    enc, imu = d.encoder, d.imu
    mpc = d.calib.m_per_count
    ts = typestore(ros)
    T = ts.types

    def header(stamp, frame):
        t = T["builtin_interfaces/msg/Time"](sec=int(stamp // 1_000_000_000), nanosec=int(stamp % 1_000_000_000))
        return T["std_msgs/msg/Header"](seq=0, stamp=t, frame_id=frame) if ros == 1 else \
            T["std_msgs/msg/Header"](stamp=t, frame_id=frame)

    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    zeros36 = np.zeros(36)

    def odom(stamp, frame, child, x, y, yaw, vx, vy, wz):
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                           orientation=Q(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))))
        tw = T["geometry_msgs/msg/Twist"](linear=V3(x=float(vx), y=float(vy), z=0.0), angular=V3(x=0.0, y=0.0, z=float(wz)))
        return T["nav_msgs/msg/Odometry"](header=header(stamp, frame), child_frame_id=child,
                                          pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=zeros36),
                                          twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=zeros36))

    streams = []        # (msgtype, topic, receive stamps, message factory(i))
    c = enc.counts
    cfg = {"wheel_topic": tp[wheel], "imu_topic": tp["imu"], "imu_up": imu_up, "gt_topic": tp["gt"],
           "T_gt_wheel": [float(v) for v in d.calib.T_gt_wheel]}
    wl = d.wheels if d.encoders and wheel in ("joint_state", "can") else None      # several wheels
    if wl:
        cfg["wheels"] = [{"name": w.name, "index": k, "pose": [float(v) for v in w.T_gt_wheel]} for k, w in enumerate(wl)]
        cfg["og_wheel"] = list(d.og_wheels)
    if wheel == "joint_state":
        ws = wl or [Wheel(JOINT, enc, mpc, None)]
        names = [w.name for w in wl] if wl else [JOINT]
        if joint_position == "angle":
            pos = np.column_stack([(w.encoder.counts - w.encoder.counts[0]) * w.m_per_count / wheel_radius for w in ws])
            cfg.update(wheel_mode="angle", wheel_radius=float(wheel_radius))
        else:
            pos = np.column_stack([w.encoder.counts.astype(float) for w in ws])
            cfg.update(wheel_mode="ticks", m_per_count=float(mpc))
            if wl:
                for e, w in zip(cfg["wheels"], wl):
                    e["m_per_count"] = float(w.m_per_count)
        vel = _interval_speed(enc.stamps, pos)
        if not wl:
            cfg["wheel_joint"] = JOINT

        def wheel_msg(i):
            return T["sensor_msgs/msg/JointState"](header=header(enc.stamps[i], "base_link"), name=names,
                                                   position=pos[i].copy(), velocity=vel[i].copy(),
                                                   effort=np.zeros(0))
        streams.append(("sensor_msgs/msg/JointState", tp[wheel], enc.stamps + receive_lag_ns, wheel_msg))
    elif wheel == "can":
        speed = _interval_speed(enc.stamps, np.column_stack([(w.encoder.counts - w.encoder.counts[0]) * w.m_per_count
                                                             for w in wl]))
        layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        cfg.update(wheel_mode="speed")
        streams.append(("std_msgs/msg/Float64MultiArray", tp[wheel], enc.stamps,
                        lambda i: T["std_msgs/msg/Float64MultiArray"](layout=layout, data=speed[i].copy())))
    elif wheel == "counter":
        short = counter_type.rsplit("/", 1)[-1]
        bits = _BITS.get(short)
        raw = np.mod(c, 1 << bits) if bits else c
        if bits and short.startswith("Int"):
            raw = np.where(raw >= 1 << (bits - 1), raw - (1 << bits), raw)    # two's complement
        cls = T[counter_type]
        cfg.update(wheel_mode="ticks", m_per_count=float(mpc))
        streams.append((counter_type, tp[wheel], enc.stamps, lambda i: cls(data=int(raw[i]))))
    else:
        speed = _interval_speed(enc.stamps, (c - c[0]) * mpc)
        g = d.gt
        w_at = np.interp((enc.stamps - g.stamps[0]).astype(float), (g.stamps - g.stamps[0]).astype(float), g.yaw_rate)
        cfg.update(wheel_mode="twist")
        streams.append(("nav_msgs/msg/Odometry", tp[wheel], enc.stamps + receive_lag_ns,
                        lambda i: odom(enc.stamps[i], "odom", "wheel", 0.0, 0.0, 0.0, speed[i], 0.0, w_at[i])))
    if wheel != "counter" and (wheel in ("odometry", "can") or joint_position == "angle"):
        cfg["speed_integration"] = "interval"      # exact for the interval-mean speeds written above

    R = imu_rotation(imu_up, imu_forward)
    if imu_forward is not None:                    # F: z-up frame with x = I's forward (+y) axis
        R = imu_rotation("z", "y").T @ R           # v_msg = R^T F v_I, F = imu_rotation("z", "y")
    gyro_b = imu.gyro @ R                          # row-wise v_msg = R^T v_I
    g_imu = result.streams["gravity_imu"]          # C_enu_I^T [0, 0, g]
    has_g = result.config.imu.gravity
    acc = imu.accel + (g_imu if accel_gravity and not has_g else -g_imu if has_g and not accel_gravity else 0.0)
    acc_b = acc @ R
    cov = np.zeros(9)
    ocov = np.zeros(9)
    ocov[0] = -1.0

    def imu_msg(i):
        return T["sensor_msgs/msg/Imu"](header=header(imu.stamps[i], "imu_link"),
                                        orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=ocov,
                                        angular_velocity=V3(x=float(gyro_b[i, 0]), y=float(gyro_b[i, 1]), z=float(gyro_b[i, 2])),
                                        angular_velocity_covariance=cov,
                                        linear_acceleration=V3(x=float(acc_b[i, 0]), y=float(acc_b[i, 1]), z=float(acc_b[i, 2])),
                                        linear_acceleration_covariance=cov)
    streams.append(("sensor_msgs/msg/Imu", tp["imu"], imu.stamps + receive_lag_ns, imu_msg))

    g = d.gt
    gi = np.arange(0, len(g.stamps), int(gt_every))
    P, bv, w = g.trajectory.poses, g.body_velocity, g.yaw_rate
    streams.append(("nav_msgs/msg/Odometry", tp["gt"], g.stamps[gi] + receive_lag_ns,
                    lambda k: odom(g.stamps[gi[k]], "enu", "gt", P[gi[k], 0], P[gi[k], 1], P[gi[k], 2],
                                   bv[gi[k], 0], bv[gi[k], 1], w[gi[k]])))

    write_messages(path, streams, ros, storage, ts)
    if write_config:
        import yaml
        config_path(path).write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path, cfg
