"""What every benchmark result file records about its run, so that a figure in a README
table can be traced to the run that measured it: the date, the commit measured (and
whether the tree had uncommitted changes), and the machine (CPU model, cores, memory,
kernel, the load when the run started).

Each suite's script writes `bench/results/SUITE.json` through `write_results`, which puts
this under the key "run" beside the suite's own numbers. The results are committed;
`scripts/figures.py` makes the tables of bench/README.md and the README's benchmark
figures from them.
"""

import datetime
import json
import os
import platform
import subprocess


def _git(root, *args):
    try:
        return subprocess.run(
            ["git", "-C", root, *args], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def _cpu_model():
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mem_gib():
    try:
        with open("/proc/meminfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    return round(int(line.split()[1]) / 1024 / 1024, 1)
    except OSError:
        pass
    return None


def run_info(root, load_at_start=None):
    """The run's description (see the module doc). `load_at_start`: the 1-minute load
    average when the measurements began, where the script read it then."""
    commit = _git(root, "rev-parse", "--short=12", "HEAD")
    dirty = bool(_git(root, "status", "--porcelain", "--untracked-files=no"))
    if load_at_start is None:
        try:
            load_at_start = float(open("/proc/loadavg").read().split()[0])
        except (OSError, ValueError, IndexError):
            load_at_start = None
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).date().isoformat(),
        "commit": commit + ("-dirty" if dirty else ""),
        "machine": {
            "cpu": _cpu_model(),
            "cores": os.cpu_count(),
            "memory_gib": _mem_gib(),
            "kernel": platform.release(),
        },
        "load_at_start": load_at_start,
    }


def write_results(root, suite, data, load_at_start=None):
    """Writes bench/results/SUITE.json: `data` (a dict) with the run's description under
    "run"; returns the path."""
    out = dict(data)
    out["run"] = run_info(root, load_at_start)
    path = os.path.join(root, "bench", "results", f"{suite}.json")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1, sort_keys=True)
        f.write("\n")
    return path
