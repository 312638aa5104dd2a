#!/usr/bin/env python3
"""Tables of issue 28's contact-mechanics runs (bench/README.md, "Contact mechanics").

usage: analyze.py RUN_DIR...

For each run directory (holds.csv and result.json written by `rubble run` or a sweep): the
body, the spring frame and limit basis, the filling fraction of its packing, the mean fraction
of each increment the body kept in the holds up to its critical hold, the critical spin, its
hold, the ellipticity there, the failure mode and hold, and the critical spin re-read from the
same holds with failure.lag 1, 2, 3 and 5 increments. The runs are made with failure.lag 5:
the criteria only stop a run, they do not change its trajectory, so a run with a smaller lag
would have taken exactly these holds up to its own stop. The rule is engine/measure.cpp's
analyze_holds(), written again here (stall, lag, mass loss; the peak up to the failure)."""
import csv
import json
import os
import sys


def read_holds(path):
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def first_failure(holds, deficit, lag, mass_loss, d_omega):
    """Index of the first failed record and its mode (len(holds) and 'none' if none)."""
    for k, h in enumerate(holds):
        if holds[0]["mass_fraction"] - h["mass_fraction"] > mass_loss:
            return k, "mass_loss"
        if k == 0:
            stall = h["measured_spin"] < h["imposed_spin"] - deficit * d_omega
        else:
            p = holds[k - 1]
            stall = (h["measured_spin"] - p["measured_spin"]
                     < h["imposed_spin"] - p["imposed_spin"] - deficit * d_omega)
        if stall:
            return k, "spin_stall"
        if h["measured_spin"] < h["imposed_spin"] - lag * d_omega:
            return k, "spin_deficit"
    return len(holds), "none"


def critical(holds, deficit, lag, mass_loss, d_omega):
    kf, mode = first_failure(holds, deficit, lag, mass_loss, d_omega)
    last = kf if kf < len(holds) else len(holds) - 1
    peak = 0
    for k in range(1, last + 1):
        if holds[k]["measured_spin"] > holds[peak]["measured_spin"]:
            peak = k
    return {"spin": holds[peak]["measured_spin"], "hold": int(holds[peak]["hold"]),
            "eps": holds[peak]["eps"], "failure_hold": int(holds[kf]["hold"]) if kf < len(holds) else -1,
            "mode": mode, "peak": peak}


def body_name(scene):
    c = scene["cohesion"]
    if scene["core_radius"] == 0:
        return "homogeneous %g" % c["shell"]
    return "R_b %g, core %g / interface %g" % (scene["core_radius"], c["core"], c["interface"])


def main(dirs):
    rows = []
    for d in dirs:
        res = json.load(open(os.path.join(d, "result.json")))
        holds = read_holds(os.path.join(d, "holds.csv"))
        sc = res["scene"]
        fc = sc["failure"]
        d_omega = sc["spinup"]["d_omega"]
        cr = critical(holds, fc["deficit"], 3.0, fc["mass_loss"], d_omega)
        # kept: each hold's gain of measured spin over its imposed gain, up to the critical hold
        kept = [(holds[k]["measured_spin"] - holds[k - 1]["measured_spin"])
                / (holds[k]["imposed_spin"] - holds[k - 1]["imposed_spin"])
                for k in range(1, cr["peak"] + 1)]
        lags = {L: critical(holds, fc["deficit"], L, fc["mass_loss"], d_omega)["spin"]
                for L in (1.0, 2.0, 3.0, 5.0)}
        after = holds[cr["peak"] + 1:]
        drop = (cr["spin"] - min(h["measured_spin"] for h in after)) / d_omega if after else 0.0
        rows.append({
            "body": body_name(sc), "frame": sc["contact"].get("spring_frame", "lab (model 4)"),
            "basis": sc["contact"].get("limit_basis", "net"), "T_hold": sc["spinup"]["hold_time"],
            "phi": res["packing"]["filling_fraction"],
            "kept": sum(kept) / len(kept) if kept else float("nan"),
            "crit": cr, "lags": lags, "drop": drop,
            "eps_max": max(h["eps"] for h in holds), "holds": len(holds),
            "mass": holds[-1]["mass_fraction"], "dp": res.get("analytic_drucker_prager_spin"),
            "version": res.get("model_version"), "wall": res.get("wall_seconds"), "dir": d})
    print("| body | frame | basis | T_hold | phi | kept per increment | critical spin (hold) "
          "| eps at critical | failure (hold), lag 3 | fall after the peak [d_omega] | max eps | "
          "mass at end | lag 1 / 2 / 3 / 5 | model | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        c = r["crit"]
        print("| %s | %s | %s | %g | %.4f | %.1f %% | %.5f (%d) | %.4f | %s (%d) | %.1f | %.3f | %.3f "
              "| %s | %s | %.0f |" % (
                  r["body"], r["frame"], r["basis"], r["T_hold"], r["phi"], 100 * r["kept"],
                  c["spin"], c["hold"], c["eps"], c["mode"], c["failure_hold"], r["drop"],
                  r["eps_max"], r["mass"],
                  " / ".join("%.5f" % r["lags"][L] for L in (1.0, 2.0, 3.0, 5.0)),
                  r["version"], r["wall"] or 0))


if __name__ == "__main__":
    main(sys.argv[1:])
