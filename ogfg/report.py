"""The results page of a run: ``report.html`` (one self-contained file: no scripts, no external
resources; the figures are embedded as base64 PNG) and the summary table the CLI prints.

The page holds the command line and the resolved options, the OG vs smoothed table with what each
number means, the figures with what to look for, warnings and input repairs, the input sources,
the run times (progress stages) and links to every file of the results folder.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import json
from dataclasses import dataclass, field
from pathlib import Path

from . import __version__

MEANING = {
    "t_err": "Boreas leaderboard metric (the KITTI odometry metric in SE(2), as pyboreas computes it): "
             "the position drift over every path segment of 100, 200, ..., 800 m, in % of the segment "
             "length, averaged over all segments. Lower is better (the paper's OG on real Boreas: 0.20 %).",
    "r_err": "Heading drift over the same segments, in degrees per 100 m of path.",
    "ate": "Absolute trajectory error: RMS distance between estimated and true positions after the best "
           "rigid 2-D fit (rotation + translation) of the whole trajectory.",
    "episodes": "Simulated drives only: true slip episodes (simulator labels) in which the smoother flagged "
                "at least one 0.1 s keyframe interval (slip residual beyond its 99 % chi-square gate); a "
                "false alarm is a run of flagged intervals that touches no true slip. OG cannot detect slip.",
    "flags": "Per keyframe interval: precision = flagged intervals that truly slip / all flagged; recall = "
             "truly slipping intervals that are flagged / all truly slipping; F1 their harmonic mean.",
    "rpe": "Mean translation error of the smoothed trajectory over 1 s windows [m], in windows that overlap "
           "true slip and in the others.",
    "nees": "Normalised estimation error squared of the keyframe poses against GT (3 degrees of freedom): "
            "a mean near 3 means honest covariances, below 3 cautious ones, above 3 over-confident ones.",
    "flagged": "Keyframe intervals whose wheel disagrees with the redundant information (slip residual beyond "
               "the 99 % chi-square gate): the smoother's slip flags, in slip.csv.",
    "time": "Wall time of the estimator alone (OG dead reckoning; the smoother: graph build, solve and "
            "covariances), from the progress lines.",
    "length": "Length of the ground-truth path that was evaluated.",
}

FILE_NOTES = {
    "report.html": "this page",
    "metrics.json": "every metric of this page and more (per segment length, devkit 3-D numbers, timings, "
                    "input repairs), machine readable",
    "trajectory.png": "top view: OG (and smoothed) vs ground truth, slip marked on the path",
    "speed.png": "wheel encoder speed vs the ground speed of the wheel, slip shaded",
    "slip.png": "slip-prior weights and estimated slip velocity",
    "bias.png": "gyro bias estimate with its ±3σ band",
    "segment_errors.png": "translation and rotation error per segment length",
    "slip.csv": "per keyframe interval: weight, flag, estimated forward / lateral slip [m/s] (and the truth)",
    "bias.csv": "gyro bias [rad/s] per keyframe with its standard deviation (and the truth)",
    "pose_covariance.csv": "keyframe poses (GT frame) with their marginal covariances",
    "smoother_report.txt": "which redundant information the smoother had (observability)",
}

FIGURE_NOTES = {
    "trajectory_png": "OG integrates the wheel through every slip: after a drift its heading and position stay off. "
                      "The band on the ground-truth path marks true slip (simulator), the dots on the smoothed "
                      "path the intervals the smoother flagged.",
    "speed_png": "While the wheel slips, its rolling speed (orange) leaves the ground speed of the wheel point "
                 "(grey: ground truth; blue: the smoother's estimate from the accelerometer and the vehicle "
                 "model). Blue shading: flagged intervals; the strip along the bottom: true slip.",
    "slip_png": "Top: the robust weight of each interval's zero-slip prior (1 = the wheel agrees with the rest, "
                "-> 0 = slipping). Bottom: the estimated slip velocity (rolling minus ground speed forward, "
                "and sideways), with the simulator's truth in black.",
    "bias_png": "The smoothed gyro bias with its ±3σ band, OG's stop-to-stop estimate and the true bias "
                "(simulated drives).",
    "segments_png": "KITTI-style errors per segment length: the table's numbers are the means over these "
                    "segments.",
}
FIGURE_ORDER = ("trajectory_png", "speed_png", "slip_png", "bias_png", "segments_png")


@dataclass
class Row:
    label: str
    og: str
    smoothed: str | None
    meaning: str


@dataclass
class RunInfo:
    """What the page says about the run besides the metrics."""
    command: str                                   # the command line as typed
    title: str
    options: dict = field(default_factory=dict)    # resolved options (name -> value)
    sources: dict = field(default_factory=dict)    # what fed what (Drive.sources), calibration
    warnings: list = field(default_factory=list)
    repairs: list = field(default_factory=list)
    notes: list = field(default_factory=list)      # e.g. the smoother's observability report
    stages: list = field(default_factory=list)     # (label, seconds) progress stages


def _num(m: dict | None, key: str, fmt: str) -> str:
    v = (m or {}).get(key)
    return "n/a" if v is None else format(v, fmt)


def stage_time(stages, *prefixes) -> float | None:
    """Summed seconds of the progress stages whose label starts with one of ``prefixes``."""
    ts = [dt for label, dt in stages if label.startswith(prefixes)]
    return sum(ts) if ts else None


def summary_rows(metrics: dict | None, smoothed: bool, stages=(), details: bool = False,
                 n_flagged: int | None = None) -> list[Row]:
    """The OG vs smoothed table. ``metrics``: the run's metrics.json dict (smoothed at the top level
    and OG under ``"og"`` for a smoother run; OG at the top level otherwise; None without GT).
    ``stages``: progress (label, s) for the run times; ``n_flagged``: the smoother's flagged
    intervals (shown when there are no true labels). ``details`` adds flag precision/recall, RPE
    inside/outside slip and NEES (the report's table)."""
    og = (metrics or {}).get("og") if smoothed else metrics
    sm = metrics if smoothed else None
    rows = []
    if metrics is not None:
        def pair(key, fmt, label, meaning):
            rows.append(Row(label, _num(og, key, fmt), _num(sm, key, fmt) if smoothed else None, MEANING[meaning]))
        pair("t_err_percent", ".3f", "translation error [%]", "t_err")
        pair("r_err_deg_per_100m", ".4f", "rotation error [deg/100 m]", "r_err")
        pair("ate_rmse_m", ".2f", "ATE RMSE [m]", "ate")
    if smoothed:
        fl = (metrics or {}).get("slip_flags")
        if fl:
            rows.append(Row("slip episodes found / true", "-",
                            f"{fl['episodes_detected']} of {fl['episodes']}, {fl['false_alarm_runs']} false alarm(s)",
                            MEANING["episodes"]))
            if details:
                rows.append(Row("slip flags precision / recall / F1", "-",
                                f"{fl['precision']:.2f} / {fl['recall']:.2f} / {fl['f1']:.2f}", MEANING["flags"]))
        elif n_flagged is not None:
            rows.append(Row("flagged intervals", "-", str(n_flagged), MEANING["flagged"]))
        rpe = (metrics or {}).get("rpe")
        if details and rpe and rpe.get("rpe_inside_slip_m") is not None:
            rows.append(Row("RPE 1 s inside / outside slip [m]", "-",
                            f"{rpe['rpe_inside_slip_m']:.3f} / {rpe['rpe_outside_slip_m']:.4f}", MEANING["rpe"]))
        nees = (metrics or {}).get("nees")
        if details and nees:
            rows.append(Row("NEES mean (expected 3)", "-", f"{nees['nees_mean']:.2f}", MEANING["nees"]))
    t_og = stage_time(stages, "OG")
    t_sm = stage_time(stages, "batch smoothing", "iSAM2")
    if t_og is not None or t_sm is not None:
        rows.append(Row("run time [s]", "n/a" if t_og is None else f"{t_og:.2f}",
                        ("n/a" if t_sm is None else f"{t_sm:.2f}") if smoothed else None, MEANING["time"]))
    if details and metrics is not None and metrics.get("path_length_m") is not None:
        rows.append(Row("evaluated path [km]", f"{metrics['path_length_m'] / 1000:.2f}",
                        f"{metrics['path_length_m'] / 1000:.2f}" if smoothed else None, MEANING["length"]))
    return rows


def format_table(rows: list[Row]) -> str:
    """The summary table as aligned text (terminal)."""
    if not rows:
        return ""
    smoothed = any(r.smoothed is not None for r in rows)
    head = ["", "OG"] + (["smoothed"] if smoothed else [])
    body = [[r.label, r.og] + ([r.smoothed or ""] if smoothed else []) for r in rows]
    w = [max(len(x[i]) for x in [head] + body) for i in range(len(head))]
    lines = ["  " + "  ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(x)) for x in [head] + body]
    return "\n".join(lines)


# -- the page ---------------------------------------------------------------------------------------
_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;margin-top:1.8em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #ddd;padding:.3em .6em;vertical-align:top}
th{background:#f4f4f4;text-align:left;white-space:nowrap}td.n{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
td.m{font-size:.9em;color:#444}code,pre{background:#f6f6f6;border-radius:3px}pre{padding:.6em;overflow-x:auto}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #eee}figcaption{font-size:.9em;color:#444}
.warn{color:#8a4b00}.small{font-size:.85em;color:#666}
"""


def _e(x) -> str:
    return html.escape(str(x))


def _img(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _kv_table(d: dict) -> str:
    rows = "".join(f"<tr><th>{_e(k)}</th><td><code>{_e(_short(v))}</code></td></tr>" for k, v in d.items())
    return f"<table>{rows}</table>"


def _short(v) -> str:
    s = v if isinstance(v, str) else json.dumps(v, default=str)
    return s if len(s) <= 300 else s[:300] + " ..."


def write_report(out_dir, info: RunInfo, metrics: dict | None, figures: dict, smoothed: bool,
                 n_flagged: int | None = None) -> Path:
    """Write ``out_dir/report.html`` (see the module docstring); returns its path. ``figures``:
    name -> PNG path (``ogfg.figures.run_figures``); every file in ``out_dir`` gets a link."""
    out = Path(out_dir)
    rows = summary_rows(metrics, smoothed, info.stages, details=True, n_flagged=n_flagged)
    parts = [f"<h1>{_e(info.title)}</h1>",
             f"<p class='small'>ogfg {_e(__version__)}, {_e(_dt.datetime.now().strftime('%Y-%m-%d %H:%M'))}. "
             f"Results folder: <code>{_e(out.resolve())}</code></p>",
             f"<pre>{_e(info.command)}</pre>"]
    parts.append("<h2>Result</h2>")
    if rows:
        head = "<tr><th></th><th>OG</th>" + ("<th>smoothed</th>" if smoothed else "") + "<th>what it means</th></tr>"
        body = "".join(f"<tr><th>{_e(r.label)}</th><td class='n'>{_e(r.og)}</td>"
                       + (f"<td class='n'>{_e(r.smoothed or '')}</td>" if smoothed else "")
                       + f"<td class='m'>{_e(r.meaning)}</td></tr>" for r in rows)
        parts.append(f"<table>{head}{body}</table>")
    if metrics is None:
        parts.append("<p>No ground truth in this recording: no error metrics, the estimates only.</p>")
    if info.warnings or info.repairs:
        parts.append("<h2>Warnings and input repairs</h2><ul>"
                     + "".join(f"<li class='warn'>{_e(_warning(w))}</li>" for w in info.warnings)
                     + "".join(f"<li>repaired: {_e(r)}</li>" for r in info.repairs) + "</ul>")
    notes = [n for n in info.notes if n not in info.warnings]
    if notes:
        parts.append("<h2>What the estimator had</h2><ul>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>")
    figs = [(k, figures[k]) for k in FIGURE_ORDER if k in figures] + \
           [(k, v) for k, v in figures.items() if k not in FIGURE_ORDER]
    if figs:
        parts.append("<h2>Figures</h2>")
        for k, p in figs:
            p = Path(p)
            parts.append(f"<figure><img src='{_img(p)}' alt='{_e(p.name)}'><figcaption>"
                         f"<a href='{_e(p.name)}'>{_e(p.name)}</a>: {_e(FIGURE_NOTES.get(k, ''))}</figcaption></figure>")
    parts.append("<h2>Files</h2><table><tr><th>file</th><th>size</th><th>what it holds</th></tr>")
    for p in sorted(out.iterdir()):
        if p.is_file() and not p.name.startswith("."):
            note = file_note(p.name, metrics)
            size = "" if p.name == "report.html" else _size(p.stat().st_size)
            parts.append(f"<tr><td><a href='{_e(p.name)}'>{_e(p.name)}</a></td><td class='n'>{size}</td>"
                         f"<td class='m'>{_e(note)}</td></tr>")
    parts.append("</table>")
    parts.append("<h2>Options</h2>" + _kv_table(info.options))
    if info.sources:
        parts.append("<h2>Inputs</h2>" + _kv_table(info.sources))
    if info.stages:
        total = sum(dt for _, dt in info.stages)
        parts.append("<h2>Run times</h2><table>" + "".join(
            f"<tr><td>{_e(label)}</td><td class='n'>{dt:.2f} s</td></tr>" for label, dt in info.stages)
            + f"<tr><th>sum of the stages</th><td class='n'>{total:.2f} s</td></tr></table>")
    page = ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>{_e(info.title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


def _warning(w: str) -> str:
    return w if w.lower().startswith(("warning", "note:")) else f"warning: {w}"


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB" if n >= 1e3 else f"{n} B"


def file_note(name: str, metrics: dict | None = None) -> str:
    """What a file of a results folder holds (by its name)."""
    if name in FILE_NOTES:
        return FILE_NOTES[name]
    seq = (metrics or {}).get("sequence")
    if name.endswith("_gt_tum.txt"):
        return "ground truth in TUM format (GT frame, ENU), the reference for the file above"
    if name.endswith("_tum.txt"):
        gt = name[:-len("_tum.txt")] + "_gt_tum.txt"
        return (f"the estimate in TUM format (t x y z qx qy qz qw; GT frame, ENU, aligned at the first GT stamp); "
                f"evo_ape tum {gt} {name}")
    if name.endswith(".txt") and (seq is None or name == f"{seq}.txt"):
        return ("Boreas leaderboard file: T_k_0 of the radar frame (z down) at every radar stamp; "
                "score it with ogfg eval or pyboreas")
    return ""
