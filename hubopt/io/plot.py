"""Figures (matplotlib): kept out of the core modules; every function returns its Figure.  Outside a notebook
or a chosen backend (MPLBACKEND) the figures are drawn by Agg, for files."""
from __future__ import annotations

import os

import matplotlib

if "MPLBACKEND" not in os.environ:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..model.contact import Contact  # noqa: E402
from ..model.removal import Footprint  # noqa: E402


def _fill(ax, geom, **kw):
    """Fill a shapely (Multi)Polygon, holes left open.  The axes' data limits grow by the outline's vertices
    (``add_patch`` would walk every segment of the path as a Bezier curve for them: most of a segmentation plot's
    time); the caller autoscales the view once, after its fills."""
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        rings = [np.asarray(poly.exterior.coords)[:, :2]] + [np.asarray(r.coords)[:, :2] for r in poly.interiors]
        path = Path.make_compound_path(*[Path(r, closed=True) for r in rings])
        ax.add_artist(PathPatch(path, **kw))
        ax.update_datalim(rings[0])


def plot_segmentation(seg, paths=None, lifts=None, title: str = "", ax=None, cross=()):
    """The projection with its cells (colours), passes (lines) and lifted moves (dashed), paper Fig. 4 style.

    seg : Segmentation; paths : list of CellPath (or Pass lists) to draw; lifts : list of ((3,), (3,)) moves;
    cross : the Segmentations of cross patches (:mod:`hubopt.pipeline.cross`), drawn over seg's cells, hatched.
    """
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 8))
    _fill(ax, seg.region, color="0.9")
    cmap = plt.get_cmap("tab20")
    for k, s in enumerate([seg, *cross]):
        for c in s.cells:
            _fill(ax, c.polygon(s.r_mm), color=cmap(c.index % 20), alpha=0.55, lw=0, hatch="///" if k else None)
            mid = c.segments[len(c.segments) // 2].line
            ax.text(*mid[len(mid) // 2], str(c.index), fontsize=8, ha="center", va="center")
    for path in paths or []:
        passes = getattr(path, "passes", path)
        for p in passes:
            ax.plot(p.points_mm[:, 0], p.points_mm[:, 1], "k-", lw=0.6)
        for con in getattr(path, "connectors", ()):
            ax.plot(con[:, 0], con[:, 1], "k-", lw=0.6)
    for k, (a, b) in enumerate(lifts or []):
        ax.annotate("", xy=b[:2], xytext=a[:2], arrowprops=dict(arrowstyle="->", color="r", ls="--", lw=1.2))
    ax.autoscale_view()                                 # to the fills' outlines and the passes
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title or f"{seg.family.name}, r = {seg.r_mm:g} mm: {len(seg.cells)} sub-regions")
    return fig if fig is not None else ax.figure


def plot_contact(contact: Contact, footprint: Footprint, feed_mm_s: float = 10.0, title: str = ""):
    """Pressure over the disc, the footprint on the workpiece and the cross-feed depth of one pass."""
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    x = contact.rho_mm * np.cos(contact.theta_rad)
    y = contact.rho_mm * np.sin(contact.theta_rad)
    sc = ax[0].scatter(x, y, c=contact.pressure_mpa, s=2, cmap="viridis")
    ax[0].set_aspect("equal")
    ax[0].set_title(f"pressure on the disc, h = {contact.h_mm:.3f} mm")
    ax[0].set_xlabel("x_d [mm] (towards c)")
    ax[0].set_ylabel("y_d [mm]")
    fig.colorbar(sc, ax=ax[0], label="p [MPa]")
    mask = footprint.rate_um_s.any(axis=1)
    u = footprint.u_mm[mask]
    im = ax[1].pcolormesh(footprint.v_mm, u, footprint.rate_um_s[mask], shading="auto", cmap="magma")
    ax[1].set_aspect("equal")
    ax[1].set_title("footprint (depth rate)")
    ax[1].set_xlabel("across feed y_c [mm]")
    ax[1].set_ylabel("along feed x_c [mm]")
    fig.colorbar(im, ax=ax[1], label="rate [um/s]")
    prof = footprint.pass_profile(feed_mm_s)
    ax[2].plot(footprint.v_mm, prof)
    ax[2].set_title(f"depth of one pass at {feed_mm_s:g} mm/s, F = {contact.force_n:.3g} N")
    ax[2].set_xlabel("across feed [mm]")
    ax[2].set_ylabel("depth [um]")
    ax[2].grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_depth_maps(run, plans, titles=None, vmax: float | None = None):
    """Depth maps of spacing plans side by side (paper Fig. 5 style), in the wheel plane.

    run : spacing.Run; plans : list of SpacingPlan; colour scale 0 .. wanted + over-grind (or vmax) [um].
    """
    fig, axes = plt.subplots(1, len(plans), figsize=(6.5 * len(plans), 5.5), squeeze=False)
    T, PH = np.meshgrid(run.t, run.phi, indexing="ij")
    X, Y = run.family.strip_xy(T.ravel(), PH.ravel()).T.reshape(2, *T.shape)
    top = vmax if vmax is not None else float(np.max(run.target_um)) * 1.25
    for ax, plan, title in zip(axes[0], plans, titles or [p.method for p in plans]):
        depth = np.where(run.material, plan.depth_um, np.nan)
        im = ax.pcolormesh(X, Y, depth, shading="gouraud", cmap="viridis", vmin=0, vmax=top)
        ax.set_aspect("equal")
        s = plan.stats
        ax.set_title(f"{title}: MR {s.mr_um:.2f} um, RMS {s.rms_um:.1f} um,\n"
                     f"{100 * s.within_tol:.1f} % within tolerance, {plan.wall_s:.1f} s")
        for L in plan.levels_mm:
            ax.plot(*run.family.strip_xy(run.t, np.full(len(run.t), L)).T, "w-", lw=0.8)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        fig.colorbar(im, ax=ax, label="depth [um]")
    fig.tight_layout()
    return fig


def plot_face_depth(points_mm: np.ndarray, depth_um: np.ndarray, wanted_um: float, over_um: float, title: str = "",
                    ax=None):
    """Simulated depth on the face (wheel-plane view), coloured from wanted - 30 to wanted + over + 30 um
    (paper Fig. 6 style)."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 7))
    sc = ax.scatter(points_mm[:, 0], points_mm[:, 1], c=depth_um, s=0.3, cmap="RdYlBu_r",
                    vmin=wanted_um - 30.0, vmax=wanted_um + over_um + 30.0, rasterized=True)
    (fig or ax.figure).colorbar(sc, ax=ax, label="depth [um]")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title or "simulated depth")
    return fig if fig is not None else ax.figure


def plot_depth_histogram(depth_um: np.ndarray, wanted_um: float, over_um: float, below_um: float = 10.0,
                         title: str = "", ax=None, area_mm2: np.ndarray | None = None):
    """Histogram of the depth against the tolerance band [wanted - below, wanted + over]: of the face
    points, or with ``area_mm2`` (k,) of the face area [mm^2]."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(depth_um, bins=120, color="0.4", weights=area_mm2)
    ax.axvspan(wanted_um - below_um, wanted_um + over_um, color="g", alpha=0.15, label="tolerance")
    ax.axvline(wanted_um, color="g", label="wanted")
    ax.axvline(wanted_um + over_um, color="r", ls="--", label="wanted + over-grind")
    ax.set_xlabel("depth [um]")
    ax.set_ylabel("face points" if area_mm2 is None else "face area [mm^2]")
    ax.legend()
    ax.set_title(title or "simulated depth over the face")
    return fig if fig is not None else ax.figure


def plot_face_difference(points_mm: np.ndarray, diff_um: np.ndarray, title: str = "", ax=None):
    """A signed depth difference [um] on the face (wheel-plane view), coloured symmetrically about 0 out to its
    99th percentile of |difference|."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 7))
    ok = np.isfinite(diff_um)
    top = float(np.percentile(np.abs(diff_um[ok]), 99)) if ok.any() else 1.0
    sc = ax.scatter(points_mm[ok, 0], points_mm[ok, 1], c=diff_um[ok], s=0.3, cmap="coolwarm", vmin=-max(top, 1.0),
                    vmax=max(top, 1.0), rasterized=True)
    (fig or ax.figure).colorbar(sc, ax=ax, label="difference [um]")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title)
    return fig if fig is not None else ax.figure


def plot_reach(points_mm: np.ndarray, reachable: np.ndarray, title: str = "", ax=None,
               along_passes: np.ndarray | None = None, held_off: np.ndarray | None = None):
    """The reachability map (wheel-plane view): face points a clear tool pose presses in grey, the others red;
    with ``along_passes`` (bool, like ``reachable``), the reachable points that no pose feeding along the passes
    presses in orange; with ``held_off`` (bool), the unreachable points where a pose is clear but the pad rests on
    the part around them in blue."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 7))
    r = np.asarray(reachable, bool)
    grey = r
    if along_passes is not None:
        other = r & ~np.asarray(along_passes, bool)
        grey = r & ~other
        ax.scatter(points_mm[other, 0], points_mm[other, 1], s=1.0, color="orange",
                   label="reachable, but not feeding along the passes", rasterized=True)
    ax.scatter(points_mm[grey, 0], points_mm[grey, 1], s=0.5, color="0.75", label="reachable", rasterized=True)
    struck = ~r
    if held_off is not None:
        held = np.asarray(held_off, bool) & ~r
        struck &= ~held
        ax.scatter(points_mm[held, 0], points_mm[held, 1], s=1.5, color="tab:blue",
                   label="clear, but the pad rests on the part around it", rasterized=True)
    ax.scatter(points_mm[struck, 0], points_mm[struck, 1], s=1.5, color="r", label="unreachable with this tool",
               rasterized=True)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.legend(loc="upper right", markerscale=6)
    ax.set_title(title or "reachable face")
    return fig if fig is not None else ax.figure


def plot_robot(points_mm: np.ndarray, margin_deg: np.ndarray, reached: np.ndarray, rotations_deg: np.ndarray,
               rotation_unreached: np.ndarray, chosen_deg: float, title: str = "", base_xy=None):
    """The arm against the program: the waypoints (wheel-plane view) coloured by their worst margin [deg] (the
    joint margin or axis 5's distance from 0), those out of reach red, an arrow towards the robot's base
    (``base_xy``: the base's origin in the wheel frame [mm]); beside it the rotation search (waypoints out of
    reach against the wheel's rotation, the chosen one marked)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.3, 1]})
    r = np.asarray(reached, bool)
    sc = ax.scatter(points_mm[r, 0], points_mm[r, 1], c=margin_deg[r], s=1.0, cmap="viridis", rasterized=True)
    ax.scatter(points_mm[~r, 0], points_mm[~r, 1], s=4.0, color="r", marker="x", label="out of reach",
               rasterized=True)
    fig.colorbar(sc, ax=ax, label="worst margin [deg]")
    if base_xy is not None:
        d = np.asarray(base_xy, float)[:2]
        d = d / max(np.linalg.norm(d), 1e-9)
        r0 = float(np.abs(points_mm[:, :2]).max())
        ax.annotate("robot base", xy=tuple(1.15 * r0 * d), xytext=tuple(0.75 * r0 * d), ha="center",
                    arrowprops=dict(arrowstyle="->", color="k"))
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    if (~r).any():
        ax.legend(loc="upper right", markerscale=3)
    ax.set_title(title or "the arm's margins along the program")
    bx.plot(rotations_deg, rotation_unreached, ".-")
    bx.axvline(chosen_deg, color="k", ls="--", label=f"chosen: {chosen_deg:g} deg")
    bx.set_xlabel("wheel rotation about its axis [deg]")
    bx.set_ylabel("waypoints out of reach (search sample, scaled)")
    bx.legend(loc="upper right")
    bx.set_title("rotation search")
    fig.tight_layout()
    return fig
