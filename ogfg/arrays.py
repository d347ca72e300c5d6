"""Small integer-array helpers used on hot paths.

numpy 2.4's ``np.unique`` / ``np.union1d`` / ``np.isin`` on int64 take a hash path that was measured
~30x slower than sorting and comparing neighbours (DEVELOPERS.md, measured facts).
"""
from __future__ import annotations

import numpy as np


def run_starts(a_sorted) -> tuple[np.ndarray, np.ndarray]:
    """(value, first index) of each run of equal values in a sorted array."""
    a_sorted = np.asarray(a_sorted)
    if not len(a_sorted):
        return a_sorted, np.zeros(0, np.int64)
    first = np.flatnonzero(np.concatenate([[True], a_sorted[1:] != a_sorted[:-1]]))
    return a_sorted[first], first


def sorted_unique(a) -> np.ndarray:
    """Sorted unique values of an integer array (any order in)."""
    return run_starts(np.sort(np.asarray(a).ravel(), kind="stable"))[0]
