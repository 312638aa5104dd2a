#!/usr/bin/env python3
"""Plot of `rubble bench accuracy`: error of the critical spin and of the ellipticity at
critical spin against CPU time, one marker per knob, the Pareto front marked.

usage: accuracy_plot.py accuracy.csv accuracy.png
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def front(points):
    """Indices of the points no other point beats in both time and error."""
    keep = []
    for i, (t, e) in enumerate(points):
        dominated = any(
            (t2 <= t and e2 <= e and (t2 < t or e2 < e)) for j, (t2, e2) in enumerate(points) if j != i
        )
        if not dominated:
            keep.append(i)
    return sorted(keep, key=lambda i: points[i][0])


def main():
    src, png = sys.argv[1], sys.argv[2]
    rows = [r for r in csv.DictReader(open(src)) if r["status"] == "completed" and r["error"] != "-"]
    reduced = [r for r in rows if r["group"] == "reduced"]
    if not reduced:
        sys.exit("accuracy_plot.py: no completed case with an error against a reference in " + src)
    knobs = []
    for r in reduced:
        if r["knob"] not in knobs:
            knobs.append(r["knob"])
    markers = "osD^v<>px*h"
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2))
    for ax, col, label in (
        (axes[0], "error_domega", "|critical spin - reference| [d_omega = 0.0055]"),
        (axes[1], "eps_error", "|eps at critical - reference|"),
    ):
        for k, knob in enumerate(knobs):
            sel = [r for r in reduced if r["knob"] == knob]
            xs = [float(r["cpu_seconds"]) for r in sel]
            ys = [abs(float(r[col])) for r in sel]
            ax.scatter(xs, ys, marker=markers[k % len(markers)], s=50, label=knob, zorder=3)
            for r, x, y in zip(sel, xs, ys):
                if knob not in ("reference", "default"):
                    ax.annotate(r["value"], (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7)
        knobbed = [r for r in reduced if r["knob"] not in ("seed (packing)", "noise floor")]
        pts = [(float(r["cpu_seconds"]), abs(float(r[col]))) for r in knobbed]
        idx = front(pts)
        ax.step([pts[i][0] for i in idx], [pts[i][1] for i in idx], where="post", color="k",
                lw=1.2, ls="--", label="Pareto front", zorder=2)
        ax.scatter([pts[i][0] for i in idx], [pts[i][1] for i in idx], s=160, facecolors="none",
                   edgecolors="k", zorder=4)
        ax.set_xscale("log")
        ax.set_xlabel("CPU time of the run [s] (one thread)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        if col == "error_domega":
            ax.axhline(1.0, color="gray", lw=0.8)
            ref = [r for r in reduced if r["knob"] == "reference"]
            if ref:
                cs = float(ref[0]["critical_spin"])
                ax.axhline(0.01 * cs / 0.0055, color="r", lw=0.8, ls=":")
                ax.text(ax.get_xlim()[0], 0.01 * cs / 0.0055, " 1 % of the reference", color="r",
                        fontsize=8, va="bottom")
    n = reduced[0]["particles"] if reduced else "?"
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"rubble bench accuracy: N = {n}, one knob moved from the defaults at a time")
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    main()
