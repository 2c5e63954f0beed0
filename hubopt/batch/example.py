"""A small study to try a batch with (:func:`write_example`): an annular plate, 40-90 mm, with coarse planning
and verification settings, so that each plan takes seconds; the notebook, the batch benchmark and the tests
use it."""
from __future__ import annotations

from pathlib import Path

SMALL_CONFIG = """[config.face]
part = "any"
[config.plan]
r_mm = 2.0
station_mm = 12.0
row_mm = 3.0
sim_spacing_mm = 2.5
sim_step_mm = 1.0
tighten_rounds = 0
refine = "off"
spacing = "greedy"
pass_gap_mm = 30.0
[config.verify]
elements = 200
spacing_mm = 3.0
edge_spacing_mm = 2.0
sub_mm = 1.0
step_mm = 4.0
[config.cell]
rotation = "fixed"
"""
"""The manifest's [config] of the small study: coarse grids, the greedy spacing, no feed refinement, a coarse
verifier, the wheel's rotation fixed."""


def write_plate(path: str | Path, r_in_mm: float = 40.0, r_out_mm: float = 90.0) -> Path:
    """An annular plate 10 mm thick, its face at z = 0 (STL, mm)."""
    import trimesh
    m = trimesh.creation.annulus(r_min=r_in_mm, r_max=r_out_mm, height=10.0, sections=256)
    m.apply_translation([0.0, 0.0, -5.0])
    path = Path(path)
    m.export(path)
    return path


def write_example(folder: str | Path, forces_n=(10.0, 12.0, 14.0, 16.0)) -> Path:
    """Write ``plate.stl`` and ``study.toml`` (the plate planned at each force of ``forces_n`` [N]) into
    ``folder``; return the manifest's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_plate(folder / "plate.stl")
    values = ", ".join(f"{float(f):g}" for f in forces_n)
    path = folder / "study.toml"
    path.write_text(f'[[models]]\npath = "plate.stl"\naxis = "z"\n\n{SMALL_CONFIG}\n[study]\n'
                    f'"process.force_n" = [{values}]\n')
    return path
