"""The ``ogfg`` command line. Run ``ogfg --help`` or ``ogfg <command> --help``."""
from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

from . import __version__, progress
from .errors import InputError

DESCRIPTION = """\
ogfg: wheel-encoder + gyroscope ("OG") odometry and slip-aware factor-graph smoothing.

Typical use:
  ogfg demo                                   simulate a drive with wheel slip, OG vs slip-aware smoothing, report.html
  ogfg og SEQ_DIR --out OUT                   OG on a Boreas-layout sequence folder
  ogfg info BAG                               topics of a ROS1 / ROS2 bag
  ogfg og BAG --wheel-topic T --imu-up y --gt-topic /fix --out OUT    OG on a ROS bag
  ogfg smooth SEQ_DIR --out OUT               slip-aware factor-graph smoothing (batch; --isam2)
  ogfg eval PRED_DIR --gt BOREAS_ROOT         Boreas leaderboard metric of prediction files
  ogfg simulate --scenario drift --out DIR    write a simulated Boreas-layout sequence
  ogfg calibrate SEQ_DIR|BAG [...] --out calib.yaml   wheel scale + pose from GT velocities or positions
  ogfg slip SEQ_DIR --out DIR                 RMS side / forward slip vs GT, slip plots, OG error
"""


# the first line of every subcommand's --help
EXAMPLES = {
    "og": "ogfg og /data/boreas/boreas-2021-09-02-11-42 --out out/og",
    "smooth": "ogfg smooth /data/boreas/boreas-2021-09-02-11-42 --out out/sm",
    "demo": "ogfg demo --out ogfg_results/demo",
    "info": "ogfg info husky.bag",
    "eval": "ogfg eval out/og --gt /data/boreas",
    "simulate": "ogfg simulate --scenario drift --route suburbs --seed 1 --out sim/drift",
    "calibrate": "ogfg calibrate SEQ_DIR1 SEQ_DIR2 --out calib.yaml",
    "slip": "ogfg slip SEQ_DIR --calib calib.yaml --out out/slip",
}


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose help starts with an example line (``example``)."""

    def __init__(self, *args, example: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.example = example

    def format_help(self):
        text = super().format_help()
        return f"example: {self.example}\n\n{text}" if self.example else text


# -- output paths, checked before any work ---------------------------------------------------------
def check_out_dir(path, option: str = "--out") -> Path:
    """Create the output folder ``path`` (with its parents) and check that it is writable; an
    InputError naming the problem otherwise (an existing file, a path below a file, no permission)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{option} {p}: is an existing file, not a folder; give a folder (it is created if needed)")
    above = next((a for a in [p, *p.parents] if a.exists()), None)
    if above is not None and not above.is_dir():
        raise InputError(f"{option} {p}: {above} is a file, so no folder can be created below it")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p, prefix=".ogfg-write-check-"):
            pass
    except OSError as e:
        raise InputError(f"{option} {p}: cannot write there ({e.strerror or e})") from None
    return p


def check_out_file(path, option: str = "--out") -> Path:
    """Check that the file ``path`` can be written (its folder is created); InputError otherwise
    (a folder given, a parent that is a file, no permission)."""
    p = Path(path)
    if str(path).endswith(("/", os.sep)) or p.is_dir():
        raise InputError(f"{option} {path}: is a folder; give a file name, e.g. {p / 'calib.yaml'}")
    check_out_dir(p.parent if str(p.parent) else Path("."), option=f"{option} {p}: folder")
    return p


