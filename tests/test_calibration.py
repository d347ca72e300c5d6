"""Wheel calibration (ogfg.calibration, ``ogfg calibrate``): accuracy on simulated drives with
realistic GT noise from the Boreas defaults, the lever-arm sign, robust losses on slip, honest std,
multi-sequence fits, the clock-offset check, file round trip, bad input and the CLI."""
import dataclasses
import shutil

import numpy as np
import pytest
import yaml
from scipy.optimize import least_squares

from ogfg.calibration import (X_SCALE, CalibrationSamples, block_ids, bootstrap_replicates, calibrate,
                              calibration_errors, calibration_samples, residuals, save_result, time_offset)
from ogfg.cli import main
from ogfg.drive import BOREAS_M_PER_COUNT, BOREAS_T_APPLANIX_WHEEL, Calibration
from ogfg.errors import InputError
from ogfg.sim import APPLANIX_GT_NOISE, EncoderParams, simulate, simulate_to_folder

VEHICLE_MPC = BOREAS_M_PER_COUNT * (1 + 0.0013)      # one simulated vehicle, for the multi-drive tests


@pytest.fixture(scope="module")
def noisy():
    """600 s nominal suburbs drive, Applanix-like GT velocity / yaw-rate noise; the true scale is
    0.25 % below the Boreas default and the wheel yaw 1.7 deg off it (the simulator's default)."""
    return simulate("nominal", "suburbs", seed=11, duration_s=600, gt_noise=APPLANIX_GT_NOISE,
                    encoder=EncoderParams(m_per_count=BOREAS_M_PER_COUNT * (1 - 0.0025)))


@pytest.fixture(scope="module")
def clean():
    return simulate("nominal", "suburbs", seed=5, duration_s=150)


def test_recovers_truth_from_boreas_defaults_with_realistic_gt_noise(noisy):
    truth = noisy.truth.calib
    start = calibration_errors(Calibration(), truth)       # the defaults are clearly off
    assert abs(start["yaw_deg"]) > 1.5 and abs(start["scale_percent"]) > 0.2
    res = calibrate([noisy.drive])                           # initial = Boreas defaults, not the truth
    e = calibration_errors(res.calibration, truth)
    sd = res.std
    print(f"\nrealistic: scale {e['scale_percent']:+.4f} % (std {100 * sd['m_per_count'] / truth.m_per_count:.4f} %), "
          f"lever {e['lever_cm']:.2f} cm (std {100 * sd['x']:.2f}/{100 * sd['y']:.2f} cm), yaw {e['yaw_deg']:+.4f} deg "
          f"(std {np.degrees(sd['yaw']):.4f}); formal scale std {100 * res.std_formal['m_per_count'] / truth.m_per_count:.4f} %")
    assert abs(e["scale_percent"]) <= 0.05
    assert e["lever_cm"] <= 5.0
    assert abs(e["yaw_deg"]) <= 0.05
    # the reported (bootstrap) std are consistent with the actual errors ...
    assert abs(e["scale_percent"]) < 4 * 100 * sd["m_per_count"] / truth.m_per_count
    assert abs(e["x_cm"]) < 4 * 100 * sd["x"] + 0.5 and abs(e["y_cm"]) < 4 * 100 * sd["y"] + 0.5
    # ... and larger than the formal ones, which ignore the time correlation of the GT errors
    for k in ("m_per_count", "x", "y", "yaw"):
        assert sd[k] > 2 * res.std_formal[k]
    assert 0.005 < res.residual_rms < 0.02                   # ~ the GT noise at 0.2 s windows
    assert res.inlier_fraction > 0.99
    assert abs(res.time_offsets[noisy.drive.sequence]["offset_s"]) < 0.003
    assert res.warnings == []


def test_noise_free_drive_recovered_essentially_exactly(clean):
    res = calibrate([clean.drive], std_method="formal")
    e = calibration_errors(res.calibration, clean.truth.calib)
    assert abs(e["scale_percent"]) < 1e-3 and e["lever_cm"] < 0.05 and abs(e["yaw_deg"]) < 1e-3
    assert res.residual_rms < 0.003                          # encoder quantisation only


