"""Factor-graph smoothing of wheel + gyro odometry (batch and incremental), slip-aware.

The model is a GTSAM factor graph (keys ``X/V/B/A/U/W(k)``: :mod:`ogfg.smoother.keys`)::

    model = build(drive)                      # ogfg's factors for the drive (+ OG start values)
    graph, values = model.graph(), model.values()       # as gtsam objects (CustomFactors)
    result = solve(model, extra, extra_values)           # + any gtsam factors of yours, fast

``smooth(drive, SmootherOptions(...))`` = ``solve(build(drive, ...))``; ``smooth_incremental`` runs
iSAM2. Both return a :class:`~ogfg.smoother.batch.SmootherResult` with the dense wheel-frame trajectory.
"""
from .batch import SmootherResult, build, dense_trajectory, observability_report, smooth, solve
from .isam import smooth_incremental
from .keys import A, B, U, V, W, X
from .model import SmootherOptions, build_model

__all__ = ["SmootherOptions", "SmootherResult", "build", "build_model", "dense_trajectory", "observability_report",
           "smooth", "smooth_incremental", "solve", "X", "V", "B", "A", "U", "W"]
