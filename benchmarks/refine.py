"""The feed refinement's NLP with the Hessian built from its structure against CasADi's automatic one.

A part is planned up to the feed refinement (no verify-and-tighten rounds); then the same refinement is solved
with ``hessian="structured"`` and ``hessian="automatic"``, each ``--repeat`` times, alternately, in one
process.  The two must reach the same feed (their largest difference is recorded); the figure is the ratio of
their best wall times.

    python benchmarks/refine.py --json results/refine.json [--models small_hub hub5] [--repeat 3]
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import commit, parser, write_json  # noqa: E402

SMALL_HUB = dict(outer_radius_mm=120, flange_width_mm=25, hub_radius_mm=50, bore_radius_mm=18, dish_depth_mm=8,
                 thickness_mm=10, spokes=3, spoke_width_mm=30, window_inner_mm=55, window_outer_mm=90,
                 window_corner_mm=6, lug_holes=0, lug_circle_mm=35, lug_radius_mm=5, sections=128)
"""The small hub of notebook 06 and the tests' fixture (radius 120 mm)."""


def captured_refinement(model: str):
    """(positional, keyword) arguments of the plan's feed refinement of ``model`` ("small_hub" or a shipped
    model's name), planned without verify-and-tighten rounds."""
    import dataclasses

    import hubopt.pipeline.plan as plan_mod
    from hubopt.geometry.hubgen import HubSpec, build_hub, shipped_model_path
    from hubopt.geometry.surface import surface_from_mesh
    from hubopt.pipeline.config import Config, PlanConfig
    coarse = dict(r_mm=2.0, station_mm=12.0, row_mm=3.0, sim_spacing_mm=2.5, sim_step_mm=1.0)
    if model == "small_hub":
        kw = {"surface": surface_from_mesh(build_hub(HubSpec(**SMALL_HUB)), "small hub")}
        cfg = Config(plan=PlanConfig(**coarse, tighten_rounds=0))
    else:
        kw = {"model": shipped_model_path(model)}
        cfg = Config(plan=dataclasses.replace(Config().plan, tighten_rounds=0))
    calls = []
    real = plan_mod.refine_feed

    def spy(*a, **k):
        calls.append((a, k))
        return real(*a, **k)
    plan_mod.refine_feed = spy
    try:
        plan_mod.plan_hub(config=cfg, **kw)
    finally:
        plan_mod.refine_feed = real
    return calls[0]


def main() -> None:
    ap = parser(__doc__.splitlines()[0], "results/refine.json")
    ap.add_argument("--models", nargs="*", default=["small_hub", "hub5"])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import numpy as np

    from hubopt.motion.refine import refine_feed
    models = ["small_hub"] if args.quick else args.models
    rows = []
    for model in models:
        a, k = captured_refinement(model)
        best, result = {}, {}
        for _ in range(1 if args.quick else args.repeat):
            for how in ("structured", "automatic"):
                t0 = time.perf_counter()
                traj, ref = refine_feed(*a, **{**k, "hessian": how})
                wall = time.perf_counter() - t0
                best[how] = min(best.get(how, np.inf), wall)
                result[how] = (traj.speed_mm_s, ref)
        (vs, rs), (va, ra) = result["structured"], result["automatic"]
        row = {"model": model, "commit": commit(), "waypoints": len(rs.model.waypoints),
               "poses": rs.model.poses, "points": len(rs.model.points_mm),
               "structured_s": best["structured"], "automatic_s": best["automatic"],
               "speedup": best["automatic"] / best["structured"],
               "iterations": [rs.iterations, ra.iterations], "status": [rs.status, ra.status],
               "max_feed_difference_mm_s": float(np.max(np.abs(vs - va)))}
        print(f"{model}: {row['waypoints']} waypoints, {row['poses']} poses; structured {row['structured_s']:.2f} s, "
              f"automatic {row['automatic_s']:.2f} s ({row['speedup']:.2f}x); iterations {row['iterations']}; "
              f"feeds differ by at most {row['max_feed_difference_mm_s']:.2e} mm/s")
        rows.append(row)
    write_json(args.json, {"rows": rows})


if __name__ == "__main__":
    main()