def test_lever_arm_sign_convention(clean):
    """R v_wheel = v_GT + omega x p with p the wheel's position; the paper's printed -omega x p
    fits worse at the true lever arm, and fitted, puts the wheel on the wrong side of the car."""
    truth = clean.truth.calib
    s = calibration_samples(clean.drive)
    x_true = np.array([truth.m_per_count, *truth.T_gt_wheel])
    rms_right = np.sqrt(np.mean(residuals(x_true, s, +1.0) ** 2))
    rms_flip = np.sqrt(np.mean(residuals(x_true, s, -1.0) ** 2))
    turning = np.abs(s.omega) > 0.1
    r_flip = residuals(x_true, _subset(s, turning), -1.0)
    print(f"\nat the true calibration: rms {rms_right:.4f} m/s (ours) vs {rms_flip:.4f} m/s (flipped); "
          f"in turns {np.sqrt(np.mean(r_flip ** 2)):.3f} m/s")
    assert rms_right < 0.003 and rms_flip > 10 * rms_right
    assert np.sqrt(np.mean(r_flip ** 2)) > 0.1
    ours = calibrate([clean.drive], std_method="formal")
    flipped = calibrate([clean.drive], std_method="formal", lever_sign=-1.0)
    assert calibration_errors(ours.calibration, truth)["lever_cm"] < 0.5
    pf = np.array(flipped.calibration.T_gt_wheel[:2])
    assert np.allclose(pf, -np.array(truth.T_gt_wheel[:2]), atol=0.02)     # the mirror image ...
    assert calibration_errors(flipped.calibration, truth)["lever_cm"] > 150  # ... 1.9 m off: wrong side
    assert pf[0] > 0                       # the rear-LEFT wheel would sit right of the Applanix origin


def _subset(s: CalibrationSamples, m) -> CalibrationSamples:
    return CalibrationSamples(*(getattr(s, f)[m] for f in ("stamps", "count_rate", "v_gt", "omega", "sequence", "lo", "hi")))


def test_robust_loss_resists_drift_plain_least_squares_does_not():
    res = simulate("drift", "suburbs", seed=1, duration_s=300, gt_noise=APPLANIX_GT_NOISE)
    # the rigid model (no compliance: no slip-window exclusion either) under plain least squares
    plain = calibrate([res.drive], loss="linear", std_method="formal", time_offsets=False, fit_compliance=False)
    robust = calibrate([res.drive], std_method="formal")                       # default: cauchy
    ep, er = (calibration_errors(r.calibration, res.truth.calib) for r in (plain, robust))
    print(f"\ndrift: linear scale {ep['scale_percent']:+.3f} % lever {ep['lever_cm']:.1f} cm; "
          f"cauchy scale {er['scale_percent']:+.4f} % lever {er['lever_cm']:.2f} cm")
    assert ep["lever_cm"] > 30 or abs(ep["scale_percent"]) > 0.1        # pulled off by the slip windows
    assert ep["lever_cm"] > 5 * er["lever_cm"]
    assert er["lever_cm"] <= 5.0 and abs(er["scale_percent"]) <= 0.05 and abs(er["yaw_deg"]) < 0.05
    assert any("left out: within" in w for w in robust.warnings)         # it did find the slip windows
    # the clock-offset check ignores the slip windows (a locked wheel would bias the correlation)
    assert abs(robust.time_offsets[res.drive.sequence]["offset_s"]) < 0.005


def test_multi_sequence_calibration_shares_parameters():
    sims = [simulate("nominal", route, seed, duration_s=200, gt_noise=APPLANIX_GT_NOISE,
                     encoder=EncoderParams(m_per_count=VEHICLE_MPC)) for route, seed in (("suburbs", 21), ("campus", 22))]
    drives = [r.drive for r in sims]
    assert sims[0].calib.m_per_count == sims[1].calib.m_per_count == VEHICLE_MPC
    single = [calibrate([d], std_method="formal", time_offsets=False) for d in drives]
    both = calibrate(drives, n_boot=50)
    assert both.n_windows == sum(s.n_windows for s in single)
    assert both.n_windows_per_drive == {d.sequence: s.n_windows for d, s in zip(drives, single)}
    assert set(both.time_offsets) == {d.sequence for d in drives}
    e = calibration_errors(both.calibration, sims[0].calib)
    assert abs(e["scale_percent"]) <= 0.05 and e["lever_cm"] <= 5
    # pooled: between the single-drive estimates (weighted mean-like), tighter formal std than either
    lo, hi = sorted(s.calibration.m_per_count for s in single)
    assert lo - 1e-9 <= both.calibration.m_per_count <= hi + 1e-9
    assert both.std_formal["m_per_count"] < min(s.std_formal["m_per_count"] for s in single)
    assert "2 drive(s)" in both.calibration.notes


