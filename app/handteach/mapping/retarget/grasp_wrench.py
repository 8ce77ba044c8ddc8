"""The grasp wrench space (GWS) of a parallel gripper and the wrench a held object needs.

Model (soft finger, the one a parallel gripper needs: two hard fingers cannot resist a
moment about the line between them):

- each fingertip contact i presses a force f_n n_i (0 <= f_n <= max_force_n) and may add a
  tangential force |f_t| <= mu f_n (Coulomb) and a torsion |m_n| <= gamma f_n about its
  normal (a disk pad of radius a under uniform pressure: gamma = (2/3) mu a);
- the Coulomb cone is linearised with k edges d_j = n + mu' (cos t_j t + sin t_j o), with
  mu' = mu cos(pi/k): the polygon lies inside the circle, so the linear set never claims a
  wrench the real cone cannot resist (crocoddyl's ``FrictionCone`` does the same);
- a contact's wrench set is the convex hull of 0 and the 2k generators scaled by the
  force bound; the GWS is the Minkowski sum over the contacts, kept as an H-representation
  ``A w <= b`` (``scipy.spatial.ConvexHull``) in the end-effector frame about the object's COM.

The required wrench (what the contacts must apply to the object, base frame, about the COM):
``[m (a_c - g); I alpha + omega x (I omega)]`` with ``a_c = a_E + alpha x p + omega x (omega x p)``
for a rigid grasp, p the COM's offset from the end-effector origin.

The margin of a wrench w is ``1 - max_i (a_i . w) / b_i``: 1 for no load, 0 on the boundary,
negative outside; a margin of 0.3 means the load could grow by 1 / (1 - 0.3) and still be held.
It has no units, so forces and torques need no common scale.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

FloatArray = NDArray[np.float64]

GRAVITY_M_S2 = np.array([0.0, 0.0, -9.81])


def skew(v: FloatArray) -> FloatArray:
    """[v]x: skew(v) @ u == cross(v, u)."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _unit(v: FloatArray, name: str) -> FloatArray:
    v = np.asarray(v, dtype=float).reshape(3)
    norm = float(np.linalg.norm(v))
    if not math.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {v.tolist()}")
    return v / norm


