"""Named simulator configurations: ``SimConfig.preset(NAME, **overrides)`` or
``simulate(..., preset=NAME)`` (``ogfg simulate --preset NAME``).

* ``default``: ``SimConfig()``: flat ground, no tilt, rigid tyres, an ideal-geometry IMU in the GT
  frame with gravity removed, perfect GT. OG with the true calibration: ~0.03 %.
* ``hilly``: ``default`` on hills: procedural grades up to 8 %, a 2 % cross slope (the road falls
  to the right), suspension pitch and roll (:mod:`.terrain`).
* ``realistic``: a calibrated Boreas-like car (``experiments/sim_realism.py`` measures what each
  part does to OG; see there and DEVELOPERS.md): the real altitude of a replayed Boreas route (else
  grades up to 4 %, as on the Toronto route), 2 % camber, suspension, the Applanix origin 1.6 m
  above the rear axle, rear-axle cornering compliance 0.23 deg per m/s^2 (the real Boreas car's,
  measured from its GT: ``experiments/results/compliance_real.md``, -0.23 +- ~0.05), tyre growth
  k = 2e-3, a per-drive (per-day) spread of the rolling radius of 0.1 % (tyre pressure with
  temperature, load, wear between calibration and use), a tactical-grade IMU (gravity removed, as
  Boreas ``imu.csv``; gyro scale factor 150 ppm, axes 0.1 mrad), engine / road vibration, GT
  velocity noise of a post-processed GNSS/INS (``APPLANIX_GT_NOISE``).
* ``consumer``: a car or robot with a consumer MEMS IMU that includes gravity, mounted 6 deg
  nose-up (``mount_rpy = (6 deg, 0, 0)``: about the Applanix x = right axis), gyro scale errors
  0.3 % and 0.1 deg axis misalignment, vibration, IMU stamps 20 ms late, on hills (8 %).

Tactical-grade IMU numbers (typical FOG-IMU datasheet class, e.g. Northrop Grumman LN-200:
angle random walk ~0.07 deg/sqrt(h), bias ~1 deg/h, scale factor ~100-300 ppm; Applanix's
``imu.csv`` is already bias-compensated by its navigator). Consumer MEMS (Bosch BMI088 datasheet
class): gyro noise 0.014 deg/s/sqrt(Hz), zero-rate offset +-1 deg/s (0.5 deg/s after board
calibration), accelerometer 160 ug/sqrt(Hz), offset ~10 mg, scale +-0.5 %.
"""
from __future__ import annotations

import numpy as np

from .sensors import APPLANIX_GT_NOISE, DEG, G0, EncoderParams, ImuParams, VibrationParams
from .terrain import SuspensionParams, TerrainParams
from .vehicle import VehicleParams

PRESETS = ("default", "hilly", "realistic", "consumer")

TACTICAL_IMU = dict(gyro_noise_density=0.07 / 60 * DEG, gyro_bias_sigma=1.0 / 3600 * DEG, gyro_bias_rw=2e-8,
                    accel_noise_density=0.05 / 60, accel_bias_sigma=0.01, accel_bias_rw=2e-6,
                    gyro_scale_sigma=150e-6, gyro_misalignment_sigma=1e-4)
CONSUMER_IMU = dict(gyro_noise_density=0.014 * DEG, gyro_bias_sigma=0.5 * DEG, gyro_bias_rw=2e-6,
                    accel_noise_density=160e-6 * G0, accel_bias_sigma=0.1, accel_bias_rw=3e-5,
                    gyro_scale_sigma=3e-3, gyro_misalignment_sigma=0.1 * DEG)


def preset_fields(name: str) -> dict:
    """The :class:`ogfg.sim.SimConfig` fields a preset sets (module docstring)."""
    if name == "default":
        return {}
    if name == "hilly":
        return {"terrain": TerrainParams(max_grade=0.08, camber=0.02), "suspension": SuspensionParams()}
    if name == "realistic":
        return {"terrain": TerrainParams(max_grade=0.04, camber=0.02), "suspension": SuspensionParams(),
                "vehicle": VehicleParams(gt_height_m=1.6, rear_compliance=np.radians(0.23)),
                "encoder": EncoderParams(tyre_growth=2e-3, m_per_count_rel_std=0.001),
                "imu": ImuParams(**TACTICAL_IMU, vibration=VibrationParams()),
                "gt_noise": APPLANIX_GT_NOISE}
    if name == "consumer":
        return {"terrain": TerrainParams(max_grade=0.08, camber=0.02), "suspension": SuspensionParams(),
                "vehicle": VehicleParams(gt_height_m=1.0, rear_compliance=np.radians(0.4)),
                "encoder": EncoderParams(tyre_growth=2e-3),
                "imu": ImuParams(**CONSUMER_IMU, gravity=True, mount_rpy=(np.radians(6.0), 0.0, 0.0),
                                 vibration=VibrationParams(), time_offset_s=0.02),
                "gt_noise": APPLANIX_GT_NOISE}
    raise ValueError(f"unknown preset {name!r}: expected one of {', '.join(PRESETS)}")