def test_bootstrap_replicates_equal_scipy_refits(noisy):
    """The vectorised re-weighted Gauss-Newton of the bootstrap = scipy's robust fit of the same
    resampled windows."""
    s = calibration_samples(noisy.drive)
    x = np.array([noisy.truth.calib.m_per_count, *noisy.truth.calib.T_gt_wheel, 0.0])   # with the compliance
    blocks = block_ids(s, 20.0)
    x[4] = -1e-3                                  # inside the bound C <= 0: a free compliance
    held = x.copy()
    held[4] = 0.0                                 # at the bound: held there (the rigid model's replicates)
    X, Xh = (bootstrap_replicates(s, v, blocks, "cauchy", 0.05, n_boot=2, seed=3) for v in (x, held))
    rng = np.random.default_rng(3)
    nb = int(blocks.max()) + 1
    for k, draw in enumerate(rng.integers(0, nb, (2, nb))):
        pick = np.concatenate([np.flatnonzero(blocks == b) for b in draw])
        sb = _subset(s, pick)
        for x0, got in ((x, X[k]), (held[:4], Xh[k, :4])):
            ref = least_squares(residuals, x0, args=(sb,), loss="cauchy", f_scale=0.05, method="trf", xtol=1e-12,
                                ftol=1e-12, x_scale=np.array([X_SCALE[0] * x0[0], *X_SCALE[1:len(x0)]])).x
            assert np.allclose(got, ref, rtol=0, atol=[1e-11, 1e-5, 1e-5, 1e-6, 1e-6][:len(x0)])
        assert Xh[k, 4] == 0.0


def test_drifts_on_tight_turns_do_not_become_a_compliance():
    """A drift's sideways slide looks like a huge cornering compliance (every drift is a turn): on the
    campus route the robust fit once took -1.9 deg per m/s^2 and put the forward lever arm 87 cm off.
    Windows near wheel slip are left out of the compliance fit, and C keeps its physical sign."""
    res = simulate("drift", "campus", seed=2, gt_noise=APPLANIX_GT_NOISE)
    r = calibrate([res.drive], std_method="formal", time_offsets=False)
    e = calibration_errors(r.calibration, res.truth.calib)
    assert e["lever_cm"] <= 3.0 and abs(e["scale_percent"]) <= 0.05, e
    assert r.compliance <= 0.0 and abs(np.degrees(r.compliance)) < 0.6
    assert any("left out: within" in w for w in r.warnings)


def test_time_offset_detects_a_clock_offset(clean):
    d = clean.drive
    for shift in (0.03, -0.012):
        enc = dataclasses.replace(d.encoder, stamps=d.encoder.stamps + int(shift * 1e9))
        off, rho = time_offset(dataclasses.replace(d, encoder=enc), calib=clean.truth.calib)
        assert off == pytest.approx(-shift, abs=0.002) and rho > 0.99
    enc = dataclasses.replace(d.encoder, stamps=d.encoder.stamps + 40_000_000)
    res = calibrate([dataclasses.replace(d, encoder=enc)], std_method="formal")
    assert res.time_offsets[d.sequence]["offset_s"] == pytest.approx(-0.040, abs=0.003)
    assert any("clock offset" in w and "> 20 ms" in w for w in res.warnings)
    assert "clock offset" in res.summary()


