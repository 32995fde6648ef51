"""The bench scenarios and their timing loops.

Every system is timed on the same configuration at every step (lockstep: all of them
solve at the configuration that qpik's compiled step produced), so that its joint
velocity can be compared with qpik's before any time is compared.

- ``peer``: pink's, mink's and PlaCo's own problem on the Panda — a pose task on the
  flange (SE(3)-log error, cost 1) plus a posture task (cost 1e-3), configuration and
  velocity limits, damping 1e-12, dt = 10 ms — with the target moving on a 10 cm circle
  (one turn per 2 s), so that the QP is live every step. Two variants: ``inactive``
  (the circle within reach, bounds mostly inactive) and ``binding`` (the same circle
  1.5 m away, out of reach: the velocity limits saturate).
- ``seed``: the chapter's problem — the hand's pose as a hard equality with W at
  priority 0, the elbow at priority 1, limits — with both methods.
- ``scale``: the peer problem on serial chains of 7 to 56 joints and on Baxter.
- ``overhead``: a step called from Python against the same step timed inside C++.
- ``static`` (extra): the former peer scenario, a fixed target 10 cm away, dt = 1 ms,
  with every QP backend of pink and mink.
- ``qp`` (extra): the reusable VelocityQP against the one-shot function.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..controller import Controller
from ..qp import VelocityQP, solve_velocity_qp
from ..robot import Robot, load_robot
from ..tasks import ElbowTask, PoseTask, PostureTask
from ..trajectory import Sine
from . import peers

DT = 1e-2  # the moving-target peer scenario
DT_FAST = 1e-3  # seed and static
RADIUS, PERIOD = 0.10, 2.0
FAR = np.array([1.5, 0.0, 0.0])  # the binding variant's circle: out of the Panda's reach
VARIANTS = ("inactive", "binding")
#: Seconds of busy CPU right before each timed loop that follows a wait, in qpik's
#: process and in a peer's worker alike: this machine's CPU comes back from an idle wait
#: (qpik's process waiting on a peer's subprocess) at about half speed for up to a
#: second. Measured: the binding streaming loop 5.9 µs a step warm, 10-12 µs in its
#: first 25 ms after a 1 s sleep, still after 0.5 s of spinning, not after 1 s.
WARM_SECONDS = 1.0


def spin(seconds: float | None = None) -> None:
    """Keep the CPU busy for ``seconds`` (default WARM_SECONDS, read at the call)."""
    end = time.perf_counter() + (WARM_SECONDS if seconds is None else seconds)
    while time.perf_counter() < end:
        pass


def _stats(us: list[float]) -> tuple[float, float, float]:
    """(median, p99, max) of step times (µs); NaN where every step failed."""
    a = np.asarray(us)
    if a.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def circle_target(T0: pin.SE3, t: float, variant: str = "inactive",
                  radius: float = RADIUS) -> pin.SE3:
    """T0 moved on a circle in its x-y plane (base axes), one turn per PERIOD seconds."""
    w = 2 * np.pi / PERIOD
    offset = radius * np.array([np.cos(w * t) - 1.0, np.sin(w * t), 0.0])
    if variant == "binding":
        offset = offset + FAR
    return pin.SE3(T0.rotation, T0.translation + offset)


def peer_controller(robot: Robot, q0: np.ndarray, target: pin.SE3, engine: str = "auto",
                    solver: str | None = None, frame: str | None = None,
                    dt: float = DT) -> Controller:
    """pink's/mink's problem in qpik terms: one level, the pose (log error, gain 1/dt so
    that ṗ = e/dt: the peers ask J Δq = e) and the posture (weight cost² = 1e-6), their
    Tikhonov damping 1e-12, and the same limits (gain 0.5)."""
    c = Controller(robot, dt, solver=solver, limit_gain=0.5, tikhonov=1e-12, engine=engine)
    c.add_task(PoseTask(frame or robot.end_effector, target=target, gain=1.0 / dt,
                        error="log"), 0, 1.0)
    c.add_task(PostureTask(q0, gain=1.0 / dt), 0, peers.POSTURE_COST**2)
    return c


def placo_controller(robot: Robot, q0: np.ndarray, target: pin.SE3, frame: str,
                     dt: float = DT, engine: str = "compiled") -> Controller:
    """PlaCo's formulation in qpik terms (see placo_worker.py): the split pose error (world
    position difference and rotation vector, base axes: qpik's ``error="split"``), the
    same weights as pink's problem, joint limits with no gain (limit_gain 1), velocity
    limits and the damping 1e-12."""
    c = Controller(robot, dt, limit_gain=1.0, tikhonov=1e-12, engine=engine)
    c.add_task(PoseTask(frame, target=target, gain=1.0 / dt, error="split"), 0, 1.0)
    c.add_task(PostureTask(q0, gain=1.0 / dt), 0, peers.POSTURE_COST**2)
    return c


class _Qpik:
    """qpik as a bench system, timed on its hot path (``Controller.step``; the next
    configuration it returns is not used: every system replays the same ones)."""

    def __init__(self, c: Controller) -> None:
        self.c = c
        self.pose = c.levels[0][0]

    def set_target(self, T: pin.SE3) -> None:
        self.pose.set_target(T)

    def solve(self, q: np.ndarray, solver: str, options: dict[str, Any]) -> None:
        self.c.step(q)

    def velocity(self) -> np.ndarray:
        """The joint velocity of the last solve (read outside the timed call)."""
        return self.c.last.qdot


BLOCK = 100  # steps per system and round: block-interleaved timing


def _replay(systems: dict[str, tuple[Any, str, np.ndarray | None]], qs: list[np.ndarray],
            targets: list[pin.SE3] | None, warmup: int
            ) -> tuple[dict[str, list[float]], dict[str, float], dict[str, list]]:
    """Time every system on the recorded configurations, block-interleaved (each system
    runs BLOCK steps in turn, so that none pays for another's cache footprint), and its
    joint velocities against the reference given with it (None: not compared). A step
    that raises (pink's NoSolutionFound with proxqp, say) is not timed: it is counted in
    ``failures[name]`` = [steps, the first error]; the bench goes on."""
    times = {k: [] for k in systems}
    diff = {k: 0.0 for k, (_, _, ref) in systems.items() if ref is not None}
    failures: dict[str, list] = {}
    for start in range(0, len(qs), BLOCK):
        for name, (system, solver, ref) in systems.items():
            options = peers.PEER_OPTIONS.get(solver, {}) if name.startswith(("pink", "mink")) \
                else {}
            for k in range(start, min(start + BLOCK, len(qs))):
                if targets is not None:
                    system.set_target(targets[k])
                t0 = time.perf_counter()
                try:
                    v = system.solve(qs[k], solver, options)
                except Exception as exc:  # a peer's failure is a row's, not the bench's
                    fail = failures.setdefault(name, [0, f"{type(exc).__name__}: {exc}"])
                    fail[0] += 1
                    continue
                t1 = time.perf_counter()
                if k >= warmup:
                    times[name].append((t1 - t0) * 1e6)
                if ref is not None:
                    v = system.velocity() if v is None else v
                    diff[name] = max(diff[name], float(np.abs(v - ref[k]).max()))
    return times, diff, failures


def _record(c: Controller, T0: pin.SE3, n: int, variant: str = "inactive",
            radius: float = RADIUS) -> tuple[list[np.ndarray], list[pin.SE3], np.ndarray]:
    """qpik compiled's closed loop on the moving target: configurations, targets, qdot."""
    pose = c.levels[0][0]
    q = c.robot.home.copy()
    qs, targets, qdots = [], [], []
    for k in range(n):
        T = circle_target(T0, k * c.dt, variant, radius)
        pose.set_target(T)
        qs.append(q.copy())
        targets.append(T)
        q = c.step(q)
        qdots.append(c.last.qdot)
    return qs, targets, np.asarray(qdots)


def _active_fraction(c: Controller, qs: list[np.ndarray], targets: list[pin.SE3],
                     warmup: int) -> float:
    pose = c.levels[0][0]
    active = 0
    for q, T in zip(qs[warmup:], targets[warmup:], strict=True):
        pose.set_target(T)
        sol = c.solve(q)
        active += bool(sol.active_lower.size or sol.active_upper.size)
    return active / max(1, len(qs) - warmup)


def peer(variant: str, solvers: list[str], steps: int = 2000, warmup: int = 100,
         placo_python: str | None = None) -> dict[str, Any]:
    """Every system on the moving-target Panda, on qpik compiled's trajectory."""
    robot = load_robot("panda")
    q0 = robot.home.copy()
    T0 = robot.frame_pose(q0, peers.FRAME)
    target = circle_target(T0, 0.0, variant)
    comp = peer_controller(robot, q0, target, "compiled", frame=peers.FRAME)
    qs, targets, qdot = _record(comp, T0, warmup + steps, variant)
    comp_placo = placo_controller(robot, q0, target, peers.FRAME)
    systems: dict[str, tuple[Any, str, np.ndarray | None]] = {
        "qpik compiled": (_Qpik(comp), "", None), PLACO_FORM: (_Qpik(comp_placo), "", None)}
    missing = peers.missing()
    for solver in solvers:
        ref = peer_controller(robot, q0, target, "reference", solver, frame=peers.FRAME)
        systems[f"qpik reference/{solver}"] = (_Qpik(ref), solver, qdot)
        if not missing:
            systems[f"pink/{solver}"] = (peers.PinkPeer(robot, q0, target, DT), solver, qdot)
            systems[f"mink/{solver}"] = (peers.MinkPeer(robot, q0, target, DT), solver, qdot)
    times, diff, failures = _replay(systems, qs, targets, warmup)
    rows = [_row(name, us, diff.get(name), failures.get(name)) for name, us in times.items()]
    out: dict[str, Any] = {"scenario": "peer", "variant": variant, "robot": "panda",
                           "steps": steps, "dt": DT, "rows": rows,
                           "bound_active_fraction": _active_fraction(comp, qs, targets,
                                                                     warmup)}
    placo = _placo(placo_python, robot, qs, targets, warmup,
                   _velocities(comp_placo, qs, targets))
    if isinstance(placo, dict):
        rows.append(placo)
    else:
        out["placo"] = placo
    if missing:
        out["missing"] = f"pip install -e '.[bench]' (missing: {', '.join(missing)})"
    out["ratios"] = _ratios(rows)
    return out


def _velocities(c: Controller, qs: list[np.ndarray], targets: list[pin.SE3]) -> np.ndarray:
    """A controller's joint velocities at the given configurations and targets."""
    pose = c.levels[0][0]
    out = []
    for q, T in zip(qs, targets, strict=True):
        pose.set_target(T)
        out.append(c.solve(q).qdot)
    return np.asarray(out)


def _row(name: str, us: list[float], diff: float | None,
         failure: list | None = None) -> dict[str, Any]:
    med, p99, top = _stats(us)
    row = {"system": name, "median_us": med, "p99_us": p99, "max_us": top}
    if diff is not None:
        row["max_velocity_difference"] = diff
    if failure is not None:
        row["failed_steps"], row["failure"] = failure
    return row


#: The row of qpik compiled solving PlaCo's formulation (compared with PlaCo).
PLACO_FORM = "qpik compiled, PlaCo's form"


def _ratios(rows: list[dict[str, Any]]) -> dict[str, float]:
    """qpik compiled's median over each peer's, where the problems are the same (1e-6):
    PlaCo against qpik on PlaCo's formulation, every other peer against pink's."""
    med = {r["system"]: r["median_us"] for r in rows}
    out = {}
    for r in rows:
        name = r["system"]
        if name.startswith("qpik compiled") or r.get("max_velocity_difference", 1.0) > 1e-6 \
                or r.get("failed_steps"):
            continue
        base = PLACO_FORM if name == "placo" else "qpik compiled"
        if base in med:
            out[f"{base}/{name}"] = med[base] / r["median_us"]
    return out


def _placo(python: str | None, robot: Robot, qs: list[np.ndarray], targets: list[pin.SE3],
           warmup: int, qdot_qpik: np.ndarray, dt: float = DT,
           frame: str = peers.FRAME) -> dict[str, Any] | str:
    """PlaCo on the same configurations, in its own environment (it pins pin 3.8), its
    joint velocities against qpik's on PlaCo's formulation (``qdot_qpik``)."""
    from . import placo_peer

    try:
        res = placo_peer.run(python, robot, frame, qs, [T.homogeneous for T in targets], dt,
                             peers.POSTURE_COST)
    except placo_peer.PlacoUnavailable as exc:
        return str(exc)
    row = _row("placo", res["us"][warmup:],
               float(np.abs(np.asarray(res["qdot"]) - qdot_qpik).max()))
    row["version"] = res["version"]
    return row


def seed_controller(robot: Robot, method: str, engine: str = "auto",
                    solver: str | None = None) -> Controller:
    """The chapter's problem: the hand's pose a hard equality with W (eq. 3-43), the
    elbow's position at priority 1 following a sine, limits."""
    W = np.array([2.0, 2.0, 1.5, 1.5, 1.0, 1.0, 1.0])
    c = Controller(robot, DT_FAST, W=W, solver=solver, method=method, engine=engine)
    c.add_task(PoseTask(gain=1000.0), 0)
    c.add_task(ElbowTask(gain=10.0).follow(Sine(0.1, 1, 4.0)), 1)
    return c


def seed(steps: int = 2000, warmup: int = 200, solver: str = "daqp") -> dict[str, Any]:
    """The chapter's problem on the Panda, both methods, compiled and reference, on the
    trajectory of the compiled QP cascade (the elbow's sine runs on each one's clock)."""
    robot = load_robot("panda")
    rec = seed_controller(robot, "qp", "compiled")
    q = robot.home.copy()
    qs = []
    for _ in range(warmup + steps):
        qs.append(q.copy())
        q = rec.step(q)
    rows = []
    for method in ("qp", "nullspace"):
        comp = seed_controller(robot, method, "compiled")
        ref = _Qpik(seed_controller(robot, method, "reference", solver))
        qdot = []
        for k, q in enumerate(qs):  # the compiled joint velocities to compare with
            comp.time = k * DT_FAST
            qdot.append(comp.solve(q).qdot)
        comp.time = 0.0
        systems = {"qpik compiled": (_Qpik(comp), "", None),
                   f"qpik reference/{solver}": (ref, solver, np.asarray(qdot))}
        times, diff, failures = _replay(systems, qs, None, warmup)
        rows += [{**_row(name, us, diff.get(name), failures.get(name)), "method": method}
                 for name, us in times.items()]
    return {"scenario": "seed", "robot": "panda", "steps": steps, "dt": DT_FAST,
            "rows": rows}


def chain_urdf(n: int) -> str:
    """A serial chain of n revolute joints alternating z, y, 0.1 m apart, as URDF."""
    links = ['<link name="base"/>'] + [f'<link name="link{i}"/>' for i in range(n)]
    joints = []
    for i in range(n):
        parent = "base" if i == 0 else f"link{i - 1}"
        axis = "0 0 1" if i % 2 == 0 else "0 1 0"
        z = 0.0 if i == 0 else 0.1
        joints.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="link{i}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>'
            f'<limit lower="-3" upper="3" velocity="3" effort="100"/></joint>')
    links.append('<link name="tip"/>')
    joints.append(f'<joint name="tip_joint" type="fixed"><parent link="link{n - 1}"/>'
                  '<child link="tip"/><origin xyz="0 0 0.1"/></joint>')
    return f'<robot name="chain{n}">{"".join(links)}{"".join(joints)}</robot>'


_CHAIN_DIR = Path(tempfile.gettempdir()) / "qpik-bench-chains"


def chain_robot(n: int) -> Robot:
    """The chain of ``chain_urdf`` loaded like any robot (from a URDF file)."""
    _CHAIN_DIR.mkdir(exist_ok=True)
    path = _CHAIN_DIR / f"chain{n}.urdf"
    path.write_text(chain_urdf(n))
    home = list(np.tile([0.3, 0.5], n // 2 + 1)[:n])
    return load_robot(path, end_effector="tip", elbow=f"link{n // 2}", home=home)


def scale(steps: int = 500, warmup: int = 50, solver: str = "daqp",
          placo_python: str | None = None) -> dict[str, Any]:
    """µs per step against n on the peer problem (2 cm circle): qpik compiled and
    reference, pink and PlaCo, on serial chains of 7..56 joints and on Baxter."""
    robots = [chain_robot(n) for n in (7, 14, 28, 56)] + [load_robot("baxter")]
    have_pink = "pin-pink" not in peers.missing()
    rows = []
    for robot in robots:
        q0 = robot.home.copy()
        T0 = robot.frame_pose(q0)
        comp = peer_controller(robot, q0, T0, "compiled")
        qs, targets, qdot = _record(comp, T0, warmup + steps, radius=0.02)
        comp_placo = placo_controller(robot, q0, T0, robot.end_effector)
        systems: dict[str, tuple[Any, str, np.ndarray | None]] = {
            "qpik compiled": (_Qpik(comp), "", None), PLACO_FORM: (_Qpik(comp_placo), "", None),
            "qpik reference": (_Qpik(peer_controller(robot, q0, T0, "reference", solver)),
                               solver, qdot)}
        if have_pink:
            systems["pink"] = (peers.PinkPeer(robot, q0, T0, DT, frame=robot.end_effector),
                               solver, qdot)
        times, diff, failures = _replay(systems, qs, targets, warmup)
        for name, us in times.items():
            rows.append({**_row(name, us, diff.get(name), failures.get(name)),
                         "robot": robot.name, "n": robot.nv})
        placo = _placo(placo_python, robot, qs, targets, warmup,
                       _velocities(comp_placo, qs, targets), frame=robot.end_effector)
        if isinstance(placo, dict):
            rows.append({**placo, "robot": robot.name, "n": robot.nv})
    exponents = {}
    for name in ("qpik compiled", PLACO_FORM, "qpik reference", "pink", "placo"):
        chains = [r for r in rows if r["system"] == name and r["robot"].startswith("chain")
                  and math.isfinite(r["median_us"])]
        if len(chains) >= 2:
            exponents[name] = float(np.polyfit(np.log([r["n"] for r in chains]),
                                               np.log([r["median_us"] for r in chains]), 1)[0])
    return {"scenario": "scale", "rows": rows, "growth_exponent": exponents,
            "note": "exponent: slope of log(median µs) against log(n) over the chains; mink "
                    "is not run here (it needs an MJCF model of each synthetic chain)"}


def overhead(steps: int = 3000, warmup: int = 200) -> dict[str, Any]:
    """A compiled step called from Python (Controller.step) against the same step timed
    inside C++ (its own clock, around the whole step but the call itself)."""
    robot = load_robot("panda")
    q0 = robot.home.copy()
    T0 = robot.frame_pose(q0, peers.FRAME)
    rows = []
    for name, c in (("peer", peer_controller(robot, q0, circle_target(T0, 0.0), "compiled",
                                             frame=peers.FRAME)),
                    ("seed qp", seed_controller(robot, "qp", "compiled")),
                    ("seed nullspace", seed_controller(robot, "nullspace", "compiled"))):
        assert c.engine == "compiled", c.engine_reason
        core = c._compiled.core
        pose = c.levels[0][0] if name == "peer" else None
        q = q0.copy()
        py, cpp = [], []
        for k in range(warmup + steps):
            if pose is not None:
                pose.set_target(circle_target(T0, k * DT))
            t0 = time.perf_counter()
            q = c.step(q)
            t1 = time.perf_counter()
            if k >= warmup:
                py.append((t1 - t0) * 1e6)
                cpp.append(core.timing.total * 1e6)
        rows.append({"problem": name, "python_median_us": _stats(py)[0],
                     "cpp_median_us": _stats(cpp)[0],
                     "overhead_us": _stats(py)[0] - _stats(cpp)[0]})
    return {"scenario": "overhead", "rows": rows}


def static(solvers: list[str], steps: int = 2000, warmup: int = 200) -> dict[str, Any]:
    """The former peer scenario: a fixed target 10 cm away (and turned 0.3 rad), dt 1 ms;
    most steps are taken once the target is reached (bounds inactive)."""
    robot = load_robot("panda")
    q0 = robot.home.copy()
    target = peers.peer_target(robot, q0)
    missing = peers.missing()
    rows, diffs = [], {}
    for solver in solvers:
        comp = peer_controller(robot, q0, target, "compiled", frame=peers.FRAME, dt=DT_FAST)
        systems: dict[str, Any] = {"qpik reference": _Qpik(peer_controller(
            robot, q0, target, "reference", solver, peers.FRAME, DT_FAST))}
        if not missing:
            systems["pink"] = peers.PinkPeer(robot, q0, target, DT_FAST)
            systems["mink"] = peers.MinkPeer(robot, q0, target, DT_FAST)
        options = peers.PEER_OPTIONS.get(solver, {})
        times: dict[str, list[float]] = {"qpik compiled": [], **{k: [] for k in systems}}
        diff = {k: 0.0 for k in systems}
        q = q0.copy()
        for k in range(warmup + steps):
            t0 = time.perf_counter()
            q_next = comp.step(q)
            t1 = time.perf_counter()
            v_ref = comp.last.qdot
            if k >= warmup:
                times["qpik compiled"].append((t1 - t0) * 1e6)
            for name, system in systems.items():
                t0 = time.perf_counter()
                v = system.solve(q, solver, {} if name.startswith("qpik") else options)
                t1 = time.perf_counter()
                if k >= warmup:
                    times[name].append((t1 - t0) * 1e6)
                diff[name] = max(diff[name], float(np.abs(v - v_ref).max()))
            q = q_next
        for name, us in times.items():
            rows.append({**_row(name, us, diff.get(name)), "solver": solver})
            if name in diff:
                diffs[f"{name}/{solver}"] = diff[name]
    out = {"scenario": "static", "robot": "panda", "steps": steps, "rows": rows,
           "velocity_difference": diffs,
           "max_velocity_difference": max(diffs.values()) if diffs else None}
    if missing:
        out["missing"] = f"pip install -e '.[bench]' (missing: {', '.join(missing)})"
    return out


def qp(solvers: list[str], calls: int = 300) -> dict[str, Any]:
    """The reusable VelocityQP against the one-shot solve_velocity_qp, 6 x 7 problems."""
    rng = np.random.default_rng(0)
    problems = []
    for _ in range(calls):
        J = rng.standard_normal((6, 7))
        A = rng.standard_normal((7, 7))
        problems.append((J, A @ A.T / 7 + 0.3 * np.eye(7), rng.standard_normal(6)))
    rows = []
    for solver in solvers:
        reusable = VelocityQP(7, 6, solver=solver)
        t_re, t_one = [], []
        for J, W, p in problems:
            t0 = time.perf_counter()
            reusable.solve(J, p, W, -100.0, 100.0)
            t1 = time.perf_counter()
            solve_velocity_qp(J, p, W, -100.0, 100.0, solver=solver)
            t2 = time.perf_counter()
            t_re.append((t1 - t0) * 1e6)
            t_one.append((t2 - t1) * 1e6)
        rows.append({"solver": solver, "reusable_median_us": _stats(t_re)[0],
                     "one_shot_median_us": _stats(t_one)[0]})
    return {"scenario": "qp", "rows": rows}
