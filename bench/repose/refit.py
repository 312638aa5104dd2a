#!/usr/bin/env python3
"""Refits the surface profiles that `rubble bench repose --profile FILE` wrote, with
another height window: the angle's sensitivity to the fit's choice, without a new run.
Usage: bench/repose/refit.py FILE.csv [lo hi ...]   (pairs of fractions of the heap height;
default 0.2 0.8, the bench's, then 0.3 0.7 and 0.1 0.9). The same rule as the bench: per
sector, the bins from outside the last one above the window to the first below it."""
import csv
import math
import statistics
import sys
from collections import defaultdict


def fit(pts):
    n = len(pts)
    if n < 3:
        return None
    sr = sum(r for r, _ in pts)
    sh = sum(h for _, h in pts)
    srr = sum(r * r for r, _ in pts)
    srh = sum(r * h for r, h in pts)
    den = n * srr - sr * sr
    return None if den <= 0 else (n * srh - sr * sh) / den


def main():
    path = sys.argv[1]
    args = [float(a) for a in sys.argv[2:]] or [0.2, 0.8, 0.3, 0.7, 0.1, 0.9]
    windows = list(zip(args[0::2], args[1::2]))
    cases = defaultdict(lambda: defaultdict(list))
    for row in csv.DictReader(open(path)):
        key = (row["mu"], row["mu_r"], row["frame"], row["seed"])
        cases[key][int(row["sector"])].append((float(row["r"]), float(row["h"])))
    for key, sectors in cases.items():
        height = max(h for prof in sectors.values() for _, h in prof)
        for lo_f, hi_f in windows:
            lo, hi = lo_f * height, hi_f * height
            angles = []
            for prof in sectors.values():
                prof.sort()
                first = 0
                for k, (_, h) in enumerate(prof):
                    if h > hi:
                        first = k + 1
                last = first
                while last < len(prof) and not prof[last][1] < lo:
                    last += 1
                pts = [(r, h) for r, h in prof[first:last] if lo <= h <= hi]
                s = fit(pts)
                if s is not None:
                    angles.append(math.degrees(math.atan(-s)))
            m = statistics.mean(angles)
            se = statistics.stdev(angles) / math.sqrt(len(angles)) if len(angles) > 1 else float("nan")
            print("mu %s mu_r %s %s seed %s window %.2f-%.2f: %.2f +- %.2f deg (%d sectors)"
                  % (*key, lo_f, hi_f, m, se, len(angles)))


if __name__ == "__main__":
    main()
