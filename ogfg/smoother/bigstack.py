"""Run gtsam on a big stack: some gtsam C++ paths (LM, iSAM2, elimination trees) recurse per variable
and overflow the default 8 MB stack near 1e5 variables (``../shared/notes/gtsam-python.md``, P7)."""
from __future__ import annotations

import threading

BIG_STACK_VARIABLES = 50_000        # from this many keyframes on, gtsam runs in a big-stack thread
BIG_STACK_MB = 512


def run_with_big_stack(fn, *args, stack_mb: int = BIG_STACK_MB, **kwargs):
    """Run ``fn(*args, **kwargs)`` in a thread with a ``stack_mb`` stack; return its result or re-raise.
    (gtsam keeps the GIL during C++ calls: this gives no concurrency, only stack.)"""
    out = {}

    def target():
        try:
            out["r"] = fn(*args, **kwargs)
        except BaseException as e:  # re-raised in the caller's thread
            out["e"] = e

    old = threading.stack_size()
    threading.stack_size(int(stack_mb) * 1024 * 1024)
    try:
        th = threading.Thread(target=target, name="ogfg-big-stack")
        th.start()
    finally:
        threading.stack_size(old)
    th.join()
    if "e" in out:
        raise out["e"]
    return out["r"]
