"""The paper's experiment 4.1 (Table 2) on the shipped half hub: segmentation and sequencing, no removal
model.  10 mm pass gap, feed in contact 10 mm/s, lifted moves 20 mm/s, landing 10 mm/s (MoveParams'
defaults), 10 mm lift height, tool starting 100 mm above the hub's centre.

Cases: A plain raster (straight passes, lifting at every window); B segmented (straight sweeps), plain
order (cells in index order, type 1); C segmented and sequenced; D C with arc sweeps.  Interval moves are
the moves between cells (or raster pieces) that lift, plus the first landing; moves between neighbouring
pass ends that stay on the face are made in contact and count as grinding.

    python benchmarks/table2.py --json results/table2.json
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402

from hubopt.geometry.face import select_face  # noqa: E402
from hubopt.geometry.hubgen import shipped_model_path  # noqa: E402
from hubopt.geometry.passes import SurfaceLifter, cell_ends, is_contact_move, layout_cells, raster, zigzag  # noqa: E402
from hubopt.geometry.segmentation import Arcs, Lines, segment  # noqa: E402
from hubopt.geometry.surface import load_surface  # noqa: E402
from hubopt.params import MoveParams  # noqa: E402
from hubopt.planning.sequencing import MoveModel, sequence  # noqa: E402

PAPER = {"A": {"regions": None, "lifts": 36, "interval_mm": 2694, "total_s": 763},
         "B": {"regions": 10, "lifts": 9, "interval_mm": 843, "total_s": 484},
         "C": {"regions": 10, "lifts": 7, "interval_mm": 660, "total_s": 412},
         "D": {"regions": 6, "lifts": 6, "interval_mm": 1188, "total_s": 384}}
GAP_MM = 10.0


def main() -> None:
    args = parser(__doc__, "results/table2.json").parse_args()
    moves = MoveParams(start_mm=(100.0, 0.0, 100.0))
    face = select_face(load_surface(shipped_model_path("half_hub5")))
    lifter = SurfaceLifter(face.mesh)
    grown = face.region.buffer(1e-3)
    model = MoveModel(moves, contact=lambda a, b: is_contact_move(a, b, grown, GAP_MM))
    feed = moves.contact_feed_mm_s
    cases = {}

    # A: the raster, pieces in zig-zag order.
    ras = raster(Lines(np.pi / 2), face.region, GAP_MM, lifter, 1.0)
    first_len, first_t = model.from_start(ras.pieces[0].start)
    contact_mm = sum(p.length_mm for p in ras.pieces)
    interval_mm, interval_s = float(first_len[0]), float(first_t[0])
    for a, b, lifted in zip(ras.pieces[:-1], ras.pieces[1:], ras.lifted):
        if lifted:
            interval_mm += float(MoveModel(moves).length(a.end, b.start)[0])
            interval_s += float(MoveModel(moves).time(a.end, b.start)[0])
        else:
            contact_mm += float(np.linalg.norm(b.start - a.end))
    cases["A"] = {"regions": None, "lifts": ras.lifts, "interval_mm": interval_mm, "interval_s": interval_s,
                  "grinding_s": contact_mm / feed, "total_s": contact_mm / feed + interval_s}

    for case, family, method in (("B", Lines(np.pi / 2), "plain"), ("C", Lines(np.pi / 2), "auto"),
                                 ("D", Arcs(), "auto")):
        seg = segment(face.region, family, 1.0)
        cells = layout_cells(seg, lifter, GAP_MM, 1.0)
        seq = sequence(cell_ends(cells), model, method, seed=0)
        paths = [zigzag(cells[c], int(seq.types[c])) for c in seq.order]
        contact_mm = sum(p.contact_length_mm for p in paths)
        lifted_mm = sum(m.length_mm for m in seq.moves if m.lifted)
        lifted_s = sum(m.time_s for m in seq.moves if m.lifted)
        contact_mm += sum(m.length_mm for m in seq.moves if not m.lifted)
        cases[case] = {"regions": len(seg.cells), "lifts": seq.lifts, "interval_mm": lifted_mm,
                       "interval_s": lifted_s, "grinding_s": contact_mm / feed, "total_s": contact_mm / feed + lifted_s,
                       "sequencing_method": seq.method, "sequencing_s": seq.solver_s}
    print(f"{'case':4s} {'regions':>8s} {'lifts':>6s} {'interval mm':>12s} {'grinding s':>11s} {'total s':>9s}"
          "   paper: regions lifts mm s")
    for k, v in cases.items():
        p = PAPER[k]
        print(f"{k:4s} {str(v['regions']):>8s} {v['lifts']:6d} {v['interval_mm']:12.0f} {v['grinding_s']:11.0f} "
              f"{v['total_s']:9.0f}   {p['regions']} {p['lifts']} {p['interval_mm']} {p['total_s']}")
    order_holds = {
        "A_far_above_B_and_C_in_lifts": cases["A"]["lifts"] > 2 * max(cases["B"]["lifts"], cases["C"]["lifts"]),
        "A_above_B_and_C_in_time": cases["A"]["total_s"] > max(cases["B"]["total_s"], cases["C"]["total_s"]),
        "C_below_B_in_interval_length": cases["C"]["interval_mm"] < cases["B"]["interval_mm"],
        "D_shortest_total_time": cases["D"]["total_s"] == min(c["total_s"] for c in cases.values()),
    }
    print(json.dumps(order_holds, indent=2))
    write_json(args.json, {"cases": cases, "paper": PAPER, "order_holds": order_holds,
                           "settings": {"gap_mm": GAP_MM, "force_n": 12.0, "moves": moves.to_dict()}})


if __name__ == "__main__":
    main()
