"""Collision avoidance: a velocity damper on every close pair, as inequality rows.

For a pair (a, b) at distance d with witness points p_a, p_b and unit normal n from a
to b (Coal; d < 0 when they overlap), the distance changes at

    ḋ = nᵀ (v_b − v_a),   v = J_p qdot (+ the obstacle's own velocity),

where J_p = J_v − [p − o_j]× J_ω is the Jacobian of the witness point on its link's
joint j (eq. 3-28 at a point that is not the joint's origin). The velocity damper asks

    ḋ >= −ξ (d − d_s − δ) / (d_i − d_s)   for every pair with d < d_i,

so the pair may approach at most at ξ (m/s) at the influence distance d_i, ever more
slowly as it nears the security distance d_s, and is pushed apart below it. δ is the
step's discretisation margin ½κ(dt·‖v_max‖)²: the largest second-order drift of a point
over one control period (κ the robot's reach bounds |∂²p/∂q²|), so that the distance
after a step (not only its linear prediction) stays above d_s. One row per pair,

    nᵀ (J_a − J_b) qdot <= ξ (d − d_s − δ)/(d_i − d_s) + nᵀ v_b,obstacle,

joins the QP cascade at the group's priority (:class:`qpik.cascade.Inequality`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from . import checks
from .checks import Array
from .errors import ObstacleError
from .geometry import collision_model
from .obstacle import Obstacle, as_obstacle
from .robot import LWA, Robot

#: Defaults of a collision group: influence distance d_i and security distance d_s (m),
#: and the damper's approach speed ξ at d_i (m/s).
D_I, D_S, XI = 0.10, 0.02, 0.5
#: Coal's GJK tolerance for the distances (m).
GJK_TOLERANCE = 1e-9


@dataclass
class PairDistance:
    """One pair's distance (m; < 0: overlapping by that much), witness points on each
    body and the unit normal from the first to the second, in the base frame."""

    names: tuple[str, str]
    distance: float
    point_a: Array
    point_b: Array
    normal: Array


@dataclass
class _Pair:
    a: int                      # robot geometry index
    b: int | None               # robot geometry index (self-collision) or None
    obstacle: Obstacle | None
    names: tuple[str, str]


class CollisionAvoidance:
    """One group of pairs with one (d_i, d_s, ξ, priority): the robot's non-adjacent
    links with each other (``self_collision``) and each link with each obstacle.

    ``pairs`` restricts the group to the listed pairs of names (link or obstacle names),
    ``exclude`` leaves pairs out. Left out as well: pairs on one joint or on adjacent
    joints, the SRDF's disabled pairs and the manifest's ``[collision] exclude``, and
    self pairs already within d_s at the home configuration (``notes`` lists them).
    """

    def __init__(self, robot: Robot, dt: float, obstacles: Iterable[Any] = (),
                 self_collision: bool = True, d_i: float = D_I, d_s: float = D_S,
                 xi: float = XI, priority: int = 0, pairs: Sequence[Sequence[str]] | None = None,
                 exclude: Sequence[Sequence[str]] = ()) -> None:
        self.robot, self.dt = robot, dt
        self.d_i = checks.number(d_i, "d_i")
        self.d_s = checks.number(d_s, "d_s")
        self.xi = checks.number(xi, "xi", positive=True)
        if not 0 <= self.d_s < self.d_i:
            raise ObstacleError(f"collision avoidance: need 0 <= d_s < d_i, got d_s = {d_s}, "
                                f"d_i = {d_i}")
        if self.xi * dt >= self.d_i - self.d_s:
            raise ObstacleError(f"collision avoidance: xi·dt = {self.xi * dt:.3g} m must be "
                                f"below d_i − d_s = {self.d_i - self.d_s:.3g} m (else one "
                                f"step may cross the whole band); at most xi = "
                                f"{(self.d_i - self.d_s) / dt:.3g} m/s at dt = {dt} s")
        if int(priority) != priority or priority < 0:
            raise ObstacleError(f"collision avoidance: priority must be an integer >= 0, "
                                f"got {priority!r}")
        self.priority = int(priority)
        self.obstacles = [as_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)]
        names = [o.name for o in self.obstacles]
        if len(set(names)) != len(names):
            raise ObstacleError(f"obstacle names must be distinct, got {names}")
        self.geom = collision_model(robot)
        self.gdata = self.geom.createData()
        self.model = robot.model
        self.links = [self.model.frames[o.parentFrame].name for o in self.geom.geometryObjects]
        clash = set(names) & set(self.links)
        if clash:
            raise ObstacleError(f"obstacle names {sorted(clash)} are link names of "
                                f"{robot.name}: pick others")
        v_bar = float(np.linalg.norm(np.where(np.isfinite(robot.v_max), robot.v_max, 0.0)))
        self.margin = 0.5 * max(robot.reach, 1.0) * (dt * v_bar) ** 2
        self.notes: list[str] = []
        self._request = coal.DistanceRequest()
        # GJK to well below the distances that matter, so that ḋ is resolved too
        self._request.gjk_tolerance = GJK_TOLERANCE
        self._spheres = [_bounding_sphere(o.geometry) for o in self.geom.geometryObjects]
        self.pairs = self._select(bool(self_collision), pairs, exclude)
        self.last: list[PairDistance] = []

    # -- pairs ------------------------------------------------------------------------
    def _select(self, self_collision: bool, pairs, exclude) -> list[_Pair]:
        known = set(self.links) | {o.name for o in self.obstacles}
        wanted = None if pairs is None else {self._pair_key(p, known, "pairs") for p in pairs}
        left_out = {self._pair_key(p, known, "exclude") for p in exclude}
        left_out |= {self._pair_key(p, known, "robot [collision] exclude")
                     for p in self.robot.collision.get("exclude", [])}
        out = []
        objs = self.geom.geometryObjects
        if self_collision:
            disabled = self._srdf_disabled()
            for i in range(len(objs)):
                for j in range(i + 1, len(objs)):
                    ja, jb = objs[i].parentJoint, objs[j].parentJoint
                    names = (self.links[i], self.links[j])
                    key = frozenset(names)
                    if ja == jb or self.model.parents[ja] == jb or self.model.parents[jb] == ja:
                        continue  # adjacent links touch at their joint by design
                    if frozenset((i, j)) in disabled or key in left_out:
                        continue
                    if wanted is not None and key not in wanted:
                        continue
                    out.append(_Pair(i, j, None, names))
            out = self._drop_touching_at_home(out)
        for i, obj in enumerate(objs):
            if obj.parentJoint == 0:
                continue  # the fixed base cannot keep away from anything
            for o in self.obstacles:
                key = frozenset((self.links[i], o.name))
                if key in left_out or (wanted is not None and key not in wanted):
                    continue
                out.append(_Pair(i, None, o, (self.links[i], o.name)))
        return out

    def _pair_key(self, pair: Any, known: set[str], key: str) -> frozenset[str]:
        if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                or not all(isinstance(s, str) for s in pair)):
            raise ObstacleError(f"collision avoidance: {key}: each entry must be two names, "
                                f"got {pair!r}")
        for name in pair:
            if name not in known:
                raise ObstacleError(f"collision avoidance: {key}: {name!r} is neither a "
                                    f"link with collision geometry nor an obstacle; known: "
                                    f"{sorted(known)}")
        return frozenset(pair)

    def _srdf_disabled(self) -> set[frozenset[int]]:
        srdf = self.robot.collision.get("srdf")
        if srdf is None:
            return set()
        g = self.geom.copy()
        g.addAllCollisionPairs()
        every = {frozenset((p.first, p.second)) for p in g.collisionPairs}
        pin.removeCollisionPairs(self.model, g, str(srdf))
        kept = {frozenset((p.first, p.second)) for p in g.collisionPairs}
        return every - kept

    def _drop_touching_at_home(self, pairs: list[_Pair]) -> list[_Pair]:
        if not pairs or self.robot.home.size != self.robot.nq:
            return pairs
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, self.robot.home)
        pin.updateGeometryPlacements(self.model, data, self.geom, self.gdata)
        kept = []
        for p in pairs:
            d = self._distance(p, 0.0)
            if d.distance <= self.d_s:
                self.notes.append(f"{p.names[0]}–{p.names[1]} left out: {d.distance:.3g} m "
                                  f"apart at the home configuration (d_s = {self.d_s})")
            else:
                kept.append(p)
        return kept

    # -- distances and rows --------------------------------------------------------------
    def _distance(self, p: _Pair, t: float) -> PairDistance:
        oMa = self.gdata.oMg[p.a]
        if p.b is not None:
            oMb, gb = self.gdata.oMg[p.b], self.geom.geometryObjects[p.b].geometry
        else:
            oMb, gb = p.obstacle.placement(t), p.obstacle.geometry
        res = coal.DistanceResult()
        d = coal.distance(self.geom.geometryObjects[p.a].geometry,
                          coal.Transform3s(oMa.rotation, oMa.translation), gb,
                          coal.Transform3s(oMb.rotation, oMb.translation), self._request, res)
        return PairDistance(p.names, float(d), np.array(res.getNearestPoint1()),
                            np.array(res.getNearestPoint2()), np.array(res.normal))

    def distances(self, t: float = 0.0, within: float = np.inf) -> list[PairDistance]:
        """The distance of every pair that may be nearer than ``within`` (default: all),
        at the configuration of the robot's last ``update`` and time t (obstacles moved
        by their velocity). Pairs whose bounding spheres are farther apart than
        ``within`` are not computed (broad phase), except the one that may be nearest."""
        pin.updateGeometryPlacements(self.model, self.robot.data, self.geom, self.gdata)
        lower = np.array([self._lower_bound(p, t) for p in self.pairs])
        near = lower < within
        if lower.size and not near.any():
            near[int(np.argmin(lower))] = True
        self.last = [self._distance(p, t) for p, k in zip(self.pairs, near, strict=True) if k]
        return self.last

    def _center(self, geometry: int) -> tuple[Array, float]:
        c, r = self._spheres[geometry]
        oMg = self.gdata.oMg[geometry]
        return oMg.rotation @ c + oMg.translation, r

    def _lower_bound(self, p: _Pair, t: float) -> float:
        """A lower bound of the pair's distance from bounding spheres (−inf: none)."""
        ca, ra = self._center(p.a)
        if p.b is not None:
            cb, rb = self._center(p.b)
        else:
            if p.obstacle.shape == "halfspace":
                return -np.inf
            c, rb = _bounding_sphere(p.obstacle.geometry)
            M = p.obstacle.placement(t)
            cb = M.rotation @ c + M.translation
        return float(np.linalg.norm(ca - cb)) - ra - rb

    def point_jacobian(self, geometry: int, point: Array) -> Array:
        """J_p (3 x nv): the linear velocity of a point fixed to a geometry's link,
        J_v − [p − o_j]× J_ω (the robot's last ``update``)."""
        j = self.geom.geometryObjects[geometry].parentJoint
        J = pin.getJointJacobian(self.model, self.robot.data, j, LWA)
        r = point - self.robot.data.oMi[j].translation
        return J[:3] - pin.skew(r) @ J[3:]

    def rows(self, t: float = 0.0) -> tuple[Array, Array]:
        """(G, h): one row G qdot <= h per pair nearer than d_i (module doc), from the
        robot's last ``update``; updates ``last`` with every pair's distance."""
        n = self.robot.nv
        G, h = [], []
        scale = self.xi / (self.d_i - self.d_s)
        by_names = {p.names: p for p in self.pairs}
        for d in self.distances(t, self.d_i):
            if d.distance >= self.d_i:
                continue
            p = by_names[d.names]
            row = d.normal @ self.point_jacobian(p.a, d.point_a)
            rhs = scale * (d.distance - self.d_s - self.margin)
            if p.b is not None:
                row = row - d.normal @ self.point_jacobian(p.b, d.point_b)
            else:
                rhs += float(d.normal @ p.obstacle.velocity)
            G.append(row)
            h.append(rhs)
        if not G:
            return np.zeros((0, n)), np.zeros(0)
        return np.array(G), np.array(h)

    def closest(self) -> PairDistance | None:
        """The nearest pair of the last ``rows``/``distances``."""
        return min(self.last, key=lambda d: d.distance) if self.last else None


def _bounding_sphere(geometry: Any) -> tuple[Array, float]:
    """Centre (in the geometry's frame) and radius of a sphere around a shape."""
    geometry.computeLocalAABB()
    return np.array(geometry.aabb_center), float(geometry.aabb_radius)