def _add_og_options(p):
    p.add_argument("--calib", metavar="FILE", help="calibration YAML/JSON (m_per_count, wheel: {x, y, yaw}); "
                   "default: calib/ogfg_calib.yaml in the sequence, else Boreas defaults")
    p.add_argument("--gyro", choices=["auto", "imu", "imu_raw", "dmu"], default="auto",
                   help="gyro source: applanix/imu.csv, applanix/imu_raw.csv or imu/dmu_imu.csv (default: auto = imu.csv if present)")
    p.add_argument("--bias-tau", type=float, default=10.0, metavar="S",
                   help="time constant of the gyro-bias low-pass update during stops [s] (default 10)")
    p.add_argument("--bias-init", type=float, default=2.0, metavar="S",
                   help="length of the stationary window for the initial gyro bias [s] (default 2, as the paper)")
    p.add_argument("--rigid-tyres", action="store_true",
                   help="ignore the calibration's rear_compliance (the paper's OG with rigid tyres)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    g = p.add_argument_group("IMU alignment and sensor checks (decided from the data unless given)")
    g.add_argument("--imu-gravity", choices=["auto", "included", "removed"], default="auto",
                   help="does the accelerometer's specific force include gravity? (default auto: from its mean)")
    g.add_argument("--imu-tilt", default="auto", metavar="auto|none|ROLL,PITCH",
                   help="IMU mounting tilt against the vehicle in degrees (default auto: from gravity)")
    g.add_argument("--imu-yaw", default="auto", metavar="auto|DEG",
                   help="yaw of the IMU's x axis in the GT frame in degrees (default auto: from the wheel's "
                   "acceleration)")
    g.add_argument("--gyro-scale", type=float, metavar="S", help="multiply the gyro by S (e.g. 0.0174533 for deg/s)")
    g.add_argument("--imu-time-offset", type=float, metavar="S", help="the IMU stamps are S seconds late: subtract S")
    g.add_argument("--encoder-time-offset", type=float, metavar="S",
                   help="the encoder stamps are S seconds late: subtract S")


def _bias_params(args):
    import math

    from .imu_alignment import AlignmentOptions
    from .og import BiasParams

    def angles(text, n, what):
        if text in ("auto", "none"):
            return text
        try:
            v = [math.radians(float(x)) for x in str(text).split(",")]
        except ValueError:
            v = []
        if len(v) != n:
            raise InputError(f"{what} must be auto, {'none, ' if n == 2 else ''}or {n} number(s) in degrees, "
                             f"got {text!r}")
        return tuple(v) if n > 1 else v[0]
    imu = AlignmentOptions(gravity=args.imu_gravity, tilt=angles(args.imu_tilt, 2, "--imu-tilt"),
                           yaw=angles(args.imu_yaw, 1, "--imu-yaw"))
    return BiasParams(init_s=args.bias_init, tau_s=args.bias_tau, imu=imu)


def _corrections(args) -> dict:
    return {"gyro_scale": args.gyro_scale, "imu_time_offset_s": args.imu_time_offset,
            "encoder_time_offset_s": args.encoder_time_offset, "rigid_tyres": args.rigid_tyres}


def run_og_on_folder(seq_dir, out_dir, calib=None, gyro="auto", bias_params=None, plots=True, corrections=None,
                     **reader_options):
    """Read a recording (Boreas-layout folder or ROS bag: ``ogfg.readers.open_drive``; bag options
    in ``reader_options``), run OG, write outputs (and the figures of ``ogfg.figures`` when
    ``plots``). Returns (drive, og_result, outputs)."""
    from .og import run_og
    from .pipeline import read_checked, write_outputs

    with progress.stage(f"reading {seq_dir}"):      # checks against GT: ogfg.checks (corrections: its options)
        drive, _, check_warnings = read_checked(seq_dir, **(corrections or {}), bias_params=bias_params, gyro=gyro,
                                                calib=calib, **reader_options)
    with progress.stage(f"OG on {len(drive.encoder)} encoder + {len(drive.imu)} gyro samples"):
        og = run_og(drive, bias_params)
    extra = {"report": og.steps.standstill.summary() + og.steps.alignment.summary()}
    if drive.meta.get("repairs"):
        extra["input_repairs"] = list(drive.meta["repairs"])
    outputs = write_outputs(drive, og.trajectory, out_dir, label="og", plots=False, extra_metrics=extra,
                            warnings=check_warnings + og.warnings)
    if plots:
        from .figures import run_figures
        with progress.stage("figures"):
            outputs.files.update(run_figures(out_dir, drive, og.trajectory, outputs.metrics))
    return drive, og, outputs


def _run_options(args, result=None) -> dict:
    """The options of the run for the report: the command line's (defaults resolved by argparse)
    and, for the smoother, its resolved SmootherOptions."""
    import dataclasses
    opts = {k: v for k, v in vars(args).items() if k not in ("func", "command_line") and v is not None}
    if result is not None:
        for k, v in dataclasses.asdict(result.model.options).items():
            if k in ("gnss", "gnss_velocity"):
                v = None if v is None else f"{len(v[0])} fixes, sigma {v[2]:g}"
            opts[f"smoother.{k}"] = v
        opts["smoother: redundancy used"] = ", ".join(result.model.redundancy) or "none"
    return opts


def _sources(drive, extra: dict | None = None) -> dict:
    import numpy as np
    c = drive.calib
    src = {**(extra or {}), **{k: str(v) for k, v in drive.sources.items()}}
    src["calibration values"] = (f"m_per_count {c.m_per_count:.9g} m; wheel in the GT frame x {c.T_gt_wheel[0]:+.4f} m, "
                                 f"y {c.T_gt_wheel[1]:+.4f} m, yaw {np.degrees(c.T_gt_wheel[2]):+.3f} deg"
                                 + ("" if c.T_gt_radar is None else
                                    f"; radar x {c.T_gt_radar[0]:+.4f} m, y {c.T_gt_radar[1]:+.4f} m, "
                                    f"yaw {np.degrees(c.T_gt_radar[2]):+.3f} deg")
                                 + (f"; rear cornering compliance {np.degrees(c.rear_compliance):+.3f} deg per m/s^2 "
                                    "(side slip in turns)" if c.rear_compliance else "; rigid tyres")
                                 + (f"; gyro scale x{c.gyro_scale:.6f}" if c.gyro_scale != 1.0 else ""))
    return src


def _finish_run(args, drive, outputs, result=None, sources=None):
    """After a job: warnings and input repairs on stderr (repairs also in metrics.json as
    ``input_repairs``), the figures (smoother runs) and report.html. Returns the summary table rows."""
    from . import report as R
    repairs = list(drive.meta.get("repairs") or [])
    lines = list(dict.fromkeys([str(w) for w in outputs.warnings] + [str(w) for w in drive.meta.get("warnings") or []]
                               + [f"repaired: {r}" for r in repairs]))
    for w in lines:
        print(w if w.lower().startswith(("warning", "note:", "repaired:")) else f"warning: {w}", file=sys.stderr)
    warnings = [w for w in lines if not w.startswith("repaired: ")]
    m = outputs.metrics
    if m is not None and m.get("input_repairs") != repairs:
        m["input_repairs"] = repairs
        (outputs.out_dir / "metrics.json").write_text(
            json.dumps(m, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)) + "\n")
    if result is not None and not getattr(args, "no_plots", False):
        from .figures import run_figures
        with progress.stage("figures"):
            outputs.files.update(run_figures(outputs.out_dir, drive, result.og.trajectory, m, result))
    stages = progress.history()
    figs = {k: v for k, v in outputs.files.items() if str(v).endswith(".png")}
    n_flagged = int(result.slip_flags().sum()) if result is not None else None
    info = R.RunInfo(command=args.command_line, title=f"ogfg {args.command}: {drive.sequence}",
                     options=_run_options(args, result), sources=_sources(drive, sources), warnings=warnings,
                     repairs=repairs, notes=list(result.report if result is not None else (m or {}).get("report") or []),
                     stages=stages)
    outputs.files["report"] = R.write_report(outputs.out_dir, info, m, figs, smoothed=result is not None,
                                             n_flagged=n_flagged)
    return R.summary_rows(m, result is not None, stages, n_flagged=n_flagged)


