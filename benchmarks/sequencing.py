"""Sequencing: the heuristic against the paper's GA + TSP, both against the exact optimum.

100 random instances each of 8 and 12 cells, and the shipped hubs (arcs and lines, 10 mm pass gap): gap
to the exact optimum (where the exact DP runs, n <= 16) and wall time.  Targets: heuristic within 1 % of
the optimum on at least 95 % of instances and at least 10 times faster than GA+TSP.

    python benchmarks/sequencing.py --json results/sequencing.json
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402

from hubopt.geometry.face import select_face  # noqa: E402
from hubopt.geometry.hubgen import MODELS, shipped_model_path  # noqa: E402
from hubopt.geometry.passes import SurfaceLifter, cell_ends, layout_cells  # noqa: E402
from hubopt.geometry.segmentation import Arcs, Lines, segment  # noqa: E402
from hubopt.geometry.surface import load_surface  # noqa: E402
from hubopt.params import MoveParams  # noqa: E402
from hubopt.planning.sequencing import EXACT_MAX, MoveModel, random_ends, sequence  # noqa: E402


def compare(ends: np.ndarray, model: MoveModel, seed: int) -> dict:
    n = len(ends)
    ex = sequence(ends, model, "exact") if n <= EXACT_MAX else None
    h = sequence(ends, model, "heuristic", seed=seed)
    g = sequence(ends, model, "ga_tsp", seed=seed)
    row = {"n": n, "heuristic_s": h.solver_s, "ga_tsp_s": g.solver_s, "heuristic_interval_s": h.interval_s,
           "ga_tsp_interval_s": g.interval_s}
    if ex is not None:
        row.update({"exact_s": ex.solver_s, "exact_interval_s": ex.interval_s,
                    "heuristic_gap": h.interval_s / ex.interval_s - 1, "ga_tsp_gap": g.interval_s / ex.interval_s - 1})
    return row


def summary(rows: list[dict]) -> dict:
    hg = np.array([r["heuristic_gap"] for r in rows if "heuristic_gap" in r])
    gg = np.array([r["ga_tsp_gap"] for r in rows if "ga_tsp_gap" in r])
    th = np.array([r["heuristic_s"] for r in rows])
    tg = np.array([r["ga_tsp_s"] for r in rows])
    return {"instances": len(rows), "heuristic_within_1pct": float(np.mean(hg <= 0.01)) if hg.size else None,
            "heuristic_gap_mean": float(hg.mean()) if hg.size else None,
            "heuristic_gap_max": float(hg.max()) if hg.size else None,
            "ga_tsp_within_1pct": float(np.mean(gg <= 0.01)) if gg.size else None,
            "ga_tsp_gap_mean": float(gg.mean()) if gg.size else None,
            "heuristic_s_total": float(th.sum()), "ga_tsp_s_total": float(tg.sum()),
            "speedup_heuristic_vs_ga_tsp": float(tg.sum() / th.sum())}


def main() -> None:
    args = parser(__doc__, "results/sequencing.json").parse_args()
    model = MoveModel(MoveParams())
    count = 5 if args.quick else 100
    out = {"random": {}, "hubs": []}
    for n in (8, 12):
        rows = [compare(random_ends(n, seed), model, seed) for seed in range(count)]
        out["random"][str(n)] = {"summary": summary(rows), "rows": rows}
        print(n, json.dumps(out["random"][str(n)]["summary"]))
    models = ["half_hub5"] if args.quick else list(MODELS)
    for name in models:
        face = select_face(load_surface(shipped_model_path(name)))
        lifter = SurfaceLifter(face.mesh)
        for fam_name, fam in (("arcs", Arcs()), ("lines", Lines(np.pi / 2))):
            seg = segment(face.region, fam, 1.0)
            ends = cell_ends(layout_cells(seg, lifter, 10.0, 1.0))
            row = {"model": name, "sweep": fam_name, **compare(ends, model, 0)}
            print(json.dumps(row))
            out["hubs"].append(row)
    write_json(args.json, out)


if __name__ == "__main__":
    main()
