#!/usr/bin/env python3
"""Generates the benchmark workloads (called by bench/run.sh; stdlib only).

Every workload is written in four equivalent forms: a dragflow pipeline, a Snakefile, a
dvc.yaml and a plain shell script. The commands are the same in all of them; only the
file locations differ (dragflow gives each step its own output directory `{out}`, the
other tools write `chain/step_<i>.txt` / `fan/<i>.txt`).

`--variant K` (K > 0) changes one step near the end (step 195 of the chain, item 195 of
the fan-in) so that the output of that step changes: in the chain steps 195..199 must
rerun, in the fan-in item 195 and the gathering step.

    gen.py chain  DIR [--variant K] [--n 200] [--only TOOL]
    gen.py fanin  DIR [--variant K] [--n 200] [--only TOOL]

`--only dragflow|snakemake|dvc|shell` writes just that tool's files (so that the state of
the others is left alone).
    gen.py plan   DIR [--rows 10000]
    gen.py hashes DIR            (pipeline only; the data is written by run.sh)
"""

import argparse
import json
import os
import random

CHANGED = 195  # the step whose command the "parameter change" measurement edits


def q(s):
    """A TOML basic string."""
    return json.dumps(s)


ONLY = None  # set by --only: write just this tool's files


def write(path, text):
    if ONLY and not path.split("/")[-2] == ONLY:
        return
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def label(i, variant):
    """What step/item i echoes: its number, or a changed word for the edited step."""
    return f"{i}-v{variant}" if (i == CHANGED and variant) else f"{i}"


# --------------------------------------------------------------------------- chain
def chain_cmds(n, variant):
    """The peers' commands (Snakemake, DVC, shell): step i -> chain/step_i.txt."""
    cmds = [f"echo {label(0, variant)} > chain/step_0.txt"]
    for i in range(1, n):
        cmds.append(
            f"cat chain/step_{i - 1}.txt > chain/step_{i}.txt; echo {label(i, variant)} >> chain/step_{i}.txt"
        )
    return cmds


def gen_chain(d, n, variant):
    # dragflow: n exec nodes, step i reads the output of step i-1.
    out = ["[pipeline]", 'name = "bench-chain"', ""]
    for i in range(n):
        out.append(f"[nodes.step_{i}]")
        out.append('kind = "exec"')
        if i == 0:
            cmd = f"echo {label(0, variant)} > {{out}}/x.txt"
        else:
            out.append(f'inputs = {{ prev = "step_{i - 1}" }}')
            cmd = f"cat {{in.prev}}/x.txt > {{out}}/x.txt; echo {label(i, variant)} >> {{out}}/x.txt"
        out.append(f'argv = ["sh", "-c", {q(cmd)}]')
        out.append('outputs = ["x.txt"]')
        out.append("")
    write(f"{d}/dragflow/chain.toml", "\n".join(out))

    cmds = chain_cmds(n, variant)
    # Snakemake: n explicit rules (one per step, so one rule's command can be edited).
    sm = [f'rule all:\n    input: "chain/step_{n - 1}.txt"\n']
    for i, c in enumerate(cmds):
        sm.append(f"rule step_{i}:")
        if i:
            sm.append(f'    input: "chain/step_{i - 1}.txt"')
        sm.append(f'    output: "chain/step_{i}.txt"')
        sm.append(f"    shell: {q(c)}\n")
    write(f"{d}/snakemake/Snakefile", "\n".join(sm))

    # DVC: n stages.
    dv = ["stages:"]
    for i, c in enumerate(cmds):
        dv.append(f"  step_{i}:")
        dv.append(f"    cmd: {q(c)}")
        if i:
            dv.append(f"    deps: [chain/step_{i - 1}.txt]")
        dv.append(f"    outs: [chain/step_{i}.txt]")
    write(f"{d}/dvc/dvc.yaml", "\n".join(dv) + "\n")

    # Plain shell: the same commands, one `sh -c` each (every tool spawns a shell per step).
    sh = ["#!/bin/sh", "set -e", "mkdir -p chain"]
    sh += [f"sh -c {shq(c)}" for c in cmds]
    write(f"{d}/shell/run.sh", "\n".join(sh) + "\n")


def shq(s):
    return "'" + s.replace("'", "'\\''") + "'"


