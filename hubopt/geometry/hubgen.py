"""A parametric car-wheel (hub) generator: rim flange, dished front face, spokes and windows, bore, lug holes.

Millimetres, wheel axis along z, front face towards +z.  The solid is a revolved profile (a dished face of
constant thickness and a rim flange with a lip) from which the windows between the spokes, the centre bore
and the lug holes are cut with manifold3d booleans, so the result is watertight.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from shapely.geometry import Point, Polygon, box

from ..errors import InputError
from ..params import _TomlMixin, spec


@dataclass(frozen=True)
class HubSpec(_TomlMixin):
    """The parameters of a generated hub [mm, rad]."""

    TABLE = "hub"

    outer_radius_mm: float = spec(215.0, "mm", "outer radius of the rim flange", lo=0.0)
    flange_width_mm: float = spec(30.0, "mm", "radial width of the rim flange", lo=0.0)
    lip_height_mm: float = spec(0.0, "mm", "height of a lip at the flange's outer edge (0: flat)", lo=0.0,
                                lo_open=False)
    hub_radius_mm: float = spec(85.0, "mm", "radius of the flat centre (hub pad)", lo=0.0)
    bore_radius_mm: float = spec(32.0, "mm", "radius of the centre bore", lo=0.0)
    dish_depth_mm: float = spec(22.0, "mm", "drop of the front face from hub pad to flange", lo=0.0,
                                lo_open=False)
    thickness_mm: float = spec(16.0, "mm", "thickness of the face", lo=0.0)
    spokes: int = spec(5, "1", "number of spokes (twin spokes count as one pair)", lo=1, hi=40, lo_open=False)
    spoke_width_mm: float = spec(34.0, "mm", "width of a spoke (or of each twin)", lo=0.0)
    twin_gap_mm: float = spec(0.0, "mm", "gap between the two spokes of a twin pair (0: single spokes)",
                              lo=0.0, lo_open=False)
    window_inner_mm: float = spec(100.0, "mm", "inner radius of the windows", lo=0.0)
    window_outer_mm: float = spec(172.0, "mm", "outer radius of the windows", lo=0.0)
    window_corner_mm: float = spec(8.0, "mm", "corner radius of the windows", lo=0.0, lo_open=False)
    sweep_rad: float = spec(0.0, "rad", "turn of a spoke from window_inner to window_outer (curved spokes)")
    lug_holes: int = spec(5, "1", "number of lug holes", lo=0, hi=12, lo_open=False)
    lug_radius_mm: float = spec(7.0, "mm", "radius of a lug hole", lo=0.0)
    lug_circle_mm: float = spec(57.0, "mm", "radius of the lug-hole circle (half the PCD)", lo=0.0)
    sections: int = spec(256, "1", "facets round the axis", lo=16, hi=4096, lo_open=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (self.bore_radius_mm < self.lug_circle_mm - self.lug_radius_mm
                and self.lug_circle_mm + self.lug_radius_mm < self.hub_radius_mm
                and self.hub_radius_mm <= self.window_inner_mm < self.window_outer_mm
                < self.outer_radius_mm - self.flange_width_mm):
            raise InputError("HubSpec radii must satisfy bore < lug circle -/+ lug radius < hub pad <= window "
                             "inner < window outer < outer radius - flange width")


def face_height(spec_: HubSpec, r: np.ndarray) -> np.ndarray:
    """Height z [mm] of the front face at radius r [mm] (the dish: a smooth drop from hub pad to flange)."""
    r = np.asarray(r, float)
    r0, r1 = spec_.hub_radius_mm, spec_.outer_radius_mm - spec_.flange_width_mm
    s = np.clip((r - r0) / (r1 - r0), 0.0, 1.0)
    return spec_.dish_depth_mm * (1.0 - (3 * s * s - 2 * s ** 3))


def _profile(spec_: HubSpec) -> np.ndarray:
    """(r, z) profile of the revolved solid [mm]: from the axis along the front face outwards, over the lip,
    down the rim barrel and back along the face's underside to the axis."""
    r_flange = spec_.outer_radius_mm - spec_.flange_width_mm
    t = spec_.thickness_mm
    rs = np.linspace(0.0, r_flange, 80)
    top = np.column_stack([rs, face_height(spec_, rs)])
    lip = spec_.outer_radius_mm - 8.0
    flange = np.array([(lip, 0.0), (lip + 3.0, spec_.lip_height_mm), (spec_.outer_radius_mm, spec_.lip_height_mm),
                       (spec_.outer_radius_mm, -t - 40.0), (r_flange + 6.0, -t - 40.0), (r_flange + 6.0, -t)])
    bottom = np.column_stack([rs[::-1], face_height(spec_, rs[::-1]) - t])
    return np.vstack([top, flange, bottom])


