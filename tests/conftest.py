"""Shared fixtures: the paper's parameters, a plane and its frames, the half hub's face, and one small hub
planned and simulated once for every test that reads a whole plan."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hubopt.geometry.hubgen import build_hub
from hubopt.geometry.surface import surface_from_mesh
from hubopt.model.contact import Plane, plane_frames
from hubopt.params import ProcessParams
from hubopt.pipeline.plan import plan_hub, simulate_plan

from .helpers import FAST, SMALL

GROUPS = {"planned": "planned", "depth_map": "planned", "plan_data": "planned", "reworked": "reworked",
          "ground": "ground", "deep_planned": "deep_planned"}
"""The fixtures that plan a part, by the group of the tests that read them."""


def pytest_collection_modifyitems(config, items):
    """The tests that read one planned part (the shared small hub, a module's plan) form one group: with
    pytest-xdist's ``--dist loadgroup`` (``make test``) they run on one worker, so the part is planned once."""
    for item in items:
        groups = sorted({GROUPS[f] for f in getattr(item, "fixturenames", ()) if f in GROUPS})
        if groups:
            item.add_marker(pytest.mark.xdist_group(groups[0]))


@pytest.fixture(scope="session")
def params() -> ProcessParams:
    return ProcessParams()


@pytest.fixture(scope="session")
def plane() -> Plane:
    return Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))


@pytest.fixture(scope="session")
def frames(params):
    return plane_frames(params)


@pytest.fixture(scope="session")
def half_face():
    """The shipped half hub's front face (the paper's experiment piece)."""
    from hubopt.geometry.face import select_face
    from hubopt.geometry.hubgen import shipped_model_path
    from hubopt.geometry.surface import load_surface
    return select_face(load_surface(shipped_model_path("half_hub5")))


@pytest.fixture(scope="session")
def small_hub() -> trimesh.Trimesh:
    return build_hub(SMALL)


@pytest.fixture(scope="session")
def planned(small_hub):
    """The small hub planned with the verify-and-tighten rounds."""
    import dataclasses
    return plan_hub(surface=surface_from_mesh(small_hub, "small_hub"),
                    config=dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, tighten_rounds=3)))


@pytest.fixture(scope="session")
def depth_map(planned):
    return simulate_plan(planned)
