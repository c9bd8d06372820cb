#!/usr/bin/python3
"""Do our schemes' curves lie under both thesis schemes? From `fovea bench thesis` CSVs.

Usage: foveal_dominance.py CSV [CSV ...]   (docs/results/thesis-NAME.csv)

For each volume (one rate: the images do not depend on it), each scheme's foveal-weighted error
(`foveal_rmse`, against the ray-cast truth) is a step curve over cumulative payload bytes: the
error of the last image whose bytes are at most b; before a scheme's first image it has none,
which counts as worse than any image. At every byte count where any curve steps, each of ours
(foveal-priority, fovea-first) is compared with each thesis scheme. Prints a Markdown table.
"""
import csv
import sys

OURS = ("foveal-priority", "fovea-first")
THESIS = ("region-based", "coarse-to-fine")


def curves(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{path}: no rows")
    rate = rows[0]["rate"]
    out = {}
    for r in rows:
        if r["rate"] == rate:
            out.setdefault(r["scheme"], []).append(
                (int(r["cum_payload_bytes"]), float(r["foveal_rmse"])))
    return rows[0]["volume"], rate, out


def error_at(curve, b):
    e = None
    for bytes_, err in curve:
        if bytes_ <= b:
            e = err
    return e


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    print("| volume | scheme | step points | above region-based | above coarse-to-fine | "
          "largest excess |")
    print("|---|---|---:|---:|---:|---:|")
    for path in sys.argv[1:]:
        volume, rate, c = curves(path)
        if any(s not in c for s in OURS + THESIS):
            sys.exit(f"{path}: needs {', '.join(OURS + THESIS)}")
        points = sorted({b for curve in c.values() for b, _ in curve})
        for name in OURS:
            above = {t: 0 for t in THESIS}
            worst = 0.0
            for b in points:
                ours = error_at(c[name], b)
                for t in THESIS:
                    theirs = error_at(c[t], b)
                    if theirs is None:
                        continue
                    if ours is None or ours > theirs:
                        above[t] += 1
                        worst = max(worst, float("inf") if ours is None else ours - theirs)
            print(f"| {volume} | {name} | {len(points)} | {above['region-based']} | "
                  f"{above['coarse-to-fine']} | {worst:.6f} |")

if __name__ == "__main__":
    main()
