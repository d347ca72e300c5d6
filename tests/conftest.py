"""Shared fixtures. Data in ../shared (beside the project root) is optional: tests skip without it."""
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
BOREAS_SEQ = SHARED / "data" / "boreas" / "boreas-2021-09-02-11-42"
HUSKY_BAG = SHARED / "data" / "rosbag" / "husky_test1.bag"


@pytest.fixture
def boreas_seq():
    if not (BOREAS_SEQ / "applanix" / "radar_poses.csv").is_file():
        pytest.skip(f"shared Boreas sequence not found at {BOREAS_SEQ}")
    return BOREAS_SEQ


@pytest.fixture
def husky_bag():
    if not HUSKY_BAG.is_file():
        pytest.skip(f"shared ROS bag not found at {HUSKY_BAG}")
    return HUSKY_BAG


def perturbed(state, seed: int = 0, slip_sigma: float = 0.1):
    """A copy of a smoother State moved off its values (pose on the right, 1e-2; velocity 0.1 m/s;
    gyro bias 1e-4 rad/s; accel bias 0.01 m/s^2; slips U and W ``slip_sigma`` m/s): a point where every
    factor's residual and Jacobian are non-trivial."""
    import numpy as np

    from factors import se2
    rng = np.random.default_rng(seed)
    s = state.copy()
    s.X = se2.compose(s.X, se2.exp(rng.normal(0, 1e-2, s.X.shape)))
    s.V += rng.normal(0, 0.1, s.V.shape)
    s.B += rng.normal(0, 1e-4, s.B.shape)
    s.A += rng.normal(0, 0.01, s.A.shape)
    s.U += rng.normal(0, slip_sigma, s.U.shape)
    s.W += rng.normal(0, slip_sigma, s.W.shape)
    return s


def check_group_jacobians(group, state, blocks=None, n: int = 30, rtol: float = 2e-5):
    """Every Jacobian of a smoother factor group at ``state`` against central differences (poses:
    right perturbation; every other instance, so that no two share a keyframe). ``blocks``: the
    (block, offset) set the group must depend on. Returns the instances' residuals."""
    import numpy as np

    from factors import se2
    sub = group.subset(np.arange(0, len(group), 2)[:n])
    r0, H = sub.evaluate(state, True)
    if blocks is not None:
        assert set(H) == set(blocks), (group.name, set(H))
    for (block, off), J in H.items():
        for c in range(J.shape[2]):
            def moved(h):
                t = state.copy()
                rows = sub.kf + off
                if block == "X":
                    d = np.zeros((len(rows), 3))
                    d[:, c] = h
                    t.X[rows] = se2.compose(t.X[rows], se2.exp(d))
                elif block == "B":
                    t.B[rows] += h
                else:
                    getattr(t, block)[rows, c] += h
                return sub.evaluate(t, False)
            num = (moved(1e-6) - moved(-1e-6)) / 2e-6
            assert np.abs(num - J[:, :, c]).max() < rtol * max(1.0, np.abs(J[:, :, c]).max()), \
                (group.name, block, off, c)
    return r0
