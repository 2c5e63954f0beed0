"""The whole plan of the default hub, greedy and global: wall time, peak memory and the simulated result.

Each mode runs in its own process (so that its peak memory is its own): ``hubopt.pipeline.plan.plan_hub`` and
``simulate_plan`` on the shipped default hub with the default configuration (only ``[plan] spacing``
changed), then the report files into ``DIR/full_plan_<mode>/``.  Targets (2-core machine): greedy under 3
minutes, global under 10 minutes, peak memory under 4 GB, at least 90 % of the face within tolerance and no
spot above wanted + over-grind, by the simulator's figures.  ``model_vs_sim`` compares the optimisers' own
depth prediction with the simulation, over the face and by distance to its edge.

    python benchmarks/full_plan.py --json results/full_plan.json
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402


def child(mode: str, out: str) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import dataclasses
    import logging
    import resource
    import time

    logging.basicConfig(level=logging.WARNING)
    from hubopt.io.report import write_report
    from hubopt.pipeline.config import Config
    from hubopt.pipeline.plan import plan_hub, simulate_plan
    from hubopt.pipeline.summary import summary
    t0 = time.perf_counter()
    cfg = Config()
    cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, spacing=mode))
    planned = plan_hub(None, cfg)
    dm = simulate_plan(planned)
    wall = time.perf_counter() - t0
    s = summary(planned, dm)
    Path(out).mkdir(parents=True, exist_ok=True)
    write_report(planned, dm, s, Path(out))
    s.update({"wall_s": wall, "peak_mem_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0})
    s["model_vs_sim"] = model_vs_sim(planned, dm)
    print("RESULT " + json.dumps(s))


def model_vs_sim(planned, dm) -> dict:
    """The planner's own depth prediction against the simulation at the cloud's points, over the face and
    by distance to the face's edge (after the timing: a diagnosis, not part of the plan).  The prediction is
    the feed refinement's model (the executed feed) when the refinement is on, else the spacing stage's."""
    import numpy as np
    import shapely

    from hubopt.model.figures import depth_stats
    p = planned.plan.config.process
    xy = dm.cloud.points_mm[:, :2]
    ref = planned.refinement
    model = ref.depth_at(xy) if ref is not None else planned.prediction.depth(xy)
    sim = dm.depth_um
    edge = shapely.distance(planned.face.region.boundary, shapely.points(xy))

    def part(m):
        err = sim[m] - model[m]
        return {"points": int(m.sum()),
                "sim_within_tol": depth_stats(sim[m], p.target_depth_um, p.max_over_um).within_tol,
                "model_within_tol": depth_stats(model[m], p.target_depth_um, p.max_over_um).within_tol,
                "sim_minus_model_mean_um": float(err.mean()), "sim_minus_model_std_um": float(err.std())}
    out = {"model": "feed refinement" if ref is not None else "spacing", "face": part(np.ones(len(sim), bool))}
    for a, b in ((0, 5), (5, 15), (15, np.inf)):
        out[f"edge_{a}_{b}_mm"] = part((edge >= a) & (edge < b))
    return out


def main() -> None:
    ap = parser(__doc__, "results/full_plan.json")
    ap.add_argument("--child", nargs=2, metavar=("MODE", "OUT"), help=argparse_hidden())
    ap.add_argument("--modes", nargs="+", default=["greedy", "global"])
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    results = {}
    base = Path(args.json).with_suffix("")
    for mode in args.modes:
        out = str(base.parent / f"{base.name}_{mode}")
        proc = subprocess.run([sys.executable, __file__, "--child", mode, out], capture_output=True, text=True)
        line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
        if proc.returncode or not line:
            raise SystemExit(f"{mode} failed:\n{proc.stderr[-3000:]}")
        results[mode] = json.loads(line[0][7:])
        r = results[mode]
        print(f"{mode}: {r['wall_s']:.0f} s, {r['peak_mem_mb']:.0f} MB, within tolerance {r['within_tol']:.1%}, "
              f"largest over-grind {r['max_over_um']:.1f} um, MR {r['mr_um']:.2f} um, total {r['total_s']:.0f} s")
        for zone, z in r["model_vs_sim"].items():
            if zone == "model":
                continue
            print(f"  {zone}: {z['points']} points, within tolerance {z['sim_within_tol']:.1%} simulated, "
                  f"{z['model_within_tol']:.1%} by the model; simulated - model {z['sim_minus_model_mean_um']:+.1f} "
                  f"+- {z['sim_minus_model_std_um']:.1f} um")
    targets = {}
    if "greedy" in results:
        targets["greedy_under_180_s"] = results["greedy"]["wall_s"] < 180.0
    if "global" in results:
        targets["global_under_600_s"] = results["global"]["wall_s"] < 600.0
    targets["peak_under_4_gb"] = all(r["peak_mem_mb"] < 4096 for r in results.values())
    targets["within_tol_at_least_90_pct"] = all(r["within_tol"] >= 0.9 for r in results.values())
    targets["no_over_grind"] = all(r["max_over_um"] <= 0.0 for r in results.values())
    results["targets"] = targets
    print(json.dumps(targets, indent=2))
    write_json(args.json, results)


def argparse_hidden():
    import argparse
    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
