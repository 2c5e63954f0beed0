import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "01_contact_model.ipynb", [
("md", """# 01 · The disc-tool contact model

The tilted disc under a constant normal force (paper Eq. 1-3) and Preston removal (Eq. 4), with the
paper's Table 1 parameters. Units: mm, s, N, MPa, um."""),
("code", """import numpy as np
import matplotlib.pyplot as plt
from hubopt import ProcessParams
from hubopt.model.contact import DiscGrid, Plane, plane_frames, solve_contact
from hubopt.model.removal import footprint
from hubopt.io.plot import plot_contact
params = ProcessParams()
params"""),
("md", """## The frames {c} and {d}
{c} sits at the contact point with z_c along the surface normal and x_c along the feed; {d} is {c} turned by
the tilt about y_c, its origin at the centre of the disc's bottom face, x_d pointing at c."""),
("code", """fr = plane_frames(params)
print("x_c, y_c, z_c (columns):\\n", fr.c_axes.round(4))
print("x_d, y_d, z_d (columns):\\n", fr.d_axes.round(4))
print("disc centre o_d [mm]:", fr.disc_centre.round(3))
fig, ax = plt.subplots(figsize=(7, 3))
R, w = params.disc_radius_mm, params.tilt_rad
rim = np.array([fr.disc_centre + s * R * fr.d_axes[:, 0] for s in (-1, 1)])
ax.plot([-90, 20], [0, 0], "k-", lw=1, label="workpiece (plane)")
ax.plot(rim[:, 0], rim[:, 2], "b-", lw=3, label="disc bottom face")
pad = np.array([rim[0], rim[1], rim[1] + params.pad_thickness_mm * fr.axis, rim[0] + params.pad_thickness_mm * fr.axis])
ax.add_patch(plt.Polygon(pad[:, [0, 2]], closed=True, alpha=0.2, label="pad"))
ax.plot(*fr.contact[[0, 2]], "ro", label="contact point c")
ax.arrow(0, 0, 10, 0, head_width=1.5, color="r"); ax.text(11, -3, "feed x_c")
ax.set_aspect("equal"); ax.set_xlabel("x [mm]"); ax.set_ylabel("z [mm]"); ax.legend(loc="upper left")
ax.set_title(f"side view, tilt {np.degrees(w):.1f} deg")"""),
("md", """## Pressure, footprint and one-pass depth for 8 N and 12 N at 10 mm/s"""),
("code", """plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
profiles = {}
for F in (8.0, 12.0):
    c = solve_contact(fr, plane, params, DiscGrid(), force_n=F)
    fp = footprint(c, params, spacing_mm=0.25)
    L, W = fp.extent()
    profiles[F] = (fp.v_mm, fp.pass_profile(10.0))
    print(f"F = {F:4.1f} N: h = {c.h_mm:.4f} mm, patch {W:.1f} mm across x {L:.2f} mm along the feed, "
          f"peak pressure {c.pressure_mpa.max():.3f} MPa, peak depth {profiles[F][1].max():.1f} um per pass")
    plot_contact(c, fp, 10.0, title=f"plane, F = {F:g} N")"""),
("code", """fig, ax = plt.subplots(figsize=(7, 4))
for F, (v, d) in profiles.items():
    ax.plot(v, d, label=f"{F:g} N")
ax.set_xlabel("across the feed [mm]"); ax.set_ylabel("depth per pass at 10 mm/s [um]"); ax.legend(); ax.grid(alpha=.3)"""),
("md", """## Convergence in the number of disc elements N"""),
("code", """for g in (DiscGrid(15, 90), DiscGrid(30, 180), DiscGrid(60, 360), DiscGrid(120, 720)):
    c = solve_contact(fr, plane, params, g)
    print(f"N = {g.rings * g.sectors:6d}: h(12 N) = {c.h_mm:.5f} mm")"""),
])
