#!/usr/bin/env python3
"""Tables of the study's database for docs/study.md and bench/RESULTS.md (issue 29).

usage: tables.py DB [--stats] [--lag] [--start-bias] [--patterns] [--sweeps=A,B]

--stats        per sweep and point: n, the critical spin and the ellipticity at critical,
               mean +- standard error over the replicates, and the spread (min-max), from
               the database's critical_spin_stats view (Markdown).
--lag          the critical spin of every done run of the study's sweeps re-read from its
               recorded holds with failure.lag 1, 2, 3 and 5 increments, by point (mean over
               the replicates) and the largest shift from lag 3 in increments. A run stops at
               its own first failure plus three holds; a smaller lag only stops it earlier, so
               lags 1 and 2 are exact re-readings. Lag 5 is exact when the run's failure at lag 3
               was a stall or mass loss (a lag-5 crossing cannot come before the lag-3 one);
               for a run stopped by the lag-3 test itself it is not known and left out ("n/a").
--sweeps=A,B   the sweeps the lag table reads and the start-bias table compares with
               (default core_size,core_strength, the study's)
--start-bias   the ellipticity at critical (and the critical spin) of the start_bias sweep's
               bodies, spun up from rest, against the same points of the study's sweeps (the
               study's fast start at 0.75 of the weakest Drucker-Prager spin), mean +- standard
               error over the replicates, the difference and its standard error.
--patterns     every done run of the sweeps (default: every sweep of the file) with its
               failure-pattern labels (docs/model.md section 9.1) and the pattern measures of
               its last hold, from the failure_patterns view, with the largest 90th percentile
               of the non-rigid displacement over the holds up to the critical one (what the
               body does before it fails: the evidence for the `deformed` threshold) (Markdown).
The rule is engine/measure.cpp's analyze_holds(), as bench/contact_mechanics/analyze.py
writes it again (imported from there)."""
import json
import math
import os
import sqlite3
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "contact_mechanics"))
from analyze import critical, body_name  # noqa: E402

STUDY = ("core_size", "core_strength")


def runs_of(db, sweeps):
    """Done runs of the sweeps: run_id -> (scene, result, holds), each run once."""
    out = {}
    q = ("SELECT r.run_id, r.scene, s.result FROM sweep_runs AS l JOIN runs AS r USING (run_id) "
         "JOIN results AS s USING (run_id) WHERE r.status = 'done' AND l.sweep IN (%s)"
         % ",".join("?" * len(sweeps)))
    for run_id, scene, result in db.execute(q, sweeps):
        holds = [dict(hold=h, imposed_spin=i, measured_spin=m, eps=e, mass_fraction=f)
                 for h, i, m, e, f in db.execute(
                     "SELECT hold, imposed_spin, measured_spin, eps, mass_fraction FROM holds "
                     "WHERE run_id = ? ORDER BY hold", (run_id,))]
        if holds:
            out[run_id] = (json.loads(scene), json.loads(result), holds)
    return out


def point_of(scene):
    c = scene["cohesion"]
    return (scene["core_radius"], c["shell"], c["interface"], c["core"])


def mean_se(xs):
    n = len(xs)
    if n == 0:
        return float("nan"), float("nan"), 0
    m = sum(xs) / n
    if n < 2:
        return m, float("nan"), n
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    return m, sd / math.sqrt(n), n


def fmt(m, se, digits=5):
    if math.isnan(m):
        return "n/a"
    if math.isnan(se):
        return "%.*f" % (digits, m)
    return "%.*f +- %.*f" % (digits, m, digits, se)


