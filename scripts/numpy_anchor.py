#!/usr/bin/env python3
"""The numpy anchor of the simulator benchmark (issue 10): what a researcher would write in
an afternoon, a vectorised SW-LFSE loop of the same shape of work as
`cargo bench -p secest --bench simulator` (1,000 nodes, in-degree 10, two consensus modes,
f = 3, 1,000 rounds) on a random link schedule (each link up with probability 0.7 in each
round), one core.

    python3 scripts/numpy_anchor.py            # best of 5
    python3 scripts/numpy_anchor.py --quick    # one repetition

Per round and mode: every node keeps, per in-neighbour, the latest value it received and its
stamp; arriving values (links up this round) replace them; the kept values are rescaled by
lambda^(k - stamp), the f largest and f smallest dropped, the rest averaged and multiplied
by lambda. Sources (the first 12 nodes) know their mode exactly, as a local observer would
after its transient. No adversary, no channel delays, no digest: a lower bound on the work of
the Rust case it is set beside (which also has adversaries, the observers and an XXH3-128
digest of every estimate). Needs numpy (`apt-get install python3-numpy` on Debian, or
`pip install numpy`); not part of CI. Its time moves by up to 8 % from one run to the next
here (0.98-1.06 s): run it beside the bench, more than once.
"""

import sys
import time

import numpy as np


def run(rng_seed=7, nodes=1000, indeg=10, f=3, rounds=1000, sources=12, p_up=0.7):
    rng = np.random.default_rng(rng_seed)
    lambdas = np.array([1.02, -1.01])
    modes = len(lambdas)
    # In-neighbours: as in a random strongly robust graph (the Rust bench's), node i >= sources
    # takes indeg distinct nodes among 0..i, so the MEDAG of each mode is every in-link and its
    # levels follow the node order; the sources' rows are unused.
    nbrs = np.zeros((nodes, indeg), dtype=np.int64)
    for i in range(sources, nodes):
        nbrs[i] = rng.choice(i, size=indeg, replace=False)
    z = np.array([1.0, -1.0])
    est = np.zeros((nodes, modes))
    est[:sources] = z
    mem = np.zeros((nodes, indeg, modes))
    stamp = np.full((nodes, indeg), -1, dtype=np.int64)
    for k in range(rounds):
        up = rng.random((nodes, indeg)) < p_up
        sent = est[nbrs]  # (nodes, indeg, modes): what each in-neighbour sent this round
        mem = np.where(up[:, :, None], sent, mem)
        stamp = np.where(up, k, stamp)
        age = np.where(stamp >= 0, k - stamp, 0)
        scaled = mem * lambdas[None, None, :] ** age[:, :, None]
        scaled = np.where((stamp >= 0)[:, :, None], scaled, 0.0)
        kept = np.sort(scaled, axis=1)[:, f : indeg - f, :]
        new = lambdas * kept.mean(axis=1)
        z = lambdas * z
        new[:sources] = z
        est = new
    return est, z


def main():
    reps = 1 if "--quick" in sys.argv else 5
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        est, z = run()
        best = min(best, time.perf_counter() - t)
    err = np.abs(est - z).max() / max(np.abs(z).max(), 1.0)
    print(
        f"numpy SW-LFSE, 1000 nodes x in-degree 10 x 2 modes x 1000 rounds, random schedule "
        f"p_up = 0.7: {best:.3f} s (best of {reps}); final max relative error {err:.1e}"
    )


if __name__ == "__main__":
    main()
