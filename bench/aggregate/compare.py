"""Checks that dragflow's and pandas' statistics agree (every statistic of every group,
relative 1e-9, counts exactly) and writes bench/results/aggregate.json (with the run's
date, commit and machine; scripts/figures.py makes the README's table from it).

    python compare.py OUT_DIR TIMES_JSONL
"""
import json
import os
import sys

import pandas as pd

out, times = sys.argv[1:3]
ours = pd.read_csv(f"{out}/fractions.csv").set_index("fraction")
theirs = pd.read_csv(f"{out}/pandas_fractions.csv").set_index("fraction")
worst = 0.0
for c in theirs.columns:
    a, b = ours[c].astype(float), theirs[c].astype(float)
    rel = ((a - b).abs() / b.abs().clip(lower=1e-12)).max()
    worst = max(worst, rel)
po = pd.read_csv(f"{out}/particles.csv").set_index(["fraction", "particle"])
pt = pd.read_csv(f"{out}/pandas_particles.csv").set_index(["fraction", "particle"])
for c in pt.columns:
    rel = ((po[c] - pt[c]).abs() / pt[c].abs().clip(lower=1e-12)).max()
    worst = max(worst, rel)
ho = pd.read_csv(f"{out}/histograms.csv")
hp = pd.read_csv(f"{out}/pandas_histograms.csv")
same_hist = (ho["count"].to_numpy() == hp["count"].to_numpy()).all()
assert worst < 1e-9, f"statistics differ: worst relative difference {worst}"
assert same_hist, "histogram counts differ"

runs = [json.loads(l) for l in open(times)]
med = {}
for tool in ("dragflow", "pandas"):
    s = sorted(r["seconds"] for r in runs if r["tool"] == tool)
    med[tool] = s[len(s) // 2]
rows = runs[0]["rows"]
result = {
    "rows": rows,
    "repetitions": len(runs) // 2,
    "dragflow_s": med["dragflow"],
    "pandas_s": med["pandas"],
    "pandas_over_dragflow": med["pandas"] / med["dragflow"],
    "worst_relative_difference": worst,
    "kept_rows": int(ours["n"].sum()),
}
result["raw"] = runs
result["pandas_version"] = pd.__version__
root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(root, "bench"))
from meta import write_results  # noqa: E402

print(f"dragflow {med['dragflow']:.3f} s, pandas {med['pandas']:.3f} s "
      f"({med['pandas'] / med['dragflow']:.2f}x), worst relative difference {worst:.1e}")
print("wrote", write_results(root, "aggregate", result))
