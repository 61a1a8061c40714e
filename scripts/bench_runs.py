"""Shared by the reference BP scripts (numpy_bp_reference.py, pgmax_bp_reference.py): timed runs
after a warm-up, and the comparison with stored reference beliefs. Needs numpy only, so that
each script still runs with its own dependencies alone."""
import time

import numpy as np


def timed_runs(run, repeat):
    """Call `run()` repeat + 1 times; returns (its results, its seconds), the warm-up dropped."""
    results, seconds = [], []
    for _ in range(repeat + 1):
        t0 = time.perf_counter()
        results.append(run())
        seconds.append(time.perf_counter() - t0)
    return results[1:], seconds[1:]


def median(xs):
    return sorted(xs)[len(xs) // 2]


def print_reference_diff(beliefs, reference):
    """Max |belief - reference| and argmax agreement against an .npz with `marg`."""
    ref = np.load(reference)["marg"]
    print(f"max_abs_belief_diff {np.max(np.abs(beliefs - ref)):.2e}   argmax_agreement {np.mean(beliefs.argmax(-1) == ref.argmax(-1)):.4f}")