def _print_summary(rows, metrics, out_dir):
    from .report import format_table
    if metrics is None:
        print("  no ground truth: no error metrics, the estimates only")
    elif metrics.get("position_only"):
        print("  GT has positions only: no rotation error (trajectory least-squares aligned to the positions)")
    if rows:
        print(format_table(rows))
    print(f"  report: {Path(out_dir).resolve() / 'report.html'}")


def cmd_og(args):
    check_out_dir(args.out)
    drive, og, outputs = run_og_on_folder(args.seq_dir, args.out, args.calib, args.gyro, _bias_params(args),
                                          not args.no_plots, _corrections(args), **_bag_options(args))
    rows = _finish_run(args, drive, outputs)
    print(f"OG on {args.seq_dir} -> {outputs.out_dir}")
    _print_summary(rows, outputs.metrics, outputs.out_dir)
    return 0


# -- ROS bags: `ogfg info`, bag options of `ogfg og` (ogfg/readers/rosbag.py) ------------------------
BAG_OPTIONS = ("wheel_topic", "wheel_mode", "wheel_joint", "imu_topic", "imu_up", "imu_forward", "gt_topic", "config",
               "m_per_count", "wheel_radius", "speed_integration", "max_gap_s", "check_imu_axes", "og_wheel", "columns")


def _add_bag_options(p):
    g = p.add_argument_group("ROS bags (.bag, ROS2 folder / .db3 / .mcap)")
    g.add_argument("--wheel-topic", metavar="TOPIC", help="JointState, counter (std_msgs Int*/Float*) or "
                   "Odometry / TwistStamped wheel topic")
    g.add_argument("--wheel-mode", choices=["ticks", "angle", "speed", "twist"],
                   help="ticks: cumulative ticks (needs --m-per-count); angle: wheel angle [rad] (needs --wheel-radius); "
                   "speed: JointState velocity [rad/s] or a Float topic [m/s]; twist: Odometry twist.linear.x [m/s]")
    g.add_argument("--wheel-joint", metavar="NAME[,NAME]",
                   help="JointState joint(s), or the names of a Float64MultiArray's elements (CAN wheel speeds) in "
                   "order; several: one wheel each, kept in the drive, OG integrating their mean (see --og-wheel); "
                   "per-wheel radius / sign / pose: a wheels: list in --config")
    g.add_argument("--imu-topic", metavar="TOPIC", help="sensor_msgs/Imu topic (default: the only one)")
    g.add_argument("--imu-up", choices=["x", "y", "z", "-x", "-y", "-z"], metavar="AXIS",
                   help="IMU axis pointing up: x|y|z|-x|-y|-z (default z; write --imu-up=-y for negative axes)")
    g.add_argument("--gt-topic", metavar="TOPIC", help="ground truth: Odometry, PoseStamped or NavSatFix")
    g.add_argument("--config", metavar="FILE", help="YAML file with these and further bag options "
                   "(ogfg.readers.rosbag.BagOptions); command-line values win")
    g.add_argument("--m-per-count", type=float, metavar="M", help="metres per tick (wheel mode ticks)")
    g.add_argument("--wheel-radius", type=float, metavar="M", help="wheel radius [m] (wheel modes angle, speed)")
    g.add_argument("--speed-integration", choices=["trapezoid", "interval"],
                   help="speed samples are instantaneous (trapezoid, default) or means over the preceding interval")
    g.add_argument("--imu-forward", choices=["x", "y", "z", "-x", "-y", "-z"], metavar="AXIS",
                   help="IMU axis pointing forward (perpendicular to --imu-up; default: completed cyclically)")
    g.add_argument("--check-imu-axes", action=argparse.BooleanOptionalAction, default=None,
                   help="check --imu-up against gravity and the yaw rate against the wheel / GT (default: on); "
                   "--no-check-imu-axes only records the checks")
    g = p.add_argument_group("several wheels (JointState joints, CAN speeds, applanix/wheels.csv, CSV column maps)")
    g.add_argument("--og-wheel", metavar="mean|NAME[,NAME]",
                   help="the wheel OG integrates: a wheel name, a comma-separated list (their mean: e.g. a car's "
                   "rear pair of four CAN wheels) or mean (default: the mean of all wheels, the axle / robot centre)")
    g.add_argument("--columns", metavar="MAP.yaml", help="column map of CSV logs (ogfg.readers.csvdrive); default: "
                   "ogfg_columns.yaml in the folder given")
    g = p.add_argument_group("input checks")
    g.add_argument("--max-gap-s", type=float, metavar="S",
                   help="longest allowed gap in the wheel / IMU stream [s] (default: 0.5 Boreas, 1.0 bags)")


