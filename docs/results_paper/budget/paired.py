"""The budget table (docs/results_paper/budget/README.md): oracle seed 0 at 8e6 frames against its own 4e6
checkpoint and the two HEIGHT seeds at 4e6, paired over the same 500 scenarios per setting, 95 % bootstrap
over episodes (4,000 replicates, seed 0). Run from the repository root: python docs/results_paper/budget/paired.py"""
import csv

import numpy as np

S=["train","less_crowded","more_crowded","less_constrained","more_constrained"]
def succ(p):
    return {int(r["episode"]):(float(r["success"]),float(r["collision_human"]),float(r["collision_obstacle"]),float(r["timeout"]),float(r["nav_time"]) if r["success"]=="1" else np.nan) for r in csv.DictReader(open(p))}
rng=np.random.default_rng(0)
def ci(d):
    bs=[rng.choice(d,len(d)).mean() for _ in range(4000)]; return d.mean(), *np.percentile(bs,[2.5,97.5])
rows=[]
print("| setting | oracle 8e6 success | human / obstacle coll. | timeout | oracle 4e6 | HEIGHT s0 / s1 | 8e6 - 4e6 (oracle s0) | 8e6 - HEIGHT (mean of s0, s1) |")
print("|---|---|---|---|---|---|---|---|")
for s in S:
    L=succ(f"docs/results_paper/budget/eval/oracle_none_{s}_seed0/records.csv")
    O=succ(f"docs/results_paper/eval/oracle_none_{s}_seed0/records.csv")
    H0=succ(f"docs/results_paper/eval/height_none_{s}_seed0/records.csv")
    H1=succ(f"docs/results_paper/eval/height_none_{s}_seed1/records.csv")
    ids=sorted(L)
    l=np.array([L[i][0] for i in ids]); o=np.array([O[i][0] for i in ids]); h=np.array([(H0[i][0]+H1[i][0])/2 for i in ids])
    a=ci(l-o); b=ci(l-h)
    ch=np.mean([L[i][1] for i in ids]); co=np.mean([L[i][2] for i in ids]); to=np.mean([L[i][3] for i in ids])
    print(f"| {s} | {l.mean():.3f} | {ch:.3f} / {co:.3f} | {to:.3f} | {o.mean():.3f} | {np.mean([H0[i][0] for i in ids]):.3f} / {np.mean([H1[i][0] for i in ids]):.3f} | {a[0]:+.3f} [{a[1]:+.3f}, {a[2]:+.3f}] | {b[0]:+.3f} [{b[1]:+.3f}, {b[2]:+.3f}] |")
