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

import copy
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from . import checks
from .checks import Array
from .errors import ObstacleError
from .geometry import collision_model, cross3
from .obstacle import Obstacle, as_obstacle
from .robot import LWA, Robot

#: Defaults of a collision group: influence distance d_i and security distance d_s (m),
#: and the damper's approach speed ξ at d_i (m/s).
D_I, D_S, XI = 0.10, 0.02, 0.5
#: Coal's GJK tolerance for the distances (m).
GJK_TOLERANCE = 1e-9
#: A polytope's vertices at most this much farther than its nearest point (m) may get
#: rows too (CollisionAvoidance._vertex_rows: the extreme ones along the tangent
#: directions below); a vertex within VERTEX_SAME of the nearest point is that point.
VERTEX_BAND = 0.02
VERTEX_SAME = 1e-9
#: Vertices this close (m) to the extreme along a tangent direction count as tied.
VERTEX_TIE = 1e-9
TANGENT_DIRECTIONS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))
_DIRECTIONS = np.array(TANGENT_DIRECTIONS, dtype=float)  # (a, b): a t₁ + b t₂


@dataclass
class PairDistance:
    """One pair's distance (m; < 0: overlapping by that much), witness points on each
    body and the unit normal from the first to the second, in the base frame."""

    names: tuple[str, str]
    distance: float
    point_a: Array
    point_b: Array
    normal: Array
    #: The pair's index in the group's ``pairs``.
    pair: int = -1


@dataclass
class _Pair:
    a: int                      # robot geometry index
    b: int | None               # robot geometry index (self-collision) or None
    obstacle: Obstacle | None
    names: tuple[str, str]


