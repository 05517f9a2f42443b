"""Goals, crashes, stops, caps, MST and MNPD of bench_armtd.py JSON files (union by scene): armtd8."""
import json, numpy as np, sys
rs={}
for p in sys.argv[1:]:
    for r in json.load(open(p)): rs[r["world"]]=r
rs=[rs[k] for k in sorted(rs)]
n=len(rs); g=sum(r["outcome"]=="goal" for r in rs); cr=sum(bool(r["crashed"]) for r in rs)
viol=sum(r["outcome"]=="violation" for r in rs)
caps=sum(r["outcome"]=="iteration_limit" for r in rs); st=sum(r["outcome"]=="safe_stop" for r in rs)
t=np.array([x for r in rs for x in r["planning_times_s"]])
npd=[r["normalized_path_distance"] for r in rs if r["normalized_path_distance"] is not None]
tmo=sum("time limit" in r["stop_reason"] for r in rs)
print(f"{n} scenes: goals {g}, crashes {cr}, violations {viol}, safe stops {st} (timeouts {tmo}), caps {caps}; MST {1e3*t.mean():.1f} ms median {1e3*np.median(t):.1f} p95 {1e3*np.percentile(t,95):.0f} ms, iterations {t.size}; MNPD {np.mean(npd):.3f} (n {len(npd)})")
print("not goal:", [r["world"][-3:]+":"+r["outcome"][:4] for r in rs if r["outcome"]!="goal"])
