#!/usr/bin/env python3
"""PGMax (loopy BP in JAX) on a shared/bench instance, with the factor graph of
shared/bench/README.md, to time on the same machine as `posefuse bench --instance`: the
README's PGMax figures come from another CPU, and a speed ratio means something only when
both run in one place.

Setup (PyPI): pip install --target /tmp/pgm pgmax==0.6.1 jax==0.4.30 jaxlib==0.4.30 "numpy<2" "scipy<1.14"
              (PGMax 0.6.1 calls jax.lib.xla_bridge, gone from JAX 0.5 on)
Usage: PYTHONPATH=/tmp/pgm python3 scripts/pgmax_bp_reference.py ../shared/bench/instance_T10.npz \
           [--reference ../shared/bench/reference_beliefs_pgmax_T10.npz] [--repeat 3]
Prints bp_s (median of the timed runs after a compiling warm-up; graph building not
included) and, with --reference, max |belief difference|. PGMax needs about 4.7 GiB at T = 10
and 16 GiB at T = 30 (the enumerated M^3 configurations of every ternary factor).
"""
import argparse
import json

import numpy as np
from bench_runs import median, print_reference_diff, timed_runs
from pgmax import fgraph, fgroup, infer, vgroup


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("instance")
    ap.add_argument("--reference")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    inst = np.load(a.instance, allow_pickle=False)
    pos, unary = inst["positions"].astype(np.float64), inst["unary"]
    pairs = json.loads(str(inst["meta"]))["sym_pairs"]
    T, N, M, _ = pos.shape

    variables = vgroup.NDVarArray(num_states=M, shape=(T, N))
    fg = fgraph.FactorGraph(variable_groups=variables)
    configs = np.stack(np.meshgrid(np.arange(M), np.arange(M), np.arange(M), indexing="ij"), -1).reshape(-1, 3)
    triples, potentials = [], []
    for t in range(1, T - 1):
        for j in range(N):
            triples.append([variables[t - 1, j], variables[t, j], variables[t + 1, j]])
            e = pos[t, j][None, :, None, :] - (pos[t - 1, j][:, None, None, :] + pos[t + 1, j][None, None, :, :]) / 2
            potentials.append((-1250.0 * np.linalg.norm(e, axis=-1)).reshape(-1))
    fg.add_factors(fgroup.EnumFactorGroup(variables_for_factors=triples, factor_configs=configs, log_potentials=np.array(potentials)))
    pair_vars, pair_pots = [], []
    for t in range(T):
        for p, q in pairs:
            pair_vars.append([variables[t, p], variables[t, q]])
            d = np.linalg.norm(pos[t, p][:, None, :] - pos[t, q][None, :, :], axis=-1)
            pair_pots.append(-np.logaddexp(0.0, 15.0 - 100.0 * d))
    fg.add_factors(fgroup.PairwiseFactorGroup(variables_for_factors=pair_vars, log_potential_matrix=np.array(pair_pots)))

    bp = infer.BP(fg.bp_state, temperature=1.0)  # temperature 1: sum-product

    def run():
        arrays = bp.run(bp.init(evidence_updates={variables: unary}), num_iters=5, damping=0.0)
        return np.asarray(infer.get_marginals(bp.get_beliefs(arrays))[variables])

    results, times = timed_runs(run, a.repeat)
    print(f"bp_s {median(times):.3f} (median of {a.repeat} after a compiling warm-up; PGMax 0.6.1)")
    if a.reference:
        print_reference_diff(results[-1], a.reference)


if __name__ == "__main__":
    main()
