"""Collision clearance as velocity dampers on exact distances (coal, through Pinocchio).

Why coal: the arm's collision geometry is the URDF's own (boxes for the PX100, the Panda's
convex collision meshes), the same shapes PyBullet simulates, so the clearance the QP keeps
is the one the simulator measures; GJK/EPA gives signed distances, witness points and the
normal, all from one C++ call for every pair. Scene objects are boxes, the table a half-space.

A broad phase keeps a lower bound of every pair's distance from step to step, so only pairs
that may lie within ``influence_m`` get the exact distance (see :meth:`CollisionLimit._cull`):
a point of a link turns about joint i by at most ``|dq_i|`` times its distance from the joint,
which the model bounds once (link lengths plus the geometry's bounding sphere); one
matrix-vector product then says how far each pair may have come closer since its distance
was last measured. The active pairs, and so the rows, are the same as with every distance
computed (the tests compare both).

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


def _vertical_joints(model: pin.Model) -> set[int]:
    """Joints that turn about a vertical axis in every pose: their own axis is vertical and so
    is every joint's above them (turning about vertical axes keeps an axis vertical)."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    vertical: set[int] = set()
    for j in range(1, model.njoints):
        axis = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}.get(model.joints[j].shortname())
        parent = int(model.parents[j])
        if axis is not None and abs(float(data.oMi[j].rotation[2, axis])) > 1.0 - 1e-12 and (
                parent == 0 or parent in vertical):
            vertical.add(j)
    return vertical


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
        vertical = _vertical_joints(robot.model)
        for i in arm_ids:
            gi = gm.geometryObjects[i]
            if gi.parentJoint == 0:
                continue  # the base never moves
            link = _link_of(gi.name)
            # a link only turned about vertical axes (the waist's) keeps its height over the
            # table: no joint changes that distance, so it could give no row
            level = all(int(k) in vertical for k in robot.model.supports[gi.parentJoint] if k > 0)
            for name, j in self._object_ids.items():
                if frozenset((link, name)) in ignored_set or (name == TABLE and level):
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
        self._set_up_broad_phase(KinematicState(robot))
        if self_collision:
            self._drop_resting_self_pairs(robot, [profile.home_rad, profile.sleep_rad, *reference_poses_rad])
        # a fixed number of rows keeps the QP's size constant (one PIQP set-up, then updates);
        # the closest pairs get them, spare rows read 0 <= 1
        self.max_rows = max(1, min(int(max_rows), len(pairs)))
        self.G = np.zeros((self.max_rows, robot.dof), order="F")
        self.h = np.ones(self.max_rows)
        self.row_pairs: list[int] = []      # the pair (index into ``pairs``) of each filled row
        self._filled_rows = 0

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
                    self._set_active(k, False)

    def _set_active(self, k: int, active: bool) -> None:
        # a pair left out reads +inf (never near); taken back in, it is measured afresh
        if active != self._active[k]:
            self._active[k] = active
            self._bound_m[k] = -np.inf if active else np.inf

    def _set_up_broad_phase(self, state: KinematicState) -> None:
        """The motion bound of every pair and the buffers of the per-step rows."""
        gm, model = self.geometry_model, self.model
        dof = state.dof
        first = np.array([a for a, _ in self._pair_ids], dtype=int)
        second = np.array([b for _, b in self._pair_ids], dtype=int)
        self._first_joint = np.array([self._geom_joint[g] for g in first], dtype=int)
        self._second_joint = np.array([self._geom_joint[g] for g in second], dtype=int)
        # support[j]: the joints that move joint j's body (profile column order), none for the base
        support_pin = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for i in model.supports[j]:
                if i > 0:
                    support_pin[j, model.idx_vs[i]] = 1.0
        self._support = np.ascontiguousarray(state.from_pin_columns(support_pin))
        # reach[g, i]: the largest distance of any point of geometry g from joint i's origin,
        # for each joint i that moves it; a turn dq_i moves the point by at most |dq_i| reach
        reach_pin = np.zeros((len(gm.geometryObjects), model.nv))
        revolute = all(model.nqs[j] == 1 and model.nvs[j] == 1 and model.joints[j].shortname().startswith(
            "JointModelR") for j in range(1, model.njoints))
        for g, obj in enumerate(gm.geometryObjects):
            j = self._geom_joint[g]
            if j == 0:
                continue
            geometry = obj.geometry
            geometry.computeLocalAABB()
            # the bounding sphere in the joint's frame: its centre's distance plus its radius
            centre = obj.placement.act(np.asarray(geometry.aabb_center, dtype=float))
            reach_m = float(np.linalg.norm(centre)) + float(geometry.aabb_radius)
            k = j
            while k > 0:
                reach_pin[g, model.idx_vs[k]] = reach_m
                # one joint up: the link between them adds its (fixed) length
                reach_m += float(np.linalg.norm(model.jointPlacements[k].translation))
                k = model.parents[k]
        reach = state.from_pin_columns(reach_pin)
        # a joint that moves both geometries of a pair moves them as one body: only the
        # joints that move one side alone change the pair's distance
        s1, s2 = self._support[self._first_joint], self._support[self._second_joint]
        motion = reach[first] * (1.0 - s2) + reach[second] * (1.0 - s1)
        # other joint kinds (prismatic, free) have no such bound: every pair measured each step
        self.culling = revolute
        self._motion = np.ascontiguousarray(motion)
        # lower bound of each active pair's distance (-inf: not measured yet); +inf when left out
        self._bound_m = np.where(self._active, -np.inf, np.inf)
        self._clearance_list = self._clearance.tolist()
        self._q_bound: FloatArray | None = None                 # the q the bounds hold at
        self._dq_abs = np.zeros(dof)
        self.exact_pairs = 0          # pairs measured exactly in the last step
        # the columns of a pair's joints: +1 moving the second side alone, -1 the first alone,
        # 0 both or neither (they move the pair as one body)
        self._relative_support = np.ascontiguousarray(s2 - s1)

    @property
    def distances_m(self) -> FloatArray:
        """Each pair's distance at the last step: exact for the active pairs within
        ``influence_m``, a lower bound (at least ``influence_m``) for the other active ones,
        +inf for pairs left out."""
        return self._bound_m.copy()

    def set_object_pose(self, name: str, T_object_to_base: FloatArray) -> None:
        """Move a scene object (a carried or pushed cube)."""
        gid = self._object_ids[name]
        self.geometry_model.geometryObjects[gid].placement = pin.SE3(
            np.asarray(T_object_to_base[:3, :3]), np.asarray(T_object_to_base[:3, 3]))
        # the motion bound covers the arm only: the object's pairs are measured afresh
        moved = [k for k, (a, b) in enumerate(self._pair_ids) if gid in (a, b) and self._active[k]]
        self._bound_m[moved] = -np.inf

    def set_pair_enabled(self, link: str, object_name: str, enabled: bool) -> None:
        """Allow contact between one link and one object (the fingers and the cube while grasping)."""
        for k, pair in enumerate(self.pairs):
            if _link_of(pair.first) == link and pair.second == object_name:
                self._set_active(k, enabled)

    def set_clearance(self, links: Iterable[str], object_name: str, clearance_m: float) -> None:
        """Another clearance for some links against one object (the hand over the surface it
        picks from)."""
        chosen = set(links)
        for k, pair in enumerate(self.pairs):
            if _link_of(pair.first) in chosen and pair.second == object_name:
                self._clearance[k] = float(clearance_m)
        self._clearance_list = self._clearance.tolist()

    def write_rows_into(self, G: FloatArray, h: FloatArray) -> None:
        """Keep the rows in these arrays from now on (``max_rows x dof`` and ``max_rows``): the
        solver's stacked constraints, which then need no copy each step."""
        if G.shape != self.G.shape or h.shape != self.h.shape:
            raise ValueError(f"rows need shapes {self.G.shape} and {self.h.shape}, got {G.shape} and {h.shape}")
        G[:] = self.G
        h[:] = self.h
        self.G, self.h = G, h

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

    def _cull(self, state: KinematicState) -> list[tuple[float, int, coal.DistanceResult]]:
        """(distance, pair) of the active pairs within influence, measured exactly; the other
        pairs keep lower bounds (the geometry placements are updated when a pair is measured).

        A pair's bound is its distance when last measured, less the most the arm's motion
        since then can have brought it closer (``motion @ |q - q_then|``, summed step by
        step); a pair is measured again once its bound drops below ``influence_m``.
        """
        gm, gd = self.geometry_model, self.geometry_data
        bound = self._bound_m
        q = state.q_rad
        if self._q_bound is None:
            self._q_bound = np.array(q, dtype=float)
        elif self.culling:
            dq_abs = self._dq_abs
            np.subtract(q, self._q_bound, out=dq_abs)
            np.abs(dq_abs, out=dq_abs)
            bound -= self._motion @ dq_abs
            self._q_bound[:] = q
        if not self.culling:
            bound[self._active] = -np.inf       # every active pair measured (the reference)
        influence = self.influence_m
        near: list[tuple[float, int, coal.DistanceResult]] = []
        measured = (bound < influence).nonzero()[0]
        self.exact_pairs = pairs = measured.size
        if not pairs:
            return near
        pin.updateGeometryPlacements(self.model, state.data, gm, gd)
        # GJK from its default guess: a distance depends on the pose alone, not on which steps
        # measured it before (a guess cached from the last measure moves the result within
        # GJK's tolerance), so culled and full measures agree to the bit
        ks = measured.tolist()
        results = [pin.computeDistance(gm, gd, k) for k in ks]
        distances = [result.min_distance for result in results]
        bound[measured] = distances       # one write for every pair measured
        for d, k, result in zip(distances, ks, results, strict=True):
            if d < influence:
                near.append((d, k, result))
        return near

    def compute_qp_inequalities(self, state: KinematicState, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """(G, h): one row for each of the ``max_rows`` closest pairs within influence.

        ``state`` must be up to date (``state.update(q)`` this step).
        """
        near = self._cull(state)
        if len(near) > self.max_rows:
            near = sorted(near, key=lambda item: (item[0], item[1]))[: self.max_rows]
        G, h = self.G, self.h
        m = len(near)
        if self._filled_rows > m:             # spare rows read 0 <= 1
            G[m:self._filled_rows] = 0.0
            h[m:self._filled_rows] = 1.0
        self._filled_rows = m
        self.row_pairs = []
        if m == 0:
            return G, h
        # every row at once: n^T (J_2(p_2) - J_1(p_1)) with the base-frame Jacobian of all
        # joints, n^T v(p) = [n, p x n] . (v_0, w). The witness points differ along the
        # normal (p_2 = p_1 + d n), so p_2 x n = p_1 x n: one weight vector serves both sides,
        # and the pair's relative support picks the joints (and signs) that move it
        xi = min(1.0, self.damping_per_s * dt_s)
        clearance, margin, push = self._clearance_list, self.safety_margin_m, -self.push_out_m
        pairs: list[int] = []
        h_rows: list[float] = []
        flat: list[float] = []      # the rows' weights, six a row, made one array below
        for d, k, res in near:
            # scalar cross products: numpy's per-call cost exceeds the arithmetic at 3 values
            nx, ny, nz = res.normal.tolist()         # from the first geometry to the second
            px, py, pz = res.getNearestPoint1().tolist()
            # negated: G holds -dd (negating the factors negates the product exactly)
            flat += (-nx, -ny, -nz, pz * ny - py * nz, px * nz - pz * nx, py * nx - px * ny)
            pairs.append(k)
            # dd = row @ dq >= -xi (d - clearance), at most a small push when already inside
            h_rows.append(max(xi * (d - clearance[k] - margin), push))
        rows = G[:m]
        np.multiply(np.array(flat).reshape(m, 6) @ state.world_jacobian(),
                    self._relative_support.take(pairs, 0), out=rows)
        if (rows * rows).sum(axis=1).min() < 1e-12:
            # no joint moves a pair (a link turning in place over the table): no row for it
            keep = [i for i in range(m) if float(rows[i] @ rows[i]) >= 1e-12]
            kept = rows[keep]
            pairs, h_rows = [pairs[i] for i in keep], [h_rows[i] for i in keep]
            G[:len(keep)] = kept
            G[len(keep):m] = 0.0
            h[len(keep):m] = 1.0
        h[:len(pairs)] = h_rows
        self.row_pairs = pairs
        return G, h