def lag_table(db):
    runs = runs_of(db, STUDY)
    if not runs:
        print("no done runs in sweeps %s" % ", ".join(STUDY))
        return
    by_point = {}
    for run_id, (scene, result, holds) in runs.items():
        fc = scene["failure"]
        dw = scene["spinup"]["d_omega"]
        base = critical(holds, fc["deficit"], fc["lag"], fc["mass_loss"], dw)
        row = {}
        for lag in (1.0, 2.0, 3.0, 5.0):
            if lag > fc["lag"] and base["mode"] == "spin_deficit":
                row[lag] = None  # the run stopped on the lag test itself: not known
            else:
                row[lag] = critical(holds, fc["deficit"], lag, fc["mass_loss"], dw)["spin"]
        by_point.setdefault(point_of(scene), []).append((scene, row, dw, base["mode"]))
    print("| body | n | lag 1 | lag 2 | lag 3 | lag 5 | largest shift from lag 3 [d_omega] | failure modes |")
    print("|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for p in sorted(by_point):
        rs = by_point[p]
        dw = rs[0][2]
        cells = []
        for lag in (1.0, 2.0, 3.0, 5.0):
            xs = [r[lag] for _, r, _, _ in rs if r[lag] is not None]
            cells.append(fmt(*mean_se(xs)[:2]) + ("" if len(xs) == len(rs) else " (%d of %d)" % (len(xs), len(rs))))
        shift = max(abs(r[lag] - r[3.0]) / dw for _, r, _, _ in rs for lag in (1.0, 2.0, 5.0)
                    if r[lag] is not None)
        worst = max(worst, shift)
        modes = ", ".join(sorted({m for _, _, _, m in rs}))
        print("| %s | %d | %s | %.2f | %s |" % (body_name(rs[0][0]), len(rs), " | ".join(cells), shift, modes))
    print("\nlargest shift over every run: %.2f increments (%d runs)" % (worst, len(runs)))


def stats_table(db):
    cols = [r[1] for r in db.execute("PRAGMA table_info(critical_spin_stats)")]
    for sweep in STUDY:
        rows = db.execute("SELECT * FROM critical_spin_stats WHERE sweep = ? ORDER BY core_radius, "
                          "core_cohesion, interface_cohesion, shell_cohesion", (sweep,)).fetchall()
        if not rows:
            continue
        print("\n**%s**\n" % sweep)
        print("| R_b | shell | interface | core | n | critical spin | spread | eps at critical | spread | lower bounds |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            r = dict(zip(cols, row))
            if not r["n"]:
                continue
            se = r["critical_spin_stderr"]
            ese = r["eps_at_critical_stderr"]
            print("| %g | %g | %g | %g | %d of %d | %s | %.5f-%.5f | %s | %.4f-%.4f | %d |" % (
                r["core_radius"], r["shell_cohesion"], r["interface_cohesion"], r["core_cohesion"],
                r["n"], r["replicates"],
                fmt(r["critical_spin_mean"], float("nan") if se is None else se),
                r["critical_spin_min"], r["critical_spin_max"],
                fmt(r["eps_at_critical_mean"], float("nan") if ese is None else ese, digits=4),
                r["eps_at_critical_min"], r["eps_at_critical_max"], r["lower_bounds"] or 0))


def start_bias(db):
    fast = runs_of(db, STUDY)
    rest = runs_of(db, ("start_bias",))
    points = sorted({point_of(s) for s, _, _ in rest.values()})
    print("| body | start | n | eps at critical | critical spin |")
    print("|---|---|---|---|---|")
    for p in points:
        cols = {}
        for name, runs in (("from rest", rest), ("fast (0.75 DP)", fast)):
            # the same packings: the start_bias sweep's seeds
            sel = [(s, r) for s, r, _ in runs.values() if point_of(s) == p
                   and s["spinup"]["start_fraction"] == (0 if name == "from rest" else 0.75)]
            eps = [r["eps_at_critical"] for _, r in sel]
            spin = [r["critical_spin"] for _, r in sel]
            cols[name] = (mean_se(eps), mean_se(spin))
            body = body_name(sel[0][0]) if sel else str(p)
            print("| %s | %s | %d | %s | %s |" % (body, name, len(sel), fmt(*cols[name][0][:2], digits=4),
                                                  fmt(*cols[name][1][:2])))
        # paired by packing: the same seed from rest and from the fast start
        by_seed = {}
        for name, runs, frac in (("rest", rest, 0), ("fast", fast, 0.75)):
            for sc, r, _ in runs.values():
                if point_of(sc) == p and sc["spinup"]["start_fraction"] == frac:
                    by_seed.setdefault(sc["seed"], {})[name] = r
        pairs = [v for v in by_seed.values() if len(v) == 2]
        if pairs:
            de = mean_se([v["rest"]["eps_at_critical"] - v["fast"]["eps_at_critical"] for v in pairs])
            ds = mean_se([(v["rest"]["critical_spin"] - v["fast"]["critical_spin"])
                          / sel[0][0]["spinup"]["d_omega"] for v in pairs])
            print("| | rest - fast, paired by packing | %d | %s | %s d_omega |"
                  % (len(pairs), fmt(de[0], de[1], digits=4).replace("+-", "+-"),
                     fmt(ds[0], ds[1], digits=2)))


def patterns_table(db, sweeps):
    if not sweeps:
        sweeps = [r[0] for r in db.execute("SELECT name FROM sweeps ORDER BY name")]
    cols = ("disp_p90", "disp_core", "disp_surface", "disp_subsurface", "surf_radial_eq",
            "surf_toward_eq", "sub_toward_eq", "radius_eq", "radius_pol", "dent",
            "lost_fraction", "largest_fragment")
    print("| sweep | body | seed | critical spin | label at critical / failure / end | end hold |"
          " max p90 to critical | " + " | ".join(cols) + " |")
    print("|---" * (7 + len(cols)) + "|")
    q = ("SELECT p.sweep, p.run_id, p.core_radius, p.shell_cohesion, p.interface_cohesion, "
         "p.core_cohesion, p.seed, p.critical_spin, p.pattern_at_critical, p.pattern_at_failure, "
         "p.failure_pattern, p.end_hold, s.critical_hold, " + ", ".join("p." + c for c in cols) +
         " FROM failure_patterns AS p JOIN results AS s USING (run_id) WHERE p.sweep IN (%s) "
         "AND p.failure_pattern IS NOT NULL ORDER BY p.sweep, p.core_radius, p.core_cohesion, "
         "p.interface_cohesion, p.shell_cohesion, p.seed" % ",".join("?" * len(sweeps)))
    for row in db.execute(q, sweeps):
        (sweep, run_id, rb, shell, iface, core, seed, spin, at_c, at_f, at_e, end, crit) = row[:13]
        values = row[13:]
        before = db.execute("SELECT MAX(disp_p90) FROM holds WHERE run_id = ? AND hold <= ?",
                            (run_id, crit)).fetchone()[0]
        body = body_name({"core_radius": rb, "cohesion": {"shell": shell, "interface": iface, "core": core}})
        print("| %s | %s | %s | %.5f | %s / %s / %s | %d | %.3f | " % (
            sweep, body, seed, spin, at_c, at_f or "-", at_e, end, before)
            + " | ".join("%.3f" % v for v in values) + " |")


def main(argv):
    if len(argv) < 2:
        sys.stderr.write(__doc__)
        return 2
    global STUDY
    sweeps = []
    for a in argv:
        if a.startswith("--sweeps="):
            sweeps = a.split("=", 1)[1].split(",")
            STUDY = tuple(sweeps)
    db = sqlite3.connect("file:%s?mode=ro" % argv[1], uri=True)
    if "--patterns" in argv:
        patterns_table(db, sweeps)
        return 0
    only = [a for a in argv[2:] if a in ("--stats", "--lag", "--start-bias")]
    if "--stats" in argv or not only:
        stats_table(db)
        print()
    if "--lag" in argv or not only:
        lag_table(db)
    if "--start-bias" in argv or not only:
        print()
        start_bias(db)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