def test_bad_input_gives_input_errors(clean):
    d = clean.drive
    with pytest.raises(InputError, match="ground truth"):
        calibrate([dataclasses.replace(d, gt=None)])
    with pytest.raises(InputError, match="moving windows"):
        calibrate([d], min_speed=100.0)
    with pytest.raises(InputError, match="no drives"):
        calibrate([])
    with pytest.raises(InputError, match="loss"):
        calibrate([d], loss="l2")
    late = dataclasses.replace(d.encoder, stamps=d.encoder.stamps + int(1e12))    # no overlap with GT
    with pytest.raises(InputError, match="overlap"):
        calibrate([dataclasses.replace(d, encoder=late)])
    with pytest.raises(InputError, match="window"):
        calibrate([d], window_s=0.0)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_result_file_round_trip_with_std(clean, tmp_path, suffix):
    res = calibrate([clean.drive], n_boot=20, block_s=5.0)
    f = save_result(res, tmp_path / f"calib{suffix}")
    back = Calibration.load(f)
    c = res.calibration
    assert back.m_per_count == c.m_per_count and back.T_gt_wheel == c.T_gt_wheel
    assert back.T_gt_radar == c.T_gt_radar
    assert set(back.std) == {"m_per_count", "x", "y", "yaw"} and back.std == {k: res.std[k] for k in back.std}
    assert "compliance" in res.std and raw_fit(f)["rear_compliance_rad_per_mps2"] == pytest.approx(res.compliance)
    assert all(v > 0 for v in back.std.values())
    raw = yaml.safe_load(f.read_text())                     # JSON is YAML too
    assert raw["fit"]["residual_rms_mps"] == pytest.approx(res.residual_rms)
    assert raw["fit"]["n_windows"] == res.n_windows and raw["fit"]["std_formal"] == res.std_formal
    assert "block bootstrap" in raw["fit"]["std_method"]


def raw_fit(path):
    return yaml.safe_load(path.read_text())["fit"]


# -- CLI -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sim_folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("calib")
    return [simulate_to_folder("nominal", route, seed, out=root / f"sim-{route}-{seed}", duration_s=150,
                               gt_noise=APPLANIX_GT_NOISE, encoder=EncoderParams(m_per_count=VEHICLE_MPC))
            for route, seed in (("suburbs", 31), ("campus", 32))]


def test_cli_calibrate_two_sequences(sim_folders, tmp_path, capsys):
    out = tmp_path / "calib.yaml"
    assert main(["-q", "calibrate", *map(str, sim_folders), "--out", str(out), "--n-boot", "30", "--block", "10"]) == 0
    text = capsys.readouterr().out
    assert "m_per_count" in text and "vs truth" in text and str(out) in text
    c = Calibration.load(out)
    truth = Calibration.load(sim_folders[0] / "calib" / "ogfg_calib.yaml")
    e = calibration_errors(c, truth)
    assert abs(e["scale_percent"]) < 0.05 and e["lever_cm"] < 5 and abs(e["yaw_deg"]) < 0.05
    assert set(c.std) == {"m_per_count", "x", "y", "yaw"}
    fit = yaml.safe_load(out.read_text())["fit"]
    assert fit["sequences"] == [p.name for p in sim_folders] and fit["loss"] == "cauchy"
    assert fit["initial"]["m_per_count"] == BOREAS_M_PER_COUNT          # started from the Boreas defaults
    assert fit["initial"]["wheel"]["yaw"] == pytest.approx(BOREAS_T_APPLANIX_WHEEL[2])
    # the result feeds ogfg og
    assert main(["-q", "og", str(sim_folders[1]), "--out", str(tmp_path / "og"), "--calib", str(out), "--no-plots"]) == 0


def test_cli_calibrate_options_and_init(sim_folders, tmp_path):
    init = tmp_path / "init.json"
    Calibration(BOREAS_M_PER_COUNT * 1.01, (-0.7, -0.3, 1.6)).save(init)
    out = tmp_path / "c.json"
    assert main(["-q", "calibrate", str(sim_folders[0]), "--out", str(out), "--loss", "linear", "--std", "formal",
                 "--window", "0.5", "--min-speed", "2", "--init", str(init)]) == 0
    fit = yaml.safe_load(out.read_text())["fit"]
    assert fit["loss"] == "linear" and fit["window_s"] == 0.5 and fit["min_speed_mps"] == 2.0
    assert fit["std_method"] == "formal" and fit["initial"]["m_per_count"] == pytest.approx(BOREAS_M_PER_COUNT * 1.01)


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0 and err.startswith("ogfg calibrate: error:"), err
    for w in words:
        assert w in err, err