class CollisionAvoidance:
    """One group of pairs with one (d_i, d_s, ξ, priority): the robot's non-adjacent
    links with each other (``self_collision``) and each link with each of the
    ``obstacles`` (:class:`qpik.Obstacle` or tables of its fields), for a controller of
    period ``dt`` (s); pairs nearer than ``d_i`` (m) approach at most at ``xi`` (m/s),
    never nearer than ``d_s`` (m).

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
        try:
            self.d_i = checks.number(d_i, "d_i")
            self.d_s = checks.number(d_s, "d_s")
            self.xi = checks.number(xi, "xi", positive=True)
        except ValueError as exc:
            raise ObstacleError(f"collision avoidance: {exc}") from None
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
        # copies: moving one (Controller.move_obstacle) moves this group's, not the
        # scenario's (a reset brings it back)
        self.obstacles = [copy.copy(as_obstacle(o, f"obstacles[{i}]"))
                          for i, o in enumerate(obstacles)]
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
        self._vertices = [_polytope_vertices(o.geometry) for o in self.geom.geometryObjects]
        self._shapes = [o.geometry for o in self.geom.geometryObjects]
        self._obstacle_index = {id(o): i for i, o in enumerate(self.obstacles)}
        self._index: tuple[Array, Array] | None = None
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
    def _distance(self, p: _Pair, t: float, index: int = -1,
                  placed: dict[int, Any] | None = None) -> PairDistance:
        """One pair's distance; ``placed`` (key: geometry index, or ``~i`` for obstacle i)
        holds the Coal transforms this call of :meth:`distances` made already."""
        placed = {} if placed is None else placed
        res = coal.DistanceResult()
        d = coal.distance(self._shapes[p.a], self._transform(p.a, None, t, placed),
                          self._shapes[p.b] if p.b is not None else p.obstacle.geometry,
                          self._transform(p.b, p.obstacle, t, placed), self._request, res)
        return PairDistance(p.names, float(d), np.array(res.getNearestPoint1()),
                            np.array(res.getNearestPoint2()), np.array(res.normal), index)

    def _transform(self, g: int | None, obstacle: Obstacle | None, t: float,
                   placed: dict[int, Any]) -> Any:
        """The Coal transform of robot geometry g, or of ``obstacle`` at time t (g None),
        made once per call of :meth:`distances` (a geometry is in many pairs)."""
        key = g if g is not None else ~self._obstacle_index[id(obstacle)]
        tf = placed.get(key)
        if tf is None:
            M = self.gdata.oMg[g] if g is not None else obstacle.placement(t)
            tf = placed[key] = coal.Transform3s(M.rotation, M.translation)
        return tf

    def distances(self, t: float = 0.0, within: float = np.inf,
                  data: pin.Data | None = None) -> list[PairDistance]:
        """The distance of every pair that may be nearer than ``within`` (default: all),
        at the configuration of the robot's last ``update`` (or of ``data``, whose joint
        placements the caller computed) and time t (obstacles moved by their velocity).
        Pairs whose bounding spheres are farther apart than ``within`` are not computed
        (broad phase), except the one that may be nearest."""
        pin.updateGeometryPlacements(self.model, self.robot.data if data is None else data,
                                     self.geom, self.gdata)
        lower = self._lower_bounds(t)
        near = lower < within
        if lower.size and not near.any():
            near[int(np.argmin(lower))] = True
        placed: dict[int, Any] = {}
        self.last = [self._distance(self.pairs[i], t, int(i), placed)
                     for i in np.flatnonzero(near)]
        return self.last

    def _lower_bounds(self, t: float) -> Array:
        """Per pair, a lower bound of its distance from bounding spheres (−inf for a
        half-space): |c_a − c_b| − r_a − r_b, the centres in the base frame."""
        if not self.pairs:
            return np.zeros(0)
        if self._index is None:  # pair → sphere indices, robot spheres first
            self._index = self._sphere_index()
        a, b = self._index
        centres = [M.act(c) for M, (c, _) in zip(self.gdata.oMg, self._spheres, strict=True)]
        radii = [r for _, r in self._spheres]
        for o in self.obstacles:
            c, r = _bounding_sphere(o.geometry)
            M = o.placement(t)
            centres.append(M.act(c))
            radii.append(np.inf if o.shape == "halfspace" else r)  # a bound of −inf
        C, R = np.array(centres), np.array(radii)
        return np.sqrt(((C[a] - C[b]) ** 2).sum(axis=1)) - R[a] - R[b]

    def _sphere_index(self) -> tuple[Array, Array]:
        ng = len(self._spheres)
        names = [o.name for o in self.obstacles]
        a = np.array([p.a for p in self.pairs])
        b = np.array([p.b if p.b is not None else ng + names.index(p.obstacle.name)
                      for p in self.pairs])
        return a, b

    def point_jacobian(self, geometry: int, point: Array,
                       joints: dict[int, tuple[Array, Array]] | None = None) -> Array:
        """J_p (3 x nv): the linear velocity of a point fixed to a geometry's link,
        J_v − [p − o_j]× J_ω (the robot's last ``update``); ``joints`` keeps each joint's
        Jacobian and origin for the other points of one call of :meth:`rows`."""
        j = self.geom.geometryObjects[geometry].parentJoint
        known = None if joints is None else joints.get(j)
        if known is None:
            known = (pin.getJointJacobian(self.model, self.robot.data, j, LWA),
                     self.robot.data.oMi[j].translation)
            if joints is not None:
                joints[j] = known
        J, o = known
        return J[:3] - pin.skew(point - o) @ J[3:]

    def rows(self, t: float = 0.0) -> tuple[Array, Array]:
        """(G, h): the damper's rows G qdot <= h (module doc) for every pair nearer than
        d_i, from the robot's last ``update``, with the obstacles where they are at time
        ``t`` (s); updates ``last`` with every pair's
        distance.

        A polytope's distance is not smooth: where a face of a box or of a mesh's hull
        faces the other body, the witness point is one point of that face, and turning
        the face brings another of its vertices nearer, which the witness point's row
        does not see. So each vertex of a robot's polytope that lies within VERTEX_BAND
        of the nearest point along the normal (and nearer than d_i) gets a row of its
        own, with its own distance d + its offset (:meth:`_vertex_rows`)."""
        n = self.robot.nv
        G, h = [], []
        joints: dict[int, tuple[Array, Array]] = {}
        for d in self.distances(t, self.d_i):
            if d.distance >= self.d_i:
                continue
            p = self.pairs[d.pair]
            G.append(self._row(p, d.normal, d.point_a, d.point_b, joints))
            h.append(self._rhs(p, d.normal, d.distance))
            for g, sign in ((p.a, 1.0), (p.b, -1.0)):
                for v, dist in self._vertex_rows(g, sign, d):
                    pa, pb = (v, d.point_b) if sign > 0 else (d.point_a, v)
                    G.append(self._row(p, d.normal, pa, pb, joints))
                    h.append(self._rhs(p, d.normal, dist))
        if not G:
            return np.zeros((0, n)), np.zeros(0)
        return np.array(G), np.array(h)

    def _row(self, p: _Pair, normal: Array, point_a: Array, point_b: Array,
             joints: dict[int, tuple[Array, Array]] | None = None) -> Array:
        row = normal @ self.point_jacobian(p.a, point_a, joints)
        if p.b is not None:
            row = row - normal @ self.point_jacobian(p.b, point_b, joints)
        return row

    def _rhs(self, p: _Pair, normal: Array, distance: float) -> float:
        rhs = self.xi / (self.d_i - self.d_s) * (distance - self.d_s - self.margin)
        if p.obstacle is not None:
            rhs += float(normal @ p.obstacle.velocity)
        return rhs

    def _vertex_rows(self, g: int | None, sign: float, d: PairDistance
                     ) -> list[tuple[Array, float]]:
        """The vertices of robot geometry g (a polytope) near the pair's nearest point
        that bound its contact face: among those within VERTEX_BAND along the normal
        (and nearer than d_i), the farthest from the nearest point in each of the eight
        directions ±t₁, ±t₂, ±t₁±t₂ of the tangent plane (the corners a small turn of
        the face lowers first; the many vertices between them would only repeat their
        rows). (vertex in the base frame, its distance along the normal), in index
        order."""
        if g is None or self._vertices[g] is None:
            return []
        M = self.gdata.oMg[g]
        W = self._vertices[g] @ M.rotation.T + M.translation
        point = d.point_a if sign > 0 else d.point_b
        off = W - point
        # how much farther than the nearest point each vertex lies along the normal
        dist = d.distance - sign * (off @ d.normal)
        cand = np.flatnonzero(dist < min(self.d_i, d.distance + VERTEX_BAND))
        if cand.size == 0:
            return []
        t1, t2 = tangents(d.normal)
        scores = off[cand] @ (_DIRECTIONS @ np.array([t1, t2])).T  # a column a direction
        best = scores.max(axis=0)
        # per direction, of the vertices tied for its extreme (a box's corners are, up to
        # round-off) the nearest along the normal, then the first: a round-off never
        # decides; a direction whose extreme is the nearest point itself adds none
        tied = np.where(scores >= best - VERTEX_TIE, dist[cand][:, None], np.inf)
        chosen = np.unique(cand[np.argmin(tied, axis=0)[best > VERTEX_SAME]])
        return [(W[i], float(dist[i])) for i in chosen]

    def obstacle(self, name: str) -> tuple[int, Obstacle] | None:
        """The index and the obstacle called ``name`` in this group (None: none)."""
        return next(((i, o) for i, o in enumerate(self.obstacles) if o.name == name), None)

    def display_twin(self) -> CollisionAvoidance:
        """A copy for another thread (the viewer's): its own geometry data, the same
        geometry, pairs and obstacles (so it sees them move)."""
        twin = copy.copy(self)
        twin.gdata = self.geom.createData()
        twin.last = []
        return twin

    def closest(self) -> PairDistance | None:
        """The nearest pair of the last ``rows``/``distances``."""
        return min(self.last, key=lambda d: d.distance) if self.last else None


def _bounding_sphere(geometry: Any) -> tuple[Array, float]:
    """Centre (in the geometry's frame) and radius of a sphere around a shape."""
    geometry.computeLocalAABB()
    return np.array(geometry.aabb_center), float(geometry.aabb_radius)


def _polytope_vertices(geometry: Any) -> Array | None:
    """The vertices of a box or a convex hull in its own frame (None: a smooth shape)."""
    if isinstance(geometry, coal.Box):
        h = np.array(geometry.halfSide)
        return np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1)
                         for sy in (-1, 1) for sz in (-1, 1)])
    if isinstance(geometry, coal.ConvexBase):
        return np.array(geometry.points())[:geometry.num_points]
    return None


def tangents(n: Array) -> tuple[Array, Array]:
    """An orthonormal basis (t₁, t₂) of the plane normal to the unit vector n."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    t1 = cross3(n, e)
    t1 = t1 / np.sqrt(t1 @ t1)
    return t1, cross3(n, t1)
