"""Segmentation of the default hub's face: wall time and number of sub-regions, lines and arcs, r = 1 and
0.25 mm (best of 3).  Face selection and projection are timed separately (done once per model).

    python benchmarks/segmentation.py --json results/segmentation.json
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, timed, write_json  # noqa: E402

from hubopt.geometry.face import select_face  # noqa: E402
from hubopt.geometry.hubgen import DEFAULT_MODEL, MODELS, shipped_model_path  # noqa: E402
from hubopt.geometry.segmentation import Arcs, Lines, segment  # noqa: E402
from hubopt.geometry.surface import load_surface  # noqa: E402


def main() -> None:
    args = parser(__doc__, "results/segmentation.json").parse_args()
    models = [DEFAULT_MODEL] if args.quick else [DEFAULT_MODEL] + [m for m in MODELS if m != DEFAULT_MODEL]
    runs, faces = [], {}
    for model in models:
        surface = load_surface(shipped_model_path(model))
        face, face_s = timed(lambda: select_face(surface))
        faces[model] = {"face_select_and_project_s": face_s, "triangles": int(len(face.faces)),
                        "area_mm2": face.region.area}
        for r in ((1.0,) if args.quick else (1.0, 0.25)):
            for name, family in (("lines", Lines(np.pi / 2)), ("arcs", Arcs())):
                seg, wall = timed(lambda: segment(face.region, family, r), repeat=1 if args.quick else 3)
                row = {"model": model, "sweep": name, "r_mm": r, "wall_s": wall, "cells": len(seg.cells),
                       "curves": len(seg.levels), "segments": len(seg.segments)}
                print(json.dumps(row))
                runs.append(row)
    write_json(args.json, {"runs": runs, "faces": faces, "target": "under 1 s at r = 1 mm"})


if __name__ == "__main__":
    main()
