"""Breaking points of each strategy over the telemetry radio (docs/links.md): N = 6, 24, 100
vehicles at ΔT = 1 s (the paper's) and 0.1 s, over ideal links and `links.preset =
telemetry_radio`, on the scaled polygon layout of `uavbs bench` (src/bench/fleet.rs), whole
mission, in process. Prints one JSON row per run and writes OUT/rows.json; table.py turns the
rows into the table of bench/runs/2026-12-22-vm-links.md.

Usage: python3 bench/links/breaking_points.py target/release-tests/uavbs OUT_DIR
"""
import json, math, subprocess, sys, os
B=sys.argv[1]
out=sys.argv[2]
os.makedirs(out, exist_ok=True)
strategies={'loose_coupling':['strategy.kind=loose_coupling'],
 'loose_coupling_1hz':['strategy.kind=loose_coupling','updates.policy=periodic','updates.rate_hz=1'],
 'tight_virtual_structure':['strategy.kind=tight_virtual_structure'],
 'leader_follower':['strategy.kind=leader_follower'],
 'consensus_ring':['strategy.kind=consensus']}
rows=[]
for n in [6,24,100]:
  sides=max(n,3); radius=1.2*400/math.sin(math.pi/sides)
  starts=[]
  for i in range(n):
    a=math.tau*(i+0.5)/n+math.pi
    starts.append('[%.1f, %.1f]'%(1062+(radius+3000)*math.cos(a),1062+(radius+3000)*math.sin(a)))
  base=['mission.start_positions=[%s]'%', '.join(starts),'mission.formation.sides=%d'%sides,'mission.formation.radius_m=%.1f'%radius]
  for dt in [1.0,0.1]:
    for link in ['ideal','telemetry_radio']:
      for name,sets in strategies.items():
        d=f'{out}/n{n}-dt{dt}-{link}-{name}'
        args=[B,'run','--no-report','--force','--out',d,'--set','output.telemetry_every_ticks=%d'%(1 if dt==1.0 else 10)]
        for s in base+sets+['control.dt_s=%s'%dt,'links.preset=%s'%link]:
          args+=['--set',s]
        r=subprocess.run(['nice','-n','10']+args,capture_output=True,text=True)
        if r.returncode!=0:
          print('FAIL',d,r.stderr[-500:]); continue
        s=json.load(open(d+'/summary.json'))
        st=[x for x in s['formation']['stages'] if x['stage']=='transfer']
        t=st[0] if st else {}
        L=s.get('links') or {}
        cl=L.get('classes',{})
        off=sum(c['offered'] for c in cl.values()); drop=sum(c['queue_dropped'] for c in cl.values()); lost=sum(c['lost'] for c in cl.values())
        p99=max([c['delay_p99_ms'] or 0 for c in cl.values()] or [0])
        row=dict(n=n,dt=dt,link=link,strategy=name,transfer_samples=t.get('samples'),transfer_max=t.get('max_position_error_m'),transfer_mean=t.get('mean_position_error_m'),
          rel=t.get('mean_relative_distance_error_m'),eq2=s['loose_coupling']['within_epsilon_fraction'],offered_Bps=L.get('offered_bytes_per_s'),cap=L.get('capacity_bytes_per_s'),
          offered=off,dropped=drop,lost=lost,p99=p99,coord_bps=s['messages'].get('coordination',{}).get('bytes_per_s'))
        rows.append(row); print(json.dumps(row)); sys.stdout.flush()
json.dump(rows,open(out+'/rows.json','w'),indent=1)
