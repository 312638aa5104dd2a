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
import matplotlib.lines  # noqa: E402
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


def by_point(sweep, runs=None):
    """The runs grouped by point (the replicates of one point share it), in sweep order."""
    groups = {}
    for r in sweep["runs"] if runs is None else runs:
        groups.setdefault(r["point"], []).append(r)
    return groups


def spin_time(sweep, path):
    groups = [g for g in by_point(sweep, [r for r in sweep["runs"] if r["holds"]["time"]]).values()]
    n = len(groups)
    ncol = min(3, n)
    nrow = int(math.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False,
                             sharex=False, sharey=True)
    for k, runs in enumerate(groups):
        ax = axes[k // ncol][k % ncol]
        for j, r in enumerate(sorted(runs, key=lambda x: (x["replicate"], x["seed"] or 0))):
            c = "C%d" % (j % 10)
            h = r["holds"]
            ts, ws = staircase(r)
            ax.plot(ts, ws, color="0.6", lw=1.0, alpha=0.7,
                    label="imposed" if j == 0 else None)
            label = "seed %s" % r["seed"]
            if r["critical_spin"] is not None:
                label += ": critical %.4f" % r["critical_spin"]
            if r["critical_spin_lower_bound"]:
                label += " (lower bound%s)" % (
                    ", " + r["lower_bound_reason"].replace("_", " ") if r["lower_bound_reason"] else "")
            ax.plot(h["time"], h["measured_spin"], "o-", ms=2.5, lw=1, color=c, label=label)
            if r["critical_spin"] is not None and r["critical_hold"] is not None:
                ax.axhline(r["critical_spin"], color=c, ls="--", lw=0.8)
                if r["critical_hold"] in h["hold"]:
                    i = h["hold"].index(r["critical_hold"])
                    ax.plot([h["time"][i]], [h["measured_spin"][i]],
                            "^" if r["critical_spin_lower_bound"] else "*", ms=11, color=c,
                            markeredgecolor="k", markeredgewidth=0.5)
            if r["failure_hold"] is not None and r["failure_hold"] in h["hold"]:
                i = h["hold"].index(r["failure_hold"])
                ax.axvline(h["time"][i], color=c, ls=":", lw=1)
        modes = sorted({r["failure_mode"] for r in runs if r["failure_mode"]})
        planned = next((p["replicates"] for p in sweep["stats"] if p["point"] == runs[0]["point"]),
                       len(runs))
        title = runs[0]["label"] + " (%d replicate%s%s)" % (
            planned, "" if planned == 1 else "s",
            "" if planned == len(runs) else ", %d with holds" % len(runs))
        if modes:
            title += "\nfailure: " + ", ".join(modes)
        ax.set_title(title, fontsize=8)
        ax.set_xlabel(r"$t$ [$1/\sqrt{\pi\rho G}$]")
        if k % ncol == 0:
            ax.set_ylabel(r"spin $\omega_z$ [$\sqrt{\pi\rho G}$]")
        ax.legend(fontsize=6, loc="upper left")
        ax.grid(alpha=0.3)
    for k in range(n, nrow * ncol):
        axes[k // ncol][k % ncol].axis("off")
    fig.suptitle("Sweep %s: spin against time per point (imposed staircase, measured spin of the "
                 "main body of each replicate; star: critical, triangle: lower bound)"
                 % sweep["name"], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def strengths_of(x):
    return (x["shell_cohesion"], x["interface_cohesion"], x["core_cohesion"])


def series(ax, sweep, points, xkey, ykey, color, label, replicates=True, lower_bounds=True):
    """One series of points: the means joined by a line, +- stderr bars where n > 1, each
    replicate as a faint dot and the lower-bound critical spins as open triangles. `xkey`
    names the abscissa (a column of both the stats rows and the runs), `ykey` the quantity
    ("critical_spin" or "eps_at_critical")."""
    pts = sorted((p for p in points if p[ykey + "_mean"] is not None), key=lambda p: p[xkey])
    if not pts:
        return
    ax.plot([p[xkey] for p in pts], [p[ykey + "_mean"] for p in pts], "o-", color=color,
            ms=5, label=label)
    bars = [p for p in pts if p[ykey + "_stderr"] is not None]
    if bars:
        ax.errorbar([p[xkey] for p in bars], [p[ykey + "_mean"] for p in bars],
                    yerr=[p[ykey + "_stderr"] for p in bars], fmt="none", ecolor=color,
                    capsize=4, lw=1.2)
    names = {p["point"] for p in pts}
    runs = [r for r in sweep["runs"] if r["point"] in names and r[ykey] is not None]
    if replicates:
        ax.plot([r[xkey] for r in runs], [r[ykey] for r in runs], "o", color=color, ms=3,
                alpha=0.3, markeredgewidth=0)
    if lower_bounds:
        lb = [r for r in runs if r["critical_spin_lower_bound"]]
        if lb:
            ax.plot([r[xkey] for r in lb], [r[ykey] for r in lb], "^", ms=8,
                    markerfacecolor="none", markeredgecolor=color, markeredgewidth=1.2)


def lower_bound_legend(ax, sweep):
    """A legend entry for the lower-bound marker, when the sweep has lower bounds."""
    reasons = sorted({r["lower_bound_reason"] for r in sweep["runs"]
                      if r["critical_spin_lower_bound"] and r["lower_bound_reason"]})
    if any(r["critical_spin_lower_bound"] for r in sweep["runs"]):
        ax.plot([], [], "^", ms=8, markerfacecolor="none", markeredgecolor="k",
                label="lower bound" + (" (%s)" % ", ".join(x.replace("_", " ") for x in reasons)
                                       if reasons else ""))


def homogeneous_points(sweep):
    return [p for p in sweep["stats"] if p["core_radius"] == 0]


def dp_spin_of(sweep, point):
    for r in sweep["runs"]:
        if r["point"] == point and r["drucker_prager_spin"] is not None:
            return r["drucker_prager_spin"]
    return None


def homogeneous_lines(ax, sweep, ykey="critical_spin", analytic=True):
    """The homogeneous bodies: the mean over their replicates as a horizontal line with a
    shaded +- stderr band, and (critical spin) their Drucker-Prager spin."""
    for j, p in enumerate(homogeneous_points(sweep)):
        c = "C%d" % (7 + j % 3)
        m, e = p[ykey + "_mean"], p[ykey + "_stderr"]
        if m is not None:
            ax.axhline(m, color=c, ls="--", lw=1.2,
                       label="homogeneous %g (mean of %d)" % (p["shell_cohesion"], p["n"]))
            if e is not None:
                ax.axhspan(m - e, m + e, color=c, alpha=0.15, lw=0)
        dp = dp_spin_of(sweep, p["point"])
        if analytic and dp is not None:
            ax.axhline(dp, color=c, ls=":", lw=1.5,
                       label="Drucker-Prager, Y = %g" % p["shell_cohesion"])


def cored_points(sweep):
    return [p for p in sweep["stats"] if p["core_radius"] > 0]


def strength(sweep, path):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    pts = cored_points(sweep)
    for k, rb in enumerate(sorted({p["core_radius"] for p in pts})):
        series(ax, sweep, [p for p in pts if p["core_radius"] == rb], "core_cohesion",
               "critical_spin", "C%d" % k, r"$R_b$ = %g" % rb)
    homogeneous_lines(ax, sweep)
    lower_bound_legend(ax, sweep)
    xs = [p["core_cohesion"] for p in pts if p["critical_spin_mean"] is not None]
    if xs and min(xs) > 0 and max(xs) / min(xs) > 10:
        ax.set_xscale("log")
    ax.set_xlabel(r"core strength $\sigma_c$ (core-core) [$\pi\rho^2 G R^2$]")
    ax.set_ylabel(r"critical spin [$\sqrt{\pi\rho G}$]")
    ax.set_title("Sweep %s: critical spin against core strength (mean $\\pm$ stderr)\n"
                 "(interface strengths as in the table of the report)" % sweep["name"],
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def radius(sweep, path):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    pts = cored_points(sweep)
    for k, s in enumerate(sorted({strengths_of(p) for p in pts})):
        series(ax, sweep, [p for p in pts if strengths_of(p) == s], "core_radius",
               "critical_spin", "C%d" % k, "shell %g, interface %g, core %g" % s)
    homogeneous_lines(ax, sweep)
    lower_bound_legend(ax, sweep)
    ax.set_xlabel(r"core radius $R_b$ [$R$]")
    ax.set_ylabel(r"critical spin [$\sqrt{\pi\rho G}$]")
    ax.set_title("Sweep %s: critical spin against core radius (mean $\\pm$ stderr)"
                 % sweep["name"], fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def eps(sweep, path):
    fig, (a, b) = plt.subplots(1, 2, figsize=(11.0, 4.6), sharey=True)
    pts = cored_points(sweep)
    for k, rb in enumerate(sorted({p["core_radius"] for p in pts})):
        series(a, sweep, [p for p in pts if p["core_radius"] == rb], "core_cohesion",
               "eps_at_critical", "C%d" % k, r"$R_b$ = %g" % rb, lower_bounds=False)
    for k, s in enumerate(sorted({strengths_of(p) for p in pts})):
        series(b, sweep, [p for p in pts if strengths_of(p) == s], "core_radius",
               "eps_at_critical", "C%d" % k, "shell %g, interface %g, core %g" % s,
               lower_bounds=False)
    for ax in (a, b):
        homogeneous_lines(ax, sweep, "eps_at_critical", analytic=False)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    xs = [p["core_cohesion"] for p in pts if p["eps_at_critical_mean"] is not None]
    if xs and min(xs) > 0 and max(xs) / min(xs) > 10:
        a.set_xscale("log")
    a.set_xlabel(r"core strength $\sigma_c$ (core-core) [$\pi\rho^2 G R^2$]")
    b.set_xlabel(r"core radius $R_b$ [$R$]")
    a.set_ylabel(r"ellipticity at critical $\epsilon = 1 - (q_2 + q_3)/2$")
    a.set_title("against core strength", fontsize=9)
    b.set_title("against core radius", fontsize=9)
    fig.suptitle("Sweep %s: ellipticity at the critical spin (mean $\\pm$ stderr)"
                 % sweep["name"], fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def drucker_prager(sweep, path):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    curve = sweep["drucker_prager_curve"]
    ax.plot(curve["cohesion"], curve["spin"], "-", color="0.3", lw=1.5,
            label=r"Drucker-Prager, $\phi_f$ = %g$^\circ$" % curve["friction_angle"])
    series(ax, sweep, homogeneous_points(sweep), "shell_cohesion", "critical_spin", "C0",
           "simulated homogeneous bodies")
    lower_bound_legend(ax, sweep)
    ax.set_xlabel(r"cohesion $Y$ (shell-shell $\sigma_c$) [$\pi\rho^2 G R^2$]")
    ax.set_ylabel(r"critical spin [$\sqrt{\pi\rho G}$]")
    ax.set_title("Sweep %s: homogeneous bodies against the Drucker-Prager limit\n"
                 "(volume-averaged stress of a homogeneous sphere)" % sweep["name"], fontsize=10)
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
                label="%s, seed %s" % (r["label"], r["seed"]))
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


# failure-pattern label (docs/model.md section 9.1) -> marker; None: a result without a label
PATTERN_MARKERS = {"fission": "X", "shedding": "v", "none": "o", "surface_flow": "s",
                   "internal": "D", "mixed": "P", None: "."}
PATTERN_PANELS = [
    ("(a) non-rigid displacement by region", r"mean $|u|$ [grain radii]",
     [("disp_core", "core"), ("disp_shell", "shell"), ("disp_surface", "surface layer")]),
    ("(b) surface layer: outward at the equator, toward it", "[grain radii]",
     [("surf_radial_eq", r"radial, below 30$^\circ$"),
      ("surf_toward_eq", r"toward the equator, above 15$^\circ$")]),
    ("(c) outline of the surface layer", r"distance from the centre of mass [$R$]",
     [("radius_eq", r"equatorial, below 30$^\circ$"), ("radius_pol", r"polar, above 60$^\circ$")]),
    ("(d) mass lost and the largest fragment", "fraction of the initial mass",
     [("lost_fraction", "lost by the main body"), ("largest_fragment", "largest fragment")]),
]
LINESTYLES = ["-", "--", ":", "-."]


def pattern_rows(sweep):
    """One row per abscissa of sweep["patterns_against"]: (abscissa, axis label, runs with
    pattern_end, group of a run, name of a group, the groups in order)."""
    rows = []
    for xkey in sweep["patterns_against"]:
        if xkey == "core_cohesion":
            runs = [r for r in sweep["runs"] if r["pattern_end"] and r["core_radius"] > 0]
            rows.append((xkey, r"core strength $\sigma_c$ (core-core) [$\pi\rho^2 G R^2$]", runs,
                         lambda r: r["core_radius"], lambda g: r"$R_b$ = %g" % g))
        else:
            runs = [r for r in sweep["runs"] if r["pattern_end"]]
            rows.append((xkey, r"core radius $R_b$ [$R$] (0: homogeneous)", runs, strengths_of,
                         lambda g: "shell %g, interface %g, core %g" % g))
    return [row + (sorted({row[3](r) for r in row[2]}),) for row in rows]


def pattern_label(run):
    return run["failure_pattern"] if run["failure_pattern"] in PATTERN_MARKERS else None


def patterns(sweep, path):
    """The failure-pattern measures at the last hold (report.json pattern_end) against core
    strength and/or core radius: one row per abscissa, one panel per group of measures; each
    replicate a point marked by its label, the means over a point's replicates joined per
    group (core radius, or set of strengths) in its line style."""
    rows = pattern_rows(sweep)
    labels = {pattern_label(r) for row in rows for r in row[2]}
    handles = [matplotlib.lines.Line2D([], [], ls="none", marker=PATTERN_MARKERS[k], color="0.6",
                                       markeredgecolor="k", markeredgewidth=0.5, ms=7,
                                       label=k if k else "no label")
               for k in PATTERN_MARKERS if k in labels]
    for xkey, _, _, _, name, groups in rows:
        where = "against core strength: " if xkey == "core_cohesion" else "against core radius: "
        handles += [matplotlib.lines.Line2D([], [], ls=LINESTYLES[k % len(LINESTYLES)], color="k",
                                            lw=1, label=where + name(g))
                    for k, g in enumerate(groups)]
    ncol = min(6, len(handles))
    legend_height = 0.22 * (int(math.ceil(len(handles) / ncol)) + 1) + 0.15
    height = 4.0 * len(rows) + 0.4 + legend_height
    fig, axes = plt.subplots(len(rows), 4, figsize=(17.0, height), squeeze=False)
    for i, (xkey, xlabel, runs, group_of, _, groups) in enumerate(rows):
        for col, (title, ylabel, measures) in enumerate(PATTERN_PANELS):
            ax = axes[i][col]
            for q, (key, name) in enumerate(measures):
                colour = "C%d" % q
                ax.plot([], [], "-", color=colour, label=name)
                for k, g in enumerate(groups):
                    # a homogeneous body has no core grains (its disp_core is 0 by definition)
                    members = [r for r in runs
                               if group_of(r) == g and r["pattern_end"].get(key) is not None
                               and not (key == "disp_core" and r["core_radius"] == 0)]
                    by_x = {}
                    for r in members:
                        by_x.setdefault(r[xkey], []).append(r["pattern_end"][key])
                    xs = sorted(by_x)
                    if len(xs) > 1:
                        ax.plot(xs, [sum(by_x[x]) / len(by_x[x]) for x in xs],
                                LINESTYLES[k % len(LINESTYLES)], color=colour, lw=1, alpha=0.7)
                    for r in members:
                        ax.plot([r[xkey]], [r["pattern_end"][key]],
                                PATTERN_MARKERS[pattern_label(r)], color=colour, ms=6,
                                markeredgecolor="k", markeredgewidth=0.5, alpha=0.85)
            xs = [r[xkey] for r in runs]
            if xkey == "core_cohesion" and xs and min(xs) > 0 and max(xs) / min(xs) > 10:
                ax.set_xscale("log")
            ax.set_xlabel(xlabel, fontsize=8)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.set_title(title, fontsize=9)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6.5, loc="best")
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=7, frameon=False,
               title="marker: failure pattern at the last hold (docs/model.md 9.1); "
                     "line style: means over replicates", title_fontsize=7)
    fig.suptitle("Sweep %s: failure-pattern measures at the last hold of each run (non-rigid "
                 "displacement since the start of the spin-up)" % sweep["name"], fontsize=10)
    fig.tight_layout(rect=(0, legend_height / height, 1, 1 - 0.35 / height))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


DRAW = {"spin_time": spin_time, "strength": strength, "radius": radius, "eps": eps,
        "drucker_prager": drucker_prager, "mass": mass, "patterns": patterns}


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
