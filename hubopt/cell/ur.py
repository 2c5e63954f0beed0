"""Closed-form kinematics of Universal Robots arms (standard Denavit-Hartenberg data d1, a2, a3, d4, d5, d6 as
Universal Robots publishes them), with the interface of ``py_opw_kinematics.Robot`` that
:mod:`hubopt.cell.reach` uses: ``batch_forward`` and ``reach`` (all eight branches in fixed slots).

The inverse is the classic one for the UR's geometry (three parallel middle axes): axis 1 from the wrist
centre's offset d4 from the base axis (two roots, the shoulder), axis 5 from the flange's height along axis 1's
normal (two roots, the wrist), axis 6 from the flange's orientation, axes 2 and 3 from the planar two-link
problem (two roots, the elbow) and axis 4 from the remaining rotation.  Slot s = 4 wrist + 2 shoulder + elbow.
Angles in degrees, lengths in mm.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import RigidTransform

ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


@dataclass(frozen=True)
class UrReach:
    """All eight branches of n poses: joints (n, 8, 6) [deg] (NaN where the branch does not exist) and
    sigma_min (n, 8) (not computed for these arms: NaN)."""

    joints: np.ndarray
    sigma_min: np.ndarray


class UrKinematics:
    """A UR arm of DH lengths (d1, a2, a3, d4, d5, d6) [mm]."""

    def __init__(self, dh: tuple):
        self.d1, self.a2, self.a3, self.d4, self.d5, self.d6 = (float(v) for v in dh)

    def _links(self, q: np.ndarray) -> np.ndarray:
        """(n, 6, 4, 4) the DH link transforms of joint angles q (n, 6) [rad]."""
        d = np.array([self.d1, 0.0, 0.0, self.d4, self.d5, self.d6])
        a = np.array([0.0, self.a2, self.a3, 0.0, 0.0, 0.0])
        ct, st = np.cos(q), np.sin(q)
        ca, sa = np.cos(ALPHA), np.sin(ALPHA)
        m = np.zeros(q.shape + (4, 4))
        m[..., 0, 0], m[..., 0, 1], m[..., 0, 2], m[..., 0, 3] = ct, -st * ca, st * sa, a * ct
        m[..., 1, 0], m[..., 1, 1], m[..., 1, 2], m[..., 1, 3] = st, ct * ca, -ct * sa, a * st
        m[..., 2, 1], m[..., 2, 2], m[..., 2, 3] = sa, ca, d
        m[..., 3, 3] = 1.0
        return m

    def forward_matrix(self, q_deg: np.ndarray) -> np.ndarray:
        """(n, 4, 4) flange poses of joint angles (n, 6) [deg]."""
        links = self._links(np.radians(np.atleast_2d(q_deg)))
        out = links[:, 0]
        for i in range(1, 6):
            out = out @ links[:, i]
        return out

    def batch_forward(self, q_deg: np.ndarray, ee_transform: RigidTransform | None = None) -> RigidTransform:
        m = self.forward_matrix(q_deg)
        if ee_transform is not None:
            m = m @ ee_transform.as_matrix()
        return RigidTransform.from_matrix(m)

    def reach(self, poses: RigidTransform, joint_limits=None, ee_transform: RigidTransform | None = None,
              threads: int = 1) -> UrReach:
        """The eight branches of each TCP pose (the flange pose times ``ee_transform``); ``joint_limits`` and
        ``threads`` are accepted for the interface and not used (the caller applies the limits)."""
        m = np.asarray(poses.as_matrix(), float).reshape(-1, 4, 4)
        if ee_transform is not None:
            m = m @ np.linalg.inv(ee_transform.as_matrix())
        n = len(m)
        out = np.full((n, 8, 6), np.nan)
        p = m[:, :3, 3]
        p5 = p - self.d6 * m[:, :3, 2]
        r5 = np.hypot(p5[:, 0], p5[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            phi = np.arccos(self.d4 / r5)
            for shoulder, sign1 in enumerate((1.0, -1.0)):
                q1 = np.arctan2(p5[:, 1], p5[:, 0]) + sign1 * phi + np.pi / 2
                s1, c1 = np.sin(q1), np.cos(q1)
                c5 = (p[:, 0] * s1 - p[:, 1] * c1 - self.d4) / self.d6
                for wrist, sign5 in enumerate((1.0, -1.0)):
                    q5 = sign5 * np.arccos(c5)
                    s5 = np.sin(q5)
                    sg = np.where(s5 >= 0.0, 1.0, -1.0)
                    q6 = np.arctan2(sg * -(m[:, 0, 1] * s1 - m[:, 1, 1] * c1), sg * (m[:, 0, 0] * s1 - m[:, 1, 0] * c1))
                    q6 = np.where(np.abs(s5) < 1e-12, 0.0, q6)
                    partial = np.zeros((n, 6))
                    partial[:, 0], partial[:, 4], partial[:, 5] = q1, q5, q6
                    links = self._links(np.nan_to_num(partial))
                    t14 = np.linalg.inv(links[:, 0]) @ m @ np.linalg.inv(links[:, 5]) @ np.linalg.inv(links[:, 4])
                    x, y = t14[:, 0, 3], t14[:, 1, 3]
                    c3 = (x * x + y * y - self.a2 ** 2 - self.a3 ** 2) / (2.0 * self.a2 * self.a3)
                    for elbow, sign3 in enumerate((1.0, -1.0)):
                        q3 = sign3 * np.arccos(c3)
                        q2 = np.arctan2(y, x) - np.arctan2(self.a3 * np.sin(q3), self.a2 + self.a3 * np.cos(q3))
                        q4 = np.arctan2(t14[:, 1, 0], t14[:, 0, 0]) - q2 - q3
                        q = np.column_stack([q1, q2, q3, q4, q5, q6])
                        bad = ~np.isfinite(q).all(axis=1)
                        deg = (np.degrees(q) + 180.0) % 360.0 - 180.0
                        deg[bad] = np.nan
                        out[:, 4 * wrist + 2 * shoulder + elbow] = deg
        return UrReach(out, np.full((n, 8), np.nan))
