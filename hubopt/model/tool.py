"""The tool's solids and their clearance from the part: the pad (the process parameters' disc radius and
thickness), the backing plate on the pad's top and the spindle housing above it, coaxial with the disc.

In contact with approach h the tool has moved h along -z_d from its zero-force pose: the pad's top is then
H - h above the disc frame's origin (the pad's undeformed bottom), the plate spans [H - h, H - h + t_p] and the
housing the next ``housing_length_mm``.  The pad itself may be pressed into by the part (that is the contact;
past H it bottoms out, :func:`hubopt.motion.trajectory.drop_bottomed`); any part of the model inside the plate
or the housing, grown by ``clearance_mm``, is a collision.  Collisions are found with FCL (python-fcl): the
part as one bounding-volume hierarchy, the plate and the housing as cylinders.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import ProcessParams, _TomlMixin, spec
from .contact import Plane, approach_many, plane_frames, tool_axes


@dataclass(frozen=True)
class ToolShape(_TomlMixin):
    """The tool's solids above the pad (the ``[tool]`` table); the pad is the ``[process]`` disc."""

    TABLE = "tool"

    plate_radius_mm: float = spec(36.0, "mm", "radius of the backing plate the pad is glued on", lo=0.0,
                                  hi=2000.0)
    plate_thickness_mm: float = spec(8.0, "mm", "thickness of the backing plate", lo=0.0, hi=2000.0)
    housing_radius_mm: float = spec(40.0, "mm", "radius of the spindle housing, coaxial with the disc",
                                   lo=0.0, hi=2000.0)
    housing_length_mm: float = spec(200.0, "mm", "length of the spindle housing above the plate",
                                   lo=0.0, hi=2000.0)
    clearance_mm: float = spec(1.0, "mm", "least distance between the plate or housing and the part", lo=0.0,
                               lo_open=False)


class Clearance:
    """Collision tests of tool poses against the part (mm).

    part : trimesh.Trimesh of the whole part; tool : the solids; params : the process (disc, pad, force: the
    approach h on a plane sets how far the plate is lowered).
    """

    def __init__(self, part, tool: ToolShape, params: ProcessParams):
        import fcl
        self._fcl = fcl
        bvh = fcl.BVHModel()
        bvh.beginModel(len(part.vertices), len(part.faces))
        bvh.addSubModel(np.asarray(part.vertices, float), np.asarray(part.faces, np.int32))
        bvh.endModel()
        self._part = fcl.CollisionObject(bvh, fcl.Transform())
        c, H = tool.clearance_mm, params.pad_thickness_mm
        fr = plane_frames(params)
        self.h_mm = float(approach_many([fr], Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), params)[0])
        base = H - min(self.h_mm, H)                # the pad's top above the disc frame's origin
        plate_len = tool.plate_thickness_mm + c
        # (radius, length, offset of the centre along z_d from the disc centre) of the plate and the housing
        dims = [(tool.plate_radius_mm + c, plate_len, base - c + plate_len / 2),
                (tool.housing_radius_mm + c, tool.housing_length_mm,
                 base + tool.plate_thickness_mm + tool.housing_length_mm / 2)]
        self._solids = [(fcl.CollisionObject(fcl.Cylinder(r, ln), fcl.Transform()), off) for r, ln, off in dims]
        self._req = fcl.CollisionRequest()
        R = params.disc_radius_mm
        self.reach_mm = max(float(np.hypot(R + r, abs(off) + ln / 2)) for r, ln, off in dims)
        """The farthest [mm] any point of the plate or the housing (grown by the clearance) lies from the TCP:
        with the TCP more than this above the part's top, no pose of the tool meets the part."""

    def collides_frames(self, d_axes: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """(k,) bool: the plate or the housing meets the part, for disc frames d_axes (k, 3, 3) (columns x_d,
        y_d, z_d) with the disc centres (k, 3) [mm] of the zero-force poses."""
        fcl = self._fcl
        out = np.zeros(len(centres), bool)
        for k in range(len(centres)):
            R, z = d_axes[k], d_axes[k][:, 2]
            for obj, offset in self._solids:
                obj.setTransform(fcl.Transform(R, centres[k] + offset * z))
                if fcl.collide(obj, self._part, self._req, fcl.CollisionResult()):
                    out[k] = True
                    break
        return out

    def collides(self, contact: np.ndarray, normal: np.ndarray, feed: np.ndarray, params: ProcessParams
                 ) -> np.ndarray:
        """(k,) bool for contact poses: contact points, outward normals and feed directions (k, 3)
        (:func:`~hubopt.model.contact.tool_axes`)."""
        if len(contact) == 0:
            return np.zeros(0, bool)
        _, d_axes, centres = tool_axes(contact, normal, feed, params)
        return self.collides_frames(d_axes, centres)
