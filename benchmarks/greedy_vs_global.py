"""Greedy against global spacing (paper experiment 4.2 and a whole sub-region).

(1) ``paper_4.2``: 3 arc paths over two neighbouring spokes of the default hub (radii 100-172 mm, the two
    spokes and the window between; the window is not material), 8 N, wanted 80 um, at most 100 um.
(2) ``whole_subregion``: the default hub's outer ring (the arc sub-region between the windows and the rim,
    radii 172.5-215 mm, the full circle; stations every 8 mm along the arcs, rows every 2 mm, as the
    pipeline plans) with 10 paths, 12 N, wanted 80 um, at most 100 um.  Each plan is also evaluated on rows
    every 1 mm (``*_1mm`` keys), to show that the coarser planning grid misses nothing.

For each: MR, RMS, share within tolerance, largest over-grind and wall time of the paper's greedy
(derivative-free 1-D search, dwell NLP inside), the exact-gradient greedy and the global NLP (started from
the exact-gradient greedy).  Saves the figures (JSON) and the depth maps side by side (PNG, paper Fig. 5).

    python benchmarks/greedy_vs_global.py --json results/greedy_vs_global.json
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

# MUMPS's OpenMP threads spin on a shared 2-core machine: measured on case (2), one thread cut the system
# time of the global solve from 118 s to 12 s and its wall time from 137 s to 108 s.  Set before CasADi loads.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402

from hubopt.geometry.face import select_face  # noqa: E402
from hubopt.geometry.hubgen import DEFAULT_MODEL, MODELS, shipped_model_path, spoke_angles  # noqa: E402
from hubopt.geometry.segmentation import Arcs  # noqa: E402
from hubopt.geometry.surface import load_surface  # noqa: E402
from hubopt.io.plot import plot_depth_maps  # noqa: E402
from hubopt.model.contact import Plane, plane_frames, solve_contact  # noqa: E402
from hubopt.model.figures import depth_stats  # noqa: E402
from hubopt.model.removal import footprint  # noqa: E402
from hubopt.params import ProcessParams  # noqa: E402
from hubopt.planning.profiles import cross_profile  # noqa: E402
from hubopt.planning.spacing import Run, SpacingModel, plan_global, plan_greedy  # noqa: E402


def profile_for(force_n: float):
    p = ProcessParams(force_n=force_n, target_depth_um=80.0, max_over_um=20.0)
    c = solve_contact(plane_frames(p), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), p)
    return p, cross_profile(footprint(c, p, 0.25))


def run_case(name, run, params, profile, fine: Run | None = None):
    model = SpacingModel(run, profile, params)
    fine_model = SpacingModel(fine, profile, params) if fine is not None else None
    rows, plans = [], []
    for m in ("paper", "gradient"):
        g = plan_greedy(model, m)
        plans.append(g)
    glob = plan_global(model, plans[-1])
    plans.append(glob)
    for p in plans:
        rows.append({"name": name, "method": p.method, "mr_um": p.stats.mr_um, "rms_um": p.stats.rms_um,
                     "within_tol": p.stats.within_tol, "max_over_um": p.stats.max_over_um, "wall_s": p.wall_s,
                     "grinding_s": p.stats.time_s, "gaps_mm": p.gaps_mm.tolist(), "status": p.status})
        if fine_model is not None:
            s = depth_stats(fine_model.depth(p.levels_mm, p.dwell_per_mm), 80.0, params.max_over_um, p.stats.time_s)
            rows[-1].update({"mr_um_1mm": s.mr_um, "within_tol_1mm": s.within_tol, "max_over_um_1mm": s.max_over_um})
        print(json.dumps(rows[-1]))
    return rows, plans


def main() -> None:
    ap = parser(__doc__, "results/greedy_vs_global.json")
    ap.add_argument("--figure", default=None, help="PNG of the depth maps (default: beside the JSON)")
    args = ap.parse_args()
    face = select_face(load_surface(shipped_model_path(DEFAULT_MODEL)))
    spec = MODELS[DEFAULT_MODEL][0]
    cases = []

    # (1) the paper's experiment 4.2
    p8, prof8 = profile_for(8.0)
    a = spoke_angles(spec)[:2]
    dt = 2.0 / 136
    t = np.arange(a[0] - 0.2, a[1] + 0.2 + 1e-9, dt)
    # Rows strictly inside the window band (the outer ring beyond 172 mm is another sub-region).
    phi = np.arange(spec.window_inner_mm, spec.window_outer_mm - 0.5 + 1e-9, 1.0 if not args.quick else 3.0)
    T, PH = np.meshgrid(t, phi, indexing="ij")
    area = shapely.contains_xy(face.region, PH * np.cos(T), PH * np.sin(T))
    run1 = Run(Arcs(), t, phi, np.full(T.shape, 80.0), np.zeros(T.shape), spec.window_inner_mm + 12.0, 3,
               (4.0, 40.0), area)
    rows1, plans1 = run_case("paper_4.2", run1, p8, prof8)
    cases += rows1

    # (2) a whole sub-region with 10 paths
    p12, prof12 = profile_for(12.0)
    r0, r1 = spec.window_outer_mm + 0.5, spec.outer_radius_mm
    t2 = np.arange(0.0, 2 * np.pi - 1e-9, (8.0 if not args.quick else 16.0) / ((r0 + r1) / 2))
    runs2 = []
    for row in (2.0, 1.0):
        phi2 = np.arange(r0, r1 + 1e-9, row)
        shape = (len(t2), len(phi2))
        runs2.append(Run(Arcs(), t2, phi2, np.full(shape, 80.0), np.zeros(shape), r0 + 1.5,
                         10 if not args.quick else 4, (2.0, 20.0)))
    rows2, plans2 = run_case("whole_subregion", runs2[0], p12, prof12, fine=runs2[1])
    cases += rows2

    by = {(r["name"], r["method"]): r for r in cases}
    targets = {
        "global_mr_over_paper_greedy_mr_case1": (by[("paper_4.2", "global")]["mr_um"]
                                                 / max(by[("paper_4.2", "paper_greedy")]["mr_um"], 1e-12)),
        "global_wall_s_case2": by[("whole_subregion", "global")]["wall_s"],
        "max_over_um_any_plan": max(r["max_over_um"] for r in cases),
        "max_over_um_any_plan_1mm_rows": max(r.get("max_over_um_1mm", 0.0) for r in cases),
    }
    print(json.dumps(targets, indent=2))
    write_json(args.json, {"cases": cases, "targets": targets})
    fig_path = Path(args.figure) if args.figure else Path(args.json).with_suffix(".png")
    fig = plot_depth_maps(run1, plans1, ["paper greedy", "exact-gradient greedy", "global"])
    fig.savefig(fig_path, dpi=90)
    print(f"wrote {fig_path}")


if __name__ == "__main__":
    main()
