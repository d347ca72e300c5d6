"""Writers (ogfg.writers) and readers (ogfg.readers.posefiles): round trips, formats, the Boreas
leaderboard convention (T_k_0, z-down radar frame) and zero score of the GT written as a prediction."""
import json

import numpy as np
import pytest

from factors import se2
from ogfg import metrics as M
from ogfg.readers.csvtable import InputError
from ogfg.readers.posefiles import read_kitti, read_leaderboard, read_leaderboard_matrices, read_tum
from ogfg.trajectory import Trajectory
from ogfg.writers import leaderboard_matrices, write_kitti, write_leaderboard, write_tum


def _traj(n=300, odd_ns=False, seed=0):
    rng = np.random.default_rng(seed)
    xi = np.column_stack([rng.uniform(0.5, 2.0, n - 1), rng.normal(0, 0.02, n - 1), rng.normal(0, 0.05, n - 1)])
    poses = se2.accumulate_exp(xi, start=(623422.85, 4848820.47, 2.9))      # ENU-sized, heading wraps
    st = 1630597331060160000 + np.cumsum(np.r_[0, rng.integers(240, 260, n - 1)]) * 1_000_000
    if odd_ns:
        st = st + rng.integers(0, 999, n)
    return Trajectory(st, poses, frame="radar", world="enu")


def _rel(tr: Trajectory) -> Trajectory:
    """Poses relative to the first one, positions differenced first (exact for ENU-sized values)."""
    p = se2.rotate(-tr.theta[0], tr.xy - tr.xy[0])
    return Trajectory(tr.stamps, np.column_stack([p, se2.wrap(tr.theta - tr.theta[0])]))


def _pose_err(a: Trajectory, b: Trajectory) -> float:
    return float(max(np.abs(a.xy - b.xy).max(), np.abs(se2.wrap(a.theta - b.theta)).max()))


