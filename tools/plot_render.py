#!/usr/bin/env python3
"""Draws the shape renders of `rubble render` from its render.json and the run's snapshots.

Usage: plot_render.py RENDER_JSON OUT_DIR

render.json (written by `rubble render` from result.json, the snapshot list and the
checkpoints) names the snapshot files: the initial state, the states to cut (critical spin,
end) and the states whose displacement field is drawn (the hold before failure and, when the
run went on past it, the last hold), and the start of that field ("reference").

The displacement field is that of the failure-pattern measures (docs/model.md section 9.1,
engine/pattern.cpp): the main body's least-squares rigid motion since the start of the
spin-up removed, in grain radii, split into its radial and tangential parts relative to the
start position's direction from the start centre of mass. Its start is the reference a
checkpoint keeps (spinup/pattern: the positions at the start of the spin-up and the surface
layer), else the initial snapshot with the main body and the surface layer found here by the
engine's rules. displacement.json gives each field's summaries as the hold record's columns.

Sections go through the centre of mass of the active grains: the equatorial plane
(perpendicular to the spin axis z) and the meridional x-z plane (containing it). A grain
cut by the plane is drawn as its circle of intersection. Latitude is the grain's latitude
in the initial state, so colours follow the material as it moves.
"""
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plot_report import require_modules  # noqa: E402

require_modules(["matplotlib", "numpy", "h5py"])

import h5py  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

DPI = 110
REGION_COLOURS = {0: "#d9a441", 1: "#3b6ea8"}  # shell, core


def load(path):
    """A snapshot as arrays sorted by grain id."""
    with h5py.File(path, "r") as f:
        ids = f["id"][:]
        order = np.argsort(ids)
        snap = {k: f[k][:][order] for k in ("position", "velocity", "radius", "region", "active")}
        snap["id"] = ids[order]
        snap["time"] = float(f.attrs["time"])
        snap["hold"] = int(f.attrs["hold"])
    return snap


def centre(s):
    a = s["active"] == 1
    m = s["radius"][a].astype(float) ** 3
    return (s["position"][a] * m[:, None]).sum(axis=0) / m.sum()


def latitude(s):
    d = s["position"] - centre(s)
    return np.degrees(np.arcsin(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1, 1)))


def section(ax, s, plane, colours, extent):
    """Circles where the grains meet the plane through the centre ('xy': z = z_c, 'xz': y = y_c)."""
    c = centre(s)
    d = s["position"] - c
    normal, (u, v) = (2, (0, 1)) if plane == "xy" else (1, (0, 2))
    cut = (s["active"] == 1) & (np.abs(d[:, normal]) < s["radius"])
    rr = np.sqrt(s["radius"][cut] ** 2 - d[cut, normal] ** 2)
    patches = [Circle((x, y), r) for x, y, r in zip(d[cut, u], d[cut, v], rr)]
    pc = PatchCollection(patches, facecolors=colours[cut], edgecolors="k", linewidths=0.2)
    ax.add_collection(pc)
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.set_xlabel("x - x_c [R]")
    ax.set_ylabel(("y - y_c" if plane == "xy" else "z - z_c") + " [R]")
    return int(cut.sum())


def extent_of(*snaps):
    e = 1.2
    for s in snaps:
        a = s["active"] == 1
        d = np.abs(s["position"][a] - centre(s)) + s["radius"][a][:, None]
        e = max(e, float(np.percentile(d.max(axis=1), 99.5)) * 1.05)
    return min(e, 3.0)


def draw_sections(state, snap, lat, spec, path):
    cmap = plt.get_cmap("coolwarm")
    norm = matplotlib.colors.Normalize(-90, 90)
    by_region = np.array([REGION_COLOURS.get(int(g), "#888888") for g in snap["region"]])
    by_lat = cmap(norm(lat))
    fig, axes = plt.subplots(2, 2, figsize=(9.8, 9.0), constrained_layout=True)
    ext = extent_of(snap)
    for row, plane, name in ((0, "xy", "equatorial section (z = z_c)"),
                             (1, "xz", "meridional section (y = y_c, contains the spin axis)")):
        n = section(axes[row][0], snap, plane, by_region, ext)
        axes[row][0].set_title("%s, by region: %d grains cut" % (name, n), fontsize=8)
        section(axes[row][1], snap, plane, by_lat, ext)
        axes[row][1].set_title("%s, by initial latitude" % name, fontsize=8)
    handles = [matplotlib.patches.Patch(color=REGION_COLOURS[1], label="core"),
               matplotlib.patches.Patch(color=REGION_COLOURS[0], label="shell")]
    axes[0][0].legend(handles=handles, fontsize=8, loc="upper right")
    sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=[axes[0][1], axes[1][1]], shrink=0.6, label="initial latitude [deg]")
    fig.suptitle("%s\n%s: hold %d, t = %.3f, imposed spin %.4f"
                 % (spec["title"], state["what"], state["hold"], state["time"],
                    state["imposed_spin"]), fontsize=9)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def rigid_fit(p0, p1, w):
    """Rotation R and centres c0, c1 with p1 ~ R (p0 - c0) + c1 (weighted Kabsch)."""
    c0 = (p0 * w[:, None]).sum(0) / w.sum()
    c1 = (p1 * w[:, None]).sum(0) / w.sum()
    h = ((p0 - c0) * w[:, None]).T @ (p1 - c1)
    u, _, vt = np.linalg.svd(h)
    dfix = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, dfix]) @ u.T
    return r, c0, c1


