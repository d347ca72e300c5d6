"""Several wheels in one recording: which wheel OG integrates, per-wheel calibration (every reader).

The data model is in :mod:`ogfg.drive` (module docstring, "Several wheels"). Readers give every
individual wheel its :class:`~ogfg.drive.EncoderData` (named, common stamps) and
:class:`~ogfg.drive.WheelCalibration`, then :func:`og_wheel` makes OG's wheel: ``og_wheel`` option
None / ``"mean"`` = the mean of all wheels (the axle / robot centre), a name = that wheel, a list
(or ``"a,b"``) = the mean of those.
"""
from __future__ import annotations

from ..drive import EncoderData, WheelCalibration, mean_wheel
from ..errors import InputError


def og_names(spec, names, where: str) -> tuple:
    """The wheels OG's wheel is made of, from the ``og_wheel`` option (see the module docstring)."""
    if spec is None or spec == "mean":
        return tuple(names)
    sel = [s.strip() for s in spec.split(",") if s.strip()] if isinstance(spec, str) else [str(s) for s in spec]
    bad = [s for s in sel if s not in names]
    if bad or not sel:
        raise InputError(f"{where}: og_wheel {spec!r}: {bad or 'empty'} not among the wheels {list(names)} "
                         "(give a wheel name, a comma-separated list for their mean, or 'mean' for all)")
    return tuple(sel)


def og_wheel(encoders, calibs: dict, spec, where: str, fallback_pose) -> tuple[EncoderData, float, tuple, tuple, str]:
    """OG's wheel of the individual ``encoders`` (named) with their ``calibs`` (name ->
    WheelCalibration). Returns (EncoderData, m_per_count, pose, og names, pose source): the pose is the
    wheel's (or the mean of theirs), else ``fallback_pose`` when a pose is unknown."""
    names = [e.name for e in encoders]
    sel = og_names(spec, names, where)
    try:
        enc, cal = mean_wheel([encoders[names.index(n)] for n in sel], [calibs[n] for n in sel])
    except ValueError as e:
        raise InputError(f"{where}: {e}") from None
    if cal.T_gt_wheel is None:
        return enc, cal.m_per_count, tuple(fallback_pose), sel, "the calibration's wheel pose (wheel poses unknown)"
    what = sel[0] if len(sel) == 1 else f"the mean of {', '.join(sel)}"
    return enc, cal.m_per_count, cal.T_gt_wheel, sel, f"{what} (per-wheel poses)"


def wheel_calibrations(names, calib_wheels: dict, m_per_count: float, where: str, notes: list) -> dict:
    """name -> WheelCalibration for ``names`` from a calibration's ``wheels`` entries; wheels without
    one get ``m_per_count`` (the calibration's top-level value) and an unknown pose (noted)."""
    out, missing = {}, []
    for n in names:
        if n in calib_wheels:
            out[n] = calib_wheels[n]
        else:
            out[n] = WheelCalibration(m_per_count, None)
            missing.append(n)
    if missing:
        notes.append(f"{where}: no per-wheel calibration for {missing}: their m_per_count is the calibration's "
                     f"{m_per_count:.6g}, their pose unknown")
    return out
