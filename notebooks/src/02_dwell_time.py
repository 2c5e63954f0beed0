import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "02_dwell_time.ipynb", [
("md", """# 02 · Dwell-time (feed-rate) planning

One path over a convex cylinder (radius 300 mm, the path running round it), the contact solved on the
surface at every path point, a wanted depth that varies along the path. The dwell NLP (CasADi + Ipopt, exact
derivatives) against the paper's SLSQP. Units: mm, s, um."""),
("code", """import numpy as np
import matplotlib.pyplot as plt
import trimesh
from hubopt import ProcessParams
from hubopt.model.contact import MeshSurface
from hubopt.model.removal import path_removal_matrix
from hubopt.paper.dwell import DwellPlanner
from hubopt.planning.limits import acceleration
params = ProcessParams(force_n=12.0)
Rc = 300.0
mesh = trimesh.creation.cylinder(radius=Rc, height=200.0, sections=1440)
mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # axis along y
mesh.apply_translation([0, 0, -Rc])                                                   # top line at z = 0
surface = MeshSurface(mesh)
# The path: n points spaced ds round the cylinder (angle phi), in the x-z plane.
n = 80
phi = (np.arange(n) - n / 2) * params.ds_mm / Rc
path = np.column_stack([Rc * np.sin(phi), np.zeros(n), Rc * np.cos(phi) - Rc])
normals = np.column_stack([np.sin(phi), np.zeros(n), np.cos(phi)])
# Workpiece points: a 0.5 mm grid on the surface over the middle of the band.
a = np.arange(phi[0] - 10 / Rc, phi[-1] + 2 / Rc, 0.5 / Rc)
y = np.arange(-3.0, 3.01, 0.5)
A, Y = np.meshgrid(a, y, indexing="ij")
points = np.column_stack([Rc * np.sin(A.ravel()), Y.ravel(), Rc * np.cos(A.ravel()) - Rc])
frames, h, w = path_removal_matrix(path, normals, surface, points, params)
print(f"{n} path points, {len(points)} workpiece points, removal matrix {w.shape}, {w.nnz} non-zeros, "
      f"h = {h.mean():.4f} mm (plane: 1.3976 mm)")"""),
("md", """## A wanted depth that varies along the path (60 to 100 um)"""),
("code", """s_points = A.ravel() * Rc
target = 80.0 + 20.0 * np.sin(2 * np.pi * s_points / 50.0)
# Count the depth error only where the path passes (the footprint lies behind the contact point).
inside = (s_points >= phi[0] * Rc) & (s_points <= phi[-1] * Rc)
planner = DwellPlanner(w, params, mode="target")
plan = planner.solve(target, weights=inside.astype(float))
print(plan.status, f"{plan.iterations} iterations, {plan.wall_s:.3f} s, violations", plan.violations)
s = phi * Rc   # arc length along the path [mm]
fig, ax = plt.subplots(1, 3, figsize=(15, 4))
ax[0].plot(s, plan.feed_mm_s); ax[0].set_xlabel("path [mm]"); ax[0].set_ylabel("feed [mm/s]"); ax[0].set_title("feed")
ax[1].plot(s, acceleration(plan.dwell_s, params.ds_mm)); ax[1].axhline(params.a_max_mm_s2, c="r", ls="--")
ax[1].axhline(-params.a_max_mm_s2, c="r", ls="--"); ax[1].set_xlabel("path [mm]"); ax[1].set_ylabel("acceleration [mm/s^2]")
centre = np.abs(Y.ravel()) < 1e-9
ax[2].plot(s_points[centre], target[centre], "k--", label="wanted")
ax[2].plot(s_points[centre], target[centre] + params.max_over_um, "r:", label="wanted + over-grind")
ax[2].plot(s_points[centre], plan.depth_um[centre], label="achieved (centre line)")
ax[2].axvspan(s[0], s[-1], color="g", alpha=0.07, label="path span")
ax[2].set_xlabel("path [mm]"); ax[2].set_ylabel("depth [um]"); ax[2].legend()
for a_ in ax: a_.grid(alpha=.3)"""),
("md", """## Ipopt against the paper's SLSQP (paper objective, uniform 80 um)"""),
("code", """paper = DwellPlanner(w, params, mode="paper")
ip = paper.solve(80.0)
rows = [("ipopt", ip.wall_s, ip.objective, ip.max_violation, ip.success)]
for grad in (False, True):
    sq = paper.solve_slsqp(80.0, gradients=grad)
    rows.append((sq.method, sq.wall_s, sq.objective, sq.max_violation, sq.success))
print(f"LP bound (no acceleration limit): {ip.lp_bound:.2f} um, Ipopt gap {ip.lp_gap:.2e}")
for r in rows:
    print(f"{r[0]:11s} {r[1]:8.3f} s   objective {r[2]:12.2f}   max violation {r[3]:.1e}   success {r[4]}")"""),
])
