"""Times scipy's linear_sum_assignment on the instances written by
`cargo run --release --example write_instances` and prints it beside this crate's time.

scipy is timed on the dense distance matrix only (computing the matrix is excluded, which
favours scipy); ours is timed from the points to the pairs, distances included. Every objective
is checked against scipy's to 1e-9 relative; the exit status is 1 if any differs.

Usage: compare.py DIR [--markdown] [--scipy-up-to N]
--markdown also prints the per-family table as markdown; --scipy-up-to N leaves scipy out above
N points (at 10,000 it takes minutes per instance on the clustered families), printing only
our time for those, with the objective unchecked.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


def repeats(n):
    return 5 if n <= 1000 else 1


def main(directory, markdown, scipy_up_to):
    directory = Path(directory)
    records = json.loads((directory / "ours.json").read_text())
    print(f"{'family':>18} {'N':>6} {'seed':>4} {'scipy s':>9} {'ours s':>9} {'ratio':>6}  "
          "objective check", flush=True)
    by_case = {}
    mismatches = 0
    for r in records:
        n = r["n"]
        if n > scipy_up_to:
            print(f"{r['family']:>18} {n:>6} {r['seed']:>4} {'-':>9} {r['ours_s']:>9.4f} "
                  f"{'-':>6}  not run", flush=True)
            case = by_case.setdefault((r["family"], n), {"scipy": None, "ours": 0.0,
                                                         "ok": None, "seeds": 0})
            case["ours"] += r["ours_s"]
            case["seeds"] += 1
            continue
        values = np.fromfile(directory / r["file"], dtype="<f8").reshape(2 * n, 2)
        positions, slots = values[:n], values[n:]
        cost = cdist(positions, slots)
        best = float("inf")
        for _ in range(repeats(n)):
            start = time.perf_counter()
            rows, cols = linear_sum_assignment(cost)
            best = min(best, time.perf_counter() - start)
        objective = float(cost[rows, cols].sum())
        relative = abs(objective - r["objective_m"]) / max(objective, 1e-300)
        ok = relative <= 1e-9
        mismatches += not ok
        print(f"{r['family']:>18} {n:>6} {r['seed']:>4} {best:>9.4f} {r['ours_s']:>9.4f} "
              f"{r['ours_s'] / best:>6.3f}  {'ok' if ok else 'MISMATCH'} (rel {relative:.1e})",
              flush=True)
        case = by_case.setdefault((r["family"], n), {"scipy": 0.0, "ours": 0.0, "ok": True,
                                                     "seeds": 0})
        case["scipy"] += best
        case["ours"] += r["ours_s"]
        case["ok"] &= ok
        case["seeds"] += 1
    print()
    print(f"{'family':>18} {'N':>6} {'seeds':>5} {'scipy s':>9} {'ours s':>9} {'ratio':>6}  "
          "objectives   (times summed over seeds)")
    order = list(dict.fromkeys(r["family"] for r in records))
    rows = sorted(by_case.items(), key=lambda kv: (kv[0][1], order.index(kv[0][0])))
    def cells(c):
        if c["scipy"] is None:
            return "-", f"{c['ours']:.4f}", "-", "not checked"
        return (f"{c['scipy']:.4f}", f"{c['ours']:.4f}", f"{c['ours'] / c['scipy']:.3f}",
                "equal" if c["ok"] else "MISMATCH")
    for (family, n), c in rows:
        scipy_s, ours_s, ratio, check = cells(c)
        print(f"{family:>18} {n:>6} {c['seeds']:>5} {scipy_s:>9} {ours_s:>9} {ratio:>6}  {check}")
    if markdown:
        print()
        print("| family | N | seeds | scipy s | ours s | ratio | objectives equal |")
        print("|---|---:|---:|---:|---:|---:|---|")
        for (family, n), c in rows:
            scipy_s, ours_s, ratio, check = cells(c)
            print(f"| {family} | {n} | {c['seeds']} | {scipy_s} | {ours_s} | {ratio} | {check} |")
    return 1 if mismatches else 0


if __name__ == "__main__":
    args = sys.argv[1:]
    markdown = "--markdown" in args
    scipy_up_to = float("inf")
    if "--scipy-up-to" in args:
        scipy_up_to = int(args[args.index("--scipy-up-to") + 1])
        del args[args.index("--scipy-up-to"):args.index("--scipy-up-to") + 2]
    args = [a for a in args if a != "--markdown"]
    sys.exit(main(args[0] if args else "target/scipy-instances", markdown, scipy_up_to))
