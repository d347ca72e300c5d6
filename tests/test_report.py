"""report.html and the printed summary table (ogfg.report), the figures (ogfg.plots), and the page in
a headless browser (skipped without chromium; ``apt-get install -y chromium``)."""
import base64
import re
import shutil
import subprocess

import numpy as np
import pytest

from ogfg import plots as P
from ogfg import report as R
from ogfg.trajectory import Trajectory

METRICS = {"t_err_percent": 0.0221, "r_err_deg_per_100m": 0.00345, "ate_rmse_m": 0.052, "path_length_m": 1488.8,
           "sequence": "seq", "t_err_per_length": {"100": 0.03, "800": 0.02}, "r_err_per_length": {"100": 0.01},
           "og": {"t_err_percent": 1.3624, "r_err_deg_per_100m": 0.00932, "ate_rmse_m": 5.381,
                  "t_err_per_length": {"100": 1.4, "800": 1.3}},
           "slip_flags": {"precision": 1.0, "recall": 0.88, "f1": 0.94, "episodes": 2, "episodes_detected": 2,
                          "false_alarm_runs": 0},
           "rpe": {"rpe_inside_slip_m": 0.017, "rpe_outside_slip_m": 0.0015}, "nees": {"nees_mean": 0.22}}
STAGES = [("reading x", 1.0), ("OG (start values and increments)", 0.1), ("batch smoothing (gnc)", 0.9)]


def test_summary_table_og_vs_smoothed():
    rows = R.summary_rows(METRICS, smoothed=True, stages=STAGES)
    cells = {r.label: (r.og, r.smoothed) for r in rows}
    assert cells["translation error [%]"] == ("1.362", "0.022")
    assert cells["rotation error [deg/100 m]"] == ("0.0093", "0.0034")   # 0.00345 is stored just below
    assert cells["ATE RMSE [m]"] == ("5.38", "0.05")
    assert cells["slip episodes found / true"] == ("-", "2 of 2, 0 false alarm(s)")
    assert cells["run time [s]"] == ("0.10", "0.90")
    assert all(r.meaning for r in rows)
    text = R.format_table(rows)
    lines = text.splitlines()
    assert lines[0].split() == ["OG", "smoothed"] and len(lines) == 1 + len(rows)
    assert len({len(x) for x in lines}) == 1                              # aligned columns
    detail = {r.label for r in R.summary_rows(METRICS, True, STAGES, details=True)}
    assert {"slip flags precision / recall / F1", "RPE 1 s inside / outside slip [m]", "NEES mean (expected 3)"} <= detail


def test_summary_table_og_only_position_only_and_without_gt():
    og_only = {k: METRICS["og"][k] for k in ("t_err_percent", "ate_rmse_m")}          # position-only GT: no r_err
    rows = R.summary_rows(og_only, smoothed=False, stages=STAGES[:2])
    cells = {r.label: (r.og, r.smoothed) for r in rows}
    assert cells["translation error [%]"] == ("1.362", None) and cells["rotation error [deg/100 m]"] == ("n/a", None)
    assert "slip episodes found / true" not in cells and cells["run time [s]"] == ("0.10", None)
    assert R.format_table(rows).splitlines()[0].split() == ["OG"]
    rows = R.summary_rows(None, smoothed=True, stages=STAGES, n_flagged=7)               # no GT, no truth
    assert [(r.label, r.smoothed) for r in rows] == [("flagged intervals", "7"), ("run time [s]", "0.90")]


def _png(path):
    return P.save_figure(path, lambda ax: ax.plot([0, 1], [0, 1]), figsize=(2, 1.5))


