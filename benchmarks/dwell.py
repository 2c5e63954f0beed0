"""Dwell-time planning: Ipopt (exact derivatives) against the paper's SLSQP and the LP bound.

For path lengths n = 50, 100, 200, 400 on a flat strip (about 11 n workpiece points, removal matrices from
the contact model at 12 N), the paper's problem (Eq. 5-7, uniform 80 um), solved by

* Ipopt on the CasADi NLP (best of 3 solves, each from the LP warm start),
* SLSQP with finite-difference gradients and SLSQP with analytic gradients (scaled; skipped at a size where
  the previous size's time, times 8 for the cubic growth, predicts over 10 minutes),
* HiGHS on the LP without acceleration limits: a lower bound on the objective.

    python benchmarks/dwell.py --json results/dwell.json
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, timed, write_json  # noqa: E402

from hubopt.paper.dwell import DwellPlanner  # noqa: E402
from hubopt.paper.strip import strip_case  # noqa: E402
from hubopt.params import ProcessParams  # noqa: E402

LIMIT_S = 600.0


def main() -> None:
    args = parser(__doc__, "results/dwell.json").parse_args()
    params = ProcessParams(force_n=12.0)
    sizes = [20, 40] if args.quick else [50, 100, 200, 400]
    rows = []
    last = {"slsqp_fd": 0.0, "slsqp_grad": 0.0}
    for n in sizes:
        case = strip_case(params, n, spacing_mm=1.0, half_width_mm=5.0)
        planner = DwellPlanner(case.w, params, "paper")
        ip, ip_s = timed(lambda: planner.solve(80.0), repeat=3)
        row = {"n": n, "m": int(case.w.shape[1]), "nnz": int(case.w.nnz), "ipopt_s": ip_s,
               "ipopt_iterations": ip.iterations, "ipopt_obj": ip.objective, "ipopt_status": ip.status,
               "ipopt_max_violation": ip.max_violation, "lp_bound": ip.lp_bound, "ipopt_gap_to_lp": ip.lp_gap}
        for key, grad in (("slsqp_fd", False), ("slsqp_grad", True)):
            if last[key] * 8 > LIMIT_S:
                row.update({f"{key}_s": None, f"{key}_obj": None, f"{key}_max_violation": None,
                            f"{key}_success": None,
                            f"{key}_skipped": f"predicted over {LIMIT_S:.0f} s ({last[key]:.0f} s at the "
                                              "previous size, times 8)"})
                continue
            sq = planner.solve_slsqp(80.0, gradients=grad)
            last[key] = sq.wall_s
            row.update({f"{key}_s": sq.wall_s, f"{key}_obj": sq.objective, f"{key}_max_violation": sq.max_violation,
                        f"{key}_success": sq.success, f"{key}_status": sq.status,
                        f"{key}_iterations": sq.iterations})
        if row["slsqp_fd_s"]:
            row["speedup_vs_slsqp_fd"] = row["slsqp_fd_s"] / ip_s
            feasible = row["slsqp_fd_max_violation"] <= 1e-6
            row["ipopt_at_least_as_good_as_slsqp_fd"] = (
                (ip.objective <= row["slsqp_fd_obj"] + 1e-6 * abs(row["slsqp_fd_obj"])) if feasible else None)
        print(json.dumps(row))
        rows.append(row)
    write_json(args.json, {"problem": "paper (Eq. 5-7), plane strip, 12 N, uniform 80 um", "sizes": rows})


if __name__ == "__main__":
    main()
