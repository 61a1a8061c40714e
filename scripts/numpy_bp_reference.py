#!/usr/bin/env python3
"""A vectorised NumPy implementation of the shared/bench factor graph (flooding, no damping,
5 iterations), to time on the same machine as `posefuse bench --instance` so that the two are
compared in one run rather than across machines (the figures in shared/bench/README.md are
from another CPU).

Usage: python3 scripts/numpy_bp_reference.py ../shared/bench/instance_T10.npz [--dtype f32|f64]
       [--domain log|exp] [--reference ../shared/bench/reference_beliefs_pgmax_T10.npz] [--repeat 3]
Prints bp_s (median), and max |belief difference| against the reference when given.
Needs numpy only. Memory: log domain, one (frames, joints, M, M, M) block per chunk of 8
frames; exp domain, every factor's M^3 table at once (T = 300: 8.7 GB in f64).

`--domain exp` is the README's other NumPy column as we read it: each temporal factor's table
exp(log f) is built once (timed apart: `tables_s`), then each iteration contracts it with the
exps of the incoming messages (max-shifted) by matrix products, in float64.
"""
import argparse
import time

import numpy as np
from bench_runs import median, print_reference_diff, timed_runs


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


def bp_exp(pos, unary, pairs, iterations=5, dtype=np.float64, chunk=8):
    """The same updates in the exp domain; returns (beliefs, seconds spent building tables)."""
    T, N, M, _ = pos.shape
    t0 = time.perf_counter()
    pos = pos.astype(dtype)
    unary = unary.astype(dtype)
    K = T - 2
    F = np.empty((K, N, M, M, M), dtype)  # [k, N, a(prev), b(mid), c(next)]
    for k0 in range(0, K, chunk):
        k1 = min(k0 + chunk, K)
        p, s, n = pos[k0:k1], pos[k0 + 1:k1 + 1], pos[k0 + 2:k1 + 2]
        e = s[:, :, None, :, None, :] - (p[:, :, :, None, None, :] + n[:, :, None, None, :, :]) / 2
        F[k0:k1] = np.exp(-1250.0 * np.sqrt(np.sum(e * e, axis=-1)))
    Ff = F.reshape(K * N, M, M * M)
    pairs = np.array(pairs)
    d = np.linalg.norm(pos[:, pairs[:, 0], :, None, :] - pos[:, pairs[:, 1], None, :, :], axis=-1)
    lcol = -np.logaddexp(0.0, 15.0 - 100.0 * d)
    tables_s = time.perf_counter() - t0
    mt = np.zeros((K, N, 3, M), dtype)
    mc = np.zeros((T, len(pairs), 2, M), dtype)

    def total():
        tot = unary.copy()
        for r in range(3):
            tot[r:K + r] += mt[:, :, r]
        np.add.at(tot, (slice(None), pairs[:, 0]), mc[:, :, 0])
        np.add.at(tot, (slice(None), pairs[:, 1]), mc[:, :, 1])
        return tot

    def shifted_exp(q):
        return np.exp(q - q.max(axis=-1, keepdims=True)).reshape(K * N, M)

    tiny = np.finfo(dtype).tiny
    for _ in range(iterations):
        tot = total()
        q0, q1, q2 = (shifted_exp(tot[r:K + r] - mt[:, :, r]) for r in range(3))
        m0 = np.matmul(Ff, (q1[:, :, None] * q2[:, None, :]).reshape(K * N, M * M, 1))[..., 0]
        g = np.matmul(Ff.reshape(K * N, M * M, M), q2[:, :, None])[..., 0].reshape(K * N, M, M)
        m1 = np.einsum("kab,ka->kb", g, q0)
        m2 = np.matmul((q0[:, :, None] * q1[:, None, :]).reshape(K * N, 1, M * M), Ff.reshape(K * N, M * M, M))[:, 0]
        new_t = np.log(np.maximum(np.stack([m0, m1, m2], axis=1), tiny)).reshape(K, N, 3, M)
        qa = tot[:, pairs[:, 0]] - mc[:, :, 0]
        qb = tot[:, pairs[:, 1]] - mc[:, :, 1]
        new_c = np.stack([lse(lcol + qb[:, :, None, :], -1), lse(lcol + qa[:, :, :, None], -2)], axis=2)
        mt, mc = normalise(new_t), normalise(new_c)
    return np.exp(normalise(total())), tables_s


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("instance")
    ap.add_argument("--reference")
    ap.add_argument("--dtype", default="f64", choices=["f32", "f64"])
    ap.add_argument("--domain", default="log", choices=["log", "exp"])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    inst = np.load(a.instance, allow_pickle=False)
    import json
    pairs = json.loads(str(inst["meta"]))["sym_pairs"]
    dtype = np.float32 if a.dtype == "f32" else np.float64
    if a.domain == "exp":
        results, times = timed_runs(lambda: bp_exp(inst["positions"], inst["unary"], pairs, dtype=dtype), a.repeat)
        b = results[-1][0]
        extra = f", tables_s {median([r[1] for r in results]):.3f} of it"
    else:
        results, times = timed_runs(lambda: bp(inst["positions"], inst["unary"], pairs, dtype=dtype), a.repeat)
        b, extra = results[-1], ""
    print(f"bp_s {median(times):.3f} (median of {a.repeat} after a warm-up{extra}; numpy {np.__version__}, {a.domain} domain, {a.dtype})")
    if a.reference:
        print_reference_diff(b, a.reference)


if __name__ == "__main__":
    main()
