"""The robot cell against a written plan: each arm of ``hubopt.cell.robots.ARMS`` in the default cell, and the
default arm with the wheel placed from 0.9 m to 2.0 m in front of its base, with the wheel's rotation searched.

For every case: whether the arm runs the program, the waypoints out of reach, the least joint margin, the
closest approach to the wrist singularity, the largest joint speed over its limit, the rotation chosen and the
wall time of the check.  The plan is a ``plan.json`` that ``hubopt plan`` wrote (``--plan``; default: the
default hub planned here with the default configuration).

    python benchmarks/cell.py --plan out/plan.json --json results/cell.json
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, timed, write_json  # noqa: E402


def main() -> None:
    ap = parser(__doc__, "results/cell.json")
    ap.add_argument("--plan", help="plan.json written by hubopt plan (default: plan the default hub)")
    args = ap.parse_args()
    from hubopt.cell.reach import cell_reach
    from hubopt.cell.robots import ARMS
    from hubopt.io.export import load_plan
    from hubopt.motion.trajectory import time_parameterise
    if args.plan:
        plan = load_plan(args.plan)
        source = str(args.plan)
    else:
        from hubopt.pipeline.plan import plan_hub
        plan = plan_hub(None).plan
        source = "the default hub, planned with the default configuration"
    cfg = plan.config
    timing = time_parameterise(plan.trajectory, cfg.process)

    def case(label: str, cell) -> dict:
        r, wall = timed(lambda: cell_reach(plan.trajectory, timing, cfg.process, cfg.tool, cell))
        d = r.to_dict()
        row = {"case": label, **{k: d[k] for k in ("model", "reachable", "unreachable_waypoints", "waypoints",
                                                  "contact_runs_unreachable", "min_joint_margin_deg",
                                                  "min_wrist_deg", "min_singularity_margin", "max_joint_speed_ratio",
                                                  "air_joint_moves", "wheel_rotation_deg")},
               "wheel_x_mm": cell.wheel_position_mm[0], "wall_s": wall}
        print(f"{label:34s} reached {d['waypoints'] - d['unreachable_waypoints']:6d}/{d['waypoints']}  "
              f"rotation {d['wheel_rotation_deg']:5.1f} deg  {wall:5.1f} s")
        return row
    rows = []
    for name, arm in ARMS.items():
        cell = dataclasses.replace(cfg.cell, robot=name, tool_mass_kg=min(cfg.cell.tool_mass_kg, arm.payload_kg))
        rows.append(case(f"{arm.title}, default cell", cell))
    xs = [900.0, 1100.0, 1300.0, 1500.0, 1700.0, 2000.0] if not args.quick else [1100.0, 2000.0]
    for x in xs:
        pos = (x,) + tuple(cfg.cell.wheel_position_mm[1:])
        rows.append(case(f"{cfg.cell.arm.title}, wheel at x = {x:g} mm",
                         dataclasses.replace(cfg.cell, wheel_position_mm=pos)))
    write_json(args.json, {"plan": source, "waypoints": len(plan.trajectory), "rows": rows})


if __name__ == "__main__":
    main()