def test_cli_calibrate_errors_exit_2(sim_folders, tmp_path, capsys):
    out = str(tmp_path / "c.yaml")
    assert main(["-q", "calibrate", str(tmp_path / "missing"), "--out", out]) == 2
    _one_line_error(capsys, "missing")
    nogt = tmp_path / "nogt"
    shutil.copytree(sim_folders[0], nogt)
    for f in ("gps_post_process.csv", "lidar_poses.csv", "radar_poses.csv"):
        (nogt / "applanix" / f).unlink()
    assert main(["-q", "calibrate", str(nogt), "--out", out]) == 2
    _one_line_error(capsys, "ground truth")
    assert main(["-q", "calibrate", str(sim_folders[0]), "--out", out, "--min-speed", "80"]) == 2
    _one_line_error(capsys, "moving windows")
    bad = tmp_path / "bad.yaml"
    bad.write_text("m_per_count: [1, 2\n")
    assert main(["-q", "calibrate", str(sim_folders[0]), "--out", out, "--init", str(bad)]) == 2
    _one_line_error(capsys, "bad.yaml")
    assert main(["-q", "calibrate", str(sim_folders[0]), "--out", out, "--init", str(tmp_path / "none.yaml")]) == 2
    _one_line_error(capsys, "none.yaml")
    assert not (tmp_path / "c.yaml").exists()


def _og_t_err(drive, calib):
    from ogfg.metrics import odometry_metrics
    from ogfg.og import run_og
    from ogfg.pipeline import reference_and_estimate
    d = dataclasses.replace(drive, calib=dataclasses.replace(calib, T_gt_radar=drive.calib.T_gt_radar))
    ref, est, _ = reference_and_estimate(d, run_og(d).trajectory)
    return odometry_metrics(ref, est).t_err_percent


def test_old_calibration_still_works_on_a_new_sequence():
    """The paper's OG21 vs OG24 finding on short drives of one vehicle: the calibration of an older
    sequence gives nearly the same OG error on a new sequence as the new sequence's own calibration
    (full table: experiments/calibration_age.py)."""
    kw = dict(duration_s=300, gt_noise=APPLANIX_GT_NOISE, encoder=EncoderParams(m_per_count=VEHICLE_MPC))
    old_drive = simulate("nominal", "suburbs", 2101, **kw).drive
    new = simulate("nominal", "suburbs", 2402, **kw)
    old = calibrate([old_drive], n_boot=20, time_offsets=False).calibration
    own = calibrate([new.drive], n_boot=20, time_offsets=False).calibration
    t = {name: _og_t_err(new.drive, c) for name, c in
         (("true", new.truth.calib), ("own", own), ("old", old), ("defaults", Calibration()))}
    print("\nOG t_err [%] on the new sequence: " + ", ".join(f"{k} {v:.4f}" for k, v in t.items()))
    assert abs(t["old"] - t["own"]) < 0.02
    assert t["old"] < t["true"] + 0.03
    assert t["defaults"] > 20 * t["old"]             # uncalibrated (scale 0.13 %, yaw 1.7 deg off) is far worse


def test_lever_arm_is_held_when_every_turn_slips():
    """150 s of campus drifts: every turn is a drift, so the slip-free windows carry no turn and the
    lever arm is not observable (the fit once put it 10-23 m off): it is held at the initial values,
    with a warning, and the scale still comes out."""
    res = simulate("drift", "campus", seed=1, duration_s=150, gt_noise=APPLANIX_GT_NOISE)
    init = Calibration(res.truth.calib.m_per_count * 1.001, (-0.7, -0.5, res.truth.calib.T_gt_wheel[2]))
    r = calibrate([res.drive], initial=init, std_method="formal", time_offsets=False)
    assert any("lever arm is not observable" in w for w in r.warnings), r.warnings
    assert r.calibration.T_gt_wheel[:2] == (-0.7, -0.5) and r.compliance is None
    assert abs(calibration_errors(r.calibration, res.truth.calib)["scale_percent"]) <= 0.05
