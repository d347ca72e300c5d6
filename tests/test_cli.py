"""End-to-end CLI: simulate -> og -> eval, the demo, and clean errors on bad input."""
import json
from pathlib import Path

import numpy as np
import pytest

from ogfg.cli import main


@pytest.fixture(scope="module")
def sim_seq(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "sim-nominal"
    assert main(["-q", "simulate", "--scenario", "nominal", "--route", "suburbs", "--seed", "4",
                 "--duration", "200", "--out", str(out)]) == 0
    return out


def test_og_then_eval_reproduce_the_same_leaderboard_number(sim_seq, tmp_path, capsys):
    out = tmp_path / "og"
    assert main(["-q", "og", str(sim_seq), "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert 0 < m["t_err_percent"] < 0.3            # nominal drive with the true calibration
    rows = np.loadtxt(out / f"{sim_seq.name}.txt")
    radar = np.loadtxt(sim_seq / "applanix" / "radar_poses.csv", delimiter=",", skiprows=1)
    assert rows.shape == (len(radar), 13)          # one row per radar stamp
    assert np.array_equal(rows[:, 0].astype(np.int64), radar[:, 0].astype(np.int64))
    assert np.allclose(rows[:, [3, 7, 9, 10, 11]], [0, 0, 0, 0, 1])   # strictly planar: T02 = T12 = T20 = T21 = 0, T22 = 1
    for f in ("trajectory.png", "segment_errors.png", f"{sim_seq.name}_tum.txt"):
        assert (out / f).stat().st_size > 0
    capsys.readouterr()
    assert main(["-q", "eval", str(out), "--gt", str(sim_seq.parent), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    ev = res["sequences"][f"{sim_seq.name}.txt"]
    assert ev["t_err_percent"] == pytest.approx(m["t_err_percent"], rel=1e-6)
    assert ev["r_err_deg_per_100m"] == pytest.approx(m["r_err_deg_per_100m"], rel=1e-6, abs=1e-9)


def _table(text: str) -> dict:
    """The rows of the printed OG vs smoothed table: label -> the cells after it."""
    rows = {}
    for line in text.splitlines():
        for label in ("translation error [%]", "rotation error [deg/100 m]", "ATE RMSE [m]", "slip episodes found / true",
                      "run time [s]"):
            if line.strip().startswith(label):
                rows[label] = line.strip()[len(label):].split()
    return rows


def test_demo_prints_og_vs_smoothed_and_writes_a_report(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)                     # the default results folder, as a new user gets it
    assert main(["-q", "demo"]) == 0
    text = capsys.readouterr().out
    out = tmp_path / "ogfg_results" / "demo"
    assert str(out.resolve()) in text and "report.html" in text
    m = json.loads((out / "metrics.json").read_text())
    rows = _table(text)
    og_t, sm_t = map(float, rows["translation error [%]"])
    assert (og_t, sm_t) == (round(m["og"]["t_err_percent"], 3), round(m["t_err_percent"], 3))
    assert m["og"]["t_err_percent"] > 0.5                       # the demo drive has handbrake drifts ...
    assert m["t_err_percent"] < m["og"]["t_err_percent"] / 3    # ... and the smoother finds them
    assert float(rows["ATE RMSE [m]"][1]) < float(rows["ATE RMSE [m]"][0])
    assert float(rows["rotation error [deg/100 m]"][0]) == round(m["og"]["r_err_deg_per_100m"], 4)
    found, true = rows["slip episodes found / true"][1], rows["slip episodes found / true"][3].rstrip(",")
    fl = m["slip_flags"]
    assert (int(found), int(true)) == (fl["episodes_detected"], fl["episodes"]) and fl["episodes"] >= 1
    assert all(float(v) > 0 for v in rows["run time [s]"])
    assert m["input_repairs"] == []
    # the report: one self-contained page with the table, every figure embedded, a link to every file
    page = (out / "report.html").read_text()
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert {"trajectory.png", "speed.png", "slip.png", "bias.png", "segment_errors.png"} <= set(pngs)
    assert page.count("src='data:image/png;base64,") == len(pngs)
    for f in out.iterdir():
        assert f"href='{f.name}'" in page or f.name == "report.html"
    assert "<script" not in page and "http://" not in page and "https://" not in page
    assert f"{m['t_err_percent']:.3f}" in page and f"{m['og']['t_err_percent']:.3f}" in page
    assert "ogfg -q demo" in page and "what it means" in page


def test_bad_input_gives_one_line_error_with_file_and_row(sim_seq, tmp_path, capsys):
    import shutil
    bad = tmp_path / "bad"
    shutil.copytree(sim_seq, bad)
    dmi = bad / "applanix" / "dmi.csv"
    lines = dmi.read_text().splitlines()
    lines[50] = lines[50].split(",")[0] + ",nan"
    dmi.write_text("\n".join(lines) + "\n")
    assert main(["og", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "dmi.csv" in err and "row 51" in err and "Traceback" not in err
    assert main(["og", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err


def test_help_lists_commands_and_every_subcommand_help_starts_with_an_example(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for cmd in ("og", "eval", "simulate", "demo", "smooth", "calibrate", "slip", "info"):
        assert cmd in text
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        first = capsys.readouterr().out.splitlines()[0]
        assert first.startswith(f"example: ogfg {cmd} ")
    with pytest.raises(SystemExit):
        main(["--version"])
    from ogfg import __version__
    assert capsys.readouterr().out.strip() == f"ogfg {__version__}"
    import re
    pyproject = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert re.search(r'^version = "([^"]+)"', pyproject, re.M).group(1) == __version__     # one version


def _unwritable(tmp_path):
    """A folder path this process cannot create (a read-only folder for non-root users; /sys for root)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    for cand in (ro / "out", Path("/sys/ogfg-out-check")):
        try:
            cand.mkdir()
        except OSError:
            return cand
        cand.rmdir()
    pytest.skip("no unwritable place found (root on a writable /sys)")


@pytest.mark.parametrize("cmd", ["og", "smooth", "slip", "demo"])
def test_out_is_checked_before_any_work(cmd, tmp_path, capsys):
    """A missing recording would fail when read: the --out error must come first, in one line."""
    f = tmp_path / "a_file.txt"
    f.write_text("x\n")
    seq = [] if cmd == "demo" else [str(tmp_path / "missing_recording")]
    for out, says in ((f, "is an existing file, not a folder"), (f / "sub", f"{f} is a file, so no folder can be "
                       "created below it"), (_unwritable(tmp_path), "cannot write there")):
        assert main([cmd, *seq, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"ogfg {cmd}: error: --out {out}: {says}" in err, err
        assert len(err.strip().splitlines()) == 1 and "reading" not in err      # one line, nothing read yet


def test_calibrate_out_must_be_a_file(sim_seq, tmp_path, capsys):
    d = tmp_path / "calib_dir"
    for out in (f"{d}/", str(tmp_path)):
        assert main(["calibrate", str(sim_seq), "--out", out]) == 2
        err = capsys.readouterr().err
        assert "is a folder; give a file name" in err and "Traceback" not in err and "reading" not in err


def test_neither_boreas_nor_bag_names_what_was_looked_for(sim_seq, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["og", str(empty), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not a recording ogfg can read" in err and "applanix/dmi.csv" in err and ".bag" in err
    assert "metadata.yaml" in err and "the folder is empty" in err and "Traceback" not in err
    assert main(["og", str(sim_seq.parent), "--out", str(tmp_path / "o")]) == 2     # the folder above sequences
    err = capsys.readouterr().err
    assert "Boreas sequence(s), not one sequence; pass one of them" in err and sim_seq.name in err


def test_repairs_are_reported_on_stderr_and_in_metrics(sim_seq, tmp_path, capsys):
    import shutil
    seq = tmp_path / sim_seq.name
    shutil.copytree(sim_seq, seq)
    dmi = seq / "applanix" / "dmi.csv"
    lines = dmi.read_text().splitlines()
    dmi.write_text("\n".join(lines[:40] + [lines[39]] + lines[40:]) + "\n")      # an exact duplicate row
    out = tmp_path / "og"
    assert main(["-q", "og", str(seq), "--out", str(out), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert "repaired: dmi.csv: dropped 1 exact duplicate row(s), first at row 41" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["input_repairs"] == ["dmi.csv: dropped 1 exact duplicate row(s), first at row 41"]
    assert "dropped 1 exact duplicate row" in (out / "report.html").read_text()


def test_reader_options_that_errors_name_are_flags(sim_seq, tmp_path, capsys):
    from ogfg.cli import _bag_options, build_parser
    a = _bag_options(build_parser().parse_args(["og", "x", "--out", "o", "--no-check-imu-axes", "--imu-forward=-y",
                                                "--max-gap-s", "2"]))
    assert (a["check_imu_axes"], a["imu_forward"], a["max_gap_s"]) == (False, "-y", 2.0)
    a = _bag_options(build_parser().parse_args(["smooth", "x", "--out", "o"]))
    assert a["check_imu_axes"] is None and a["max_gap_s"] is None      # not given: the reader's defaults
    assert main(["og", str(sim_seq), "--out", str(tmp_path / "o"), "--max-gap-s", "0.001"]) == 2
    err = capsys.readouterr().err
    assert "gap in the wheel encoder stream" in err and "limit 0.001 s" in err and "(--max-gap-s)" in err
    assert main(["og", str(sim_seq), "--out", str(tmp_path / "o"), "--imu-forward", "y"]) == 2
    assert "['imu_forward'] do not apply to a Boreas folder" in capsys.readouterr().err


def test_smooth_writes_slip_bias_covariance_and_metrics(tmp_path, capsys):
    seq = tmp_path / "sim-drift"
    assert main(["-q", "simulate", "--scenario", "drift", "--duration", "240", "--seed", "0", "--out", str(seq)]) == 0
    out = tmp_path / "sm"
    assert main(["-q", "smooth", str(seq), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "redundancy from: accelerometer" in text and "slip episodes found / true" in text
    assert float(_table(text)["translation error [%]"][1]) < float(_table(text)["translation error [%]"][0])
    m = json.loads((out / "metrics.json").read_text())
    assert m["t_err_percent"] < m["og"]["t_err_percent"] / 3
    assert m["slip_flags"]["f1"] > 0.8 and "nees" in m and "rpe" in m
    slip = np.genfromtxt(out / "slip.csv", delimiter=",", names=True)
    assert {"weight", "flag", "slip_long_mps", "slip_lat_mps", "true_flag"} <= set(slip.dtype.names)
    bias = np.genfromtxt(out / "bias.csv", delimiter=",", names=True)
    assert np.all(bias["sigma_rad_s"] > 0)
    for f in ("pose_covariance.csv", "slip.png", "bias.png", "trajectory.png", "speed.png", f"{seq.name}.txt",
              "smoother_report.txt", "report.html"):
        assert (out / f).stat().st_size > 0
    # without redundancy the run says so, and equals OG
    assert main(["-q", "smooth", str(seq), "--out", str(tmp_path / "plain"), "--accel", "off", "--no-motion-prior",
                 "--no-plots", "--fix-bias"]) == 0
    assert "slip cannot be detected" in capsys.readouterr().out
    plain = json.loads((tmp_path / "plain" / "metrics.json").read_text())
    assert plain["t_err_percent"] == pytest.approx(plain["og"]["t_err_percent"], rel=1e-6)


def test_os_errors_while_working_are_one_line(tmp_path, monkeypatch, capsys):
    """A full disk or a permission problem after the checks: one line naming the file, exit code 2."""
    import ogfg.readers.rosbag as rb

    def refuse(path):
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(rb, "bag_info", refuse)
    assert main(["info", str(tmp_path / "x.bag")]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"ogfg info: error: Permission denied: {tmp_path / 'x.bag'}"