def test_leaderboard_round_trip_us_and_ns(tmp_path):
    tr = _traj()
    p = write_leaderboard(tmp_path / "seq.txt", tr)
    rows = p.read_text().splitlines()
    assert len(rows) == len(tr) and all(len(r.split()) == 13 for r in rows)
    assert rows[0].split()[0] == str(tr.stamps[0] // 1000)          # integer microseconds
    back = read_leaderboard(p)
    assert np.array_equal(back.stamps, tr.stamps)
    assert _pose_err(back, _rel(tr)) < 1e-9
    assert back.meta["nonplanar"] == 0.0
    # ns stamps that are not whole microseconds survive with stamp_unit='ns'
    tr = _traj(odd_ns=True)
    back = read_leaderboard(write_leaderboard(tmp_path / "ns.txt", tr, stamp_unit="ns"))
    assert np.array_equal(back.stamps, tr.stamps)
    assert _pose_err(back, _rel(tr)) < 1e-9
    # us rounding of such stamps is to the nearest microsecond
    st_us, _ = read_leaderboard_matrices(write_leaderboard(tmp_path / "r.txt", tr), stamp_unit="us")
    assert np.all(np.abs(st_us - tr.stamps) <= 500)


def test_leaderboard_convention_is_inverse_relative_pose_in_z_down_frame(tmp_path):
    tr = _traj(n=20)
    st, T = read_leaderboard_matrices(write_leaderboard(tmp_path / "a.txt", tr))
    assert np.array_equal(T[0], np.eye(4))
    F = np.diag([1.0, -1.0, -1.0, 1.0])
    expected = F @ np.linalg.inv(_rel(tr).matrices4()) @ F             # F (T_0_k)^-1 F
    assert np.abs(T - expected).max() < 1e-9
    # strictly planar; T_0_k of the z-up twin has yaw dyaw, so T_k_0 has -dyaw, and conjugating
    # with F (z-down radar frame) flips the sign again
    assert np.all(T[:, 2, :3] == [0, 0, 1]) and np.all(T[:, :2, 2] == 0) and np.all(T[:, 2, 3] == 0)
    k = 5
    dyaw = se2.wrap(tr.theta[k] - tr.theta[0])
    assert np.arctan2(T[k, 1, 0], T[k, 0, 0]) == pytest.approx(dyaw, abs=1e-12)
    assert np.abs(leaderboard_matrices(tr) - T).max() < 1e-9


def test_leaderboard_resamples_at_given_stamps(tmp_path):
    tr = _traj(n=50)
    q = tr.stamps[1:-1:3] + 7_000
    back = read_leaderboard(write_leaderboard(tmp_path / "r.txt", tr, stamps=q, stamp_unit="ns"))
    assert np.array_equal(back.stamps, q)
    assert _pose_err(back, _rel(tr.interpolate(q))) < 1e-9


def test_tum_round_trip_and_format(tmp_path):
    tr = _traj(odd_ns=True)
    p = write_tum(tmp_path / "t.txt", tr)
    lines = p.read_text().splitlines()
    assert lines[0].startswith("#")
    f = lines[1].split()
    assert len(f) == 8 and f[0] == f"{tr.stamps[0] // 10**9}.{tr.stamps[0] % 10**9:09d}"
    data = np.loadtxt(p, comments="#")                                 # plain numeric table (evo)
    assert data.shape == (len(tr), 8)
    assert np.allclose(np.linalg.norm(data[:, 4:], axis=1), 1.0)
    back = read_tum(p)
    assert np.array_equal(back.stamps, tr.stamps)
    assert _pose_err(back, tr) < 1e-9
    # another tool's scientific-notation stamps still parse (float precision)
    (tmp_path / "sci.txt").write_text("1.5e+00 1 2 0 0 0 0 1\n2.5e+00 3 4 0 0 0 0.7071067811865476 0.7071067811865476\n")
    s = read_tum(tmp_path / "sci.txt")
    assert list(s.stamps) == [1_500_000_000, 2_500_000_000]
    assert s.theta[1] == pytest.approx(np.pi / 2)


def test_kitti_round_trip_with_times(tmp_path):
    tr = _traj(odd_ns=True)
    p = write_kitti(tmp_path / "k.txt", tr, times_path=tmp_path / "times.txt")
    data = np.loadtxt(p)
    assert data.shape == (len(tr), 12)
    assert np.allclose(data[0].reshape(3, 4), tr.matrices4()[0, :3, :])
    assert (tmp_path / "times.txt").read_text().splitlines()[0] == "0.000000000"
    back = read_kitti(p, tmp_path / "times.txt", t0_ns=int(tr.stamps[0]))
    assert np.array_equal(back.stamps, tr.stamps)
    assert _pose_err(back, tr) < 1e-9
    assert np.array_equal(read_kitti(p).stamps, np.arange(len(tr)) * 100_000_000)


def test_bad_files_raise_input_error(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1 1 0 0 0 0 1 0 0 0 0 1 0\n2 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(InputError, match="bad.txt: row 2: 12 values, expected 13"):
        read_leaderboard(bad)
    bad.write_text("2.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="row 2: stamp does not increase"):
        read_tum(bad)
    bad.write_text("1.0 0 0 0 0 0 nan 1\n")
    with pytest.raises(InputError, match="row 1: NaN"):
        read_tum(bad)
    with pytest.raises(InputError, match="not found"):
        read_kitti(tmp_path / "missing.txt")


def test_gt_written_as_prediction_scores_zero(boreas_seq, tmp_path):
    gt = M.leaderboard_gt(boreas_seq)            # planar z-up twin of the devkit's radar GT
    p = write_leaderboard(tmp_path / f"{boreas_seq.name}.txt", gt)
    r = M.evaluate_directory(tmp_path, boreas_seq.parent)
    m = r["sequences"][p.name]
    assert m["n_segments"] == 7718
    assert m["t_err_percent"] < 1e-9 and m["r_err_deg_per_100m"] < 1e-9
    assert m["devkit_3d_t_err_percent"] < 1e-9
    # ATE: the z-down radar_0 world of the file is mapped onto ENU before the planar fit
    assert m["ate_rmse_m"] < 1e-6 and m["ate_max_m"] < 1e-6
    json.dumps(r)
    # rows equal the devkit's T_k_0 of the GT relative to the first frame
    _, T = read_leaderboard_matrices(p)
    _, Tg, _ = M.devkit_ground_truth(boreas_seq.parent, boreas_seq.name)
    assert np.abs(T - Tg @ np.linalg.inv(Tg[0])).max() < 1e-6


def test_gt_written_as_prediction_scores_zero_in_pyboreas(boreas_seq, tmp_path):
    pytest.importorskip("pyboreas")
    from pyboreas.utils.odometry import calc_sequence_errors, get_stats, read_traj_file, read_traj_file_gt
    gt = M.leaderboard_gt(boreas_seq)
    p = write_leaderboard(tmp_path / f"{boreas_seq.name}.txt", gt)
    poses, times = read_traj_file(str(p))
    assert times[0] == gt.stamps[0] // 1000 and len(poses) == len(gt)
    _, ours = read_leaderboard_matrices(p)
    assert np.abs(np.array(poses) - ours).max() == 0.0             # same parse, same enforce_orthog
    Tg, _ = read_traj_file_gt(str(boreas_seq / "applanix" / "radar_poses.csv"), np.eye(4), 2)
    err, lengths = calc_sequence_errors(Tg, poses, 4, 2)
    t, r, _, _ = get_stats(err, lengths)
    assert len(err) == 7718 and t < 1e-9 and r < 1e-9


# -- the vectorised text formatting is byte-identical to Python's ------------------------------------
def _text_of(chars):
    return [bytes(r[r != 0]).decode() for r in chars]


def test_g17_chars_equal_python_percent_17g():
    from ogfg.writers import g17_chars
    rng = np.random.default_rng(7)
    p = 10.0 ** np.arange(-15, 50)
    near = [p, -p]
    lo, hi = p.copy(), p.copy()
    for _ in range(4):                                     # ulps next to powers of ten
        lo, hi = np.nextafter(lo, 0), np.nextafter(hi, np.inf)
        near += [lo, hi]
    v = np.concatenate(near + [
        rng.normal(0, 3000, 20000), rng.uniform(-1, 1, 20000), np.sin(rng.uniform(-1e-6, 1e-6, 5000)),
        10.0 ** rng.uniform(-330, 308, 20000) * rng.choice([-1, 1], 20000),
        rng.integers(-10**18, 10**18, 20000).astype(float),                   # 18-19 digits: rounding
        rng.integers(-10**9, 10**9, 20000) / 1024.0,                          # exact binary fractions, ties
        [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
         0.1, 0.5, 2.5, 0.30000000000000004, 1e16, 1e17, 9.999999999999999e-5, 1e-4, 1e-5]])
    assert _text_of(g17_chars(v)) == ["%.17g" % x for x in v.tolist()]
    assert g17_chars(np.array([])).shape[0] == 0


def test_integer_and_decimal_seconds_text():
    from ogfg.writers import int_chars, seconds_chars
    rng = np.random.default_rng(8)
    iv = np.r_[rng.integers(-2**62, 2**62, 5000), 0, 1, -1, 9, 10, 99, 100, 2**63 - 1, -(2**63 - 1)]
    assert _text_of(int_chars(iv)) == [str(x) for x in iv.tolist()]
    ns = np.r_[rng.integers(-10**18, 9 * 10**18, 5000), 0, -1, -500_000_000, 999_999_999, 1_000_000_000]
    expect = [("-" if x < 0 else "") + f"{abs(x) // 10**9}.{abs(x) % 10**9:09d}" for x in ns.tolist()]
    assert _text_of(seconds_chars(ns)) == expect


def test_written_files_equal_python_formatting_byte_for_byte(tmp_path):
    tr = _traj(n=3000, odd_ns=True)
    tr.poses[5] = [0.0, -0.0, 0.0]                     # zeros and a negative zero
    tr.poses[6, :2] = [1e-7, -123456.0]
    th = tr.theta

    def ref(first, vals):                               # the former writer: "%.17g" per value
        return "".join(f"{c} " + " ".join("%.17g" % x for x in row) + "\n" for c, row in zip(first, vals.tolist()))
    sec = [f"{s // 10**9}.{s % 10**9:09d}" for s in tr.stamps.tolist()]
    tum = np.column_stack([tr.xy, np.zeros((len(tr), 3)), np.sin(0.5 * th), np.cos(0.5 * th)])
    assert write_tum(tmp_path / "t.txt", tr).read_text() == "# timestamp tx ty tz qx qy qz qw\n" + ref(sec, tum)
    M = leaderboard_matrices(tr)[:, :3, :].reshape(-1, 12)
    us = [str(s) for s in ((tr.stamps + 500) // 1000).tolist()]
    assert write_leaderboard(tmp_path / "l.txt", tr).read_text() == ref(us, M)
    K = tr.matrices4()[:, :3, :].reshape(-1, 12)
    text = write_kitti(tmp_path / "k.txt", tr).read_text()
    assert text == "".join(" ".join("%.17g" % x for x in row) + "\n" for row in K.tolist())