def _bag_options(args) -> dict:
    return {k: getattr(args, k, None) for k in BAG_OPTIONS}


def cmd_info(args):
    from .readers.rosbag import bag_info, format_info
    info = bag_info(args.bag)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def cmd_eval(args):
    from .metrics import evaluate_directory
    res = evaluate_directory(args.pred_dir, args.gt)
    if args.json:
        print(json.dumps(res, indent=2, default=str))
        return 0
    def num(v, fmt):
        return format(v, fmt) if v is not None else "n/a (< 100 m)".rjust(len(format(0.0, fmt)))
    print(f"{'sequence':32s} {'t_err [%]':>10s} {'r_err [deg/100m]':>17s}")
    for seq, m in res["sequences"].items():
        print(f"{seq:32s} {num(m['t_err_percent'], '10.4f')} {num(m['r_err_deg_per_100m'], '17.4f')}")
    mean = res["mean"]
    print(f"{'mean':32s} {num(mean['t_err_percent'], '10.4f')} {num(mean['r_err_deg_per_100m'], '17.4f')}")
    return 0


# ``ogfg simulate`` choices (ogfg.sim.SCENARIOS / PRESETS; literal here so that the parser does not import
# the simulator; tests/test_sim_physics.py checks they agree)
SIM_SCENARIOS = ("nominal", "snow", "drift", "locked_drift", "wheel_spin")
SIM_PRESETS = ("default", "hilly", "realistic", "consumer")


