import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "04_sequencing.ipynb", [
("md", """# 04 · Interval-movement planning: path types and sub-region order

Each sub-region's zig-zag can start at one of four corners (paper Fig. 2); the sub-regions can be visited in
any order. We choose both so that the tool's lifted moves take the least time (paper section 3).
Speeds: 10 mm/s in contact, 20 mm/s lifted, 10 mm/s landing (the paper's experiment 4.1)."""),
("code", """import numpy as np
import matplotlib.pyplot as plt
from hubopt.geometry.hubgen import shipped_model_path
from hubopt.geometry.surface import load_surface
from hubopt.geometry.face import select_face
from hubopt.geometry.segmentation import segment, Arcs, Lines
from hubopt.geometry.passes import SurfaceLifter, layout_cells, cell_ends, zigzag, is_contact_move
from hubopt.params import MoveParams
from hubopt.planning.sequencing import MoveModel, sequence, random_ends
from hubopt.io.plot import plot_segmentation
face = select_face(load_surface(shipped_model_path("half_hub5")))
lifter = SurfaceLifter(face.mesh)
grown = face.region.buffer(1e-3)
model = MoveModel(MoveParams(start_mm=(100.0, 0.0, 100.0)), contact=lambda a, b: is_contact_move(a, b, grown, 10.0))"""),
("md", """## Plain order against sequenced (arc sweeps, 10 mm pass gap)"""),
("code", """seg = segment(face.region, Arcs(), 1.0)
cells = layout_cells(seg, lifter, 10.0, 1.0)
ends = cell_ends(cells)
fig, axes = plt.subplots(1, 2, figsize=(14, 7))
for ax, method in zip(axes, ("plain", "exact")):
    s = sequence(ends, model, method)
    paths = [zigzag(cells[c], int(s.types[c])) for c in s.order]
    lifts = [(m.a, m.b) for m in s.moves[1:] if m.lifted]
    plot_segmentation(seg, paths, lifts, ax=ax,
                      title=f"{method}: {s.lifts} lifts, interval {s.interval_mm:.0f} mm / {s.interval_s:.0f} s")
    print(f"{method:9s} order {s.order.tolist()} types {s.types.tolist()} ({s.solver_s:.3f} s)")"""),
("md", """## The methods on random instances: gap to the exact optimum and time"""),
("code", """rows = []
for seed in range(5):
    e = random_ends(10, seed)
    ex = sequence(e, model=MoveModel(), method="exact")
    for method in ("heuristic", "ga_tsp", "plain"):
        s = sequence(e, model=MoveModel(), method=method, seed=seed)
        rows.append((seed, method, s.interval_s / ex.interval_s - 1, s.solver_s))
for seed, method, gap, t in rows:
    print(f"instance {seed}  {method:9s}  gap to optimum {100 * gap:6.2f} %   {t:7.3f} s")"""),
])
