#!/usr/bin/env python3
"""A vectorised NumPy implementation of the shared/bench factor graph (log domain, flooding,
no damping, 5 iterations), to time on the same machine as `posefuse bench --instance` so that
the two are compared in one run rather than across machines (the figures in
shared/bench/README.md are from another CPU).

Usage: python3 scripts/numpy_bp_reference.py ../shared/bench/instance_T10.npz [--dtype f32|f64]
       [--reference ../shared/bench/reference_beliefs_pgmax_T10.npz] [--repeat 3]
Prints bp_s (median), and max |belief difference| against the reference when given.
Needs numpy only. Memory: one (frames, joints, M, M, M) block per chunk of 8 frames.
"""
import argparse
import time

import numpy as np


def lse(x, axis):
    m = np.max(x, axis=axis, keepdims=True)
    return np.squeeze(m, axis=axis) + np.log(np.sum(np.exp(x - m), axis=axis))


def normalise(msg):
    return msg - lse(msg, -1)[..., None]


def bp(pos, unary, pairs, iterations=5, dtype=np.float64, chunk=8):
    T, N, M, _ = pos.shape
    pos = pos.astype(dtype)
    unary = unary.astype(dtype)
    # Temporal factor k = t - 1 for t in 1..T-2 on (t-1, t, t+1): its three messages.
    mt = np.zeros((T - 2, N, 3, M), dtype)
    pairs = np.array(pairs)
    mc = np.zeros((T, len(pairs), 2, M), dtype)
    d = np.linalg.norm(pos[:, pairs[:, 0], :, None, :] - pos[:, pairs[:, 1], None, :, :], axis=-1)
    lcol = -np.logaddexp(0.0, 15.0 - 100.0 * d)  # [T, P, M, M]
    for _ in range(iterations):
        tot = unary.copy()
        for r in range(3):
            tot[r:T - 2 + r] += mt[:, :, r]
        np.add.at(tot, (slice(None), pairs[:, 0]), mc[:, :, 0])
        np.add.at(tot, (slice(None), pairs[:, 1]), mc[:, :, 1])
        new_t = np.empty_like(mt)
        for k0 in range(0, T - 2, chunk):
            k1 = min(k0 + chunk, T - 2)
            q = [tot[k0 + r:k1 + r] - mt[k0:k1, :, r] for r in range(3)]  # variable-to-factor
            p, s, n = pos[k0:k1], pos[k0 + 1:k1 + 1], pos[k0 + 2:k1 + 2]
            e = s[:, :, None, :, None, :] - (p[:, :, :, None, None, :] + n[:, :, None, None, :, :]) / 2
            lf = -1250.0 * np.sqrt(np.sum(e * e, axis=-1))  # [k, N, a(prev), b(mid), c(next)]
            new_t[k0:k1, :, 0] = lse(lse(lf + q[1][:, :, None, :, None] + q[2][:, :, None, None, :], -1), -1)
            new_t[k0:k1, :, 1] = lse(lse(lf + q[0][:, :, :, None, None] + q[2][:, :, None, None, :], -1), 1 + 1)
            new_t[k0:k1, :, 2] = lse(lse(lf + q[0][:, :, :, None, None] + q[1][:, :, None, :, None], 2), 2)
        qa = tot[:, pairs[:, 0]] - mc[:, :, 0]
        qb = tot[:, pairs[:, 1]] - mc[:, :, 1]
        new_c = np.stack([lse(lcol + qb[:, :, None, :], -1), lse(lcol + qa[:, :, :, None], -2)], axis=2)
        mt, mc = normalise(new_t), normalise(new_c)
    tot = unary.copy()
    for r in range(3):
        tot[r:T - 2 + r] += mt[:, :, r]
    np.add.at(tot, (slice(None), pairs[:, 0]), mc[:, :, 0])
    np.add.at(tot, (slice(None), pairs[:, 1]), mc[:, :, 1])
    return np.exp(normalise(tot))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("instance")
    ap.add_argument("--reference")
    ap.add_argument("--dtype", default="f64", choices=["f32", "f64"])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    inst = np.load(a.instance, allow_pickle=False)
    import json
    pairs = json.loads(str(inst["meta"]))["sym_pairs"]
    dtype = np.float32 if a.dtype == "f32" else np.float64
    times = []
    for _ in range(a.repeat + 1):
        t0 = time.perf_counter()
        b = bp(inst["positions"], inst["unary"], pairs, dtype=dtype)
        times.append(time.perf_counter() - t0)
    times = sorted(times[1:])
    print(f"bp_s {times[len(times) // 2]:.3f} (median of {a.repeat} after a warm-up; numpy {np.__version__}, {a.dtype})")
    if a.reference:
        ref = np.load(a.reference)["marg"]
        print(f"max_abs_belief_diff {np.max(np.abs(b - ref)):.2e}   argmax_agreement {np.mean(b.argmax(-1) == ref.argmax(-1)):.4f}")


if __name__ == "__main__":
    main()
