"""Collision clearance as velocity dampers on exact distances (coal, through Pinocchio).

Why coal: the arm's collision geometry is the URDF's own (boxes for the PX100, the Panda's
convex collision meshes), the same shapes PyBullet simulates, so the clearance the QP keeps
is the one the simulator measures; GJK/EPA gives signed distances, witness points and the
normal, all from one C++ call for every pair. Scene objects are boxes, the table a half-space.

A broad phase first bounds every pair's distance from bounding spheres (one vector
operation); only pairs that may lie within ``influence_m`` get the exact distance.

Each pair closer than ``influence_m`` gets one row (Faverjon-Tournassoud damper, per step):

    d + dd >= clearance + (1 - xi) (d - clearance),   dd = n^T (J_2(p_2) - J_1(p_1)) dq

i.e. the gap to the clearance may shrink by at most a fraction ``xi`` each step, so the
arm slows down as it nears an object and stops at the clearance. A pair already inside
the clearance may push out by at most ``push_out_m`` a step (a gentle recovery, no jump).

The rows hold ``clearance_m + safety_margin_m``: the margin absorbs the linearisation
between steps and the difference between models of the same shapes (PyBullet's GJK rounds
box edges by its collision margin; against the analytic box distance it reads up to about
1.4 mm off either way), so any exact measure still finds at least ``clearance_m``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from handteach.mapping.retarget.state import KinematicState
from handteach.robot.kinematics import RobotModel
from handteach.robot.scene import Scene, SceneObject

FloatArray = NDArray[np.float64]

TABLE = "table"


@dataclass(frozen=True)
class PairInfo:
    first: str                  # geometry name (arm link), or scene object
    second: str
    self_collision: bool


def _link_of(geometry_name: str) -> str:
    return geometry_name.rsplit("_", 1)[0]


def _convex_hull(points: FloatArray) -> coal.Convex:
    """The convex hull of a mesh's vertices, its own vertices and neighbours only.

    coal's ``buildConvexRepresentation`` keeps every vertex of the mesh, interior ones too,
    with the mesh's neighbour graph: GJK's hill-climbing support then stops at a vertex that
    is no extreme point, and a distance came out up to 15 cm too large (the Panda's link 6:
    942 mesh vertices, 260 on the hull). Rebuilt by qhull, every distance lies at or below
    the closest pair of vertices, as a hull's must.
    """
    vertices = coal.StdVec_Vec3s()
    for p in np.asarray(points, dtype=float):
        vertices.append(p)
    return coal.Convex.convexHull(vertices, True, "")


class CollisionLimit:
    """Rows ``G dq <= h`` that keep every arm link ``clearance_m`` away from the scene."""

    def __init__(
        self,
        robot: RobotModel,
        scene: Scene | None,
        clearance_m: float = 0.02,
        influence_m: float = 0.08,
        damping_per_s: float = 6.0,
        push_out_m: float = 0.0005,
        self_collision: bool | None = None,
        include_table: bool = True,
        ignored: Iterable[tuple[str, str]] = (),
        reference_poses_rad: Iterable[FloatArray] = (),
        max_rows: int = 8,
        safety_margin_m: float = 0.002,
    ) -> None:
        profile = robot.profile
        self.clearance_m = float(clearance_m)
        self.safety_margin_m = float(safety_margin_m)
        self.influence_m = float(influence_m)
        self.damping_per_s = float(damping_per_s)
        self.push_out_m = float(push_out_m)
        self.model = robot.model
        gm = pin.buildGeomFromUrdf(robot.model, str(profile.urdf_path), pin.COLLISION,
                                   package_dirs=[str(profile.package_dir)])
        for obj in gm.geometryObjects:
            if isinstance(obj.geometry, coal.BVHModelBase):
                # PyBullet collides a mesh as its convex hull; so does this (and GJK is fast on it)
                obj.geometry.buildConvexRepresentation(False)
                obj.geometry = _convex_hull(obj.geometry.convex.points())
        self.arm_geometries = [o.name for o in gm.geometryObjects]
        ignored_set = {frozenset(p) for p in ignored}
        self._object_ids: dict[str, int] = {}
        if scene is not None:
            for obj in scene.objects:
                if obj.role == "target":
                    continue  # a flat marker, nothing collides with it
                self._object_ids[obj.name] = self._add_box(gm, obj)
        if include_table:
            table = pin.GeometryObject(TABLE, 0, 0, pin.SE3.Identity(),
                                       coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0))
            self._object_ids[TABLE] = gm.addGeometryObject(table)
        if self_collision is None:
            self_collision = robot.dof >= 6
        pairs: list[PairInfo] = []
        arm_ids = [gm.getGeometryId(n) for n in self.arm_geometries]
        for i in arm_ids:
            gi = gm.geometryObjects[i]
            if gi.parentJoint == 0:
                continue  # the base never moves
            link = _link_of(gi.name)
            for name, j in self._object_ids.items():
                if frozenset((link, name)) in ignored_set:
                    continue
                gm.addCollisionPair(pin.CollisionPair(i, j))
                pairs.append(PairInfo(gi.name, name, False))
        if self_collision:
            for a_index, i in enumerate(arm_ids):
                for j in arm_ids[a_index + 1:]:
                    gi, gj = gm.geometryObjects[i], gm.geometryObjects[j]
                    # neighbours along the chain touch by design
                    if abs(gi.parentJoint - gj.parentJoint) < 2:
                        continue
                    if frozenset((_link_of(gi.name), _link_of(gj.name))) in ignored_set:
                        continue
                    gm.addCollisionPair(pin.CollisionPair(i, j))
                    pairs.append(PairInfo(gi.name, gj.name, True))
        self.geometry_model = gm
        self.geometry_data = pin.GeometryData(gm)
        self.pairs = pairs
        self._geom_joint = [int(o.parentJoint) for o in gm.geometryObjects]
        self._pair_ids = [(int(p.first), int(p.second)) for p in gm.collisionPairs]
        self._active = np.ones(len(pairs), dtype=bool)
        self._clearance = np.full(len(pairs), self.clearance_m)   # per pair, see set_clearance
        self._set_up_broad_phase()
        if self_collision:
            self._drop_resting_self_pairs(robot, [profile.home_rad, profile.sleep_rad, *reference_poses_rad])
        # a fixed number of rows keeps the QP's size constant (one PIQP set-up, then updates);
        # the closest pairs get them, spare rows read 0 <= 1
        self.max_rows = max(1, min(int(max_rows), len(pairs)))
        self.G = np.zeros((self.max_rows, robot.dof), order="F")
        self.h = np.ones(self.max_rows)
        self.row_pairs: list[int] = []      # the pair (index into ``pairs``) of each filled row
        self.distances_m = np.full(len(pairs), np.inf)

    # -- set-up ---------------------------------------------------------------------------
    @staticmethod
    def _box_placement(obj: SceneObject) -> pin.SE3:
        T = obj.pose()
        return pin.SE3(T[:3, :3], T[:3, 3])

    def _add_box(self, gm: pin.GeometryModel, obj: SceneObject) -> int:
        shape = coal.Box(*map(float, obj.size_m))
        return int(gm.addGeometryObject(pin.GeometryObject(obj.name, 0, 0, self._box_placement(obj), shape)))

    def _drop_resting_self_pairs(self, robot: RobotModel, poses: list[FloatArray]) -> None:
        """Self pairs that already lie within the clearance in the arm's own rest poses touch by
        design (the hand over link 7, say); like an SRDF's disabled pairs, they are left out."""
        state = KinematicState(robot)
        for q in poses:
            state.update(q)
            d = self._compute_distances(state)
            for k, pair in enumerate(self.pairs):
                if pair.self_collision and d[k] < self.clearance_m + 0.01:
                    self._active[k] = False

    def _set_up_broad_phase(self) -> None:
        gm = self.geometry_model
        centres, radii = [], []
        for obj in gm.geometryObjects:
            geometry = obj.geometry
            if isinstance(geometry, coal.Halfspace):
                centres.append(np.zeros(3))
                radii.append(0.0)
                continue
            geometry.computeLocalAABB()
            centres.append(np.asarray(geometry.aabb_center, dtype=float))
            radii.append(float(geometry.aabb_radius))
        # meshes make exact distances costly (GJK over hull vertices): then the sphere test
        # first pays; for boxes alone one C++ pass over all pairs is cheaper
        self._broad_phase = any(isinstance(o.geometry, coal.ConvexBase) for o in gm.geometryObjects)
        self._local_centres = np.array(centres)
        self._radii = np.array(radii)
        self._table_id = self._object_ids.get(TABLE, -1)
        first = np.array([a for a, _ in self._pair_ids], dtype=int)
        second = np.array([b for _, b in self._pair_ids], dtype=int)
        self._first, self._second = first, second
        self._is_table_pair = second == self._table_id
        self._pair_radii = self._radii[first] + self._radii[second]
        self._moving = sorted({int(g) for g in np.concatenate([first, second]) if self._geom_joint[g] > 0})
        self._centres = np.zeros((len(gm.geometryObjects), 3))
        self._update_fixed_centres()

    def _update_fixed_centres(self) -> None:
        for g, obj in enumerate(self.geometry_model.geometryObjects):
            if self._geom_joint[g] == 0:
                self._centres[g] = obj.placement.act(self._local_centres[g])

    def _lower_bounds(self) -> FloatArray:
        """Distance lower bounds of every pair from bounding spheres (geometry placements current)."""
        oMg = self.geometry_data.oMg
        centres = self._centres
        for g in self._moving:
            centres[g] = oMg[g].act(self._local_centres[g])
        diff = centres[self._first] - centres[self._second]
        bound = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - self._pair_radii
        if self._table_id >= 0:
            # a sphere over the table plane z = 0: its height minus its radius
            table = self._is_table_pair
            bound[table] = centres[self._first[table], 2] - self._radii[self._first[table]]
        return bound

    def set_object_pose(self, name: str, T_object_to_base: FloatArray) -> None:
        """Move a scene object (a carried or pushed cube)."""
        gid = self._object_ids[name]
        self.geometry_model.geometryObjects[gid].placement = pin.SE3(
            np.asarray(T_object_to_base[:3, :3]), np.asarray(T_object_to_base[:3, 3]))
        self._update_fixed_centres()

    def set_pair_enabled(self, link: str, object_name: str, enabled: bool) -> None:
        """Allow contact between one link and one object (the fingers and the cube while grasping)."""
        for k, pair in enumerate(self.pairs):
            if _link_of(pair.first) == link and pair.second == object_name:
                self._active[k] = enabled

    def set_clearance(self, links: Iterable[str], object_name: str, clearance_m: float) -> None:
        """Another clearance for some links against one object (the hand over the surface it
        picks from)."""
        chosen = set(links)
        for k, pair in enumerate(self.pairs):
            if _link_of(pair.first) in chosen and pair.second == object_name:
                self._clearance[k] = float(clearance_m)

    def clearance_of(self, pair_index: int) -> float:
        return float(self._clearance[pair_index])

    @property
    def gripper_links(self) -> set[str]:
        """Links carried by the last arm joint: the hand, its fingers and what holds them."""
        last = max(self._geom_joint[self.geometry_model.getGeometryId(n)] for n in self.arm_geometries)
        return {_link_of(n) for n in self.arm_geometries
                if self._geom_joint[self.geometry_model.getGeometryId(n)] == last}

    def set_gripper_may_touch(self, object_name: str, allowed: bool) -> None:
        """The gripper must reach around what it picks up; the rest of the arm keeps clear."""
        for link in self.gripper_links:
            self.set_pair_enabled(link, object_name, not allowed)

    # -- per step ----------------------------------------------------------------------------
    def _compute_distances(self, state: KinematicState) -> FloatArray:
        gm, gd = self.geometry_model, self.geometry_data
        pin.updateGeometryPlacements(self.model, state.data, gm, gd)
        pin.computeDistances(gm, gd)
        return np.array([r.min_distance for r in gd.distanceResults])

    def compute_qp_inequalities(self, state: KinematicState, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """(G, h): one row for each of the ``max_rows`` closest pairs within influence.

        ``state`` must be up to date (``state.update(q)`` this step).
        """
        gm, gd = self.geometry_model, self.geometry_data
        pin.updateGeometryPlacements(self.model, state.data, gm, gd)
        if self._broad_phase:
            # exact distances only where the bounding spheres come within the influence
            # distance; elsewhere the sphere bound stands in (it is below the true distance)
            d_all = self._lower_bounds()
            near = np.flatnonzero(self._active & (d_all < self.influence_m)).tolist()
            for k in near:
                d_all[k] = pin.computeDistance(gm, gd, k).min_distance
        else:
            pin.computeDistances(gm, gd)
            d_all = np.array([r.min_distance for r in gd.distanceResults])
            near = np.flatnonzero(self._active & (d_all < self.influence_m)).tolist()
        self.distances_m = d_all
        G, h = self.G, self.h
        G.fill(0.0)
        h.fill(1.0)
        xi = min(1.0, self.damping_per_s * dt_s)
        results = self.geometry_data.distanceResults
        candidates = np.array([k for k in near if d_all[k] < self.influence_m], dtype=int)
        if candidates.size > self.max_rows:
            candidates = candidates[np.argsort(d_all[candidates])[: self.max_rows]]
        row_index = 0
        self.row_pairs = []
        for k in candidates.tolist():
            res = results[k]
            d = d_all[k]
            first, second = self._pair_ids[k]
            n = res.normal                      # from the first geometry to the second
            j1 = self._geom_joint[first]
            j2 = self._geom_joint[second]
            if j1 > 0 and j2 > 0:
                row = (state.point_direction_row(j2, res.getNearestPoint2(), n)
                       - state.point_direction_row(j1, res.getNearestPoint1(), n))
            elif j1 > 0:
                row = -state.point_direction_row(j1, res.getNearestPoint1(), n)
            elif j2 > 0:
                row = state.point_direction_row(j2, res.getNearestPoint2(), n)
            else:
                continue
            if float(row @ row) < 1e-12:
                continue  # no joint moves this pair (a link turning in place over the table)
            # dd = row @ dq >= -xi (d - clearance), at most a small push when already inside
            G[row_index] = -row
            h[row_index] = max(xi * (d - self._clearance[k] - self.safety_margin_m), -self.push_out_m)
            self.row_pairs.append(k)
            row_index += 1
        return G, h
