"""The robot cell: the arms hubopt knows (their kinematics, joint limits and joint speed limits), the cell's
parameters (the ``[cell]`` table: which arm, where the wheel sits, the tool on the flange) and the tool's data
derived from the tool's dimensions.

The ABB arms are ortho-parallel arms with a spherical wrist, described by the seven OPW parameters of
Brandstötter, Angerer and Hofbaur (2014) and solved in closed form by ``py-opw-kinematics``; the numbers are
those of their published Denavit-Hartenberg data, joint ranges and axis speeds as collected in ARTE, A Robotics
Toolbox for Education (``robots/ABB/<arm>/parameters.m``), from ABB's product specifications.  The Universal
Robots arms are given by the DH lengths Universal Robots publishes and solved in closed form by
:mod:`hubopt.cell.ur`.  Both give eight branches per pose.  Check the numbers against the data sheet of the
arm in your cell.

Frames: the robot's base frame (mm); the wheel frame (:mod:`hubopt.geometry.frame`: axis z, towards the face)
sits at ``wheel_position_mm`` in it, its axis along the base's z, turned by the wheel rotation about it; the
flange frame is the arm's tool0; the tool frame of a waypoint is that of
:meth:`~hubopt.motion.trajectory.Trajectory.orientations` (z into the face), its origin the disc's contact
point, and it is parallel to the flange frame (the spindle coaxial with the flange).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.tool import ToolShape
from ..params import ProcessParams, _TomlMixin, choice, spec


@dataclass(frozen=True)
class Arm:
    """An industrial arm: its controller ("abb": RAPID, "ur": URScript), its geometry (``kind`` "opw": the OPW
    parameters a1, a2, b, c1, c2, c3, c4 [mm] with joint offsets [deg], the OPW zero to the controller's zero;
    "ur": the DH lengths d1, a2, a3, d4, d5, d6 [mm]), joint limits (6, 2) [deg], joint speed limits (6,)
    [deg/s], rated payload [kg] and where the numbers come from."""

    name: str
    title: str
    controller: str
    kind: str
    geometry: tuple
    limits_deg: tuple
    speed_deg_s: tuple
    payload_kg: float
    source: str
    offsets_deg: tuple = (0, 0, 0, 0, 0, 0)

    def kinematics(self):
        """The closed-form solver (angles in degrees, lengths in mm): ``py_opw_kinematics.Robot`` for an OPW
        arm, :class:`~hubopt.cell.ur.UrKinematics` for a UR arm."""
        if self.kind == "ur":
            from .ur import UrKinematics
            return UrKinematics(self.geometry)
        from py_opw_kinematics import KinematicModel, Robot
        a1, a2, b, c1, c2, c3, c4 = self.geometry
        model = KinematicModel(a1=a1, a2=a2, b=b, c1=c1, c2=c2, c3=c3, c4=c4,
                               offsets=tuple(float(v) for v in self.offsets_deg), flip_axes=(False,) * 6)
        return Robot(model, degrees=True)

    @property
    def limits(self) -> np.ndarray:
        """(6, 2) lower and upper joint limits [deg]."""
        return np.array(self.limits_deg, float)

    @property
    def speeds(self) -> np.ndarray:
        """(6,) joint speed limits [deg/s]."""
        return np.array(self.speed_deg_s, float)


_ABB = "ARTE robots/ABB/{}/parameters.m (DH, joint ranges, axis speeds from ABB's product specification)"
_UR = ("Universal Robots: 'DH parameters for calculations of kinematics and dynamics' and the e-Series technical "
       "specification (joint ranges +-360 deg, joint speeds)")
_ABB_ZERO = (0, 0, -90, 0, 0, 0)
_UR_RANGE = ((-360, 360),) * 6

ARMS: dict[str, Arm] = {
    "abb_irb4400_60": Arm(
        "abb_irb4400_60", "ABB IRB 4400/60", "abb", "opw", (200.0, -150.0, 0.0, 680.0, 890.0, 880.0, 140.0),
        ((-165, 165), (-70, 95), (-60, 65), (-200, 200), (-120, 120), (-400, 400)),
        (200, 200, 260, 360, 360, 450), 60.0, _ABB.format("IRB4400"), _ABB_ZERO),
    "abb_irb4600_40_255": Arm(
        "abb_irb4600_40_255", "ABB IRB 4600-40/2.55", "abb", "opw",
        (175.0, -175.0, 0.0, 495.0, 1095.0, 1270.0, 135.0),
        ((-180, 180), (-90, 150), (-180, 75), (-400, 400), (-125, 120), (-400, 400)),
        (200, 200, 260, 360, 360, 450), 40.0, _ABB.format("IRB4600_40_255"), _ABB_ZERO),
    "abb_irb2400_10": Arm(
        "abb_irb2400_10", "ABB IRB 2400/10", "abb", "opw", (100.0, -135.0, 0.0, 615.0, 705.0, 755.0, 85.0),
        ((-180, 180), (-105, 105), (-62.5, 62.5), (-200, 200), (-120, 120), (-400, 400)),
        (150, 150, 150, 360, 360, 450), 12.0, _ABB.format("IRB2400"), _ABB_ZERO),
    "ur10e": Arm("ur10e", "Universal Robots UR10e", "ur", "ur", (180.7, -612.7, -571.55, 174.15, 119.85, 116.55),
                 _UR_RANGE, (120, 120, 180, 180, 180, 180), 12.5, _UR),
    "ur16e": Arm("ur16e", "Universal Robots UR16e", "ur", "ur", (180.7, -478.4, -360.0, 174.15, 119.85, 116.55),
                 _UR_RANGE, (120, 120, 180, 180, 180, 180), 16.0, _UR),
}


@dataclass(frozen=True)
class CellParams(_TomlMixin):
    """The robot cell (the ``[cell]`` table): the arm, where the wheel sits in its base frame, the tool on its
    flange, the margins a reachable waypoint keeps and the force control's supervision."""

    TABLE = "cell"

    robot: str = choice("abb_irb4400_60", tuple(ARMS), "the arm (hubopt.cell.robots.ARMS)")
    wheel_position_mm: tuple = spec((1100.0, 0.0, 300.0), "mm", "the wheel frame's origin (on the wheel's axis) in "
                                    "the robot's base frame; the wheel lies face up, its axis along the base's z")
    rotation: str = choice("auto", ("auto", "fixed"), "the wheel's rotation about its axis on the fixture: chosen "
                           "for the largest worst margin over the program (auto), or rotation_deg (fixed)")
    rotation_deg: float = spec(0.0, "deg", "the wheel's rotation about its axis when rotation = fixed (auto: the "
                               "first candidate of the search)", lo=-360.0, hi=360.0, lo_open=False, hi_open=False)
    rotation_step_deg: float = spec(5.0, "deg", "step of the search over the wheel's rotation", lo=0.5, hi=90.0,
                                    lo_open=False, hi_open=False)
    position_range_mm: tuple = spec((0.0, 0.0, 0.0), "mm", "how far from wheel_position_mm the fixture can place "
                                    "the wheel along the base's x, y and z (0: fixed); the search tries every "
                                    "position_step_mm within it, with every rotation, and keeps the best")
    position_step_mm: float = spec(50.0, "mm", "step of the search over the wheel's position", lo=5.0, hi=1000.0,
                                   lo_open=False, hi_open=False)
    joint_margin_deg: float = spec(5.0, "deg", "a waypoint counts as reached only with every joint at least this "
                                   "far inside its limits", lo=0.0, hi=45.0, lo_open=False, hi_open=False)
    wrist_margin_deg: float = spec(5.0, "deg", "... and with axis 5 at least this far from 0 (the wrist "
                                   "singularity, where axes 4 and 6 line up)", lo=0.0, hi=45.0, lo_open=False,
                                   hi_open=False)
    adapter_mm: float = spec(60.0, "mm", "length of the adapter between the robot's flange and the top of the "
                             "spindle housing (with the force sensor)", lo=0.0, hi=1000.0, lo_open=False,
                             hi_open=False)
    tool_mass_kg: float = spec(15.0, "kg", "mass of everything beyond the force sensor (adapter, spindle, "
                               "plate, pad)", lo=0.0, hi=500.0)
    supervision_force_factor: float = spec(3.0, "1", "force supervision: the force control stops when the force "
                                           "along the tool's axis exceeds this times the contact force, or the "
                                           "force across it exceeds it (FCSupvForce)", lo=1.0, hi=100.0)
    supervision_box_mm: float = spec(50.0, "mm", "position supervision: the force control stops when the TCP "
                                     "leaves the trajectory's bounding box grown by this (FCSupvPos)", lo=0.0,
                                     hi=5000.0, lo_open=False, hi_open=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        arm = ARMS[self.robot]
        if any(v < 0 for v in self.position_range_mm):
            raise InputError(f"CellParams.position_range_mm = {list(self.position_range_mm)} mm: expected three "
                             "numbers >= 0")
        if len(self.offsets()) > 1000:
            raise InputError(f"CellParams.position_range_mm = {list(self.position_range_mm)} mm with "
                             f"position_step_mm = {self.position_step_mm:g} mm gives {len(self.offsets())} positions "
                             "to search, more than 1000: take a larger step or a smaller range")
        if self.tool_mass_kg > arm.payload_kg:
            raise InputError(f"CellParams.tool_mass_kg = {self.tool_mass_kg:g} kg is above the {arm.title}'s rated "
                             f"payload of {arm.payload_kg:g} kg; choose a larger robot or a lighter tool")

    @property
    def arm(self) -> Arm:
        return ARMS[self.robot]

    def offsets(self) -> np.ndarray:
        """(m, 3) the position offsets the search tries [mm], the smallest first (0, 0, 0 the first)."""
        axes = [np.arange(-np.floor(r / self.position_step_mm), np.floor(r / self.position_step_mm) + 1)
                * self.position_step_mm for r in self.position_range_mm]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return grid[np.lexsort((grid[:, 2], grid[:, 1], grid[:, 0], np.linalg.norm(grid, axis=1)))]


@dataclass(frozen=True)
class ToolData:
    """The tool's data for the controller, in the flange frame: tcp_mm (3,) the disc's contact point; mass_kg;
    cog_mm (3,); inertia_kgm2 (3,) about the centre of gravity, along the flange's axes."""

    tcp_mm: tuple
    mass_kg: float
    cog_mm: tuple
    inertia_kgm2: tuple


def tool_data(cell: CellParams, tool: ToolShape, process: ProcessParams) -> ToolData:
    """The TCP, centre of gravity and inertia of the tool from its dimensions: the adapter, the spindle housing,
    the backing plate and the pad as coaxial solid cylinders of one density, stacked along the flange's z, with
    the cell's tool mass shared by volume.  The TCP is the disc's contact point on the pad's undeformed bottom
    (the rim along the tool frame's x, :func:`hubopt.model.contact.tool_axes`)."""
    parts = [(tool.housing_radius_mm, cell.adapter_mm), (tool.housing_radius_mm, tool.housing_length_mm),
             (tool.plate_radius_mm, tool.plate_thickness_mm), (process.disc_radius_mm, process.pad_thickness_mm)]
    z0, vols, mids, radii, lengths = 0.0, [], [], [], []
    for r, length in parts:
        vols.append(math.pi * r * r * length)
        mids.append(z0 + length / 2.0)
        radii.append(r)
        lengths.append(length)
        z0 += length
    vols_a = np.array(vols)
    masses = cell.tool_mass_kg * vols_a / vols_a.sum()
    cz = float(np.dot(masses, mids) / masses.sum())
    r_m, l_m, d_m = np.array(radii) / 1e3, np.array(lengths) / 1e3, (np.array(mids) - cz) / 1e3
    izz = float(np.sum(masses * r_m ** 2 / 2.0))
    ixx = float(np.sum(masses * (3.0 * r_m ** 2 + l_m ** 2) / 12.0 + masses * d_m ** 2))
    return ToolData((process.disc_radius_mm, 0.0, z0), cell.tool_mass_kg, (0.0, 0.0, cz), (ixx, ixx, izz))
