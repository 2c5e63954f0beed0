"""Contact and removal model: timings and the flat-plane figures at the paper's parameters.

    python benchmarks/contact.py --json results/contact.json
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, timed, write_json  # noqa: E402

from hubopt.model.contact import (
    DiscGrid,
    Plane,
    approach_function,
    element_gaps,
    element_points,
    element_weights,
    plane_frames,
    solve_contact,
    solve_h,
    tool_frames,
)
from hubopt.model.removal import footprint, removal_matrix  # noqa: E402
from hubopt.params import ProcessParams  # noqa: E402


def main() -> None:
    args = parser(__doc__, "results/contact.json").parse_args()
    params = ProcessParams(force_n=12.0)
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    fr = plane_frames(params)
    grid = DiscGrid()
    _, _, _, area = element_points(fr, params, grid)
    gaps = element_gaps(fr, plane, params, grid)
    W = element_weights(area, params)

    timings = {}
    h, timings["h_of_F_exact_s"] = timed(lambda: solve_h(12.0, gaps, W, params.beta), repeat=5)
    rf = approach_function(gaps, W, params.beta)
    _, timings["h_of_F_casadi_newton_s"] = timed(lambda: float(rf(h + 0.05, 12.0)), repeat=5)
    contact, timings["solve_contact_s"] = timed(lambda: solve_contact(fr, plane, params, grid), repeat=3)
    fp, timings["footprint_0.25mm_s"] = timed(lambda: footprint(contact, params, 0.25), repeat=2)
    fp_fine = footprint(contact, params, 0.1)

    n, m = (100, 1000) if args.quick else (300, 3000)
    xs = np.arange(n) * params.ds_mm
    frames = [tool_frames(np.array([x, 0, 0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), params)
              for x in xs]
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-10, n + 10, m), rng.uniform(-25, 25, m), np.zeros(m)])
    Wm, timings[f"removal_matrix_{n}x{m}_s"] = timed(
        lambda: removal_matrix(frames, np.full(n, contact.h_mm), pts, params), repeat=2)

    length, width = fp_fine.extent()
    w, R = params.tilt_rad, params.disc_radius_mm
    convergence = []
    for g in (DiscGrid(15, 90), DiscGrid(30, 180), DiscGrid(60, 360), DiscGrid(120, 720), DiscGrid(240, 1440)):
        c = solve_contact(fr, plane, params, g)
        convergence.append({"elements": g.rings * g.sectors, "h_mm": c.h_mm})
    ref = convergence[-1]["h_mm"]
    for row in convergence:
        row["rel_diff_to_finest"] = abs(row["h_mm"] - ref) / ref
    out = {
        "plane_12N": {
            "h_mm": contact.h_mm,
            "patch_width_mm": width,
            "patch_length_mm": length,
            "patch_width_analytic_mm": 2 * np.sqrt(R * R - (R - contact.h_mm / np.tan(w)) ** 2),
            "patch_length_analytic_mm": contact.h_mm / np.sin(w),
            "peak_pressure_mpa": float(contact.pressure_mpa.max()),
            "peak_depth_um_per_pass_10mm_s": float(fp_fine.pass_profile(10.0).max()),
            "contact_area_mm2": contact.contact_area_mm2,
        },
        "element_convergence": convergence,
        "removal_matrix": {"n": n, "m": m, "nnz": int(Wm.nnz), "density": Wm.nnz / (n * m)},
        "timings_s": timings,
    }
    print(json.dumps(out, indent=2))
    write_json(args.json, out)


if __name__ == "__main__":
    main()
