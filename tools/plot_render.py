#!/usr/bin/env python3
"""Draws the shape renders of `rubble render` from its render.json and the run's snapshots.

Usage: plot_render.py RENDER_JSON OUT_DIR

render.json (written by `rubble render` from result.json and the snapshot list) names the
snapshot files: the initial state, the states to cut (critical spin, end) and the state
whose displacement from the initial positions is drawn (the hold before failure).

Sections go through the centre of mass of the active grains: the equatorial plane
(perpendicular to the spin axis z) and the meridional x-z plane (containing it). A grain
cut by the plane is drawn as its circle of intersection. Latitude is the grain's latitude
in the initial state, so colours follow the material as it moves.
"""
import json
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


def draw_displacement(init, later, state, spec, path):
    if not np.array_equal(init["id"], later["id"]):
        raise SystemExit("plot_render.py: the snapshots hold different grains")
    both = (init["active"] == 1) & (later["active"] == 1)
    w = init["radius"].astype(float) ** 3 * both
    r, c0, c1 = rigid_fit(init["position"].astype(float), later["position"].astype(float), w)
    # later positions brought back into the initial frame: the body's spin and drift removed
    back = (later["position"] - c1) @ r + c0
    disp = back - init["position"]
    d0 = init["position"] - c0
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5.8), constrained_layout=True)
    ext = extent_of(init)
    mags = []
    for ax, plane, name in ((axes[0], "xy", "equatorial section (z = z_c)"),
                            (axes[1], "xz", "meridional section (y = y_c)")):
        normal, (u, v) = (2, (0, 1)) if plane == "xy" else (1, (0, 2))
        cut = both & (np.abs(d0[:, normal]) < init["radius"])
        colours = np.array([REGION_COLOURS.get(int(g), "#888888") for g in init["region"]])
        patches = [Circle((x, y), rad) for x, y, rad in
                   zip(d0[cut, u], d0[cut, v],
                       np.sqrt(init["radius"][cut] ** 2 - d0[cut, normal] ** 2))]
        ax.add_collection(PatchCollection(patches, facecolors=colours[cut], edgecolors="none",
                                          alpha=0.35))
        mags.append(np.linalg.norm(disp[cut][:, [u, v]], axis=1))
        ax.set_xlim(-ext, ext)
        ax.set_ylim(-ext, ext)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x [R]")
        ax.set_ylabel(("y" if plane == "xy" else "z") + " [R]")
    top = max((float(m.max()) for m in mags if m.size), default=0.0)
    scale = 0.25 / top if top > 0 else 1.0  # longest arrow 0.25 R
    for ax, plane, m in ((axes[0], "xy", mags[0]), (axes[1], "xz", mags[1])):
        normal, (u, v) = (2, (0, 1)) if plane == "xy" else (1, (0, 2))
        cut = both & (np.abs(d0[:, normal]) < init["radius"])
        q = ax.quiver(d0[cut, u], d0[cut, v], scale * disp[cut, u], scale * disp[cut, v], m,
                      angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.004)
    fig.colorbar(q, ax=axes, shrink=0.8, label="in-plane displacement [R]")
    fig.suptitle("%s\ndisplacement from the initial positions to %s (hold %d, t = %.3f), rigid "
                 "rotation and drift removed; arrows x %.3g (largest %.3g R)"
                 % (spec["title"], state["what"], state["hold"], state["time"], scale, top),
                 fontsize=9)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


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
    d = spec["displacement"]
    draw_displacement(init, load(d["file"]), d, spec, os.path.join(out, "displacement.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
