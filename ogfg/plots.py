"""Figures (PNG, matplotlib's Agg backend): ``draw_*`` functions draw into given Axes, ``save_figure``
makes the PNG, and the ``plot_*`` wrappers are the one-call figures the pipeline writes.

One colour per source in every figure (Okabe-Ito, readable in greyscale and by colour-blind
readers): ground truth black, OG (and the wheel encoder it integrates) orange, the slip-aware
smoother blue; true slip (simulator labels) reddish purple, flagged slip light blue. Fonts and
line widths are sized for a 7 inch wide figure printed at its size (a two-column paper width).

Units on the axes: metres (ENU east/north), seconds since the first encoder sample, m/s, mrad/s.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from .trajectory import Trajectory  # noqa: E402

COLORS = {"GT": "#000000", "OG": "#E69F00", "smoothed": "#0072B2", "true slip": "#CC79A7",
          "flagged": "#56B4E9", "other": "#009E73"}
_ALIASES = {"og": "OG", "wheel": "OG", "encoder": "OG", "smoothed": "smoothed", "smoother": "smoothed",
            "gt": "GT", "ground truth": "GT", "reference": "GT"}
STYLE = {"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
         "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.2, "axes.grid": True,
         "grid.alpha": 0.3, "legend.framealpha": 0.85, "savefig.dpi": 150}


def color(label: str) -> str:
    """The colour of a source: 'OG' (also 'wheel ...', 'encoder ...'), 'smoothed', 'GT' ('ground
    truth'), 'true slip', 'flagged' -- by the label's first word, case-insensitive; green otherwise."""
    if label in COLORS:
        return COLORS[label]
    low = label.lower()
    key = next((v for k, v in _ALIASES.items() if low == k or low.startswith(k + " ")), None)
    return COLORS.get(key, COLORS["other"])


def save_figure(path, draw, figsize=(7.0, 4.0), nrows: int = 1, ncols: int = 1, sharex: bool = False,
                title: str = "", height_ratios=None) -> Path:
    """Make a figure of ``nrows x ncols`` Axes, call ``draw(*axes)``, save it as PNG at ``path``."""
    with plt.rc_context(STYLE):
        fig = Figure(figsize=figsize)
        axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False,
                            gridspec_kw={"height_ratios": height_ratios} if height_ratios else None)
        draw(*axes.ravel())
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(path)
    return Path(path)


def runs(mask) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a boolean array."""
    m = np.concatenate([[0], np.asarray(mask, bool).astype(np.int8), [0]])
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


# -- drawing into Axes ------------------------------------------------------------------------------
def draw_trajectories(ax, gt: Trajectory | None, estimates: dict[str, Trajectory], true_slip=None,
                      flagged=None, flagged_on: str = "smoothed"):
    """Top view (east/north [m]) of the estimates against ground truth. ``true_slip`` /
    ``flagged``: lists of (t_start, t_end) int64 ns intervals, marked on the GT path (a wide band)
    and on the ``flagged_on`` estimate (dots), where those trajectories cover them."""
    if gt is not None:
        ax.plot(gt.poses[:, 0], gt.poses[:, 1], color=color("GT"), lw=1.6, alpha=0.7, label="ground truth")
    for name, tr in estimates.items():
        ax.plot(tr.poses[:, 0], tr.poses[:, 1], color=color(name), lw=1.2, label=name)
    ref = gt if gt is not None else next(iter(estimates.values()))
    marks = ((true_slip, gt, "true slip", "true slip", dict(lw=7, alpha=0.35, solid_capstyle="round")),
             (flagged, estimates.get(flagged_on), "flagged", "flagged slip", dict(ls="none", marker="o", ms=2.5)))
    for intervals, tr, key, label, style in marks:
        if not intervals or tr is None:
            continue
        for i, (a, b) in enumerate(intervals):            # a loop per episode
            m = (tr.stamps >= a) & (tr.stamps <= b)
            pts = tr.poses[m] if m.sum() >= 2 else tr.interpolate(np.clip([a, b], tr.stamps[0], tr.stamps[-1])).poses
            ax.plot(pts[:, 0], pts[:, 1], color=color(key), label=label if i == 0 else None, **style)
    ax.plot(ref.poses[0, 0], ref.poses[0, 1], "o", color=color("GT"), mfc="white", ms=6, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.legend(loc="best")


def shade(ax, intervals_s, key: str, label: str, band=None):
    """Shade (t0, t1) intervals [s] across the Axes, or, with ``band=(y0, y1)`` (Axes fractions),
    as a strip at that height."""
    y0, y1 = band if band is not None else (0.0, 1.0)
    alpha = 0.9 if band is not None else 0.25
    for i, (a, b) in enumerate(intervals_s):          # a loop per episode
        ax.axvspan(a, b, ymin=y0, ymax=y1, color=color(key), alpha=alpha, lw=0, label=label if i == 0 else None)


def shade_slip(ax, flagged_s=None, true_s=None):
    """Flagged intervals shaded over the whole height, true slip as a strip along the bottom."""
    if flagged_s:
        shade(ax, flagged_s, "flagged", "flagged slip")
    if true_s:
        shade(ax, true_s, "true slip", "true slip", band=(0.0, 0.05))


def draw_speed(ax, series: dict[str, tuple], flagged_s=None, true_s=None):
    """Speeds over time: ``series`` maps a label to (t [s], v [m/s]) (e.g. the wheel encoder's
    rolling speed and the GT / smoothed ground speed of the wheel point). GT is drawn wide and
    light underneath and the smoothed speed dashed, so curves that coincide stay visible."""
    top = 0.0
    for name, (t, v) in sorted(series.items(), key=lambda kv: color(kv[0]) != COLORS["GT"]):   # GT first
        c = color(name)
        style = (dict(lw=2.4, alpha=0.45) if c == COLORS["GT"] else dict(lw=1.1, ls=(0, (4, 2))) if c == COLORS["smoothed"]
                 else dict(lw=1.0))
        ax.plot(t, v, color=c, label=name, **style)
        if np.isfinite(v).any():
            top = max(top, float(np.nanmax(v)))
    shade_slip(ax, flagged_s, true_s)
    ax.set_ylim(top=1.45 * top if top > 0 else None)        # room for the legend above the data
    ax.set_ylabel("speed [m/s]")
    ax.legend(loc="upper left", ncols=2)


def draw_slip_weight(ax, t, weight, threshold=None, flagged_s=None, true_s=None):
    """The robust weight of each interval's slip prior (1: consistent, -> 0: slipping)."""
    ax.plot(t, weight, color=color("smoothed"), lw=0.9, label="slip-prior weight")
    if threshold is not None:
        ax.axhline(threshold, color="k", lw=0.7, ls="--", label=f"flag threshold {threshold:g}")
    shade_slip(ax, flagged_s, true_s)
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("weight")
    ax.legend(loc="best", ncols=2)


def draw_slip_velocity(ax, t, u_long, u_lat, truth=None, flagged_s=None, true_s=None):
    """Estimated wheel slip velocity [m/s] (forward: rolling minus ground speed; lateral), and the
    simulator's (``truth`` = (t, long, lat)) dotted."""
    ax.plot(t, u_long, color=color("smoothed"), lw=1.0, label="estimated forward slip")
    ax.plot(t, u_lat, color=color("smoothed"), lw=1.0, ls="--", label="estimated lateral slip")
    if truth is not None:
        tt, ul, ua = truth
        ax.plot(tt, ul, color=color("GT"), lw=0.9, ls=":", label="true forward slip")
        ax.plot(tt, ua, color=color("GT"), lw=0.9, ls="-.", label="true lateral slip")
    shade_slip(ax, flagged_s, true_s)
    ax.set_ylabel("slip velocity [m/s]")
    ax.legend(loc="best", ncols=2)


def draw_bias(ax, t, bias, sigma=None, truth=None, og=None):
    """Gyro bias [mrad/s] over time [s]: the estimate with a +-3 sigma band, OG's estimate
    (``og`` = (t, b)) and the true bias (``truth`` = (t, b)) when known; inputs in rad/s."""
    b = np.asarray(bias) * 1e3
    if sigma is not None:
        s = 3e3 * np.asarray(sigma)
        ax.fill_between(t, b - s, b + s, color=color("smoothed"), alpha=0.25, lw=0, label="±3σ")
    ax.plot(t, b, color=color("smoothed"), label="smoothed")
    if og is not None:
        ax.plot(og[0], np.asarray(og[1]) * 1e3, color=color("OG"), lw=1.0, label="OG")
    if truth is not None:
        ax.plot(truth[0], np.asarray(truth[1]) * 1e3, color=color("GT"), ls="--", lw=1.0, label="true")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("gyro bias [mrad/s]")
    ax.legend(loc="best", ncols=2)


def draw_segment_errors(ax_t, ax_r, metrics: dict[str, dict]):
    """Translation [%] and rotation [deg/100 m] error per segment length [m], one line per estimate
    (``metrics``: label -> metrics dict with ``t_err_per_length`` / ``r_err_per_length``)."""
    for name, m in metrics.items():
        lt = sorted((float(k), v) for k, v in m.get("t_err_per_length", {}).items() if v is not None)
        if lt:
            ax_t.plot(*zip(*lt), "o-", color=color(name), ms=4, label=f"{name} ({m['t_err_percent']:.3f} %)")
        lr = sorted((float(k), v) for k, v in (m.get("r_err_per_length") or {}).items() if v is not None)
        if lr:                            # position-only ground truth has no rotation error
            ax_r.plot(*zip(*lr), "o-", color=color(name), ms=4,
                      label=f"{name} ({m['r_err_deg_per_100m']:.4f} deg/100 m)")
    for a, y in ((ax_t, "translation error [%]"), (ax_r, "rotation error [deg/100 m]")):
        a.set_xlabel("segment length [m]")
        a.set_ylabel(y)
        a.set_ylim(bottom=0)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="best")
        else:
            a.text(0.5, 0.5, "not available", transform=a.transAxes, ha="center", va="center")


# -- one-call figures ---------------------------------------------------------------------------------
def plot_trajectories(path, gt: Trajectory | None, estimates: dict[str, Trajectory], title="", true_slip=None,
                      flagged=None):
    """Top view of the estimates against ground truth (see :func:`draw_trajectories`); the figure's
    height follows the path's aspect ratio (7 inch wide)."""
    xy = np.concatenate([t.poses[:, :2] for t in ([gt] if gt is not None else []) + list(estimates.values())])
    span = np.ptp(xy, axis=0) + 1e-9
    height = float(np.clip(6.2 * span[1] / span[0] + 1.2, 3.5, 8.0))
    return save_figure(path, lambda ax: draw_trajectories(ax, gt, estimates, true_slip, flagged),
                       figsize=(7.0, height), title=title)


def plot_segment_errors(path, metrics: dict[str, dict], title=""):
    """Translation and rotation error per segment length (see :func:`draw_segment_errors`)."""
    return save_figure(path, lambda a, b: draw_segment_errors(a, b, metrics), figsize=(7.0, 3.2), ncols=2,
                       title=title)


def plot_bias(path, stamps, bias, sigma=None, truth=None, title="gyro bias", og=None):
    """Bias estimate over time with a +-3 sigma band; ``truth`` / ``og`` = (stamps ns, bias rad/s)."""
    t0 = np.asarray(stamps)[0]

    def sec(x):
        return (np.asarray(x) - t0) * 1e-9
    return save_figure(path, lambda ax: draw_bias(ax, sec(stamps), bias, sigma,
                                                  None if truth is None else (sec(truth[0]), truth[1]),
                                                  None if og is None else (sec(og[0]), og[1])),
                       figsize=(7.0, 3.0), title=title)
