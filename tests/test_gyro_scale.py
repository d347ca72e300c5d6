"""The gyro's scale-factor correction (``Calibration.gyro_scale``): a MEMS gyro is 0.1-0.5 % off, which
costs ~0.25 % translation error on a drive with turns (consumer preset). ``ogfg calibrate`` measures it
on the yaw rate OG integrates against the GT yaw rate and writes it when significant; OG applies it
first (so the smoother and every calibration see it); 1 is the paper's OG."""
import dataclasses

import numpy as np
import pytest
import yaml

from ogfg.calibration import calibrate
from ogfg.gyro_scale import fit_gyro_scale
from ogfg.cli import main
from ogfg.drive import Calibration
from ogfg.og import run_og
from ogfg.pipeline import evaluate
from ogfg.sim import simulate, simulate_to_folder
from ogfg.sim.presets import preset_fields

SCALE_Z = 0.005           # the simulated gyro's vertical scale-factor error


def consumer_imu(scale_z=SCALE_Z):
    """The consumer preset's IMU with one known scale error on the vertical axis and none else."""
    return dataclasses.replace(preset_fields("consumer")["imu"], gyro_scale=(0.0, 0.0, scale_z), gyro_scale_sigma=0.0,
                               gyro_misalignment_sigma=0.0)


def as_logged(drive):
    """The drive with its calibration's gyro_scale reset to 1 (what a reader without a calibration gives)."""
    return dataclasses.replace(drive, calib=dataclasses.replace(drive.calib, gyro_scale=1.0))


@pytest.fixture(scope="module")
def consumer():
    return [simulate("nominal", "suburbs", seed, duration_s=400, preset="consumer", imu=consumer_imu()) for seed in (11, 12)]


def test_calibration_file_round_trip_and_bad_values(tmp_path):
    c = Calibration(gyro_scale=1.004)
    assert Calibration.from_dict(c.to_dict()).gyro_scale == 1.004
    assert "gyro_scale" not in Calibration().to_dict()                  # 1: as logged, not written
    p = c.save(tmp_path / "c.yaml")
    assert Calibration.load(p).gyro_scale == 1.004
    for bad, match in ((0.5, "not a scale-factor correction"), (57.3, "deg/s"), (float("nan"), "0.8 .. 1.25")):
        with pytest.raises(ValueError, match=match):
            Calibration(gyro_scale=bad)
    d = {**Calibration().to_dict(), "gyro_scale": "fast"}
    with pytest.raises(ValueError, match="my.yaml: gyro_scale is not a number"):
        Calibration.from_dict(d, "my.yaml")


def test_og_integrates_the_corrected_gyro(consumer):
    d = consumer[0].drive
    scaled = dataclasses.replace(as_logged(d), imu=dataclasses.replace(d.imu, gyro=d.imu.gyro * d.calib.gyro_scale))
    a, b = run_og(d), run_og(scaled)
    assert np.allclose(a.trajectory.poses, b.trajectory.poses, atol=1e-9)
    assert not np.allclose(run_og(as_logged(d)).trajectory.poses, a.trajectory.poses, atol=1e-3)


def test_calibrate_measures_and_writes_the_gyro_scale(consumer):
    res = calibrate([as_logged(consumer[0].drive)], n_boot=20)
    s, std, k = res.gyro_scale_fit.scale, res.gyro_scale_fit.std, res.gyro_scale_fit.blocks
    assert k >= 5 and 0 < std < 1e-3
    assert abs(s - (1 + SCALE_Z)) < max(2 * std, 3e-4)
    assert res.calibration.gyro_scale == pytest.approx(1 / s)
    assert "gyro yaw-rate scale" in res.summary() and "written as gyro_scale" in res.summary()
    # a gyro without scale error (the default preset): the measurement is not significant, 1 is kept
    clean = calibrate([simulate("nominal", "suburbs", 13, duration_s=300).drive], n_boot=20)
    assert clean.calibration.gyro_scale == 1.0 and "not significant" in clean.summary()
    assert abs(clean.gyro_scale_fit.scale - 1) < 3 * clean.gyro_scale_fit.std + 1e-4


