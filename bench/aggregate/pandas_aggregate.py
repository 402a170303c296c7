"""The peer of coeffs.distributions' aggregation in pandas: the same rows (rows.parquet,
written by nodes/examples/aggregate.rs), the quartile outlier rule per fraction on c_D and
c_L (linear quantiles, k = 1.5), count, mean, std (ddof 1), min, Q1, median, Q3, max of
c_D, c_L, v_y and Re per fraction and per particle over the rows kept, and the histograms
of c_D (0..4, 20 bins) and c_L (0..2, 20 bins) per fraction, the last bin closed.

    python pandas_aggregate.py OUT_DIR      prints `rows seconds` (aggregation only)
"""
import sys
import time

import numpy as np
import pandas as pd

METRICS = ["cd", "cl", "vy_mps", "re"]


def stats(kept, keys):
    g = kept.groupby(keys, sort=True)[METRICS]
    parts = {
        "mean": g.mean(),
        "std": g.std(ddof=1),
        "min": g.min(),
        "q1": g.quantile(0.25),
        "median": g.median(),
        "q3": g.quantile(0.75),
        "max": g.max(),
    }
    out = pd.concat({k: v for k, v in parts.items()}, axis=1)
    out.columns = [f"{m}_{s}" for s, m in out.columns]
    out.insert(0, "n", g.size())
    return out


def histogram(kept, metric, edges):
    rows = []
    for fraction, x in kept.groupby("fraction", sort=True)[metric]:
        counts, _ = np.histogram(x.to_numpy(), bins=edges)
        for b, c in enumerate(counts):
            rows.append((fraction, metric, edges[b], edges[b + 1], int(c)))
    return pd.DataFrame(rows, columns=["fraction", "metric", "bin_lo", "bin_hi", "count"])


def main():
    out = sys.argv[1]
    df = pd.read_parquet(f"{out}/rows.parquet")
    start = time.perf_counter()
    outlier = np.zeros(len(df), dtype=bool)
    by = df.groupby("fraction")
    for c in ["cd", "cl"]:
        q1 = by[c].transform(lambda s: s.quantile(0.25))
        q3 = by[c].transform(lambda s: s.quantile(0.75))
        iqr = q3 - q1
        outlier |= ((df[c] < q1 - 1.5 * iqr) | (df[c] > q3 + 1.5 * iqr)).to_numpy()
    kept = df[~outlier]
    fractions = stats(kept, ["fraction"])
    particles = stats(kept, ["fraction", "particle"])
    hist = pd.concat(
        [
            histogram(kept, "cd", np.linspace(0.0, 4.0, 21)),
            histogram(kept, "cl", np.linspace(0.0, 2.0, 21)),
        ]
    )
    seconds = time.perf_counter() - start
    fractions.to_csv(f"{out}/pandas_fractions.csv")
    particles.to_csv(f"{out}/pandas_particles.csv")
    hist.to_csv(f"{out}/pandas_histograms.csv", index=False)
    print(f"{len(df)} {seconds:.6f}")


if __name__ == "__main__":
    main()
