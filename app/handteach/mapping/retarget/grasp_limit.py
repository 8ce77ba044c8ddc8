"""Rows ``G dq <= h`` that keep a held object's required wrench inside the grasp wrench space.

The step dq sets the end effector's next twist ``V = J dq / dt``; with the previous twist
``V_prev = J v_prev`` its acceleration is ``(J dq / dt - V_prev) / dt`` (as pink's
``AccelerationLimit`` differentiates, J taken at the current q). The required wrench is
affine in the acceleration once the velocity terms (centripetal, gyroscopic) are taken at
``V_prev``, so it is affine in dq:

    w_ee(dq) = K dq + k0,   K = R6^T M J / dt^2,   k0 = R6^T (w_vel - M J v_prev / dt)

with ``M = [[m I, -m [p]x], [0, I_world]]`` mapping [a_E; alpha] to the wrench about the COM
and ``R6 = diag(R, R)`` the EE rotation. Each GWS facet a^T w <= (1 - margin) b gives one row.

Only the ``max_rows`` facets nearest to binding (at the coasting step, then at the QP's own
solution) enter the QP, so its size stays fixed. The solver adds one slack variable s >= 0 to
every grasp row, ``G dq <= h + s``, priced far above any tracking error: when no step within
the joint limits keeps the margin (the load already past it, the arm at its speed limit),
the QP takes the step that comes closest instead of failing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handteach.mapping.retarget.grasp_wrench import GRAVITY_M_S2, FloatArray, GraspWrenchSpace, skew
from handteach.mapping.retarget.held_object import HeldObject
from handteach.mapping.retarget.state import KinematicState


class GraspWrenchLimit:
    """The grasp-stability constraint of one held object on one EE frame."""

    def __init__(self, held: HeldObject, ee_frame: str, margin: float = 0.2, edges: int = 6,
                 max_rows: int = 12) -> None:
        if not 0.0 <= margin < 1.0:
            raise ValueError(f"grasp margin must lie in [0, 1), got {margin}")
        self.held = held
        self.ee_frame = ee_frame
        self.margin = float(margin)
        self.gws = GraspWrenchSpace.from_contacts(held.contacts, held.com_m, edges=edges)
        self.max_rows = max(1, min(int(max_rows), self.gws.A.shape[0]))
        self._scaled_A = self.gws.A / self.gws.b[:, None]       # a_i / b_i: the margin is 1 - max(.)
        self.last_margin: float | None = None

    # -- the affine map dq -> required wrench (EE frame) --------------------------------------
    def wrench_map(self, state: KinematicState, v_prev_rad_s: FloatArray,
                   dt_s: float) -> tuple[FloatArray, FloatArray]:
        """(K, k0) with w_ee = K dq + k0."""
        held = self.held
        fid = state.frame_id(self.ee_frame)
        R = state.frame_rotation(fid)
        J = state.frame_jacobian(fid)
        p = R @ held.com_m
        inertia = R @ held.inertia_kg_m2 @ R.T
        m = held.mass_kg
        M = np.zeros((6, 6))
        M[:3, :3] = m * np.eye(3)
        M[:3, 3:] = -m * skew(p)
        M[3:, 3:] = inertia
        omega = J[3:] @ v_prev_rad_s
        w_vel = np.concatenate([m * (np.cross(omega, np.cross(omega, p)) - GRAVITY_M_S2),
                                np.cross(omega, inertia @ omega)])
        MJ = M @ J
        R6T = np.zeros((6, 6))
        R6T[:3, :3] = R.T
        R6T[3:, 3:] = R.T
        K = R6T @ MJ / (dt_s * dt_s)
        k0 = R6T @ (w_vel - MJ @ v_prev_rad_s / dt_s)
        return K, k0

    def margin_of(self, state: KinematicState, v_prev_rad_s: FloatArray, dq_rad: FloatArray,
                  dt_s: float) -> float:
        K, k0 = self.wrench_map(state, v_prev_rad_s, dt_s)
        return self.gws.margin(K @ dq_rad + k0)

    def all_rows(self, state: KinematicState, v_prev_rad_s: FloatArray,
                 dt_s: float) -> tuple[FloatArray, FloatArray]:
        """(G, h) over dq for every facet: ``G dq <= h`` iff the margin is at least ``margin``."""
        K, k0 = self.wrench_map(state, v_prev_rad_s, dt_s)
        G_all = self._scaled_A @ K                              # rows: a_i^T K / b_i
        h_all = (1.0 - self.margin) - self._scaled_A @ k0
        return G_all, h_all

    def select_rows(self, G_all: FloatArray, h_all: FloatArray, probes: list[FloatArray]) -> NDArray[np.int_]:
        """Indices of the ``max_rows`` facets nearest to binding at any of the probe steps."""
        slack = np.full(h_all.shape, np.inf)
        for dq in probes:
            np.minimum(slack, h_all - G_all @ dq, out=slack)
        return np.argsort(slack)[: self.max_rows]

    def compute_qp_inequalities(self, state: KinematicState, v_prev_rad_s: FloatArray,
                                dt_s: float) -> tuple[FloatArray, FloatArray]:
        """(G, h) of the ``max_rows`` facets nearest to binding when the arm coasts (dq = v dt)."""
        G_all, h_all = self.all_rows(state, v_prev_rad_s, dt_s)
        rows = self.select_rows(G_all, h_all, [v_prev_rad_s * dt_s])
        return G_all[rows], h_all[rows]