def tangent_basis(normal: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit tangents t, o with (t, o, n) right-handed."""
    n = _unit(normal, "normal")
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t = np.cross(helper, n)
    t /= np.linalg.norm(t)
    return t, np.cross(n, t)


def friction_cone_edges(normal: FloatArray, mu: float, edges: int) -> FloatArray:
    """(k, 3) edges of the inner pyramid of the Coulomb cone, each with unit normal component."""
    if edges < 3:
        raise ValueError(f"a friction cone needs at least 3 edges, got {edges}")
    if not (math.isfinite(mu) and mu >= 0.0):
        raise ValueError(f"friction coefficient must be >= 0, got {mu}")
    n = _unit(normal, "normal")
    t, o = tangent_basis(n)
    mu_inner = mu * math.cos(math.pi / edges)
    theta = 2.0 * math.pi * np.arange(edges) / edges
    return n[None, :] + mu_inner * (np.cos(theta)[:, None] * t[None, :] + np.sin(theta)[:, None] * o[None, :])


@dataclass(frozen=True)
class Contact:
    """One soft-finger contact, in the end-effector frame."""

    position_m: FloatArray            # contact point [m]
    normal: FloatArray                # unit, pointing into the object
    mu: float                         # Coulomb friction coefficient (as the simulator combines it)
    torsion_m: float                  # gamma [m]: |m_n| <= gamma f_n
    max_force_n: float                # normal force bound [N]

    def generators(self, com_m: FloatArray, edges: int) -> FloatArray:
        """(2k, 6) wrenches about the COM at the force bound: every cone edge with +/- torsion."""
        n = _unit(self.normal, "contact normal")
        r = np.asarray(self.position_m, dtype=float) - np.asarray(com_m, dtype=float)
        d = friction_cone_edges(n, self.mu, edges)                       # (k, 3)
        moments = np.cross(r[None, :], d)                                 # (k, 3)
        torsion = self.torsion_m * n[None, :]
        forces = np.vstack([d, d])
        torques = np.vstack([moments + torsion, moments - torsion])
        return self.max_force_n * np.hstack([forces, torques])


@dataclass
class GraspWrenchSpace:
    """H-representation ``A w <= b`` of the wrenches the contacts resist (EE axes, about the COM).

    ``A``'s rows are unit normals in the scaled space (torques divided by ``length_m``), so
    neighbouring facets of a fine hull can be told apart; ``b > 0`` when the origin is inside.
    """

    A: FloatArray
    b: FloatArray
    vertices: FloatArray = field(repr=False)

    @classmethod
    def from_contacts(cls, contacts: Sequence[Contact], com_m: FloatArray, edges: int = 8,
                      length_m: float = 0.05) -> GraspWrenchSpace:
        if not contacts:
            raise ValueError("a grasp needs at least one contact")
        points = np.zeros((1, 6))
        for contact in contacts:
            gens = np.vstack([np.zeros((1, 6)), contact.generators(com_m, edges)])
            # Minkowski sum of the vertex sets; the hull keeps only its extreme points
            points = (points[:, None, :] + gens[None, :, :]).reshape(-1, 6)
            if points.shape[0] > 64:
                points = points[_hull(_scaled(points, length_m)).vertices]
        hull = _hull(_scaled(points, length_m))
        normals, offsets = hull.equations[:, :6], -hull.equations[:, 6]
        # qhull triangulates: coplanar simplices repeat one facet
        key = np.round(np.hstack([normals, offsets[:, None]]), 9)
        _, keep = np.unique(key, axis=0, return_index=True)
        normals, offsets = normals[keep], offsets[keep]
        scale = np.concatenate([np.ones(3), np.full(3, 1.0 / length_m)])
        return cls(A=normals * scale[None, :], b=offsets, vertices=points[hull.vertices])

    def margin(self, wrench: FloatArray) -> float:
        """1 - max_i a_i.w / b_i (see the module docstring); -inf when the origin is not inside."""
        if self.b.min() <= 0.0:
            return -math.inf
        return float(1.0 - np.max(self.A @ np.asarray(wrench, dtype=float) / self.b))

    def contains(self, wrench: FloatArray, margin: float = 0.0) -> bool:
        return self.margin(wrench) >= margin


class GraspError(ValueError):
    """A held object whose contacts cannot form a grasp (named in the message)."""


def _hull(points: FloatArray) -> ConvexHull:
    try:
        return ConvexHull(points, qhull_options="Qx")
    except QhullError as error:  # the set is flat: no friction and no torsion, say
        raise GraspError("the contacts span no 6-D wrench set (no friction or no torsion?)") from error


def _scaled(points: FloatArray, length_m: float) -> FloatArray:
    out = points.copy()
    out[:, 3:] /= length_m
    return out


def soft_finger_torsion_m(mu: float, pad_radius_m: float) -> float:
    """gamma = (2/3) mu a: a disk pad of radius a under uniform pressure."""
    return 2.0 / 3.0 * mu * pad_radius_m


def required_wrench(mass_kg: float, inertia_kg_m2: FloatArray, com_offset_m: FloatArray,
                    a_ee_m_s2: FloatArray, alpha_rad_s2: FloatArray, omega_rad_s: FloatArray,
                    gravity_m_s2: FloatArray = GRAVITY_M_S2) -> FloatArray:
    """The wrench the contacts must apply to the object, about its COM, all in one frame.

    ``com_offset_m`` from the end-effector origin to the COM and ``inertia_kg_m2`` about the
    COM in that same frame; ``a_ee`` the EE origin's acceleration, ``alpha``/``omega`` the hand's.
    """
    p = np.asarray(com_offset_m, dtype=float)
    w = np.asarray(omega_rad_s, dtype=float)
    alpha = np.asarray(alpha_rad_s2, dtype=float)
    inertia = np.asarray(inertia_kg_m2, dtype=float)
    a_com = np.asarray(a_ee_m_s2, dtype=float) + np.cross(alpha, p) + np.cross(w, np.cross(w, p))
    force = mass_kg * (a_com - np.asarray(gravity_m_s2, dtype=float))
    torque = inertia @ alpha + np.cross(w, inertia @ w)
    return np.concatenate([force, torque])
