"""Strict CSV tables with a time column: fast vectorised parse, precise errors on bad input.

Every problem is reported as ``InputError("<file>: row <n>: <problem>")`` where row numbers count
lines of the file from 1 (the header is row 1). Documented repairs: exact duplicate rows (same
stamp, same values) are dropped (a logging artefact of some recorders) and listed in
``Table.repairs``; anything else (NaN/inf in a required column, truncated rows, non-numeric fields,
duplicate stamps with different data, stamps going backwards, empty files, missing columns) raises.

Two parsers share one set of rules:

* the **fast path** (clean files, the normal case): the stamp column is parsed to int64 ns by
  vectorised digit arithmetic on the raw bytes (no float, no per-row Python), the other columns by
  numpy's C ``loadtxt``. A 720k-row, 18-column file reads in ~3 s.
* the **precise path** (per-row Python split): runs only when the fast path refuses the file
  (any odd field, blank line, whitespace in a stamp, ...); it either finds the offending row and
  raises the ``InputError`` or, for files that are merely unusual, returns the same table.
"""
from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# One exception class for the whole package (the CLI catches it): re-exported here so readers can
# keep importing ``ogfg.readers.csvtable.InputError``.
from ..errors import InputError

__all__ = ["InputError", "Table", "check_gaps", "parse_decimal_seconds", "read_table", "read_yaml", "stamps_to_ns"]


@dataclass
class Table:
    path: Path
    stamps: np.ndarray                 # int64 ns
    columns: dict                      # name -> float64 array
    rows: np.ndarray                   # file line number (1-based) of each kept row
    repairs: list = field(default_factory=list)
    stamp_unit: str = ""               # unit the stamp column was read in ('s', 'ms', 'us', 'ns')

    def __getitem__(self, name):
        return self.columns[name]

    def __contains__(self, name):
        return name in self.columns

    def __len__(self):
        return len(self.stamps)


_MAX_SECONDS_DIGITS = 10   # 9_999_999_999 s (year 2286) still fits int64 nanoseconds
_MAX_INT_DIGITS = 18       # integer stamps (us/ns): 18 digits, or 19 below 9e18, fit int64 (ns of today: 19)
_NON_BLANK = re.compile(rb"\S")


def _row_of(rows, i):
    return int(rows[i]) if rows is not None else int(i) + 2


def parse_decimal_seconds(strings: np.ndarray, path="", rows=None) -> np.ndarray:
    """Decimal seconds strings ("1630597331.123456789") -> int64 ns without going through float.

    Digits beyond the ninth decimal are truncated. Signs, exponents and empty integer parts are
    errors (``InputError`` naming the row)."""
    s = np.char.strip(np.asarray(strings, dtype=str).reshape(-1))
    if len(s) == 0:
        return np.zeros(0, np.int64)
    whole, _, frac = np.char.partition(s, ".").T
    frac = np.char.rstrip(frac)
    ok_frac = np.char.isdigit(frac) | (np.char.str_len(frac) == 0)
    bad = ~(np.char.isdigit(whole) & ok_frac) | (np.char.str_len(whole) > _MAX_SECONDS_DIGITS)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: row {_row_of(rows, i)}: time stamp {str(strings[i]).strip()!r} is not a "
                         "decimal number of seconds")
    frac = np.char.ljust(frac, 9, "0")
    if np.any(np.char.str_len(frac) > 9):
        frac = np.array([f[:9] for f in frac])      # only reached for > ns resolution (rare)
    return whole.astype(np.int64) * 1_000_000_000 + frac.astype(np.int64)


def _auto_unit(first: int) -> str:
    return "ns" if first > 1e17 else "us" if first > 1e14 else "ms" if first > 1e11 else "s"