# --------------------------------------------------------------------------- fan-in
def gen_fanin(d, n, variant):
    words = ["w"] * n
    if variant:
        words[CHANGED] = f"v{variant}"

    # dragflow: one fanned-out exec node over a CSV axis (one row per item; the word
    # column is what the "parameter change" edits) and one gathering exec node.
    write(
        f"{d}/dragflow/fan.csv",
        "id,word\n" + "".join(f"{i},{words[i]}\n" for i in range(n)),
    )
    df = f"""[pipeline]
name = "bench-fanin"

[items.i]
csv = "fan.csv"
key = "id"

[nodes.step]
kind = "exec"
foreach = "i"
argv = ["sh", "-c", "echo ${{i.key}} ${{i.word}} > {{out}}/x.txt"]
outputs = ["x.txt"]

[nodes.gather]
kind = "exec"
inputs = {{ all = "step" }}
argv = ["sh", "-c", "cat {{in.all}}/*/x.txt | sort -n > {{out}}/all.txt"]
outputs = ["all.txt"]
"""
    write(f"{d}/dragflow/fanin.toml", df)

    cmds = [f"echo {i} {words[i]} > fan/{i}.txt" for i in range(n)]
    gather = "cat fan/*.txt | sort -n > fan_all.txt"

    sm = ['rule all:\n    input: "fan_all.txt"\n']
    for i, c in enumerate(cmds):
        sm.append(f"rule fan_{i}:\n    output: \"fan/{i}.txt\"\n    shell: {q(c)}\n")
    sm.append("rule gather:")
    sm.append("    input: [" + ", ".join(q(f"fan/{i}.txt") for i in range(n)) + "]")
    sm.append('    output: "fan_all.txt"')
    sm.append(f"    shell: {q(gather)}\n")
    write(f"{d}/snakemake/Snakefile", "\n".join(sm))

    dv = ["stages:"]
    for i, c in enumerate(cmds):
        dv.append(f"  fan_{i}:\n    cmd: {q(c)}\n    outs: [fan/{i}.txt]")
    dv.append(f"  gather:\n    cmd: {q(gather)}")
    dv.append("    deps: [" + ", ".join(f"fan/{i}.txt" for i in range(n)) + "]")
    dv.append("    outs: [fan_all.txt]")
    write(f"{d}/dvc/dvc.yaml", "\n".join(dv) + "\n")

    sh = ["#!/bin/sh", "set -e", "mkdir -p fan"]
    sh += [f"sh -c {shq(c)}" for c in cmds]
    sh.append(f"sh -c {shq(gather)}")
    write(f"{d}/shell/run.sh", "\n".join(sh) + "\n")
    # The same commands for `xargs -P 2` (the parallel floor): one per line.
    write(f"{d}/shell/fan_cmds.txt", "\n".join(cmds) + "\n")
    # The parallel floor: the same commands through `xargs -P 2`, then the gather.
    write(
        f"{d}/shell/run_p2.sh",
        "#!/bin/sh\nset -e\nmkdir -p fan\n"
        "xargs -d '\\n' -P 2 -n 1 sh -c < fan_cmds.txt\n"
        f"sh -c {shq(gather)}\n",
    )


# --------------------------------------------------------------------------- planning
def gen_plan(d, rows):
    r = random.Random(20240601)
    lines = ["id,fraction,mass_g"]
    for i in range(rows):
        lines.append(f"p{i:05d},{r.choice(['fine', 'medium', 'coarse'])},{r.uniform(0.05, 5.0):.4f}")
    write(f"{d}/manifest_{rows}.csv", "\n".join(lines) + "\n")
    p = f"""[pipeline]
name = "bench-plan-{rows}"

[items.particle]
csv = "manifest_{rows}.csv"
key = "id"

[nodes.measure]
kind = "exec"
foreach = "particle"
argv = ["sh", "-c", "echo ${{particle.key}},${{particle.fraction}},${{particle.mass_g}} > {{out}}/m.csv"]
outputs = ["m.csv"]

[nodes.derive]
kind = "exec"
foreach = "particle"
inputs = {{ m = "measure" }}
argv = ["sh", "-c", "cat {{in.m}}/m.csv > {{out}}/d.csv"]
outputs = ["d.csv"]
"""
    write(f"{d}/plan_{rows}.toml", p)


def gen_hashes(d):
    write(
        f"{d}/hash.toml",
        '[pipeline]\nname = "bench-hash"\n\n[nodes.data]\nkind = "files"\nglob = ["data/*.bin"]\n',
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["chain", "fanin", "plan", "hashes"])
    ap.add_argument("dir")
    ap.add_argument("--variant", type=int, default=0)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--rows", type=int, default=10000)
    ap.add_argument("--changed", type=int, default=195, help="the step that --variant changes")
    ap.add_argument("--only", choices=["dragflow", "snakemake", "dvc", "shell"])
    a = ap.parse_args()
    global ONLY, CHANGED
    ONLY = a.only
    CHANGED = a.changed
    if a.what == "chain":
        gen_chain(a.dir, a.n, a.variant)
    elif a.what == "fanin":
        gen_fanin(a.dir, a.n, a.variant)
    elif a.what == "plan":
        gen_plan(a.dir, a.rows)
    else:
        gen_hashes(a.dir)


if __name__ == "__main__":
    main()