def mass(s):
    """Grain masses up to a constant (one grain density: engine/grains.cpp)."""
    return s["radius"].astype(float) ** 3


def main_body(s):
    """True for the grains of the main body: the contact component (overlapping grains,
    |x_i - x_j| < r_i + r_j) of the largest mass, ties to the smallest id, as the census of
    engine/measure.cpp."""
    act = np.flatnonzero(s["active"] == 1)
    p = s["position"][act].astype(float)
    r = s["radius"][act].astype(float)
    n = len(act)
    out = np.zeros(len(s["id"]), dtype=bool)
    if n == 0:
        return out
    first, second = [], []
    block = max(1, 1000000 // n)
    for a in range(0, n, block):
        d2 = ((p[a:a + block, None, :] - p[None, :, :]) ** 2).sum(axis=2)
        i, j = np.nonzero(d2 < (r[a:a + block, None] + r[None, :]) ** 2)
        i = i + a
        first.append(i[j > i])
        second.append(j[j > i])
    i, j = np.concatenate(first), np.concatenate(second)
    # each grain's label: the smallest index (= smallest id, the snapshot is in id order)
    # of its component, by propagation along the contacts and pointer jumping
    label = np.arange(n)
    while True:
        m = np.minimum(label[i], label[j])
        new = label.copy()
        np.minimum.at(new, i, m)
        np.minimum.at(new, j, m)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    _, comp = np.unique(label, return_inverse=True)
    masses = np.bincount(comp, weights=r ** 3)
    out[act[comp == int(np.argmax(masses))]] = True
    return out


def weighted_centre(x, w):
    return (x * w[:, None]).sum(0) / w.sum()


def unit_or_z(d):
    n = np.linalg.norm(d, axis=1)
    u = np.tile([0.0, 0.0, 1.0], (len(d), 1))
    ok = n > 0
    u[ok] = d[ok] / n[ok, None]
    return u


def surface_layer(x0, radius, body, m):
    """The surface layer of engine/pattern.cpp (pattern_reference): directions from the centre
    of mass in equal-area cells (bands of equal height in sin(latitude), about sqrt(N/40) of
    them, twice as many longitudes); a grain is in the layer when its outer edge lies within
    one mean grain diameter of the outermost edge of its cell."""
    count = int(body.sum())
    a = float(radius[body].mean())
    d = x0 - weighted_centre(x0[body], m[body])
    bands = int(min(16, max(2, math.floor(math.sqrt(count / 40.0) + 0.5))))
    u = unit_or_z(d)
    b = np.minimum(bands - 1, np.floor(0.5 * (u[:, 2] + 1.0) * bands).astype(int))
    phi = np.arctan2(u[:, 1], u[:, 0]) + math.pi
    lon = np.minimum(2 * bands - 1, np.floor(phi / (2.0 * math.pi) * 2 * bands).astype(int))
    cell = np.maximum(b, 0) * 2 * bands + np.maximum(lon, 0)
    edge = np.linalg.norm(d, axis=1) + radius
    top = np.zeros(2 * bands * bands)
    np.maximum.at(top, cell[body], edge[body])
    return body & (edge >= top[cell] - 2.0 * a)


def load_reference(spec, init):
    """The state the displacements start from, in the id order of the snapshots: positions x0,
    the main body and the surface layer at the start, the mean grain radius a, and a note of
    where they come from (render.json "reference": a checkpoint's spinup/pattern, else the
    initial snapshot with the body and the layer found here by the engine's rules)."""
    src = spec.get("reference") or {"source": "initial_snapshot",
                                    "why": "render.json names no reference"}
    m = mass(init)
    if src["source"] == "checkpoint":
        with h5py.File(src["file"], "r") as f:
            ids = f["state/id"][:]
            order = np.argsort(ids)
            if not np.array_equal(ids[order], init["id"]):
                raise SystemExit("plot_render.py: checkpoint %s holds other grains than the "
                                 "initial snapshot" % src["file"])
            x0 = f["spinup/pattern/x"][:].astype(float)[order]
            surface = f["spinup/pattern/surface"][:][order] == 1
            body = (f["spinup/pattern/body"][:][order] == 1 if "spinup/pattern/body" in f
                    else init["active"] == 1)
            a = (float(np.ravel(f["spinup/pattern/grain_radius"][:])[0])
                 if "spinup/pattern/grain_radius" in f else float(init["radius"][body].mean()))
        since = int(src.get("since_hold", 0))
        note = ("start: the failure-pattern reference of checkpoint %s (positions and surface "
                "layer %s)" % (os.path.basename(src["file"]),
                               "at the start of the spin-up" if since == 0 else
                               "at the start of hold %d, where the run resumed from a checkpoint "
                               "written before the pattern measures" % since))
    else:
        x0 = init["position"].astype(float)
        body = main_body(init)
        a = float(init["radius"][body].mean())
        surface = surface_layer(x0, init["radius"].astype(float), body, m)
        note = ("start: snapshots/initial.h5, no failure-pattern reference (%s); main body "
                "and surface layer found here by the rules of engine/pattern.cpp"
                % src.get("why", "no checkpoint holds one"))
    return {"x0": x0, "body": body, "surface": surface, "a": a, "m": m, "note": note,
            "source": src}


def non_rigid(ref, later):
    """The non-rigid displacement of engine/pattern.cpp (measure_pattern): over the grains of
    the start's main body still in the main body, the mass-weighted least-squares rigid fit
    x ~ c + R (x0 - c0), u = (R^T (x - c) - (x0 - c0)) / a, in grain radii; its radial part
    u . e_r and tangential part |u - (u . e_r) e_r|, e_r the start position's direction from
    the start body's centre of mass."""
    use = ref["body"] & (later["active"] == 1) & main_body(later)
    if use.sum() < 3:
        raise SystemExit("plot_render.py: fewer than 3 grains of the start's body are left in "
                         "the main body at hold %d" % later["hold"])
    m = ref["m"]
    x0 = ref["x0"]
    rot, c0, c1 = rigid_fit(x0, later["position"].astype(float), m * use)
    now = (later["position"].astype(float) - c1) @ rot  # R^T (x - c), row by row
    u = (now - (x0 - c0)) / ref["a"]
    dir0 = x0 - weighted_centre(x0[ref["body"]], m[ref["body"]])
    e_r = unit_or_z(dir0)
    ur = (u * e_r).sum(axis=1)
    ut = np.linalg.norm(u - ur[:, None] * e_r, axis=1)
    return {"use": use, "u": u, "ur": ur, "ut": ut, "r0": x0 - c0, "now": now, "e_r": e_r,
            "dir0": dir0}


def summaries(ref, d, later, total):
    """The hold record's columns of docs/model.md 9.1 from the field (measure_pattern)."""
    use, surf = d["use"], d["use"] & ref["surface"]
    mag = np.linalg.norm(d["u"], axis=1)
    core = later["region"] == 1
    sin_lat = d["e_r"][:, 2]
    band = np.where(np.abs(sin_lat) < 0.5, 0, np.where(np.abs(sin_lat) < math.sqrt(3) / 2, 1, 2))
    body_radius = float((np.linalg.norm(ref["x0"] - weighted_centre(
        ref["x0"][ref["body"]], ref["m"][ref["body"]]), axis=1) + later["radius"])[ref["body"]].max())

    def mean(v, sel):
        return float(v[sel].mean()) if sel.any() else 0.0

    out = {"hold": later["hold"], "grains_fitted": int(use.sum()),
           "disp_mean": mean(mag, use),
           "disp_p90": float(np.sort(mag[use])[int(math.ceil(0.9 * use.sum())) - 1]),
           "disp_core": mean(mag, use & core), "disp_shell": mean(mag, use & ~core),
           "disp_surface": mean(mag, surf), "disp_interior": mean(mag, use & ~ref["surface"]),
           "disp_inner": mean(mag, use & (np.linalg.norm(d["dir0"], axis=1) < 0.5 * body_radius))}
    for k, name in enumerate(("eq", "mid", "pol")):
        out["surf_radial_" + name] = mean(d["ur"], surf & (band == k))
        out["surf_tangential_" + name] = mean(d["ut"], surf & (band == k))
    cos_lat = np.sqrt(np.maximum(0.0, 1.0 - sin_lat ** 2))
    mid = surf & (np.abs(sin_lat) >= math.sin(math.radians(15))) & (cos_lat > 1e-9)
    north = (np.array([0.0, 0.0, 1.0]) - sin_lat[:, None] * d["e_r"]) / np.where(
        cos_lat > 1e-9, cos_lat, 1.0)[:, None]
    out["surf_toward_eq"] = mean(-np.sign(sin_lat) * (d["u"] * north).sum(axis=1), mid)
    rn = np.linalg.norm(d["now"], axis=1)
    out["radius_eq"] = mean(rn, surf & (band == 0))
    out["radius_pol"] = mean(rn, surf & (band == 2))
    out["lost_fraction"] = float((ref["m"] * (ref["body"] & ~use)).sum() / total)
    return out


def draw_field(ax, d, ref, later, plane, values, cmap, norm, ext):
    """The grains of the start's body cut by the plane through the centre (start frame),
    filled by values; the surface layer with a black edge, grains that left the main body
    in light grey."""
    normal, (iu, iv) = (2, (0, 1)) if plane == "xy" else (1, (0, 2))
    r0, rad = d["r0"], later["radius"].astype(float)
    cut = ref["body"] & (np.abs(r0[:, normal]) < rad)
    rr = np.sqrt(np.maximum(rad ** 2 - r0[:, normal] ** 2, 0.0))
    for sel, face, edge, lw in ((cut & d["use"] & ~ref["surface"], None, "0.55", 0.15),
                                (cut & d["use"] & ref["surface"], None, "k", 0.9),
                                (cut & ~d["use"], "#dddddd", "0.6", 0.3)):
        if not sel.any():
            continue
        patches = [Circle((x, y), q) for x, y, q in zip(r0[sel, iu], r0[sel, iv], rr[sel])]
        if face is None:
            pc = PatchCollection(patches, cmap=cmap, norm=norm, edgecolors=edge, linewidths=lw)
            pc.set_array(values[sel])
        else:
            pc = PatchCollection(patches, facecolors=face, edgecolors=edge, linewidths=lw)
        ax.add_collection(pc)
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_aspect("equal")
    ax.set_xlabel("x [R]")
    ax.set_ylabel(("y" if plane == "xy" else "z") + " [R]")
    return cut


def draw_displacement(ref, later, state, spec, path, total):
    """displacement.png: rows the equatorial and the meridional section of the start; columns
    the in-plane arrows of u, its radial part and its tangential part."""
    d = non_rigid(ref, later)
    use = d["use"]
    r0 = d["r0"]
    e = np.abs(r0[ref["body"]]) + later["radius"][ref["body"]][:, None]
    ext = min(max(1.2, float(np.percentile(e.max(axis=1), 99.5)) * 1.05), 3.0)
    top_r = max(float(np.percentile(np.abs(d["ur"][use]), 99)), 1e-9)
    top_t = max(float(np.percentile(d["ut"][use], 99)), 1e-9)
    mag = np.linalg.norm(d["u"], axis=1)
    top_u = max(float(mag[use].max()), 1e-12)
    scale = 0.25 / top_u  # longest arrow 0.25 R
    fig, axes = plt.subplots(2, 3, figsize=(16.0, 10.6), constrained_layout=True)
    region = np.array([REGION_COLOURS.get(int(g), "#888888") for g in later["region"]])
    grey = matplotlib.colors.ListedColormap(["#ffffff"])
    for row, plane, name in ((0, "xy", "equatorial section (z = z_c)"),
                             (1, "xz", "meridional section (y = y_c, contains the spin axis)")):
        normal, (iu, iv) = (2, (0, 1)) if plane == "xy" else (1, (0, 2))
        ax = axes[row][0]
        cut = draw_field(ax, d, ref, later, plane, np.zeros(len(mag)), grey,
                         matplotlib.colors.Normalize(0, 1), ext)
        sel = cut & use
        rad = later["radius"].astype(float)
        rr = np.sqrt(np.maximum(rad[sel] ** 2 - r0[sel, normal] ** 2, 0.0))
        ax.add_collection(PatchCollection([Circle((x, y), q) for x, y, q in
                                           zip(r0[sel, iu], r0[sel, iv], rr)],
                                          facecolors=region[sel], edgecolors="none", alpha=0.3))
        q = ax.quiver(r0[sel, iu], r0[sel, iv], scale * d["u"][sel, iu], scale * d["u"][sel, iv],
                      np.linalg.norm(d["u"][sel][:, [iu, iv]], axis=1), angles="xy",
                      scale_units="xy", scale=1, cmap="viridis", width=0.004)
        ax.set_title("%s\nin-plane part of u (arrows; colour: its length)" % name, fontsize=8)
        draw_field(axes[row][1], d, ref, later, plane, d["ur"], "RdBu_r",
                   matplotlib.colors.Normalize(-top_r, top_r), ext)
        axes[row][1].set_title("%s\nradial part u . e_r (outward +)" % name, fontsize=8)
        draw_field(axes[row][2], d, ref, later, plane, d["ut"], "magma_r",
                   matplotlib.colors.Normalize(0.0, top_t), ext)
        axes[row][2].set_title("%s\ntangential part |u - (u . e_r) e_r|" % name, fontsize=8)
    fig.colorbar(q, ax=axes[:, 0], shrink=0.6, label="in-plane |u| [grain radii]")
    fig.colorbar(matplotlib.cm.ScalarMappable(matplotlib.colors.Normalize(-top_r, top_r),
                                              "RdBu_r"),
                 ax=axes[:, 1], shrink=0.6, label="radial part [grain radii]")
    fig.colorbar(matplotlib.cm.ScalarMappable(matplotlib.colors.Normalize(0.0, top_t), "magma_r"),
                 ax=axes[:, 2], shrink=0.6, label="tangential part [grain radii]")
    handles = [matplotlib.patches.Patch(facecolor="white", edgecolor="k", linewidth=1.2,
                                        label="surface layer at the start"),
               matplotlib.patches.Patch(facecolor="#dddddd", edgecolor="0.6",
                                        label="left the main body"),
               matplotlib.patches.Patch(color=REGION_COLOURS[1], alpha=0.3, label="core"),
               matplotlib.patches.Patch(color=REGION_COLOURS[0], alpha=0.3, label="shell")]
    axes[0][0].legend(handles=handles, fontsize=7, loc="upper right")
    m = summaries(ref, d, later, total)
    pattern = spec.get("pattern_end") or {}
    label = ""
    if pattern and pattern.get("hold") == state["hold"]:
        label = ("; failure pattern at this hold (result.json): %s"
                 % (spec.get("failure_pattern") or pattern.get("label")))
    fig.suptitle("%s\nnon-rigid displacement u since the start of the spin-up to %s (hold %d, "
                 "t = %.3f), the main body's least-squares rigid motion removed (docs/model.md "
                 "9.1)\nin grain radii (a = %.4g R), drawn at the start positions; arrows x %.3g R "
                 "per grain radius (largest |u| %.3g)\n%s\nmean |u| %.3g: surface layer %.3g, "
                 "below it %.3g%s"
                 % (spec["title"], state["what"], state["hold"], state["time"], ref["a"],
                    scale, top_u, ref["note"], m["disp_mean"], m["disp_surface"],
                    m["disp_interior"], label), fontsize=8)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return m


def main():
    if len(sys.argv) != 3:
        sys.stderr.write("usage: plot_render.py RENDER_JSON OUT_DIR\n")
        return 2
    with open(sys.argv[1]) as f:
        spec = json.load(f)
    out = sys.argv[2]
    init = load(spec["initial"]["file"])
    lat = latitude(init)
    for st in spec["sections"]:
        snap = load(st["file"])
        if not np.array_equal(snap["id"], init["id"]):
            raise SystemExit("plot_render.py: %s holds other grains than the initial snapshot"
                             % st["file"])
        draw_sections(st, snap, lat, spec, os.path.join(out, "section_%s.png" % st["name"]))
    ref = load_reference(spec, init)
    total = float((mass(init) * (init["active"] == 1)).sum())
    fields = []
    for key, name in (("displacement", "displacement.png"),
                      ("displacement_end", "displacement_end.png")):
        if key not in spec:
            continue
        st = spec[key]
        later = load(st["file"])
        if not np.array_equal(later["id"], init["id"]):
            raise SystemExit("plot_render.py: %s holds other grains than the initial snapshot"
                             % st["file"])
        m = draw_displacement(ref, later, st, spec, os.path.join(out, name), total)
        m.update({"output": name, "what": st["what"]})
        fields.append(m)
    with open(os.path.join(out, "displacement.json"), "w") as f:
        json.dump({"reference": dict(ref["source"], note=ref["note"], grain_radius=ref["a"],
                                     surface_grains=int(ref["surface"].sum()),
                                     body_grains=int(ref["body"].sum())),
                   "fields": fields}, f, indent=1)
        f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