def test_the_written_scale_improves_og_on_an_unseen_drive(consumer):
    """Calibrated on one drive, applied to another of the same vehicle: the turns' heading error goes."""
    cal = calibrate([as_logged(consumer[0].drive)], n_boot=20).calibration
    d = as_logged(consumer[1].drive)
    with_cal = dataclasses.replace(d, calib=dataclasses.replace(d.calib, gyro_scale=cal.gyro_scale))
    e_raw, e_cal = (evaluate(x, run_og(x).trajectory)[3]["t_err_percent"] for x in (d, with_cal))
    print(f"\nunseen consumer drive: OG {e_raw:.3f} % as logged, {e_cal:.3f} % with gyro_scale {cal.gyro_scale:.5f}")
    assert e_cal < 0.8 * e_raw


def test_fit_needs_gt_yaw_rates_and_turns():
    """No GT, GT positions only (GNSS fixes), or a drive without turns: nothing is measured or written."""
    from ogfg.drive import GroundTruth
    d = simulate("nominal", "suburbs", 14, duration_s=300).drive
    assert fit_gyro_scale([dataclasses.replace(d, gt=None)]) is None
    assert fit_gyro_scale([dataclasses.replace(d, gt=GroundTruth(d.gt.trajectory))]) is None
    straight = dataclasses.replace(d, gt=dataclasses.replace(d.gt, yaw_rate=np.zeros_like(d.gt.yaw_rate)))
    assert fit_gyro_scale([straight]) is None
    assert fit_gyro_scale([d]) is not None


def test_cli_calibrate_writes_it_and_og_names_it(tmp_path, capsys):
    seq = simulate_to_folder("nominal", "suburbs", 15, out=tmp_path / "sim-15", duration_s=400, preset="consumer",
                             imu=consumer_imu())
    out = tmp_path / "c.yaml"
    assert main(["-q", "calibrate", str(seq), "--out", str(out), "--n-boot", "20"]) == 0
    assert "written as gyro_scale" in capsys.readouterr().out
    written = yaml.safe_load(out.read_text())
    assert written["gyro_scale"] == pytest.approx(1 / (1 + SCALE_Z), abs=5e-4)
    assert written["fit"]["gyro_yaw_rate_scale"]["blocks"] >= 5
    assert main(["-q", "og", str(seq), "--calib", str(out), "--out", str(tmp_path / "og"), "--no-plots"]) == 0
    assert f"gyro scale x{written['gyro_scale']:.6f}" in (tmp_path / "og" / "report.html").read_text()


def test_position_calibration_writes_a_significant_gyro_scale():
    """GNSS fixes only (no GT yaw rate): the position fit's gyro-scale nuisance eps is written when beyond
    2 std (its std is ~3x pessimistic on consumer drives, so a written value is a safe one)."""
    from ogfg.calibration_positions import calibrate_positions
    from test_calibration_positions import _start, position_only
    res = simulate("nominal", "suburbs", 16, duration_s=900, preset="consumer", imu=consumer_imu(0.01))
    d = as_logged(position_only(res, 0.5, 1.0, 16))
    r = calibrate_positions([d], initial=dataclasses.replace(_start(res.truth.calib), m_per_count=res.truth.calib.m_per_count))
    assert abs(r.gyro_scale) >= 2 * r.gyro_scale_std
    assert r.calibration.gyro_scale == pytest.approx(1 / 1.01, abs=3e-3)
    assert "written as gyro_scale" in r.summary()