def stamps_to_ns(raw: np.ndarray, unit: str, path="", rows=None) -> tuple[np.ndarray, str]:
    """Integer or decimal stamps (as strings) -> int64 ns. ``unit``: 's', 'ms', 'us', 'ns' or 'auto'
    (decimal point anywhere -> seconds; else decided from the magnitude of the first stamp:
    ~1e9 s, ~1e12 ms, ~1e15 us, ~1e18 ns for present-day UNIX time)."""
    raw = np.char.strip(np.asarray(raw, dtype=str))
    has_dot = np.char.find(raw, ".") >= 0
    if unit == "auto":
        if has_dot.any():
            unit = "s"
        else:
            try:
                unit = _auto_unit(int(raw[0]))
            except ValueError:
                raise InputError(f"{path}: row {_row_of(rows, 0)}: time stamp {str(raw[0])!r} is not an "
                                 "integer") from None
    if unit not in ("s", "ms", "us", "ns"):
        raise ValueError(f"stamp unit must be 's', 'ms', 'us', 'ns' or 'auto', got {unit!r}")
    if unit == "s":
        return parse_decimal_seconds(raw, path, rows), unit
    if has_dot.any():
        i = int(np.argmax(has_dot))
        raise InputError(f"{path}: row {_row_of(rows, i)}: stamp {str(raw[i])!r} "
                         f"has a decimal point but the unit is integer {unit}")
    bad = ~np.char.isdigit(raw) | (np.char.str_len(raw) > _MAX_INT_DIGITS + 1)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: row {_row_of(rows, i)}: time stamp {str(raw[i])!r} is not a non-negative "
                         f"integer number of {unit} (or out of range)")
    v = raw.astype(np.int64)
    scale = {"ns": 1, "us": 1_000, "ms": 1_000_000}[unit]
    if unit != "ns" and v.max() > np.iinfo(np.int64).max // scale:
        i = int(np.argmax(v))
        raise InputError(f"{path}: row {_row_of(rows, i)}: time stamp {str(raw[i])!r} {unit} overflows int64 ns")
    return v * scale, unit


# ---------------------------------------------------------------------------------------------
# fast path
class _Refused(Exception):
    """The fast parser does not handle this file; the precise parser decides."""


def _fast_stamps(buf: np.ndarray, a: np.ndarray, b: np.ndarray, unit: str) -> tuple[np.ndarray, str]:
    """Parse the byte fields ``buf[a[i]:b[i]]`` (digits and at most one '.') to int64 ns.

    Vectorised over rows; the loop runs over the <= 30 character positions of the field."""
    w = b - a
    if len(w) == 0 or w.min() < 1 or w.max() > 30:
        raise _Refused
    n, W = len(w), int(w.max())
    last = len(buf) - 1
    chars = [buf[np.minimum(a + j, last)] for j in range(W)]
    p = w.copy()                                           # position of the dot (or field end)
    ndot = np.zeros(n, np.int64)
    for j, c in enumerate(chars):
        inside = j < w
        is_dot = inside & (c == 46)
        if np.any(inside & ~is_dot & ((c < 48) | (c > 57))):
            raise _Refused                                 # sign, exponent, blank, letter, ...
        ndot += is_dot
        p = np.where(is_dot & (ndot == 1), j, p)
    if ndot.max() > 1 or p.min() < 1:                      # "1.2.3" or ".5"
        raise _Refused
    if unit == "auto":
        unit = "s" if ndot.any() else None
    elif unit != "s" and ndot.any():
        raise _Refused                                     # the precise path words the error
    if p.max() > (_MAX_SECONDS_DIGITS if unit == "s" else _MAX_INT_DIGITS + 1):
        raise _Refused
    if unit != "s" and np.any((p == _MAX_INT_DIGITS + 1) & (chars[0] > 56)):
        raise _Refused                                     # 19 digits from 9e18 on may overflow int64
    whole = np.zeros(n, np.int64)
    frac = np.zeros(n, np.int64)
    for j, c in enumerate(chars):
        d = c.astype(np.int64) - 48
        whole = np.where(j < p, whole * 10 + d, whole)
        k = j - p - 1                                      # index of the decimal (0 = tenths)
        frac = np.where((k >= 0) & (k < 9) & (j < w), frac + d * 10 ** np.clip(8 - k, 0, 8), frac)
    if unit is None:
        unit = _auto_unit(int(whole[0]))
    if unit == "s":
        return whole * 1_000_000_000 + frac, unit
    scale = {"ns": 1, "us": 1_000, "ms": 1_000_000}[unit]
    if whole.max() > np.iinfo(np.int64).max // scale:
        raise _Refused
    return whole * scale, unit