def cmd_simulate(args):
    import dataclasses
    from .sim import SimConfig, simulate_to_folder
    t0 = time.perf_counter()
    cfg = SimConfig.preset(args.preset or "default")
    if args.terrain == "hilly":
        hilly = SimConfig.preset("hilly")
        cfg = dataclasses.replace(cfg, terrain=hilly.terrain, suspension=cfg.suspension or hilly.suspension)
    elif args.terrain == "flat":
        cfg = dataclasses.replace(cfg, terrain=None, suspension=None)
    if args.imu_gravity:
        cfg = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, gravity=True))
    if args.wheels:
        from .sim import WheelSetParams
        slip = tuple(k for k in (args.wheel_slip or "").split(",") if k)
        cfg = dataclasses.replace(cfg, wheels=WheelSetParams(layout=args.wheels, slip=slip))
    elif args.wheel_slip:
        raise InputError("--wheel-slip needs --wheels (several encoder wheels)")
    path = simulate_to_folder(scenario=args.scenario, route=args.route, seed=args.seed, out=args.out,
                              duration_s=args.duration, config=cfg)
    print(f"simulated {args.scenario} drive on route {args.route} (seed {args.seed}"
          f"{', preset ' + args.preset if args.preset else ''}) -> {path} in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_demo(args):
    """Simulate a drive with wheel slip, run OG and the slip-aware smoother on it, print the table,
    write the results folder with report.html."""
    from . import report as R
    from .sim import DEMO_DEFAULTS, simulate_to_folder
    from .smoother.job import run_smooth_on_folder
    t0 = time.perf_counter()
    out = check_out_dir(args.out)
    d = DEMO_DEFAULTS
    sim_cmd = (f"ogfg simulate --scenario {d['scenario']} --route {d['route']} --duration {d['duration_s']:g} "
               f"--seed {args.seed} --out DIR")
    print(f"ogfg demo: a simulated {d['duration_s']:g} s drive ({d['route']} route, '{d['scenario']}' slip scenario, "
          f"seed {args.seed}); OG dead reckoning vs slip-aware smoothing (no downloads)", flush=True)
    with tempfile.TemporaryDirectory(prefix="ogfg_demo_") as tmp:
        with progress.stage("simulating"):
            name = f"sim-{d['scenario']}-{d['route']}-seed{args.seed}"
            seq = simulate_to_folder(out=Path(tmp) / name, seed=args.seed, **d)
        drive, res, outputs = run_smooth_on_folder(seq, out)
        rows = _finish_run(args, drive, outputs, result=res,
                           sources={"input": f"a simulated drive, not kept ({sim_cmd} writes it again)"})
    print(R.format_table(rows))
    print(f"results in {out.resolve()}  (open report.html):")
    for f in sorted(q for q in out.iterdir() if q.is_file() and not q.name.startswith(".")):
        print(f"  {f.name:36s} {R.file_note(f.name, outputs.metrics)}")
    print(f"demo took {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_calibrate(args):
    from .calibration import calibrate, save_result, simulated_truth
    from .calibration_positions import calibrate_positions
    from .drive import Calibration
    from .readers import drive_kind, open_drive
    check_out_file(args.out)
    t0 = time.perf_counter()
    init = None
    if args.init:
        try:
            init = Calibration.load(args.init)
        except (OSError, ValueError) as e:
            raise InputError("--init: " + " ".join(str(e).split())) from None   # one line
    kinds = {seq: drive_kind(seq, getattr(args, "columns", None)) for seq in args.seq_dirs}
    boreas = [k == "boreas" for k in kinds.values()]
    if any(boreas) and not all(boreas):
        raise InputError("calibrate: Boreas folders and other recordings (bags, CSV logs) cannot share one "
                         "calibration (they count the wheel in different units): "
                         + ", ".join(f"{s} ({k})" for s, k in kinds.items()))
    boreas = all(boreas)
    # Boreas folders start from the Boreas defaults (never the folder's own file: for simulated
    # folders that is the truth); bags from what the reader makes of the bag options
    reader_calib = init or (Calibration(notes="Boreas defaults (ogfg.drive)") if boreas else None)
    if args.method == "gyro":          # no GT: the recording's own calibration holds the absolute scale and poses
        reader_calib = init
    drives, notes = [], []
    for seq in args.seq_dirs:
        with progress.stage(f"reading {seq}"):
            d = open_drive(seq, calib=reader_calib, **_bag_options(args))
        if d.gt is None and args.method != "gyro":
            why = "; ".join(w.split(": ", 1)[-1] for w in d.meta.get("warnings", []) if "ground truth" in w)
            raise InputError(f"{seq}: no ground truth to calibrate against"
                             + (f" ({why})" if why else "")
                             + ("" if boreas else " (give the GT topic: --gt-topic, Odometry / PoseStamped / NavSatFix)"))
        notes += [f"{seq}: {w}" for w in d.meta.get("warnings", [])]
        drives.append(d)
    for w in notes:                                   # the readers' warnings reach the user
        print(f"warning: {w}", file=sys.stderr)
    if args.method == "gyro":
        return _calibrate_wheels(args, drives, init, t0, gyro=True)
    no_vel = [d.sequence for d in drives if d.gt.body_velocity is None or d.gt.yaw_rate is None]
    method = args.method if args.method != "auto" else ("positions" if no_vel else "velocity")
    if method == "velocity" and no_vel:
        raise InputError(f"calibrate: {', '.join(no_vel)}: the ground truth has positions only (no velocity); "
                         "use --method positions (or auto)")
    if method == "velocity" and any(d.encoders for d in drives):
        return _calibrate_wheels(args, drives, init, t0, gyro=False)
    start = init or (Calibration(notes="Boreas defaults (ogfg.drive)") if boreas else drives[0].calib)
    with progress.stage(f"calibrating on {len(drives)} recording(s) from GT {method}"):
        if method == "velocity":
            res = calibrate(drives, initial=start, window_s=args.window, min_speed=args.min_speed, loss=args.loss,
                            f_scale=0.05 if args.f_scale is None else args.f_scale, std_method=args.std,
                            n_boot=args.n_boot or 100, block_s=args.block)
        else:
            res = calibrate_positions(drives, initial=start, segment_s=args.segment, loss=args.loss,
                                      f_scale=args.f_scale, std_method=args.std, n_boot=args.n_boot or 200,
                                      drop_inconsistent=args.drop_slipping_segments)
    if drives[0].encoders:       # OG's wheel of several: the wheels' entries follow it (else read back wrong)
        from .calibration_wheels import wheels_following_og
        res.calibration.wheels = wheels_following_og(drives[0], res.calibration)
    path = save_result(res, args.out)
    print(res.summary(truth=simulated_truth(args.seq_dirs[0]) if boreas else None))
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {path} (calibrated in {time.perf_counter() - t0:.1f} s)")
    return 0


def _calibrate_wheels(args, drives, init, t0, gyro: bool):
    """Several wheels (``ogfg.calibration_wheels``): per-wheel fits from GT velocities, or (``--method gyro``)
    scale ratios and effective track from the wheels and the gyro."""
    from .calibration import save_result, simulated_truth
    from .calibration_wheels import calibrate_wheels, calibrate_wheels_gyro, simulated_track_scale
    kw = dict(window_s=args.window, loss=args.loss, f_scale=0.05 if args.f_scale is None else args.f_scale,
              std_method=args.std, n_boot=args.n_boot or 100, block_s=args.block)
    with progress.stage(f"calibrating {len(drives[0].encoders)} wheels on {len(drives)} recording(s) from "
                        + ("the wheels and the gyro (no GT)" if gyro else "GT velocities")):
        res = (calibrate_wheels_gyro(drives, initial=init, **kw) if gyro else
               calibrate_wheels(drives, initial=init, min_speed=args.min_speed, **kw))
    path = save_result(res, args.out)
    seq = args.seq_dirs[0]
    print(res.summary(truth=simulated_truth(seq), truth_track_scale=simulated_track_scale(seq)))
    for w in res.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {path} (calibrated in {time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_slip(args):
    from .slip import TABLE_HEADER, slip_report, table_row
    check_out_dir(args.out)
    summary = slip_report(args.seq_dir, args.out, calib=args.calib, window_s=args.window, min_speed=args.min_speed,
                          threshold=args.threshold, gyro=args.gyro, plots=not args.no_plots)
    print(TABLE_HEADER)
    print(table_row(summary))
    if "truth" in summary:
        t = summary["truth"]
        print(f"  simulator labels, same windows: RMS side {t['rms_side_slip_mps']:.4f} m/s, "
              f"RMS forward {t['rms_forward_slip_mps']:.4f} m/s")
    print(f"  {summary['n_windows']} windows of {summary['window_s']} s, "
          f"{100 * summary['slip_fraction']:.1f} % with |slip| > {summary['slip_threshold_mps']} m/s")
    for w in summary["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {Path(args.out) / 'slip_summary.json'}" + ("" if args.no_plots else f" and the plots to {args.out}"))
    return 0


def _add_calibrate_slip_parsers(sub):
    p = sub.add_parser("calibrate", help="wheel calibration (metres per count, wheel pose) from GT velocities or positions",
                       description="Fit metres-per-count and the wheel's planar pose in the GT frame to one or many "
                       "recordings (Boreas folders or ROS bags, not mixed). With GT velocities (Boreas, Odometry "
                       "GT): R(yaw) [m c_dot, 0] = v_GT + omega x p over 0.2 s windows while moving. With GT "
                       "positions only (NavSatFix fixes): OG dead reckoning against the fixes over segments "
                       "(--segment), giving the scale and the lever arm; the wheel yaw is not observable and held. "
                       "Starts from the Boreas defaults for Boreas folders, from the bag options for bags (or "
                       "--init). Writes the calibration with honest standard deviations (block bootstrap) and the "
                       "fit; use it with ogfg og --calib.")
    p.add_argument("seq_dirs", nargs="+", metavar="RECORDING",
                   help="Boreas sequence folder(s), ROS bag(s) or CSV logs (--columns) with GT")
    p.add_argument("--out", required=True, metavar="FILE", help="calibration file to write (.yaml or .json)")
    p.add_argument("--method", choices=["auto", "velocity", "positions", "gyro"], default="auto",
                   help="fit GT velocities or GT positions (default auto: positions when a recording's GT has no "
                   "velocities, e.g. NavSatFix); several wheels: velocity fits every wheel and the effective track, gyro "
                   "(several wheels, no GT needed) the scale ratios and effective track from the wheels and the gyro, "
                   "the absolute scale held at the recording's own / --init calibration")
    p.add_argument("--loss", choices=["linear", "soft_l1", "huber", "cauchy"], default="cauchy",
                   help="robust loss (default cauchy: ignores slip windows / GNSS outliers; linear = plain least squares)")
    p.add_argument("--f-scale", type=float, default=None, metavar="S",
                   help="scale of the robust loss: m/s for velocities (default 0.05), metres for positions "
                   "(default 3 x the robust residual sigma)")
    p.add_argument("--window", type=float, default=0.2, metavar="S", help="velocities: window [s] (default 0.2)")
    p.add_argument("--min-speed", type=float, default=1.0, metavar="MPS",
                   help="velocities: use windows with GT speed above this [m/s] (default 1.0)")
    p.add_argument("--segment", type=float, default=None, metavar="S",
                   help="positions: segment length [s], each with its own alignment and gyro-bias drift (default "
                   "60, shortened down to 30 for short recordings so that there are 10 segments)")
    p.add_argument("--drop-slipping-segments", action="store_true",
                   help="positions: leave out the segments whose fixes OG cannot follow (wheel slip, GNSS jumps; "
                   "always named in a warning). Helps on a car's drifts, hurts a skid-steer (its turns)")
    p.add_argument("--init", metavar="FILE", help="initial calibration (default: Boreas defaults / the bag options)")
    p.add_argument("--std", choices=["bootstrap", "formal"], default="bootstrap",
                   help="standard deviations: block bootstrap (default, honest for correlated errors) or formal")
    p.add_argument("--n-boot", type=int, default=None, metavar="N",
                   help="bootstrap replicates (default 100 for velocities, 200 for positions)")
    p.add_argument("--block", type=float, default=20.0, metavar="S", help="velocities: bootstrap block length [s] (default 20)")
    _add_bag_options(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("slip", help="slip analysis against GT: RMS side/forward slip, plots, OG error",
                       description="Compare the wheel velocity from the encoder with the GT velocity of the wheel "
                       "point (0.2 s windows while moving): RMS side slip, RMS forward slip, max slip "
                       "(paper Table IV), OG error; writes OUT/slip_summary.json, slip_velocity.png, "
                       "slip_magnitude.png, segment_errors.png and the OG outputs. Simulated folders "
                       "(truth/truth.csv) also get the true slip for comparison.")
    p.add_argument("seq_dir", help="sequence folder with ground truth")
    p.add_argument("--calib", metavar="FILE", help="calibration file (default: as ogfg og)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--window", type=float, default=0.2, metavar="S", help="velocity window [s] (default 0.2)")
    p.add_argument("--min-speed", type=float, default=0.5, metavar="MPS",
                   help="analyse windows with GT speed above this [m/s] (default 0.5)")
    p.add_argument("--threshold", type=float, default=0.1, metavar="MPS",
                   help="slip magnitude counted / shaded as slip [m/s] (default 0.1)")
    p.add_argument("--gyro", choices=["auto", "imu", "imu_raw", "dmu"], default="auto", help="gyro source for OG")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=cmd_slip)


def cmd_smooth(args):
    from .smoother import SmootherOptions
    from .smoother.job import run_smooth_on_folder
    check_out_dir(args.out)
    accel = None if args.accel == "auto" else args.accel == "on"
    opt = SmootherOptions(keyframe_period_s=args.keyframe, robust=args.robust, accel=accel,
                          motion_prior=False if args.no_motion_prior else None, nhc=not args.no_nhc, slip_state=not args.no_slip_state, fix_bias=args.fix_bias,
                          wheels=not args.no_wheel_contrasts)
    drive, res, outputs = run_smooth_on_folder(args.seq_dir, args.out, opt, calib=args.calib, gyro=args.gyro,
                                               bias_params=_bias_params(args),
                                               incremental=args.isam2, gnss_sigma=args.gnss_from_gt,
                                               gnss_velocity_sigma=args.gnss_vel_from_gt,
                                               corrections=_corrections(args), **_bag_options(args))
    rows = _finish_run(args, drive, outputs, result=res)
    print(f"smoothed {drive.sequence} ({'iSAM2' if args.isam2 else 'batch, ' + args.robust}) -> {outputs.out_dir}")
    for line in res.report:
        print(f"  {line}")
    _print_summary(rows, outputs.metrics, outputs.out_dir)
    print(f"  {int(res.slip_flags().sum())} of {len(res.model.pre)} keyframe intervals flagged as slipping (slip.csv)")
    return 0


def _add_smooth_parser(sub):
    p = sub.add_parser("smooth", help="slip-aware factor-graph smoothing (batch or iSAM2) of a recording",
                       description="Preintegrated wheel+gyro factors with a gyro-bias random walk, plus the "
                       "redundant factors the drive supports (accelerometer, or a motion prior; non-holonomic; "
                       "zero velocity/rate at stops; optional GNSS), and a per-interval slip state with a robust "
                       "zero prior. Writes the files of 'ogfg og' plus slip.csv, bias.csv, pose_covariance.csv, "
                       "smoother_report.txt, figures and report.html (open it first: the table, the figures, what every "
                       "number means). With only wheel + gyro the result equals OG.")
    p.add_argument("seq_dir", help="Boreas-layout sequence folder or ROS bag")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--robust", default="gnc",
                   help="gnc (graduated non-convexity, default), cauchy, huber, tukey, gemanmcclure, dcs, welsch, "
                   "fair, or none (Gaussian)")
    p.add_argument("--accel", choices=["auto", "on", "off"], default="auto",
                   help="use the accelerometer (auto: when the recording has one; off: motion prior instead)")
    p.add_argument("--gnss-from-gt", type=float, metavar="SIGMA_M", default=None,
                   help="add 1 Hz GNSS fixes simulated from GT with SIGMA_M noise (experiments)")
    p.add_argument("--gnss-vel-from-gt", type=float, metavar="SIGMA_MPS", default=None,
                   help="add 10 Hz GNSS (Doppler) velocity fixes simulated from GT with SIGMA_MPS noise (experiments)")
    p.add_argument("--keyframe", type=float, default=0.1, metavar="S", help="keyframe period [s] (default 0.1)")
    p.add_argument("--no-motion-prior", action="store_true",
                   help="no constant-velocity motion prior when there is no accelerometer")
    p.add_argument("--no-nhc", action="store_true", help="no non-holonomic constraint")
    p.add_argument("--no-slip-state", action="store_true", help="robust wheel factors instead of slip states")
    p.add_argument("--no-wheel-contrasts", action="store_true",
                   help="several wheels: do not use the individual wheels (only OG's wheel, their mean)")
    p.add_argument("--fix-bias", action="store_true", help="hold the gyro bias at OG's estimate")
    p.add_argument("--isam2", action="store_true", help="incremental iSAM2 instead of batch")
    _add_og_options(p)
    _add_bag_options(p)
    p.set_defaults(func=cmd_smooth)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="ogfg", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"ogfg {__version__}")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress output on stderr")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("og", help="OG dead reckoning on a Boreas-layout sequence folder or a ROS bag",
                       description="Integrate the wheel encoder (applanix/dmi.csv, or a bag's wheel topic) and the "
                       "yaw gyro with the paper's OG algorithm. Writes OUT/<sequence>.txt (Boreas leaderboard format, "
                       "when there is a radar extrinsic), OUT/<sequence>_tum.txt, and with ground truth "
                       "OUT/metrics.json, figures and OUT/report.html (the results page).")
    p.add_argument("seq_dir", help="Boreas sequence folder (with applanix/, calib/), ROS1 .bag, or ROS2 bag folder")
    p.add_argument("--out", required=True, help="output folder (created)")
    _add_og_options(p)
    _add_bag_options(p)
    p.set_defaults(func=cmd_og)

    p = sub.add_parser("info", help="topics of a ROS1 / ROS2 bag: types, message counts, rates, time spans")
    p.add_argument("bag", help=".bag file, ROS2 bag folder, or .db3 / .mcap file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("eval", help="Boreas leaderboard metric (SE(2) KITTI) for a folder of prediction files",
                       description="Score every <sequence>.txt in PRED_DIR against "
                       "GT_ROOT/<sequence>/applanix/radar_poses.csv exactly as pyboreas eval_odom(radar=True).")
    p.add_argument("pred_dir")
    p.add_argument("--gt", required=True, metavar="GT_ROOT", help="folder holding the Boreas sequence folders")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("simulate", help="write a simulated drive (Boreas layout) with optional wheel slip")
    p.add_argument("--scenario", choices=SIM_SCENARIOS, default="nominal",
                   help="wheel slip: none, snow patches, handbrake drifts, drifts / braking with a fully locked "
                        "wheel, wheel spin at standstill and on pull-away")
    p.add_argument("--route", default="suburbs", help="suburbs | campus | boreas:SEQ_DIR (replay a real route)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, metavar="S", help="drive length in seconds")
    p.add_argument("--preset", choices=SIM_PRESETS, default=None,
                   help="named configuration (ogfg.sim.presets): hilly roads, a realistic Boreas-like car, "
                        "a consumer MEMS IMU with gravity (default: default)")
    p.add_argument("--terrain", choices=("flat", "hilly"), default=None,
                   help="hilly: grades up to 8 %%, 2 %% camber, suspension pitch / roll (default: the preset's)")
    p.add_argument("--imu-gravity", action="store_true", help="the accelerometer includes gravity")
    p.add_argument("--wheels", choices=("rear_axle", "diff_drive", "skid_steer"), default=None,
                   help="several encoder wheels (applanix/wheels.csv): a car's rear pair, a differential drive, or a "
                   "four-wheel skid-steer (effective track 1.5 x the geometric one); OG integrates their mean "
                   "(default: the one rear-left encoder)")
    p.add_argument("--wheel-slip", metavar="ice[,inner_spin]", default=None,
                   help="single-wheel slip with --wheels: ice (one wheel loses grip), inner_spin (the inner rear "
                   "wheel spins in turns)")
    p.add_argument("--out", required=True, help="output sequence folder")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("demo", help="the built-in example: simulate a drive with wheel slip, run OG and the "
                       "slip-aware smoother, write a results folder with report.html",
                       description="Simulate a few minutes of driving with handbrake drifts (no downloads), run OG "
                       "dead reckoning and the slip-aware batch smoother on it, print OG vs smoothed errors and the "
                       "slip episodes found, and write the files of 'ogfg smooth' plus report.html.")
    p.add_argument("--out", default="ogfg_results/demo", help="results folder (default ogfg_results/demo)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)
    _add_calibrate_slip_parsers(sub)
    _add_smooth_parser(sub)
    for name, example in EXAMPLES.items():
        if name in sub.choices:
            sub.choices[name].example = example
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not getattr(args, "command", None):
        ap.print_help()
        return 0
    progress.set_quiet(args.quiet)
    progress.take_history()
    args.command_line = "ogfg " + shlex.join(sys.argv[1:] if argv is None else [str(a) for a in argv])
    try:
        return args.func(args)
    except (InputError, FileNotFoundError) as e:   # bad input: file, row, problem (bugs keep their traceback)
        print(f"ogfg {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:                            # the machine: disk full, permissions while writing
        print(f"ogfg {args.command}: error: {e.strerror or e}" + (f": {e.filename}" if e.filename else ""),
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