def test_one_physical_gyro_over_several_drives():
    """``ImuParams.hardware_seed``: the scale errors belong to the IMU, not to the drive (a car keeps its
    gyro from day to day); without it every seed draws its own. With the drive's own seed it changes
    nothing."""
    imu = dataclasses.replace(preset_fields("consumer")["imu"], hardware_seed=21)
    a, b = (simulate("nominal", "suburbs", s, duration_s=60, preset="consumer", imu=imu).truth.calib.gyro_scale
            for s in (21, 22))
    c = simulate("nominal", "suburbs", 22, duration_s=60, preset="consumer").truth.calib.gyro_scale
    d = simulate("nominal", "suburbs", 21, duration_s=60, preset="consumer").truth.calib.gyro_scale
    assert a == b and a == d and c != a


def test_the_run_check_warns_of_an_uncalibrated_gyro_scale(consumer):
    """With GT, ``ogfg og`` / ``smooth`` measure the scale (IMU clock aligned first) and warn beyond 0.3 %."""
    from ogfg import checks
    vals, warns = checks.check_drive(as_logged(consumer[0].drive))
    assert vals["gyro_scale"] == pytest.approx(1 + SCALE_Z, abs=5e-4)
    assert any("gyro scale 1.00" in w and "ogfg calibrate writes" in w for w in warns)
    vals, warns = checks.check_drive(consumer[0].drive)                 # the true calibration corrects it
    assert abs(vals["gyro_scale"] - 1) < 5e-4 and not any("gyro scale" in w for w in warns)


def _not_constant(seed, **scale):
    """A consumer drive whose gyro scale is 1 on average but not one constant (``scale``: ImuParams'
    gyro_scale_asymmetry / gyro_scale_warmup / gyro_warmup_tau_s)."""
    imu = dataclasses.replace(consumer_imu(0.0), **scale)
    return simulate("nominal", "suburbs", seed, duration_s=900, preset="consumer", imu=imu).drive


def test_a_scale_that_differs_between_left_and_right_turns_is_measured_and_named():
    """Calibration.gyro_scale is one constant. A MEMS gyro's scale can differ between positive and
    negative rates (datasheets: scale-factor asymmetry): a constant corrects their mean only, and the
    rest costs half the difference of every turn's angle, so it is measured and named."""
    d = _not_constant(17, gyro_scale_asymmetry=0.006)
    fit = fit_gyro_scale([d])
    (dl, sdl) = fit.asymmetry
    print(f"\nasymmetry 0.6 %: measured {100 * dl:+.3f} +- {100 * sdl:.3f} %, mean scale {fit.scale:.5f} +- {fit.std:.5f}")
    assert abs(dl - 0.006) < max(3 * sdl, 5e-4) and sdl < 1.5e-3
    assert abs(fit.scale - 1) < max(3 * fit.std, 5e-4)
    assert any("left and right turns" in w for w in fit.warnings())
    res = calibrate([d], n_boot=10)                       # ogfg calibrate prints its warnings and summary
    assert any("left and right turns" in w and "corrects their mean only" in w for w in res.warnings)
    assert "left turns 1.00" in res.summary() and res.fit_dict()["gyro_yaw_rate_scale"]["asymmetry"] > 0.005


def test_a_scale_that_drifts_after_power_on_is_named():
    """A warming MEMS gyro: the scale moves 0.8 % over the first minutes. The constant a calibration
    writes is the drive's mean; the drift is named, not silently averaged."""
    fit = fit_gyro_scale([_not_constant(18, gyro_scale_warmup=0.008, gyro_warmup_tau_s=300.0)])
    tr, sd = fit.trend_per_hour
    print(f"\nwarm-up 0.8 % (tau 300 s): trend {100 * tr:+.3f} +- {100 * sd:.3f} % per hour")
    assert tr > 3 * sd
    assert any("drifts" in w for w in fit.warnings())


def test_a_constant_scale_raises_no_warning(consumer):
    """The two checks above stay quiet on gyros whose scale is one constant (0.5 % here)."""
    for r in consumer:
        fit = fit_gyro_scale([as_logged(r.drive)])
        assert fit.warnings() == [], fit.warnings()