def _fast_parse(data: bytes, header_len: int, header: list, sc: int, stamp_unit: str):
    """Clean files only: (rows, stamps ns, unit, values (n, ncol) float with NaN in the stamp column)."""
    buf = np.frombuffer(data, dtype=np.uint8)
    start = header_len
    end = len(buf)
    while end > start and buf[end - 1] in (10, 13, 32):
        end -= 1
    if end <= start:
        raise _Refused
    body = buf[start:end]
    nl = np.flatnonzero(body == 10)
    ls = np.concatenate([[0], nl + 1])
    le = np.concatenate([nl, [len(body)]])
    if np.any(le <= ls):                                 # blank line
        raise _Refused
    n_cr = data.count(b"\r", start, end)
    if n_cr:                                             # CRLF line ends are fine, other CRs are not
        crlf = body[le - 1] == 13
        if crlf.sum() != n_cr:
            raise _Refused
        le = le - crlf
        if np.any(le <= ls):
            raise _Refused
    ncol = len(header)
    commas = np.flatnonzero(body == 44)
    first = np.searchsorted(commas, ls)
    nc = np.searchsorted(commas, le) - first
    if np.any(nc != ncol - 1):
        raise _Refused
    fa = ls if sc == 0 else commas[first + sc - 1] + 1
    fb = le if sc == ncol - 1 else commas[first + sc]
    stamps, unit = _fast_stamps(body, fa, fb, stamp_unit)
    others = [j for j in range(ncol) if j != sc]
    values = np.full((len(ls), ncol), np.nan)
    if others:
        try:
            v = np.loadtxt(io.BytesIO(data[start:end]), delimiter=",", comments=None, usecols=others,
                           ndmin=2, dtype=float)
        except ValueError:
            raise _Refused from None
        if v.shape != (len(ls), len(others)):
            raise _Refused
        values[:, others] = v
    return np.arange(2, len(ls) + 2), stamps, unit, values


# ---------------------------------------------------------------------------------------------
# precise path
def _precise_parse(path, lines: list, header: list, required: list, sc: int, stamp_unit: str):
    """Per-row split with exact diagnosis. Returns (rows, stamps, unit, values, numeric mask, raw)."""
    body = [(i + 1, ln) for i, ln in enumerate(lines) if i > 0 and ln.strip()]
    if not body:
        raise InputError(f"{path}: no data rows after the header")
    rows = np.array([r for r, _ in body])
    ncol = len(header)
    fields = [ln.split(",") for _, ln in body]
    lens = np.fromiter((len(f) for f in fields), int, len(fields))
    if np.any(lens != ncol):
        i = int(np.argmax(lens != ncol))
        raise InputError(f"{path}: row {rows[i]}: {lens[i]} fields, expected {ncol} "
                         f"({'truncated row' if lens[i] < ncol else 'extra fields'})")
    arr = np.char.strip(np.array(fields, dtype=str))
    stamps, unit = stamps_to_ns(arr[:, sc], stamp_unit, path, rows)
    values = np.full((len(rows), ncol), np.nan)
    numeric = np.zeros(ncol, bool)
    for j, name in enumerate(header):
        if j == sc:
            continue
        try:
            values[:, j] = arr[:, j].astype(float)
            numeric[j] = True
        except ValueError:
            if name not in required:
                continue                                  # non-numeric extra column: ignored
            for i, x in enumerate(arr[:, j]):
                try:
                    float(x)
                except ValueError:
                    raise InputError(f"{path}: row {rows[i]}: column '{name}' = {str(x)!r} is not a number") from None
            raise
    return rows, stamps, unit, values, numeric, arr


