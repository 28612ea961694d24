"""Times scipy's linear_sum_assignment on the instances written by
`cargo run --release --example write_instances` and prints it beside this crate's time.

scipy is timed on the dense distance matrix only (computing the matrix is excluded, which
favours scipy); ours is timed from the points to the pairs, distances included.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


def repeats(n):
    return 5 if n <= 2000 else 3 if n <= 5000 else 1


def main(directory):
    directory = Path(directory)
    records = json.loads((directory / "ours.json").read_text())
    print(f"{'N':>6} {'seed':>4} {'scipy s':>9} {'ours s':>9} {'ratio':>6}  objective check")
    by_n = {}
    for r in records:
        n = r["n"]
        values = np.fromfile(directory / r["file"], dtype="<f8").reshape(2 * n, 2)
        positions, slots = values[:n], values[n:]
        cost = cdist(positions, slots)
        best = float("inf")
        for _ in range(repeats(n)):
            start = time.perf_counter()
            rows, cols = linear_sum_assignment(cost)
            best = min(best, time.perf_counter() - start)
        objective = float(cost[rows, cols].sum())
        relative = abs(objective - r["objective_m"]) / objective
        ok = "ok" if relative <= 1e-9 else "MISMATCH"
        print(f"{n:>6} {r['seed']:>4} {best:>9.4f} {r['ours_s']:>9.4f} "
              f"{r['ours_s'] / best:>6.3f}  {ok} (rel {relative:.1e})")
        total = by_n.setdefault(n, [0.0, 0.0])
        total[0] += best
        total[1] += r["ours_s"]
    print()
    print(f"{'N':>6} {'scipy s':>9} {'ours s':>9} {'ratio':>6}   (summed over seeds)")
    for n, (scipy_s, ours_s) in sorted(by_n.items()):
        print(f"{n:>6} {scipy_s:>9.4f} {ours_s:>9.4f} {ours_s / scipy_s:>6.3f}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "target/scipy-instances")
