"""Wheel-encoder + IMU drive simulator with slip, deterministic from a seed.

>>> from ogfg.sim import simulate, write_boreas
>>> res = simulate("drift", "suburbs", seed=1, duration_s=180)   # in-memory Drive + truth
>>> write_boreas(res, "out/sim-drift")                             # Boreas-layout folder

Modules: :mod:`.routes` (suburbs, campus, replay of a Boreas route), :mod:`.vehicle` (kinematics,
frames, the 3-D motion), :mod:`.terrain` (road grades, cross slope, suspension pitch / roll),
:mod:`.scenarios` (nominal / snow / drift / locked_drift / wheel_spin slip, per-sample slip kinds),
:mod:`.sensors` (IMU and encoder models, default noise levels and their sources, the realism
options), :mod:`.presets` (named configurations), :mod:`.simulate`, :mod:`.boreas_writer` (file
layout), :mod:`.bag_writer` (ROS bags).
"""
from __future__ import annotations

from pathlib import Path

from .boreas_writer import write_boreas
from .routes import Route, make_route
from .presets import PRESETS
from .scenarios import SCENARIOS, SLIP_KINDS, DriftParams, LockParams, SnowParams, SpinParams, WheelSlipParams
from .sensors import APPLANIX_GT_NOISE, EncoderParams, GtNoiseParams, ImuParams, VibrationParams
from .simulate import SimConfig, SimResult, Truth, simulate
from .terrain import SuspensionParams, TerrainParams
from .vehicle import VehicleParams, WheelSetParams

# ``ogfg demo``: a few minutes of suburbs with handbrake drifts (simulates + writes in ~1 s)
DEMO_DEFAULTS = {"scenario": "drift", "route": "suburbs", "duration_s": 240.0}


def simulate_to_folder(scenario: str = "nominal", route: str = "suburbs", seed: int = 0, out="sim_drive",
                       duration_s: float | None = None, length_m: float | None = None, preset: str | None = None,
                       imu_file: str = "applanix/imu.csv", **overrides) -> Path:
    """Simulate and write a Boreas-layout sequence folder ``out``; returns its path (for the CLI:
    ``ogfg simulate --scenario SCENARIO --route suburbs|campus|boreas:SEQ_DIR --seed N [--preset NAME]
    --out DIR``)."""
    res = simulate(scenario, route, seed, duration_s=duration_s, length_m=length_m, preset=preset, **overrides)
    return write_boreas(res, out, imu_file=imu_file)


__all__ = ["simulate", "simulate_to_folder", "write_boreas", "SimConfig", "SimResult", "Truth", "Route",
           "make_route", "SCENARIOS", "SLIP_KINDS", "PRESETS", "DriftParams", "SnowParams", "LockParams", "SpinParams",
           "EncoderParams", "ImuParams", "VibrationParams", "GtNoiseParams", "APPLANIX_GT_NOISE", "VehicleParams",
           "TerrainParams", "SuspensionParams", "DEMO_DEFAULTS", "WheelSetParams", "WheelSlipParams"]
