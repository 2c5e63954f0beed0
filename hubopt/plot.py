"""Figures (matplotlib, Agg): kept out of the core modules; every function returns its Figure."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .contact import Contact  # noqa: E402
from .removal import Footprint  # noqa: E402


def plot_contact(contact: Contact, footprint: Footprint, feed_mm_s: float = 10.0, title: str = ""):
    """Pressure over the disc, the footprint on the workpiece and the cross-feed depth of one pass."""
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    x = contact.rho_mm * np.cos(contact.theta_rad)
    y = contact.rho_mm * np.sin(contact.theta_rad)
    sc = ax[0].scatter(x, y, c=contact.pressure_mpa, s=2, cmap="viridis")
    ax[0].set_aspect("equal")
    ax[0].set_title(f"pressure on the disc, h = {contact.h_mm:.3f} mm")
    ax[0].set_xlabel("x_d [mm] (towards c)")
    ax[0].set_ylabel("y_d [mm]")
    fig.colorbar(sc, ax=ax[0], label="p [MPa]")
    mask = footprint.rate_um_s.any(axis=1)
    u = footprint.u_mm[mask]
    im = ax[1].pcolormesh(footprint.v_mm, u, footprint.rate_um_s[mask], shading="auto", cmap="magma")
    ax[1].set_aspect("equal")
    ax[1].set_title("footprint (depth rate)")
    ax[1].set_xlabel("across feed y_c [mm]")
    ax[1].set_ylabel("along feed x_c [mm]")
    fig.colorbar(im, ax=ax[1], label="rate [um/s]")
    prof = footprint.pass_profile(feed_mm_s)
    ax[2].plot(footprint.v_mm, prof)
    ax[2].set_title(f"depth of one pass at {feed_mm_s:g} mm/s, F = {contact.force_n:.3g} N")
    ax[2].set_xlabel("across feed [mm]")
    ax[2].set_ylabel("depth [um]")
    ax[2].grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