def spoke_angles(spec_: HubSpec) -> np.ndarray:
    """Angles [rad] of the spoke centre lines at the window's inner radius (twins: both of each pair)."""
    base = np.arange(spec_.spokes) * 2 * np.pi / spec_.spokes + np.pi / 2
    if spec_.twin_gap_mm <= 0:
        return base
    half = (spec_.twin_gap_mm + spec_.spoke_width_mm) / 2 / ((spec_.window_inner_mm + spec_.window_outer_mm) / 2)
    return np.sort(np.concatenate([base - half, base + half]))


def window_polygons(spec_: HubSpec) -> list[Polygon]:
    """The windows between neighbouring spokes, as 2-D polygons [mm]."""
    r_in, r_out = spec_.window_inner_mm, spec_.window_outer_mm
    ring = Point(0, 0).buffer(r_out, 512).difference(Point(0, 0).buffer(r_in, 512))
    rs = np.linspace(r_in - 5.0, r_out + 5.0, 60)
    spokes = []
    for a in spoke_angles(spec_):
        th = a + spec_.sweep_rad * (rs - r_in) / (r_out - r_in)
        centre = np.column_stack([rs * np.cos(th), rs * np.sin(th)])
        spokes.append(shapely.LineString(centre).buffer(spec_.spoke_width_mm / 2, cap_style="flat"))
    windows = ring.difference(shapely.union_all(spokes))
    c = spec_.window_corner_mm
    parts = list(getattr(windows, "geoms", [windows]))
    out = []
    for w in parts:
        if c > 0:
            w = w.buffer(-c, 64).buffer(c, 64)
        if w.area > 1.0:
            out.extend(getattr(w, "geoms", [w]))
    return out


def build_hub(spec_: HubSpec, half: bool = False) -> trimesh.Trimesh:
    """The watertight hub mesh [mm]; ``half`` keeps the half with x >= 0 (the paper's experiments)."""
    solid = trimesh.creation.revolve(_profile(spec_), sections=spec_.sections)
    if solid.volume < 0:
        solid.invert()
    cutters = []
    z0 = -spec_.thickness_mm - 100.0
    height = spec_.dish_depth_mm + spec_.thickness_mm + 200.0
    for w in window_polygons(spec_):
        shift = trimesh.transformations.translation_matrix([0, 0, z0])
        cutters.append(trimesh.creation.extrude_polygon(w, height, transform=shift))
    cutters.append(trimesh.creation.cylinder(radius=spec_.bore_radius_mm, height=2 * height, sections=128))
    for k in range(spec_.lug_holes):
        a = 2 * np.pi * k / spec_.lug_holes + np.pi / 2
        cyl = trimesh.creation.cylinder(radius=spec_.lug_radius_mm, height=2 * height, sections=48)
        cyl.apply_translation([spec_.lug_circle_mm * np.cos(a), spec_.lug_circle_mm * np.sin(a), 0.0])
        cutters.append(cyl)
    mesh = trimesh.boolean.difference([solid] + cutters, engine="manifold")
    if half:
        R = spec_.outer_radius_mm + 10
        keep = trimesh.creation.box(bounds=[[0.0, -R, z0 - 10], [R, R, height]])
        mesh = trimesh.boolean.intersection([mesh, keep], engine="manifold")
    return mesh


# The shipped models: name -> (spec, half).
MODELS: dict[str, tuple[HubSpec, bool]] = {
    "hub5": (HubSpec(), False),
    "hub6_swept": (HubSpec(spokes=6, spoke_width_mm=30.0, sweep_rad=0.45, lug_holes=6), False),
    "hub10_twin": (HubSpec(spokes=5, spoke_width_mm=18.0, twin_gap_mm=26.0, window_corner_mm=5.0), False),
    "half_hub5": (HubSpec(), True),
}
DEFAULT_MODEL = "hub5"


def front_region_exact(spec_: HubSpec, half: bool = False) -> shapely.Geometry:
    """The 2-D projection of the whole front face of a generated hub (for checks) [mm]."""
    disc = Point(0, 0).buffer(spec_.outer_radius_mm, 512)
    holes = [Point(0, 0).buffer(spec_.bore_radius_mm, 128)] + window_polygons(spec_)
    for k in range(spec_.lug_holes):
        a = 2 * np.pi * k / spec_.lug_holes + np.pi / 2
        centre = Point(spec_.lug_circle_mm * np.cos(a), spec_.lug_circle_mm * np.sin(a))
        holes.append(centre.buffer(spec_.lug_radius_mm, 48))
    region = disc.difference(shapely.union_all(holes))
    if half:
        region = region.intersection(box(0, -spec_.outer_radius_mm - 1, spec_.outer_radius_mm + 1,
                                         spec_.outer_radius_mm + 1))
    return region


def shipped_model_path(name: str = DEFAULT_MODEL):
    """Path of a shipped model file in the repository's ``models/`` folder."""
    from pathlib import Path
    if name not in MODELS:
        raise InputError(f"unknown shipped model {name!r}; shipped: {sorted(MODELS)}")
    return Path(__file__).resolve().parents[2] / "models" / f"{name}.ply"
