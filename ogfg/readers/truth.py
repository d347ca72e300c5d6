"""Simulator truth labels (``truth/truth.csv`` of a simulated sequence folder) -> ``Drive.truth``.

The dict has the same keys as the in-memory ``ogfg.sim`` truth where the file has them:
``stamps`` (int64 ns), ``pose`` (N, 3) GT frame in the local ENU plane, ``body_velocity``,
``yaw_rate``, ``gyro_bias`` (N, 3; only z is stored), ``slip_flag`` (bool), ``slip_kind`` (int8
index into ``ogfg.sim.SLIP_KINDS``: none, longitudinal, lateral, lock, spin; older folders without
the column: absent), ``slip_long``, ``slip_lat`` [m/s], ``side_slip`` [rad], wheel speeds and
distances, and for the 3-D truth ``altitude`` [m], ``roll``, ``pitch`` [rad, the vehicle body: left
side up, nose up] and ``grade`` (rise per metre along the direction of travel).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .csvtable import read_table

REQUIRED = ["x", "y", "theta", "slip_flag", "slip_long", "slip_lat"]


def load_truth(seq_dir) -> dict | None:
    """Truth labels of a simulated sequence, or None when ``truth/truth.csv`` is absent."""
    path = Path(seq_dir) / "truth" / "truth.csv"
    if not path.is_file():
        return None
    t = read_table(path, REQUIRED, stamp_column="stamp_ns", stamp_unit="ns")
    out = {"stamps": t.stamps, "pose": np.column_stack([t["x"], t["y"], t["theta"]]),
           "slip_flag": t["slip_flag"] > 0.5, "slip_long": t["slip_long"], "slip_lat": t["slip_lat"],
           "source": str(path)}
    if "vx" in t.columns and "vy" in t.columns:
        out["body_velocity"] = np.column_stack([t["vx"], t["vy"]])
    if "gyro_bias_z" in t.columns:
        out["gyro_bias"] = np.column_stack([np.zeros(len(t)), np.zeros(len(t)), t["gyro_bias_z"]])
    if "slip_kind" in t.columns:
        out["slip_kind"] = np.rint(t["slip_kind"]).astype(np.int8)
    for k in ("yaw_rate", "side_slip", "wheel_ground_speed", "wheel_rolling_speed", "wheel_distance", "gt_distance",
              "altitude", "roll", "pitch", "grade"):
        if k in t.columns:
            out[k] = t[k]
    return out
