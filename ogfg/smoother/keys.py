"""The smoother's gtsam variables and their conversion to and from the vectorised :class:`State`.

Keyframe ``k`` (0..K; keyframes every ``SmootherOptions.keyframe_period_s``) has, with
``from gtsam.symbol_shorthand import X, V, B, A, U``:

======  ============  =================================================================================
key     gtsam type    meaning (frames and units)
======  ============  =================================================================================
X(k)    Pose2         pose of the state (GT/IMU) frame in the odometry world [m, m, rad]
V(k)    Vector (2)    body velocity of the state frame, expressed in it [m/s]
B(k)    Vector (1)    gyro bias [rad/s] (a 1-element vector, not a double)
A(k)    Vector (2)    accelerometer bias in the state frame [m/s^2]
U(k)    Vector (2)    wheel slip velocity over the interval k..k+1, wheel frame (forward, lateral) [m/s]
W(k)    Vector (N)    several wheels: each wheel's forward slip velocity over k..k+1, in the order of
                      ``Drive.wheels`` [m/s] (OG's mean wheel then slips by their mean; U's forward
                      component is unused)
======  ============  =================================================================================

Only the blocks the drive's model uses exist (``Layout.blocks``: no V/A without an accelerometer or
motion prior, no U without redundancy, no B with ``fix_bias``). Tangent spaces are gtsam's:
Pose2 ``retract`` is ``X Exp(delta)`` (the model's right perturbation), vectors add.
"""
from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, B, U, V, W, X

from .problem import Layout, State

KEY = {"X": X, "V": V, "B": B, "A": A, "U": U, "W": W}
BLOCK_OF_CHAR = {"x": "X", "v": "V", "b": "B", "a": "A", "u": "U", "w": "W"}
#: keys of the stacked per-keyframe variable of the internal linear system (never in a user's Values)
_STACK_CHAR = "#"


def stack_key(k: int) -> int:
    """Key of keyframe k's stacked variable [X, V, B, A, U] in the smoother's linear system."""
    return gtsam.Symbol(_STACK_CHAR, int(k)).key()


def block_of_key(key: int, layout: Layout) -> tuple[str, int] | None:
    """(block, keyframe) of a smoother key of this layout, or None for any other key."""
    s = gtsam.Symbol(key)
    b = BLOCK_OF_CHAR.get(chr(s.chr()))
    if b is None or b not in layout.offset or s.index() >= layout.n_kf:
        return None
    return b, int(s.index())


def insert_state(values: gtsam.Values, state: State, layout: Layout, pairs=None) -> gtsam.Values:
    """Insert the free blocks of ``state`` (all keyframes, or the (block, k) ``pairs``) into ``values``."""
    if pairs is None:
        pairs = [(b, k) for b in layout.blocks for k in range(layout.n_kf)]
    for b, k in pairs:
        if b == "X":
            x = state.X[k]
            values.insert(X(k), gtsam.Pose2(float(x[0]), float(x[1]), float(x[2])))
        elif b == "B":
            values.insert(B(k), np.array([state.B[k]]))
        else:
            values.insert(KEY[b](k), np.array(getattr(state, b)[k], float))
    return values


def state_values(state: State, layout: Layout) -> gtsam.Values:
    """A new gtsam.Values with every smoother variable of ``state`` (plus ``state.extra``)."""
    v = gtsam.Values(state.extra) if state.extra is not None else gtsam.Values()
    return insert_state(v, state, layout)


def state_from_values(values: gtsam.Values, layout: Layout, base: State) -> State:
    """``base`` with the free blocks read from ``values`` (e.g. a gtsam optimizer's result); keys that
    are not smoother variables go to ``state.extra``."""
    s = base.copy()
    n = layout.n_kf
    for b in layout.blocks:
        if b == "X":
            s.X = np.array([[p.x(), p.y(), p.theta()] for p in (values.atPose2(X(k)) for k in range(n))])
        else:
            a = np.array([values.atVector(KEY[b](k)) for k in range(n)], float).reshape(n, layout.dims[b])
            setattr(s, b, a[:, 0] if b == "B" else a)
    own = {KEY[b](k) for b in layout.blocks for k in range(n)}
    rest = [k for k in values.keys() if k not in own]
    s.extra = subset(values, rest) if rest else None
    return s


def subset(values: gtsam.Values, keys) -> gtsam.Values:
    """The entries ``keys`` of ``values`` as a new Values (any value type): a copy minus the others."""
    out = gtsam.Values(values)
    keep = set(int(k) for k in keys)
    for k in list(out.keys()):
        if k not in keep:
            out.erase(k)
    return out
