"""Readers: recordings -> :class:`ogfg.Drive`. :func:`open_drive` picks the reader from what the path is.

============================================  =========================================  ==================
path                                          reader                                     kind
============================================  =========================================  ==================
folder with ``applanix/`` (Boreas layout)     :func:`ogfg.readers.boreas.read_boreas`      ``"boreas"``
``.bag`` file (ROS1)                          :func:`ogfg.readers.rosbag.read_rosbag`      ``"ros1"``
ROS2 bag folder (``metadata.yaml``), or a     :func:`ogfg.readers.rosbag.read_rosbag`      ``"ros2"``
``.db3`` / ``.mcap`` file
folder with ``ogfg_columns.yaml``, a column   :func:`ogfg.readers.csvdrive.read_csv_drive`  ``"csv"``
map ``.yaml``, or a ``.csv`` with ``columns``
============================================  =========================================  ==================

>>> from ogfg.readers import open_drive
>>> drive = open_drive("boreas-2021-09-02-11-42", gyro="imu")
>>> drive = open_drive("husky.bag", wheel_topic="/odom", imu_up="y", gt_topic="/fix")
>>> drive = open_drive("my_logs/")                  # CSV logs described by my_logs/ogfg_columns.yaml
>>> drive = open_drive("log.csv", columns="map.yaml")
"""
from __future__ import annotations

import inspect
from pathlib import Path

from ..errors import InputError

# options every reader accepts at their default (the CLI always passes them)
_NEUTRAL = {"gyro": ("auto",)}


LOOKED_FOR = ("a Boreas sequence folder (with applanix/dmi.csv and applanix/imu.csv), a ROS1 .bag file, "
              "a ROS2 bag folder (with metadata.yaml, or a single .db3 / .mcap file), a .db3 / .mcap file, "
              "or CSV logs with a column map (a folder with ogfg_columns.yaml, the map .yaml, or a .csv with --columns)")


def drive_kind(path, columns=None) -> str:
    """'boreas' | 'ros1' | 'ros2' | 'csv' for ``path`` (``columns``: a column map, for a .csv);
    InputError naming what was looked for otherwise."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: not found (expected {LOOKED_FOR})")
    if p.is_dir() and (p / "applanix").is_dir():
        return "boreas"
    from .csvdrive import MAP_NAME
    if columns is not None or (p.is_dir() and (p / MAP_NAME).is_file()) or \
            (p.is_file() and p.suffix.lower() in (".yaml", ".yml") and p.name != "metadata.yaml"):
        return "csv"
    if p.is_file() and p.suffix.lower() == ".csv":
        raise InputError(f"{p}: a CSV file: give its column map (--columns MAP.yaml, ogfg.readers.csvdrive)")
    from .rosbag import bag_kind
    try:
        return bag_kind(p)[0]
    except InputError as e:
        raise InputError(not_a_recording(p, str(e))) from None


def not_a_recording(p: Path, bag_reason: str = "") -> str:
    """The message for a path that is neither a Boreas sequence nor a bag: what was looked for,
    what is there instead, and a hint when it is a folder of Boreas sequences."""
    msg = f"{p}: not a recording ogfg can read; looked for {LOOKED_FOR}"
    if p.is_file():
        return msg + f", got a file of another kind ({p.suffix or 'no extension'})"
    entries = sorted(q.name + ("/" if q.is_dir() else "") for q in p.iterdir())
    seqs = [e[:-1] for e in entries if e.endswith("/") and (p / e / "applanix").is_dir()]
    if seqs:
        return (f"{p}: a folder of {len(seqs)} Boreas sequence(s), not one sequence; pass one of them, "
                f"e.g. {p / seqs[0]}")
    if "storage files" in bag_reason:             # a ROS2 folder with several .db3 / .mcap files
        return f"{msg}; {bag_reason.split(': ', 1)[-1]}"
    shown = ", ".join(entries[:8]) + (f", ... ({len(entries)} entries)" if len(entries) > 8 else "")
    return msg + (f"; the folder holds: {shown}" if entries else "; the folder is empty")


def open_drive(path, **options):
    """Read any supported recording into a :class:`ogfg.Drive`.

    ``options`` are the chosen reader's keyword arguments; None values count as not given, and
    options that belong to another reader raise an InputError (``gyro='auto'`` is accepted by all)."""
    kind = drive_kind(path, options.get("columns"))
    given = {k: v for k, v in options.items() if v is not None and v not in _NEUTRAL.get(k, ())}
    if kind == "csv":
        from .csvdrive import read_csv_drive as reader
        allowed = set(inspect.signature(reader).parameters) - {"path"}
        what = "CSV logs with a column map"
    elif kind == "boreas":
        from .boreas import read_boreas as reader
        allowed = set(inspect.signature(reader).parameters) - {"seq_dir"}
        what = "a Boreas folder"
    else:
        from .rosbag import BagOptions, read_rosbag as reader
        allowed = set(BagOptions.fields()) | {"config", "calib"}
        what = "a ROS bag"
    wrong = sorted(set(given) - allowed)
    if wrong:
        raise InputError(f"{path}: option(s) {wrong} do not apply to {what} (accepted: {sorted(allowed)})")
    return reader(path, **given)


__all__ = ["drive_kind", "open_drive", "not_a_recording"]
