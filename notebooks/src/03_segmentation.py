import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "03_segmentation.ipynb", [
("md", """# 03 · Hub models and sweep-line segmentation

Load a shipped hub, select its front face, project it on the wheel plane and cut it into sub-regions with
straight and arc sweeps (paper section 1, Fig. 4). Units: mm."""),
("code", """import numpy as np
import matplotlib.pyplot as plt
from hubopt.geometry.hubgen import MODELS, shipped_model_path
from hubopt.geometry.surface import load_surface
from hubopt.geometry.face import select_face, FaceRule
from hubopt.geometry.segmentation import segment, Lines, Arcs, LevelSet
from hubopt.geometry.passes import SurfaceLifter, cell_passes, evenly_spaced_levels, zigzag, count_lifts, raster
from hubopt.io.plot import plot_segmentation
print("shipped models:", list(MODELS))
surface = load_surface(shipped_model_path("half_hub5"))
face = select_face(surface, FaceRule(cone_deg=40))
print(f"{len(surface.mesh.faces)} triangles, watertight: {surface.watertight}; front face {len(face.faces)} "
      f"triangles, projected area {face.area_mm2:.0f} mm^2")"""),
("md", """## Straight lines against arcs about the axis (r = 1 mm sweeps, 10 mm pass gap)"""),
("code", """lifter = SurfaceLifter(face.mesh)
fig, axes = plt.subplots(1, 3, figsize=(18, 7))
for ax, family in zip(axes[:2], (Lines(np.pi / 2), Arcs())):
    seg = segment(face.region, family, 1.0)
    paths = [zigzag(cell_passes(seg, c, evenly_spaced_levels(seg, c, 10.0), lifter, 1.0), 1) for c in seg.cells]
    lifts = [(p.end, q.start) for p, q in zip(paths[:-1], paths[1:])]
    plot_segmentation(seg, paths, lifts, ax=ax,
                      title=f"{family.name}: {len(seg.cells)} sub-regions, {count_lifts(paths, face.region, 10.0)} lifts")
ras = raster(Lines(np.pi / 2), face.region, 10.0, lifter, 1.0)
plot_segmentation(segment(face.region, Lines(np.pi / 2), 1000.0), [ras.pieces],
                  [(a.end, b.start) for a, b, l in zip(ras.pieces[:-1], ras.pieces[1:], ras.lifted) if l], ax=axes[2],
                  title=f"plain raster (case A): {ras.lifts} lifts")"""),
("md", """## A user sweep family: level sets of any distance-like function
Here: distance to a point off the axis, so the sweep curves are circles about (0, -60)."""),
("code", """user = LevelSet(lambda x, y: np.hypot(x, y + 60.0), grid_mm=1.0)
seg = segment(face.region, user, 2.0)
plot_segmentation(seg, title=f"user level sets: {len(seg.cells)} sub-regions")"""),
])