def _report(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    figs = {"trajectory_png": _png(out / "trajectory.png"), "speed_png": _png(out / "speed.png")}
    (out / "seq.txt").write_text("1 0\n")
    (out / "seq_tum.txt").write_text("# t\n")
    (out / "metrics.json").write_text("{}\n")
    info = R.RunInfo(command="ogfg smooth SEQ --out res", title="ogfg smooth: seq <&>", options={"robust": "gnc"},
                     sources={"encoder": "applanix/dmi.csv"}, warnings=["WARNING: <b>odd</b> thing"],
                     repairs=["dmi.csv: dropped 1 exact duplicate row(s), first at row 41"],
                     notes=["redundancy from: accelerometer"], stages=STAGES)
    return out, R.write_report(out, info, METRICS, figs, smoothed=True)


def test_report_is_self_contained_and_links_every_file(tmp_path):
    out, path = _report(tmp_path)
    page = path.read_text()
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    imgs = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    assert len(imgs) == 2 and all(base64.b64decode(b)[:8] == b"\x89PNG\r\n\x1a\n" for b in imgs)
    assert not re.search(r"(src|href)='(https?:|//)", page) and "<script" not in page
    for f in ("seq.txt", "seq_tum.txt", "metrics.json", "trajectory.png", "speed.png"):
        assert f"href='{f}'" in page
    assert "evo_ape tum seq_gt_tum.txt seq_tum.txt" in page                 # what each file is for
    assert "ogfg smooth: seq &lt;&amp;&gt;" in page and "&lt;b&gt;odd&lt;/b&gt;" in page   # text is escaped
    assert "repaired: dmi.csv: dropped 1 exact duplicate row(s)" in page
    assert "1.362" in page and "0.022" in page and "2 of 2" in page and "what it means" in page
    assert "<pre>ogfg smooth SEQ --out res</pre>" in page and "robust" in page and "batch smoothing (gnc)" in page


def test_figures_share_one_colour_per_source(tmp_path):
    assert P.color("OG") == P.color("og") == P.color("wheel encoder (rolling speed)") == P.COLORS["OG"]
    assert P.color("smoothed (ground speed of the wheel)") == P.COLORS["smoothed"]
    assert P.color("GT (ground speed of the wheel)") == P.color("ground truth") == P.COLORS["GT"]
    assert len(set(P.COLORS.values())) == len(P.COLORS)
    st = np.arange(50, dtype=np.int64) * 10**8
    gt = Trajectory(st, np.column_stack([np.arange(50.0), np.zeros(50), np.zeros(50)]))
    est = Trajectory(st, np.column_stack([np.arange(50.0), np.linspace(0, 2, 50), np.zeros(50)]))
    p = P.plot_trajectories(tmp_path / "t.png", gt, {"OG": est, "smoothed": gt}, true_slip=[(st[10], st[20])],
                            flagged=[(st[12], st[18])])
    assert p.stat().st_size > 10_000
    from matplotlib.figure import Figure
    ax = Figure().subplots()
    P.draw_trajectories(ax, gt, {"OG": est, "smoothed": gt}, true_slip=[(st[10], st[20])], flagged=[(st[12], st[18])])
    by_label = {ln.get_label(): ln.get_color() for ln in ax.get_lines()}
    assert by_label["OG"] == P.COLORS["OG"] and by_label["ground truth"] == P.COLORS["GT"]
    assert by_label["true slip"] == P.COLORS["true slip"] and by_label["flagged slip"] == P.COLORS["flagged"]


def chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--enable-logging=stderr", "--v=0"]
PROBE = ("<script>window.addEventListener('load', () => { const im = [...document.images]; "
         "console.log('ogfg-images ' + im.length + ' ' + im.filter(i => i.complete && i.naturalWidth > 0).length); });"
         "</script>\n")


def browser_console(page, tmp_path, screenshot=None) -> list[str]:
    """Open ``page`` (a copy with a probe script that counts the images that decoded) in headless
    chromium; returns the console lines (errors, the probe's count)."""
    probe = tmp_path / f"probe_{page.name}"
    probe.write_text(page.read_text() + PROBE)
    args = [chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'chromium-profile'}"]
    args += [f"--screenshot={screenshot}", "--window-size=1280,2400"] if screenshot else ["--dump-dom"]
    p = subprocess.run(args + [probe.as_uri()], capture_output=True, text=True, timeout=120)
    return [ln for ln in p.stderr.splitlines() if ":CONSOLE" in ln]


@pytest.mark.skipif(chromium() is None, reason="no chromium (apt-get install -y chromium)")
def test_report_opens_in_a_headless_browser_without_errors(tmp_path):
    _, path = _report(tmp_path)
    console = browser_console(path, tmp_path)
    assert len(console) == 1 and '"ogfg-images 2 2"' in console[0], console     # no errors, both figures decode
    # the probe catches what it should: a broken image and a script error
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><img src='missing.png'><script>undefinedFunction();</script></body></html>")
    console = browser_console(bad, tmp_path)
    assert any("Uncaught ReferenceError" in ln for ln in console) and any('"ogfg-images 1 0"' in ln for ln in console)
