#!/usr/bin/env python3
"""Turns the raw timings of bench/run.sh into results/latest.json and a Markdown report.

    report.py TIMES.tsv EXTRA.tsv OUT.json OUT.md

TIMES.tsv: workload, tool, measurement, repetition, seconds. EXTRA.tsv: key, value.
Every summary figure is the median of its repetitions.
"""

import json
import os
import statistics
import sys


def load(times_path, extra_path):
    raw = []
    with open(times_path) as f:
        for line in f:
            w, tool, m, rep, s = line.rstrip("\n").split("\t")
            raw.append({"workload": w, "tool": tool, "measure": m, "rep": int(rep), "seconds": float(s)})
    extra = {}
    with open(extra_path) as f:
        for line in f:
            k, _, v = line.rstrip("\n").partition("\t")
            extra[k] = v
    return raw, extra


def fmt(s):
    if s is None:
        return "—"
    if s < 1:
        return f"{s * 1000:.1f} ms"
    return f"{s:.2f} s"


def ratio(a, b):
    """a / b formatted as a speed-up of b over a."""
    if a is None or b is None or b == 0:
        return "—"
    return f"{a / b:.1f}×"


def main():
    times_path, extra_path, out_json, out_md = sys.argv[1:5]
    raw, extra = load(times_path, extra_path)

    groups = {}
    for r in raw:
        groups.setdefault((r["workload"], r["tool"], r["measure"]), []).append(r["seconds"])
    med = {k: statistics.median(v) for k, v in groups.items()}
    summary = [
        {
            "workload": w,
            "tool": t,
            "measure": m,
            "median_s": med[(w, t, m)],
            "min_s": min(v),
            "max_s": max(v),
            "reps": len(v),
        }
        for (w, t, m), v in groups.items()
    ]

    def g(w, t, m):
        return med.get((w, t, m))

    md = []
    goals = []
    n = extra.get("n_steps", "200")
    c = int(extra.get("changed_step", "195"))

    def flow_table(w, title, jobs, changed_desc):
        if not any(k[0] == w for k in med):
            return
        md.append(f"### {title}\n")
        md.append(
            f"Parallelism: dragflow `-j {jobs}`, Snakemake `--cores {jobs}`; DVC runs stages one at a "
            "time (`dvc repro` has no parallel execution). Figures are medians; (n) is the number of repetitions.\n"
        )
        md.append("| measurement | shell | dragflow | Snakemake | DVC | Snakemake ÷ dragflow | DVC ÷ dragflow |")
        md.append("|---|---|---|---|---|---|---|")

        def reps(t, m):
            v = groups.get((w, t, m))
            return f" ({len(v)})" if v else ""

        def row(label, m, shell=None, dvc_m=None):
            df, sm, dv = g(w, "dragflow", m), g(w, "snakemake", m), g(w, "dvc", dvc_m or m)
            sh = g(w, "shell", m) if shell else None
            md.append(
                f"| {label} | {fmt(sh)}{reps('shell', m) if shell else ''} | {fmt(df)}{reps('dragflow', m)} "
                f"| {fmt(sm)}{reps('snakemake', m)} | {fmt(dv)}{reps('dvc', dvc_m or m)} "
                f"| {ratio(sm, df)} | {ratio(dv, df)} |"
            )

        row("cold run (empty cache / state)", "cold", shell=True)
        if g(w, "shell_p2", "cold") is not None:
            md.append(
                f"| cold run, shell through `xargs -P 2` | {fmt(g(w, 'shell_p2', 'cold'))}"
                f"{reps('shell_p2', 'cold')} | | | | | |"
            )
        row("no-op rerun (nothing changed)", "noop")
        row(f"rerun after changing step {c} ({changed_desc})", "change")
        row("dry run: `dragflow plan` / `snakemake -n` / `dvc repro --dry`", "dry")
        dvs = g(w, "dvc", "status")
        df = g(w, "dragflow", "dry")
        if dvs is not None:
            md.append(f"| dry run: `dvc status` | | | | {fmt(dvs)}{reps('dvc', 'status')} | | {ratio(dvs, df)} |")
        md.append("")

        # goals
        for m, label in (("noop", "no-op rerun"), ("dry", "dry run")):
            df = g(w, "dragflow", m)
            sm = g(w, "snakemake", m)
            dvc_opts = [x for x in (g(w, "dvc", m), g(w, "dvc", "status") if m == "dry" else None) if x]
            dv = min(dvc_opts) if dvc_opts else None
            if None in (df, sm, dv):
                continue
            worst = min(sm / df, dv / df)
            goals.append({
                "goal": f"{title.split(':')[0].replace('Workload ', '')}: {label} ≥ 20× faster than Snakemake and DVC",
                "measured": f"{sm / df:.1f}× vs Snakemake, {dv / df:.1f}× vs DVC"
                + (" (fastest of `repro --dry` and `status`)" if m == "dry" else ""),
                "value": worst,
                "pass": worst >= 20,
            })

    if any(k[0] == "startup" for k in med):
        md.append("### Workload S: start-up (`--version`)\n")
        md.append(
            "What every command pays before it does any work: process start, the dynamic loader "
            f"resolving the shared libraries ({extra.get('dragflow_shared_libraries', '?')} for dragflow, "
            f"named directly: {extra.get('dragflow_needed', '?')}), argument parsing. Medians; (n) repetitions.\n"
        )
        md.append("| command | median | min | max | ÷ dragflow |")
        md.append("|---|---|---|---|---|")
        df = g("startup", "dragflow", "version")
        for tool, label in (("dragflow", "`dragflow --version`"), ("snakemake", "`snakemake --version`"),
                            ("dvc", "`dvc --version`")):
            v = groups.get(("startup", tool, "version"))
            if not v:
                continue
            md.append(f"| {label} | {fmt(statistics.median(v))} ({len(v)}) | {fmt(min(v))} | {fmt(max(v))} "
                      f"| {ratio(statistics.median(v), df)} |")
        md.append("")
        goals.append({
            "goal": "S: `dragflow --version` ≤ 15 ms",
            "measured": fmt(df),
            "value": df,
            "pass": df <= 0.015,
        })

    flow_table("chain", f"Workload A: chain of {n} dependent steps", extra.get("chain_jobs", "1"),
               f"steps {c}..{int(n) - 1} rerun")
    flow_table("fanin", f"Workload B: fan-in, {n} independent steps + 1 gathering step",
               extra.get("fanin_jobs", "2"), f"step {c} and the gathering step rerun")

    for m, label in (("noop", "no-op rerun"), ("dry", "`plan`")):
        df = g("chain", "dragflow", m)
        if df is not None:
            goals.append({
                "goal": f"A: {label} of the chain ≤ 60 ms",
                "measured": fmt(df),
                "value": df,
                "pass": df <= 0.060,
            })

    df, sh = g("chain", "dragflow", "cold"), g("chain", "shell", "cold")
    if df and sh:
        goals.insert(0, {
            "goal": "A: cold run of the chain within 1.5× of the plain shell script",
            "measured": f"dragflow {fmt(df)} vs shell {fmt(sh)} = {df / sh:.2f}×",
            "value": df / sh,
            "pass": df / sh <= 1.5,
        })

    if any(k[0] == "hash" for k in med):
        size = int(extra["hash_bytes"])
        md.append(f"### Workload C: hashing {size / 2**30:.2f} GiB ({extra.get('hash_files')} files), warm page cache\n")
        md.append(
            "Each file is read once before measuring, so both read from the page cache. "
            "dragflow runs a pipeline with one `files` node (`glob = [\"data/*.bin\"]`) with a fresh "
            "`--cache` directory every time, so nothing comes from its stat cache. GB = 10⁹ bytes.\n"
        )
        md.append("| command | median time | throughput | ÷ b3sum throughput |")
        md.append("|---|---|---|---|")
        b3 = g("hash", "b3sum", "hash")
        for tool, m, label in (
            ("b3sum", "hash", "`b3sum data/*.bin` (default threads)"),
            ("b3sum_1t", "hash", "`b3sum --num-threads 1 data/*.bin`"),
            ("dragflow", "run", "`dragflow run hash.toml --cache FRESH`"),
            ("dragflow", "plan", "`dragflow plan hash.toml --cache FRESH`"),
        ):
            s = g("hash", tool, m)
            if s is None:
                continue
            md.append(f"| {label} | {fmt(s)} | {size / s / 1e9:.2f} GB/s | {b3 / s:.2f} |")
        md.append("")
        s = g("hash", "dragflow", "run")
        goals.append({
            "goal": "C: hashing throughput ≥ 80% of b3sum",
            "measured": f"dragflow run {size / s / 1e9:.2f} GB/s vs b3sum {size / b3 / 1e9:.2f} GB/s = {b3 / s * 100:.0f}%",
            "value": b3 / s,
            "pass": b3 / s >= 0.8,
        })

    if any(k[0] == "plan" for k in med):
        rows = int(extra.get("plan_rows", "10000"))
        md.append(f"### Workload D: planning {rows:,} items × 2 fanned-out nodes, nothing cached\n")
        md.append("| manifest rows | instances | `dragflow plan` | per instance |")
        md.append("|---|---|---|---|")
        sizes = sorted({int(k[2].split("_")[1]) for k in med if k[0] == "plan"})
        for r in sizes:
            s = g("plan", "dragflow", f"plan_{r}")
            nrep = len(groups[("plan", "dragflow", f"plan_{r}")])
            md.append(f"| {r:,} | {2 * r:,} | {fmt(s)}{f' (median of {nrep})' if nrep > 1 else ''} | {s / (2 * r) * 1e6:.1f} µs |")
        md.append("")
        s = g("plan", "dragflow", f"plan_{rows}")
        goals.append({
            "goal": f"D: planning {rows:,} items ({2 * rows:,} instances) well under a second",
            "measured": fmt(s),
            "value": s,
            "pass": s < 1.0,
        })

    head = ["## Goals\n", "| goal | measured | result |", "|---|---|---|"]
    for x in goals:
        head.append(f"| {x['goal']} | {x['measured']} | {'pass' if x['pass'] else '**FAIL**'} |")
    head.append("")
    env = [
        "## Machine and versions\n",
        f"- {extra.get('nproc')} cores: {extra.get('cpu_model')}, {extra.get('mem_total')} RAM, "
        f"{extra.get('kernel')}, work dir on {extra.get('filesystem')}",
        f"- load average at start {extra.get('load_start')}, at end {extra.get('load_end')}",
        f"- {extra.get('dragflow_version')}, {extra.get('dragflow_build')}",
        f"- Snakemake {extra.get('snakemake_version')}, DVC {extra.get('dvc_version')}, "
        f"{extra.get('b3sum_version')}, {extra.get('git_version')}, {extra.get('python_version')}",
        f"- run finished {extra.get('date')}; the measurements took {extra.get('total_seconds')} s",
        "",
    ]
    text = "\n".join(head + md + env)
    with open(out_md, "w") as f:
        f.write(text + "\n")
    # The committed result (bench/meta.py adds the run's date, commit and machine).
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(out_json))))
    sys.path.insert(0, os.path.join(root, "bench"))
    from meta import write_results

    suite = os.path.basename(out_json)[: -len(".json")]
    data = {"meta": extra, "goals": goals, "summary": summary, "raw": raw, "table_md": text + "\n"}
    write_results(root, suite, data)


if __name__ == "__main__":
    main()
