#!/usr/bin/env python3
"""Writes paper-particles.csv and paper-drops.csv: the paper's study size, 50 particles per
RDF fraction (Streier et al. §2) plus the model particles, one drop each, from the default
manifests beside this script. Each fraction's particles cycle through its default rows with
new seeds (new random shapes) and masses within ±20 % of the row's; deterministic.

    python3 pipelines/study/make-paper-manifests.py
"""
import csv
import os

HERE = os.path.dirname(os.path.abspath(__file__))
PER_FRACTION = 50


def rows(name):
    with open(os.path.join(HERE, name), newline="") as f:
        return list(csv.DictReader(f))


def main():
    particles, drops = rows("particles.csv"), rows("drops.csv")
    drop_of = {d["particle"]: d for d in drops}
    fields_p, fields_d = list(particles[0].keys()), list(drops[0].keys())
    out_p, out_d = [], []
    state = 12345
    for p in particles:
        if p["fraction"] == "model":
            out_p.append(p)
            out_d.append(drop_of[p["particle"]])
    fractions = []
    for p in particles:
        if p["fraction"] != "model" and p["fraction"] not in fractions:
            fractions.append(p["fraction"])
    for k, fraction in enumerate(fractions):
        templates = [p for p in particles if p["fraction"] == fraction]
        for i in range(PER_FRACTION):
            t = templates[i % len(templates)]
            state = (state * 1103515245 + 12345) % 2**31
            u = state / 2**31
            name = f"{fraction[0]}{i + 1:03d}"
            p = dict(t)
            p["particle"] = name
            p["seed"] = str(10000 * (k + 1) + i)
            p["mass_g"] = f"{float(t['mass_g']) * (0.8 + 0.4 * u):.3f}"
            out_p.append(p)
            d = dict(drop_of[t["particle"]])
            d["drop"] = f"{name}-1"
            d["particle"] = name
            d["seed"] = str(20000 * (k + 1) + i)
            out_d.append(d)
    for name, fields, data in [
        ("paper-particles.csv", fields_p, out_p),
        ("paper-drops.csv", fields_d, out_d),
    ]:
        with open(os.path.join(HERE, name), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
            w.writeheader()
            w.writerows(data)


if __name__ == "__main__":
    main()
