"""Trajectory writers: Boreas leaderboard, TUM and KITTI files (read back by
:mod:`ogfg.readers.posefiles`; TUM/KITTI as evo reads them -- we interoperate by format only).

* **Boreas leaderboard** ``<sequence>.txt``: one row per (radar) stamp,
  ``stamp T00 T01 T02 T03 T10 T11 T12 T13 T20 T21 T22 T23`` = the 3x4 of ``T_k_0`` (maps points
  of the first frame into frame k: the INVERSE of the pose relative to the first frame), in the
  **z-down radar frame**: from the planar z-up twin trajectory ``T`` we write ``F T F`` with
  ``F = diag(1, -1, -1)``. Strictly planar (z = 0, rotation about z only). Stamps as integer
  microseconds (Boreas; ns rounded to the nearest us) or ns. Values with 17 significant digits.
* **TUM**: ``t x y z qx qy qz qw``, t in decimal seconds with all 9 ns digits, the pose
  ``T_world_frame`` (z = 0, quaternion about z: qz = sin(theta/2), qw = cos(theta/2)).
* **KITTI**: 12 values per row (the 3x4 of ``T_world_frame``), no stamps; optional times file
  with one value per row, seconds since the first stamp (KITTI ``times.txt``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from factors import se2

from . import progress
from .readers.posefiles import F4
from .trajectory import Trajectory

_FMT = "%.17g"          # every float value: the text below is byte-identical to ``_FMT % v``
_CHUNK = 32768          # rows formatted at a time (bounds the temporary character matrices)

# -- exact "%.17g" and integer text, vectorised ---------------------------------------------------
# A field becomes a character matrix (rows x width) of ASCII codes padded with zero bytes; a row of
# the file is its fields and separators side by side, and the file is that matrix without its zero
# bytes (so padding may sit anywhere inside a field). TUM files are written ~5x faster than with
# Python's "%.17g" per value (experiments/bench_writers.py), byte for byte the same.
_LD_EXACT = np.finfo(np.longdouble).nmant >= 63          # x87 80-bit or IEEE quad long double
_POW10 = np.cumprod(np.r_[np.longdouble(1), np.full(27, 10, np.longdouble)])   # exact: 5^27 < 2^64
_QUAD = np.frombuffer("".join(f"{i:04d}" for i in range(10000)).encode(), np.uint8).view(np.uint32)
_QUAD_TZ = np.array([4] + [len(str(i)) - len(str(i).rstrip("0")) for i in range(1, 10000)], np.int64)
_KEEP = np.concatenate([np.ones((17, 3), np.uint8), np.arange(17) <= np.arange(17)[:, None]],   # row k: keep
                       axis=1).astype(np.uint8)                                             # digits 0..k
_ZERO, _DOT, _MINUS, _E, _PLUS, _NUL = (np.uint8(ord(c)) for c in "0.-e+\0")   # uint8: results stay uint8
# (np.take is several times faster than fancy indexing for these table look-ups)


def _quads(x, n: int) -> list[np.ndarray]:
    """Non-negative int64 ``x < 10^(4n)`` -> its n groups of 4 decimal digits, most significant
    first (in halves of 8 digits as uint32, whose divisions are ~4x faster than int64 ones)."""
    out = []
    for _ in range((n + 1) // 2):
        q = x // 10**8
        h = (x - q * 10**8).astype(np.uint32)
        hq = h // 10000
        out += [h - hq * 10000, hq]
        x = q
    return out[:n][::-1]


def _digit_chars(groups: list[np.ndarray]) -> np.ndarray:
    """Groups of 4 digits -> (N, 4 len(groups)) ASCII digits."""
    return np.take(_QUAD, np.stack(groups, axis=1)).view(np.uint8).reshape(len(groups[0]), 4 * len(groups))


def g17_chars(values) -> np.ndarray:
    """``"%.17g" % v`` of every value, byte for byte, as (N, width) ASCII codes padded with zero
    bytes (width <= 44, from the decimal exponents present).

    Fast path (1e-10 <= |v| < 1e43, long double with a 64-bit significand): with
    k = floor(log10 |v|), the 17 significant digits are rint(|v| 10^(16-k)). The product is one
    rounding of exact operands, below 2^57, so within 2^-8 of the exact value: the digits are exact
    unless its fraction lies within 2^-8 of one half (~0.8 % of values). Those, non-finite and
    out-of-range values (zeros aside) go through Python's formatter.

    Layout per value: sign, "0." and up to 3 zeros (|v| < 1), then the digits, each of the first
    ones followed by a slot that holds the point after digit k (or after the first digit in
    exponent notation), then "e+XX"; unused places stay zero bytes."""
    v = np.ascontiguousarray(values, dtype=float).reshape(-1)
    n = len(v)
    a = np.abs(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        kf = np.floor(np.log10(a))
    fast = (kf >= -10) & (kf <= 42) if _LD_EXACT else np.zeros(n, bool)     # False for 0, inf, nan
    k = np.where(fast, kf, 0.0).astype(np.int64)
    al = np.where(fast, a, 1.0).astype(np.longdouble)

    def scaled(al, k):
        s = 16 - k
        sc = al * np.take(_POW10, np.maximum(s, 0))
        div = s < 0
        if div.any():
            sc[div] = al[div] / _POW10[-s[div]]
        return sc

    sc = scaled(al, k)
    D = np.rint(sc).astype(np.int64)
    # log10 can be one off next to a power of ten (k one too large: sc < 1e16, even if D = 1e16)
    low = D < 10**16
    at = np.flatnonzero(D == 10**16)
    low[at] = sc[at] < 1e16
    off = np.flatnonzero(low | (D > 10**17))
    if len(off):
        k[off] += (D[off] > 10**17).astype(np.int64) - low[off]
        sc[off] = scaled(al[off], k[off])
        D[off] = np.rint(sc[off])
        low[off] = sc[off] < 1e16
    bad = ~fast | (np.abs((sc - D).astype(float)) >= 0.5 - 2.0 ** -8) | low | (D > 10**17)   # |sc - D| <= 0.5
    carry = D == 10**17                   # rounded up to the next power of ten
    D[carry] = 10**16
    k += carry
    # the 17 digits; `keep`: index of the last digit %g writes (trailing zeros of the fraction go)
    top = D // 10**16
    groups = _quads(D - top * 10**16, 4)
    buf = np.empty((n, 20), np.uint8)     # the 17 digits in columns 3..19: the 4-digit groups land aligned
    dig = buf[:, 3:]
    dig[:, 0] = top + _ZERO
    b32 = buf.view(np.uint32)
    for j, g in enumerate(groups):
        b32[:, 1 + j] = np.take(_QUAD, g)
    tz = np.take(_QUAD_TZ, groups[3])
    zeros = groups[3] == 0
    for j, g in ((4, groups[2]), (8, groups[1]), (12, groups[0])):
        tz = np.where(zeros, j + np.take(_QUAD_TZ, g), tz)
        zeros &= g == 0
    ok = ~bad
    whole = (k >= 0) & (k < 17) & ok      # ddd.ddd
    small = (k >= -4) & (k < 0) & ok      # 0.000ddd
    sci = ok & ~whole & ~small            # d.ddde+XX
    keep = np.where(whole, np.maximum(16 - tz, k), 16 - tz)
    buf *= np.take(_KEEP, keep, axis=0)   # the digits after `keep` become zero bytes
    # the layout: what the exponents present need
    P = 1 - int(k[small].min()) if small.any() else 0        # "0." and -k-1 zeros
    J = max(int(k[whole].max()) if whole.any() else -1, 0 if sci.any() else -1)   # point slots after digits 0..J
    T = 4 if sci.any() else 0
    zero = a == 0                         # "0", "-0"
    slow = np.flatnonzero(bad & ~zero)
    texts = [(_FMT % x).encode() for x in v[slow].tolist()]   # a loop over the values the fast path leaves out
    width = max(1 + P + 17 + J + 1 + T, max(map(len, texts), default=0))
    out = np.zeros((n, width), np.uint8)
    out[:, 0] = (v < 0).view(np.uint8) * _MINUS     # -0.0: with the zeros below
    if P:
        out[:, 1] = np.where(small, _ZERO, _NUL)
        out[:, 2] = np.where(small, _DOT, _NUL)
        for z in range(P - 2):
            out[:, 3 + z] = np.where(small & (z < -k - 1), _ZERO, _NUL)
    c = 1 + P
    point_after = np.where(whole, k, np.where(sci, 0, -1))
    point_after[keep <= point_after] = -1                   # nothing after the point: no point
    out[:, c:c + 2 * (J + 1):2] = dig[:, :J + 1]
    r = np.flatnonzero(point_after >= 0)
    np.put(out, r * width + c + 1 + 2 * point_after[r], _DOT)
    out[:, c + 2 * (J + 1):c + J + 18] = dig[:, J + 1:]
    if T:
        ak = np.abs(k[sci])
        out[sci, -4:] = np.column_stack([np.full(len(ak), _E), np.where(k[sci] > 0, _PLUS, _MINUS),
                                         _ZERO + ak // 10, _ZERO + ak % 10])
    if bad.any():
        out[np.flatnonzero(bad)] = 0
        z = np.flatnonzero(zero)
        out[z, 0] = np.where(np.signbit(v[z]), _MINUS, _ZERO)
        out[z, 1] = np.where(np.signbit(v[z]), _ZERO, 0)
    for i, b in zip(slow, texts):
        out[i, :len(b)] = np.frombuffer(b, np.uint8)
    return out


def int_chars(values, out=None, quads: int = 5) -> np.ndarray:
    """Decimal integers (``str(int(v))``, |v| < 10^(4 quads)) as (N, 4 quads + 1) ASCII codes
    padded with zero bytes (written into ``out`` when given)."""
    v = np.asarray(values, dtype=np.int64).reshape(-1)
    out = np.zeros((len(v), 4 * quads + 1), np.uint8) if out is None else out
    a = np.abs(v)
    nd = 1 + sum((a >= 10**j).astype(np.int64) for j in range(1, 4 * quads))     # number of digits
    out[:, 0] = np.where(v < 0, _MINUS, 0)
    out[:, 1:] = _digit_chars(_quads(a, quads)) * (np.arange(4 * quads, 0, -1) <= nd[:, None])
    return out


def seconds_chars(stamps_ns) -> np.ndarray:
    """int64 ns -> exact decimal seconds with all 9 ns digits ("1630597331.060160000"), as
    (N, 23) ASCII codes padded with zero bytes (sign, 12 places of whole seconds, point, 9 digits)."""
    s = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
    out = np.zeros((len(s), 23), np.uint8)
    a = np.abs(s)
    whole = a // 1_000_000_000
    int_chars(whole, out[:, :13], quads=3)
    out[:, 0] = np.where(s < 0, _MINUS, 0)               # also for -0.5 s (whole part 0)
    out[:, 13] = _DOT
    out[:, 14:] = _digit_chars(_quads(a - whole * 1_000_000_000, 3))[:, 3:]
    return out


_FIELDS = {"g": g17_chars, "int": int_chars, "sec": seconds_chars}


def _write_text(path: Path, n: int, fields: list, header: bytes = b"") -> Path:
    """Write ``header`` and ``n`` rows of ``fields``: bytes (the same text on every row), or
    (kind, column) with kind 'g' (float, %.17g), 'int' (integer) or 'sec' (int64 ns as decimal
    seconds)."""
    with open(path, "wb") as f:
        f.write(header)
        for a in range(0, n, _CHUNK):     # a loop per chunk of rows
            b = min(a + _CHUNK, n)
            M = np.concatenate([np.broadcast_to(np.frombuffer(x, np.uint8), (b - a, len(x))) if isinstance(x, bytes)
                                else _FIELDS[x[0]](x[1][a:b]) for x in fields], axis=1)
            f.write(M[M != 0].tobytes())
    return path


def _columns(values: np.ndarray, first=None) -> list:
    """Fields of rows of %.17g values separated by single spaces, optionally after a first field."""
    fields = [] if first is None else [first, b" "]
    for j in range(values.shape[1]):
        fields += [("g", values[:, j]), b" " if j < values.shape[1] - 1 else b"\n"]
    return fields


def leaderboard_matrices(traj: Trajectory, z_down: bool = True) -> np.ndarray:
    """``(N, 4, 4)`` T_k_0 = T_world_k^-1 T_world_0 of a planar trajectory (the leaderboard rows),
    z-down if asked. Positions are differenced first (``R_k^T (p_0 - p_k)``), so ENU-sized
    coordinates (~5e6 m) lose nothing to cancellation."""
    p, th = traj.xy, traj.theta
    inv = np.column_stack([se2.rotate(-th, p[0] - p), se2.wrap(th[0] - th)])
    M = Trajectory(traj.stamps, inv).matrices4()
    return F4 @ M @ F4 if z_down else M


def write_leaderboard(path, traj: Trajectory, stamps=None, z_down: bool = True,
                      stamp_unit: str = "us") -> Path:
    """Write a Boreas leaderboard file from the planar (z-up twin) radar trajectory ``traj``.

    ``stamps``: resample ``traj`` at these int64 ns stamps first (the leaderboard needs one row
    per radar stamp of ``radar_poses.csv``). ``stamp_unit``: 'us' (Boreas) or 'ns'."""
    if stamps is not None:
        traj = traj.interpolate(stamps)
    if len(traj) == 0:
        raise ValueError("write_leaderboard: empty trajectory")
    if stamp_unit == "us":
        st = (traj.stamps + 500) // 1000
    elif stamp_unit == "ns":
        st = traj.stamps
    else:
        raise ValueError(f"write_leaderboard: stamp_unit must be 'us' or 'ns', got {stamp_unit!r}")
    path = Path(path)
    with progress.stage(f"writing {path.name} ({len(traj)} poses)"):
        M = leaderboard_matrices(traj, z_down)
        _write_text(path, len(traj), _columns(M[:, :3, :].reshape(-1, 12), first=("int", st)))
    return path


def write_tum(path, traj: Trajectory, header: bool = True) -> Path:
    """Write a TUM trajectory file (``T_world_frame``; z = 0)."""
    path = Path(path)
    with progress.stage(f"writing {path.name} ({len(traj)} poses)"):
        th = traj.theta
        # z, qx, qy are zero: "%.17g" % 0.0 == "0"
        _write_text(path, len(traj), [("sec", traj.stamps), b" ", ("g", traj.xy[:, 0]), b" ", ("g", traj.xy[:, 1]),
                                      b" 0 0 0 ", ("g", np.sin(0.5 * th)), b" ", ("g", np.cos(0.5 * th)), b"\n"],
                    header=b"# timestamp tx ty tz qx qy qz qw\n" if header else b"")
    return path


def write_kitti(path, traj: Trajectory, times_path=None) -> Path:
    """Write a KITTI pose file (3x4 of ``T_world_frame`` per row) and optionally a times file
    (seconds since the first stamp, exact to the ns)."""
    path = Path(path)
    with progress.stage(f"writing {path.name} ({len(traj)} poses)"):
        M = traj.matrices4()
        _write_text(path, len(traj), _columns(M[:, :3, :].reshape(-1, 12)))
        if times_path is not None:
            _write_text(Path(times_path), len(traj), [("sec", traj.stamps - traj.stamps[0]), b"\n"])
    return path


write_boreas_odometry = write_leaderboard   # the name ogfg.pipeline uses

__all__ = ["leaderboard_matrices", "write_leaderboard", "write_boreas_odometry", "write_tum", "write_kitti"]
