"""The budget table (docs/results_paper/budget/README.md): oracle seed 0 at 8e6 frames against its own 4e6
checkpoint and the two HEIGHT seeds at 4e6 (the per-episode mean of the two), paired over the same 500
scenarios per setting; 95 % episode bootstrap (prism_rl.eval.stats.paired_interval, 4,000 replicates, seed 0).
Run from the repository root: python docs/results_paper/budget/paired.py"""
import numpy as np

from prism_rl.eval.episodes import metric_terms, read_records_csv, summarize
from prism_rl.eval.stats import paired_interval

SETTINGS = ["train", "less_crowded", "more_crowded", "less_constrained", "more_constrained"]


def records(path: str) -> list[dict]:
    return sorted(read_records_csv(path), key=lambda r: r["episode"])


def cell(iv) -> str:
    return f"{iv.estimate:+.3f} [{iv.low:+.3f}, {iv.high:+.3f}]"


print("| setting | oracle 8e6 success | human / obstacle coll. | timeout | oracle 4e6 | HEIGHT s0 / s1 "
      "| 8e6 - 4e6 (oracle s0) | 8e6 - HEIGHT (mean of s0, s1) |")
print("|---|---|---|---|---|---|---|---|")
for s in SETTINGS:
    long = records(f"docs/results_paper/budget/eval/oracle_none_{s}_seed0/records.csv")
    short = records(f"docs/results_paper/eval/oracle_none_{s}_seed0/records.csv")
    heights = [records(f"docs/results_paper/eval/height_none_{s}_seed{k}/records.csv") for k in (0, 1)]
    assert all([r["episode"] for r in other] == [r["episode"] for r in long] for other in (short, *heights))
    success = {name: metric_terms(recs, "success") for name, recs in (("long", long), ("short", short))}
    height_mean = np.mean([metric_terms(h, "success")[0] for h in heights], axis=0)
    to_short = paired_interval([success["long"]], [success["short"]], n_boot=4000, seed=0)
    to_height = paired_interval([success["long"]], [(height_mean, np.ones_like(height_mean))], n_boot=4000, seed=0)
    m = summarize(long)
    h0, h1 = (summarize(h)["success"] for h in heights)
    print(f"| {s} | {m['success']:.3f} | {m['collision_human']:.3f} / {m['collision_obstacle']:.3f} | "
          f"{m['timeout']:.3f} | {summarize(short)['success']:.3f} | {h0:.3f} / {h1:.3f} | {cell(to_short)} | "
          f"{cell(to_height)} |")
