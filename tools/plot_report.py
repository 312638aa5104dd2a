#!/usr/bin/env python3
"""Draws the figures of `rubble report` from its report.json; nothing else.

Usage: plot_report.py REPORT_JSON OUT_DIR

Every number comes from report.json, which `rubble report` writes from the results
database (through rubble::Database). The file names of the figures are chosen there too;
this script draws exactly the figures listed under each sweep's "figures".
"""
import json
import math
import os
import sys


def require_modules(names):
    """Imports the modules or exits with status 3 naming the missing ones."""
    debian = {"matplotlib": "python3-matplotlib", "numpy": "python3-numpy", "h5py": "python3-h5py"}
    missing = []
    for n in names:
        try:
            __import__(n)
        except ImportError:
            missing.append(n)
    if missing:
        pkgs = " ".join(debian.get(n, n) for n in missing)
        sys.stderr.write("%s: python3 module(s) missing: %s; install the Debian package(s) %s "
                         "(tools/install-deps installs them)\n"
                         % (os.path.basename(sys.argv[0]), ", ".join(missing), pkgs))
        sys.exit(3)


require_modules(["matplotlib", "numpy"])

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

DPI = 110


def staircase(run):
    """Times and imposed spins of the staircase: each hold's spin over its whole interval."""
    h = run["holds"]
    t, w = h["time"], h["imposed_spin"]
    if not t:
        return [], []
    dt = run["hold_time"]
    ts, ws = [], []
    for ti, wi in zip(t, w):
        ts += [ti - dt, ti]
        ws += [wi, wi]
    return ts, ws


def spin_time(sweep, path):
    runs = [r for r in sweep["runs"] if r["holds"]["time"]]
    n = len(runs)
    ncol = min(3, n)
    nrow = int(math.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False,
                             sharex=False, sharey=True)
    for k, r in enumerate(runs):
        ax = axes[k // ncol][k % ncol]
        h = r["holds"]
        ts, ws = staircase(r)
        ax.plot(ts, ws, color="0.55", lw=1.2, label="imposed")
        ax.plot(h["time"], h["measured_spin"], "o-", ms=3, lw=1, color="C0", label="measured")
        if r["critical_spin"] is not None and r["critical_hold"] is not None:
            ax.axhline(r["critical_spin"], color="C3", ls="--", lw=1)
            if r["critical_hold"] in h["hold"]:
                i = h["hold"].index(r["critical_hold"])
                ax.plot([h["time"][i]], [h["measured_spin"][i]], "*", ms=12, color="C3",
                        label="critical %.4f" % r["critical_spin"])
        if r["failure_hold"] is not None and r["failure_hold"] in h["hold"]:
            i = h["hold"].index(r["failure_hold"])
            ax.axvline(h["time"][i], color="k", ls=":", lw=1, label="failure (%s)" % r["failure_mode"])
        ax.set_title(r["label"], fontsize=9)
        ax.set_xlabel(r"$t$ [$1/\sqrt{\pi\rho G}$]")
        if k % ncol == 0:
            ax.set_ylabel(r"spin $\omega_z$ [$\sqrt{\pi\rho G}$]")
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
    for k in range(n, nrow * ncol):
        axes[k // ncol][k % ncol].axis("off")
    fig.suptitle("Sweep %s: spin against time (imposed staircase, measured spin of the main body)"
                 % sweep["name"], fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def homogeneous_lines(ax, sweep):
    """The homogeneous runs and their Drucker-Prager spin as horizontal lines."""
    for j, r in enumerate(x for x in sweep["runs"] if x["core_radius"] == 0):
        c = "C%d" % (7 + j % 3)
        if r["critical_spin"] is not None:
            ax.axhline(r["critical_spin"], color=c, ls="--", lw=1.2,
                       label="homogeneous %g (simulated)" % r["shell_cohesion"])
        if r["drucker_prager_spin"] is not None:
            ax.axhline(r["drucker_prager_spin"], color=c, ls=":", lw=1.5,
                       label="Drucker-Prager, Y = %g" % r["shell_cohesion"])


def strength(sweep, path):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    cored = [r for r in sweep["runs"] if r["core_radius"] > 0 and r["critical_spin"] is not None]
    radii = sorted({r["core_radius"] for r in cored})
    for k, rb in enumerate(radii):
        pts = sorted((r["core_cohesion"], r["critical_spin"]) for r in cored if r["core_radius"] == rb)
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color="C%d" % k,
                label=r"$R_b$ = %g" % rb)
    homogeneous_lines(ax, sweep)
    xs = [r["core_cohesion"] for r in cored]
    if xs and min(xs) > 0 and max(xs) / min(xs) > 10:
        ax.set_xscale("log")
    ax.set_xlabel(r"core strength $\sigma_c$ (core-core) [$\pi\rho^2 G R^2$]")
    ax.set_ylabel(r"critical spin [$\sqrt{\pi\rho G}$]")
    ax.set_title("Sweep %s: critical spin against core strength\n(interface strengths as in the "
                 "table of the report)" % sweep["name"], fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def radius(sweep, path):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    cored = [r for r in sweep["runs"] if r["core_radius"] > 0 and r["critical_spin"] is not None]
    pairs = sorted({(r["shell_cohesion"], r["interface_cohesion"], r["core_cohesion"]) for r in cored})
    for k, p in enumerate(pairs):
        pts = sorted((r["core_radius"], r["critical_spin"]) for r in cored
                     if (r["shell_cohesion"], r["interface_cohesion"], r["core_cohesion"]) == p)
        ax.plot([q[0] for q in pts], [q[1] for q in pts], "o-", color="C%d" % k,
                label="shell %g, interface %g, core %g" % p)
    homogeneous_lines(ax, sweep)
    ax.set_xlabel(r"core radius $R_b$ [$R$]")
    ax.set_ylabel(r"critical spin [$\sqrt{\pi\rho G}$]")
    ax.set_title("Sweep %s: critical spin against core radius" % sweep["name"], fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def mass(sweep, path):
    fig, ax = plt.subplots(figsize=(7.0, 4.6))
    for k, r in enumerate(x for x in sweep["runs"] if x["holds"]["time"]):
        h = r["holds"]
        ax.plot(h["time"], h["mass_fraction"], "o-", ms=2.5, lw=1, color="C%d" % (k % 10),
                label=r["label"])
        if r["failure_hold"] is not None and r["failure_hold"] in h["hold"]:
            i = h["hold"].index(r["failure_hold"])
            ax.plot([h["time"][i]], [h["mass_fraction"][i]], "x", ms=8, color="C%d" % (k % 10))
    lo = min((min(r["holds"]["mass_fraction"]) for r in sweep["runs"] if r["holds"]["time"]),
             default=1.0)
    ax.set_ylim(min(0.99, lo - 0.1 * (1.0 - lo)), 1.0 + 0.05 * max(0.01, 1.0 - lo))  # >= 1% range
    ax.set_xlabel(r"$t$ [$1/\sqrt{\pi\rho G}$]")
    ax.set_ylabel("main-body mass / initial mass")
    ax.set_title("Sweep %s: main-body mass fraction (x: first hold of failure)" % sweep["name"],
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


DRAW = {"spin_time": spin_time, "strength": strength, "radius": radius, "mass": mass}


def main():
    if len(sys.argv) != 3:
        sys.stderr.write("usage: plot_report.py REPORT_JSON OUT_DIR\n")
        return 2
    with open(sys.argv[1]) as f:
        data = json.load(f)
    out = sys.argv[2]
    for sweep in data["sweeps"]:
        for kind, name in sweep["figures"].items():
            DRAW[kind](sweep, os.path.join(out, name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