def read_table(path, required: list[str], stamp_column: str = "GPSTime", stamp_unit: str = "auto",
               allow_backwards: bool = False) -> Table:
    """Read a comma-separated file with a header row. Returns float columns for ``required``
    (other numeric columns are kept too) and the stamps in int64 ns (see :func:`stamps_to_ns`
    for ``stamp_unit``). Required columns must be finite; exact duplicate rows are dropped."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    data = path.read_bytes()
    nl = data.find(b"\n")
    header_line = (data if nl < 0 else data[:nl]).decode("utf-8", errors="replace").lstrip("\ufeff")
    if _NON_BLANK.search(data) is None or not header_line.strip():
        raise InputError(f"{path}: empty file (expected a header row with "
                         f"{', '.join([stamp_column] + list(required))})")
    header = [h.strip() for h in header_line.split(",")]
    missing = [c for c in [stamp_column] + list(required) if c not in header]
    if missing:
        raise InputError(f"{path}: row 1: missing column(s) {missing}; header is {header}")
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise InputError(f"{path}: row 1: duplicate column name(s) {dup} in the header")
    if nl < 0 or _NON_BLANK.search(data, nl + 1) is None:
        raise InputError(f"{path}: no data rows after the header")
    sc = header.index(stamp_column)
    ncol = len(header)
    try:
        rows, stamps, unit, values = _fast_parse(data, nl + 1, header, sc, stamp_unit)
        numeric = np.ones(ncol, bool)
        numeric[sc] = False
        raw = None
    except _Refused:
        lines = data.decode("utf-8", errors="replace").splitlines()
        rows, stamps, unit, values, numeric, raw = _precise_parse(path, lines, header, list(required), sc,
                                                                  stamp_unit)
    for name in required:
        j = header.index(name)
        bad = ~np.isfinite(values[:, j])
        if bad.any():
            i = int(np.argmax(bad))
            shown = raw[i, j] if raw is not None else str(values[i, j])
            raise InputError(f"{path}: row {rows[i]}: column '{name}' is {shown} (NaN/inf not allowed)")
    repairs = []
    d = np.diff(stamps)
    if np.any(d == 0):
        dup = np.flatnonzero(d == 0) + 1
        a, b = values[dup], values[dup - 1]
        same_v = (a == b) | (np.isnan(a) & np.isnan(b))
        if raw is not None:                                # non-numeric extra columns: compare text
            same_v = np.where(numeric[None, :], same_v, raw[dup] == raw[dup - 1])
        same_v[:, sc] = True
        same = np.all(same_v, axis=1)
        if not same.all():
            i = dup[int(np.argmax(~same))]
            j = int(np.argmax(~same_v[int(np.argmax(~same))]))
            raise InputError(f"{path}: row {rows[i]}: duplicate time stamp {_fmt_stamp(stamps[i], unit)} with "
                             f"different data than row {rows[i - 1]} (column '{header[j]}')")
        keep = np.ones(len(stamps), bool)
        keep[dup] = False
        repairs.append(f"{path.name}: dropped {len(dup)} exact duplicate row(s), first at row {rows[dup[0]]}")
        stamps, rows, values = stamps[keep], rows[keep], values[keep]
        d = np.diff(stamps)
    if not allow_backwards and np.any(d < 0):
        i = int(np.argmax(d < 0)) + 1
        raise InputError(f"{path}: row {rows[i]}: time stamp goes backwards by {-d[i - 1] * 1e-9:.6f} s "
                         f"relative to row {rows[i - 1]} (non-monotonic stamps)")
    cols = {name: values[:, j] for j, name in enumerate(header) if j != sc and numeric[j]}
    return Table(path, stamps, cols, rows, repairs, unit)


def read_yaml(path, what: str):
    """The parsed content of the YAML (or JSON) file ``path``; InputError naming the file when it is
    missing or does not parse (``what``: e.g. "config file", "column map")."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} not found")
    import yaml
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise InputError(f"{path}: cannot parse the {what} ({e})") from None


def _fmt_stamp(ns: int, unit: str) -> str:
    ns = int(ns)
    if unit == "s":
        return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s"
    scale = {"ns": 1, "us": 1_000, "ms": 1_000_000}[unit]
    return f"{ns // scale} {unit}"


def check_gaps(table: Table, max_gap_s: float, what: str):
    """Raise if consecutive stamps are more than ``max_gap_s`` apart (a logging gap)."""
    d = np.diff(table.stamps) * 1e-9
    if len(d) and d.max() > max_gap_s:
        i = int(np.argmax(d)) + 1
        raise InputError(f"{table.path}: row {table.rows[i]}: {d[i - 1]:.3f} s gap in the {what} stream "
                         f"after row {table.rows[i - 1]} (limit {max_gap_s:g} s); split the recording or "
                         "raise the limit (--max-gap-s)")
