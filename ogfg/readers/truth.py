"""Simulator truth labels (``truth/truth.csv`` of a simulated sequence folder) -> ``Drive.truth``.

The dict has the same keys as the in-memory ``ogfg.sim`` truth where the file has them:
``stamps`` (int64 ns), ``pose`` (N, 3) GT frame in the local ENU plane, ``body_velocity``,
``yaw_rate``, ``gyro_bias`` (N, 3; only z is stored), ``slip_flag`` (bool), ``slip_kind`` (int8
index into ``ogfg.drive.SLIP_KINDS``: none, longitudinal, lateral, lock, spin; older folders without
the column: absent), ``slip_long``, ``slip_lat`` [m/s], ``side_slip`` [rad], wheel speeds and
distances, and for the 3-D truth ``altitude`` [m], ``roll``, ``pitch`` [rad, the vehicle body: left
side up, nose up] and ``grade`` (rise per metre along the direction of travel). Several wheels:
``wheels`` = name -> {slip_kind (int8), slip_long, slip_lat [m/s], rolling_speed, ground_speed
[m/s], distance [m]} from the ``<name>_<column>`` columns (``ogfg.sim.boreas_writer.WHEEL_TRUTH_COLUMNS``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .csvtable import InputError, read_table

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
    names = [c[:-len("_slip_kind")] for c in t.columns if c.endswith("_slip_kind")]
    if names:
        cols = ("slip_kind", "slip_long", "slip_lat", "rolling_speed", "ground_speed", "distance")
        missing = [f"{w}_{c}" for w in names for c in cols if f"{w}_{c}" not in t.columns]
        if missing:
            raise InputError(f"{path}: per-wheel truth column(s) {missing} missing")
        out["wheels"] = {w: {c: np.rint(t[f"{w}_{c}"]).astype(np.int8) if c == "slip_kind" else t[f"{w}_{c}"]
                             for c in cols} for w in names}
    return out
