import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "05_spacing.ipynb", [
("md", """# 05 · Path spacing: greedy against global

Three arc paths over two neighbouring spokes of the default hub (the paper's experiment 4.2, at a reduced
grid for speed): 8 N, wanted 80 um, at most 100 um. The paper's greedy (a derivative-free search over each new
gap, the new path's dwell planned inside), the exact-gradient greedy (gap and dwell in one Ipopt NLP) and the
global NLP (all gaps and dwells at once, exact first and second derivatives, started from the greedy plan)."""),
("code", """import numpy as np
import shapely
from hubopt.params import ProcessParams
from hubopt.model.contact import Plane, plane_frames, solve_contact
from hubopt.model.removal import footprint
from hubopt.planning.profiles import cross_profile
from hubopt.geometry.segmentation import Arcs
from hubopt.planning.spacing import Run, SpacingModel, plan_greedy, plan_global
from hubopt.geometry.hubgen import MODELS, shipped_model_path, spoke_angles
from hubopt.geometry.surface import load_surface
from hubopt.geometry.face import select_face
from hubopt.io.plot import plot_depth_maps
params = ProcessParams(force_n=8.0, target_depth_um=80.0, max_over_um=20.0)
contact = solve_contact(plane_frames(params), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), params)
profile = cross_profile(footprint(contact, params, 0.25))
face = select_face(load_surface(shipped_model_path("hub5")))
spec = MODELS["hub5"][0]
a = spoke_angles(spec)[:2]
t = np.arange(a[0] - 0.2, a[1] + 0.2 + 1e-9, 4.0 / 136)       # 4 mm stations at r = 136 mm
phi = np.arange(100.0, 171.0 + 1e-9, 2.0)                      # 2 mm rows, inside the window band
T, PH = np.meshgrid(t, phi, indexing="ij")
area = shapely.contains_xy(face.region, PH * np.cos(T), PH * np.sin(T))   # the spokes, not the window
run = Run(Arcs(), t, phi, np.full(T.shape, 80.0), np.zeros(T.shape), 112.0, 3, (4.0, 40.0), area)
model = SpacingModel(run, profile, params)"""),
("code", """paper = plan_greedy(model, "paper")
grad = plan_greedy(model, "gradient")
glob = plan_global(model, grad)
for p in (paper, grad, glob):
    s = p.stats
    print(f"{p.method:13s} gaps {np.round(p.gaps_mm, 2)} mm  MR {s.mr_um:5.2f} um  RMS {s.rms_um:5.2f} um  "
          f"within tol {100 * s.within_tol:5.1f} %  over {s.max_over_um:.2f} um  grinding {s.time_s:6.1f} s  "
          f"wall {p.wall_s:6.2f} s")
plot_depth_maps(run, [paper, grad, glob], ["paper greedy", "exact-gradient greedy", "global"])"""),
("md", """## Feed along each path of the global plan"""),
("code", """import matplotlib.pyplot as plt
fig, ax = plt.subplots(figsize=(8, 4))
for L, f in zip(glob.levels_mm, glob.feed_mm_s):
    ax.plot(np.degrees(t), f, label=f"r = {L:.1f} mm")
ax.set_xlabel("angle [deg]"); ax.set_ylabel("feed [mm/s]"); ax.legend(); ax.grid(alpha=.3)"""),
])
