"""Shared fixtures: the paper's parameters, a flat patch, cylinder patches."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hubopt.contact import Plane, plane_frames
from hubopt.params import ProcessParams


@pytest.fixture(scope="session")
def params() -> ProcessParams:
    return ProcessParams()


@pytest.fixture(scope="session")
def plane() -> Plane:
    return Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))


@pytest.fixture(scope="session")
def frames(params):
    return plane_frames(params)


def cylinder_mesh(radius: float, convex: bool, axis: str = "x", sections: int = 2048) -> trimesh.Trimesh:
    """A cylinder of ``radius`` [mm] whose top (convex) or bottom (concave) line touches z = 0 at the origin."""
    m = trimesh.creation.cylinder(radius=radius, height=400.0, sections=sections)
    # trimesh's cylinder is along z; turn its axis to x or y.
    if axis == "x":
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    else:
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    m.apply_translation([0.0, 0.0, -radius if convex else radius])
    return m


@pytest.fixture(scope="session")
def half_face():
    """The shipped half hub's front face (the paper's experiment piece)."""
    from hubopt.face import select_face
    from hubopt.hubgen import shipped_model_path
    from hubopt.surface import load_surface
    return select_face(load_surface(shipped_model_path("half_hub5")))
