"""The sweep table of bench/runs/2026-12-22-vm-links.md from a `uavbs sweep` over
strategy.kind and one link key, with several seeds: per strategy and value, the range over the
seeds. "holds": transfer max error under 100 m (uavbs compare's criterion) in every seed, and
at least 95 % of the ideal run's vehicle-ticks in transfer (nobody left behind).

Usage: python3 bench/links/table.py SWEEP_DIR/sweep.csv KEY        (KEY: links.preset, ...)
       python3 bench/links/table.py --breaking OUT_DIR/rows.json
"""
import csv, sys

def breaking(path):
    import json
    rows=json.load(open(path))
    ideal={(r['n'],r['dt'],r['strategy']):r for r in rows if r['link']=='ideal'}
    print("| N | ΔT (s) | strategy | offered (bytes/s) | of 7200 B/s | queue dropped | lost | transfer samples (of ideal) | transfer max error (m), ideal → radio | holds |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r['link']!='telemetry_radio': continue
        i=ideal[(r['n'],r['dt'],r['strategy'])]
        frac=(r['offered_Bps'] or 0)/7200
        drop=f"{r['dropped']} of {r['offered']} ({100*r['dropped']/max(r['offered'],1):.0f} %)"
        samp=(r['transfer_samples'] or 0)/max(i['transfer_samples'] or 1,1)
        f=lambda x: '—' if x is None else '%.0f'%x
        holds = r['transfer_max'] is not None and r['transfer_max']<100 and samp>=0.95
        print(f"| {r['n']} | {r['dt']} | {r['strategy']} | {r['offered_Bps']:.0f} | {100*frac:.0f} % | {drop} | {r['lost']} | {samp:.2f} | {f(i['transfer_max'])} → {f(r['transfer_max'])} | {'yes' if holds else 'no'} |")

if sys.argv[1] == '--breaking':
    breaking(sys.argv[2])
    sys.exit(0)
path, key = sys.argv[1], sys.argv[2]
rows=list(csv.DictReader(open(path)))
groups={}
for r in rows:
    groups.setdefault((r['strategy.kind'], r[key]), []).append(r)
IDEAL={}
def f(x): return float(x) if x not in ('',None) else None
print(f"| strategy | {key} | transfer samples (of ideal) | transfer max error (m) | rel. distance error mean (m) | eq. 2 fraction | lost | queue dropped | p99 delay (ms) | holds |")
print("|---|---|---|---|---|---|---|---|---|---|")
for (s,v),g in groups.items():
    ts=[f(r['transfer_samples']) for r in g]; mx=[f(r['transfer_max_error_m']) for r in g]
    rel=[f(r['mean_relative_distance_error_m']) for r in g]; eq=[f(r['eq2_within_epsilon_fraction']) for r in g]
    lost=[f(r['link_lost']) or 0 for r in g]; drop=[f(r['link_queue_dropped']) or 0 for r in g]; p99=[f(r['link_delay_p99_ms']) for r in g]
    IDEAL.setdefault(s, min(ts))
    base=IDEAL[s]
    mxv=[m for m in mx if m is not None]
    holds = all(m is not None and m<100 for m in mx) and min(ts)>=0.95*base
    rng=lambda xs,fmt: (fmt%min(xs) if min(xs)==max(xs) else (fmt%min(xs))+'–'+(fmt%max(xs))) if xs and all(x is not None for x in xs) else '—'
    print(f"| {s} | {v} | {rng([t/base for t in ts],'%.2f')} | {rng(mxv,'%.0f')} | {rng(rel,'%.1f')} | {rng(eq,'%.3f')} | {rng(lost,'%.0f')} | {rng(drop,'%.0f')} | {rng([p or 0 for p in p99],'%.0f')} | {'yes' if holds else 'no'} |")
