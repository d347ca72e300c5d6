"""Helpers shared by the experiment scripts (run as ``python experiments/X.py``, so this folder is on
``sys.path``): Markdown/CSV tables, pooled flag scores, the common command-line options and a
best-of timer."""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np


def fmt(v, digits: int = 4) -> str:
    """A table cell: floats with ``digits`` decimals below 10, fewer above; '-' for None/NaN."""
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "-"
        return f"{v:.{digits}f}" if abs(v) < 10 else (f"{v:.2f}" if abs(v) < 1000 else f"{v:.0f}")
    return "-" if v is None else str(v)


def md_table(rows: list[dict], cols=None) -> str:
    cols = cols or list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def write_csv(path, rows: list[dict]):
    cols = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)


def best_of(fn, n: int = 3):
    """(best wall time [s] of ``n`` calls, the last result)."""
    best, out = float("inf"), None
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def prf(tp, flagged, true):
    """Pooled precision, recall, F1 from counts: NaN where undefined (no flags / no true labels),
    F1 0 when there are true labels but no hit."""
    p = tp / flagged if flagged else float("nan")
    r = tp / true if true else float("nan")
    f1 = 2 * p * r / (p + r) if flagged and true and (p + r) > 0 else (0.0 if true else float("nan"))
    return p, r, f1


def seeded_run_parser(doc: str, quick_help: str, duration_s: float, out: Path) -> argparse.ArgumentParser:
    """The options of the simulated-drive tables: --quick, --seeds (3), --duration, --out."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=quick_help)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=duration_s, metavar="S",
                    help=f"drive length [s] (default {duration_s:g})")
    ap.add_argument("--out", type=Path, default=out)
    return ap


def run_grid(fn, names, routes, seeds, duration, describe):
    """``fn(name, route, seed, duration)`` for every scenario x route x seed (a loop per simulated
    drive), printing ``describe(row)`` after each; returns the rows."""
    rows = []
    for name in names:
        for route in routes:
            for seed in seeds:
                r = fn(name, route, seed, duration)
                rows.append(r)
                print(f"  {name:20s} {route:8s} seed {seed}: {describe(r)}", flush=True)
    return rows
