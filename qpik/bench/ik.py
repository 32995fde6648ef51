"""``qpik bench ik``: position-level IK on random reachable targets, qpik and its peers.

Targets are the end effector's poses at uniform random configurations inside the limits
(:meth:`qpik.Robot.random_configuration`, seeded), so every one is reachable. Each system
starts from the robot's home configuration, gets the same time budget per target, and
is judged by one independent check: Pinocchio's forward kinematics at the configuration
it returns, within ``tol_position`` (m) and ``tol_orientation`` (rad), inside the joint
limits. The peers:

- TRAC-IK (PyPI ``pytracik``: KDL's Newton iteration and an SQP run side by side, with
  random restarts, until its own timeout), on the URDF's chain from the root link to the
  end effector, with qpik's joint limits (pytracik reads 0 for some of the Panda's) and
  an epsilon of tol/√3 per twist component, so that its own success implies ours;
- ikpy (SciPy's least squares from home, no restarts, no time budget);
- the closed-loop baseline: pink's differential IK iterated from home, as a control loop
  would reach the pose, without restarts, until the budget runs out (and, as the issue's
  baseline, for 500 steps whatever the time).
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin

from ..position_ik import IKSolver, pose_errors
from ..robot import Robot, load_robot

#: The robots of the issue's table (Baxter: its left arm, the rest of it locked by
#: Robot.chain) and the root link of each URDF's chain (TRAC-IK and ikpy need it).
ROBOTS = {"panda": "panda_link0", "ur5": "world", "srs7": "base_link", "baxter": "base"}


def targets(robot: Robot, n: int, seed: int = 0) -> tuple[Robot, list[pin.SE3]]:
    """The arm the IK moves (:meth:`qpik.Robot.chain`) and n reachable targets."""
    chain, _ = robot.chain()
    rng = np.random.default_rng(seed)
    return chain, [chain.frame_pose(q) for q in chain.random_configuration(rng, size=n)]


def check(chain: Robot, q: np.ndarray | None, T: pin.SE3, tol_p: float, tol_o: float) -> bool:
    """The one success test of every system: FK at q within tolerance, q inside limits."""
    if q is None or not np.isfinite(q).all():
        return False
    qt = q[chain.tangent_index]
    if np.any(qt < chain.tangent_q_min - 1e-12) or np.any(qt > chain.tangent_q_max + 1e-12):
        return False
    ep, eo = pose_errors(chain.frame_pose(q), T)
    return ep <= tol_p and eo <= tol_o


def _summary(name: str, ok: list[bool], seconds: list[float], **extra: Any) -> dict[str, Any]:
    ms = np.asarray(seconds) * 1e3
    return {"system": name, "targets": len(ok), "solved": int(sum(ok)),
            "success": float(np.mean(ok)) if ok else math.nan,
            "median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), **extra}


def run_qpik(robot: Robot, chain: Robot, Ts: list[pin.SE3], tol_p: float, tol_o: float,
             budget: float) -> dict[str, Any]:
    solver = IKSolver(robot)
    ok, secs, restarts, statuses = [], [], [], {}
    for k, T in enumerate(Ts):
        r = solver.solve(T, tol_position=tol_p, tol_orientation=tol_o, time_budget=budget,
                         seed=k)
        q = r.q if solver._q_index is None else r.q[solver._q_index]
        ok.append(r.status == "solved" and check(chain, q, T, tol_p, tol_o))
        secs.append(r.time)
        restarts.append(r.restarts)
        statuses[r.status] = statuses.get(r.status, 0) + 1
    return _summary("qpik", ok, secs, statuses=statuses,
                    restarts_mean=float(np.mean(restarts)), restarts_max=int(max(restarts)))


def _tracik(chain: Robot, base: str, tol_p: float, tol_o: float,
            budget: float) -> Callable[[pin.SE3], np.ndarray | None]:
    import pytracik

    eps = min(tol_p, tol_o) / math.sqrt(3.0)
    s = pytracik.TRAC_IK(base, chain.end_effector, chain.urdf_path.read_text(), budget, eps,
                         pytracik.SolveType.Speed)
    pytracik.set_joint_limits(s, chain.tangent_q_min, chain.tangent_q_max)
    home = chain.home.copy()

    def solve(T: pin.SE3) -> np.ndarray | None:
        x = pin.Quaternion(T.rotation)
        r = pytracik.ik(s, home, *T.translation, x.x, x.y, x.z, x.w)
        return None if r[0] < 0 else np.asarray(r[1:])

    return solve


def _ikpy(chain: Robot, base: str) -> Callable[[pin.SE3], np.ndarray | None]:
    import ikpy.chain

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        links = ikpy.chain.Chain.from_urdf_file(str(chain.urdf_path),
                                                base_elements=_urdf_path(chain, base))
    names = [link.name for link in links.links]
    mask = [n in chain.joint_names for n in names]
    links = ikpy.chain.Chain(links.links, active_links_mask=mask)
    where = [names.index(n) for n in chain.joint_names]
    start = np.zeros(len(names))
    start[where] = chain.home

    def solve(T: pin.SE3) -> np.ndarray | None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            full = links.inverse_kinematics_frame(T.homogeneous, initial_position=start,
                                                  orientation_mode="all")
        return np.asarray(full)[where]

    return solve


def _urdf_path(chain: Robot, base: str) -> list[str]:
    """link, joint, link, ... from ``base`` to the end effector in the URDF (ikpy follows
    a URDF's first branch unless told the whole way)."""
    import xml.etree.ElementTree as ET

    parent = {j.find("child").get("link"): (j.get("name"), j.find("parent").get("link"))
              for j in ET.parse(chain.urdf_path).getroot().findall("joint")}
    path, link = [chain.end_effector], chain.end_effector
    while link != base:
        joint, link = parent[link]
        path = [link, joint, *path]
    return path


def _pink_loop(chain: Robot, budget: float | None, tol_p: float,
               tol_o: float, steps: int = 500) -> Callable[[pin.SE3], np.ndarray | None]:
    """pink's differential IK from home, iterated as a loop (dt 0.01 s, gain 1: each
    step asks for the whole error), no restarts, until within tolerance, the budget or
    (budget None) ``steps`` steps. Its QPs by quadprog: with DAQP, pink raises
    NoSolutionFound on most of these targets."""
    import pink
    from pink.exceptions import NoSolutionFound
    from pink.limits import ConfigurationLimit, VelocityLimit

    model = chain.model
    task = pink.tasks.FrameTask(chain.end_effector, position_cost=1.0, orientation_cost=1.0)
    limits = [ConfigurationLimit(model, config_limit_gain=0.5), VelocityLimit(model)]
    dt = 0.01

    def solve(T: pin.SE3) -> np.ndarray | None:
        conf = pink.Configuration(model, model.createData(), chain.home.copy())
        task.set_target(T)
        end = time.perf_counter() + (budget if budget is not None else math.inf)
        q = conf.q
        for _ in range(steps if budget is None else 10**9):
            if time.perf_counter() >= end:
                break
            if check(chain, conf.q, T, tol_p, tol_o):
                return conf.q.copy()
            try:
                v = pink.solve_ik(conf, [task], dt, solver="quadprog", limits=limits)
            except NoSolutionFound:  # one of its known failures: the loop ends there
                solve.failures += 1
                break
            conf.integrate_inplace(v, dt)
            q = conf.q
        return q.copy()

    solve.failures = 0
    return solve


def run_peer(name: str, solve: Callable[[pin.SE3], np.ndarray | None], chain: Robot,
             Ts: list[pin.SE3], tol_p: float, tol_o: float) -> dict[str, Any]:
    ok, secs = [], []
    for T in Ts:
        t0 = time.perf_counter()
        q = solve(T)
        secs.append(time.perf_counter() - t0)
        ok.append(check(chain, q, T, tol_p, tol_o))
    extra = {"exceptions": solve.failures} if hasattr(solve, "failures") else {}
    return _summary(name, ok, secs, **extra)


def throughput(robot: Robot, Ts: list[pin.SE3], budget: float) -> list[dict[str, Any]]:
    """ik_batch's targets per second with 1 and 2 processes and on a local Ray instance
    (started here with 2 CPUs, shut down after); start-up included."""
    from ..batch import ik_batch

    rows = []
    for processes in (1, 2):
        t0 = time.perf_counter()
        res = ik_batch(robot, Ts, processes=processes, time_budget=budget)
        dt = time.perf_counter() - t0
        rows.append({"where": f"{processes} process{'es' if processes > 1 else ''}",
                     "targets": len(Ts), "per_s": len(Ts) / dt,
                     "solved": sum(r.success for r in res)})
    try:
        import ray
    except ImportError:
        rows.append({"where": "ray", "error": "not installed: pip install 'qpik[cluster]'"})
        return rows
    if "RAY_AUTH_TOKEN_PATH" not in os.environ and "RAY_AUTH_TOKEN" not in os.environ:
        import secrets
        import tempfile

        path = os.path.join(tempfile.mkdtemp(prefix="qray"), "token")
        with open(path, "w") as f:
            f.write(secrets.token_hex(32))
        os.environ["RAY_AUTH_TOKEN_PATH"] = path
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        t0 = time.perf_counter()
        res = ik_batch(robot, Ts, address="auto", time_budget=budget)
        dt = time.perf_counter() - t0
        rows.append({"where": "ray (local, 2 CPUs)", "targets": len(Ts),
                     "per_s": len(Ts) / dt, "solved": sum(r.success for r in res)})
    finally:
        ray.shutdown()
    return rows


def ik_benchmark(n: int = 10000, peer_targets: int = 1000, ikpy_targets: int = 200,
                 budget: float = 5e-3, tol_p: float = 1e-6, tol_o: float = 1e-5,
                 robots: tuple[str, ...] = tuple(ROBOTS), seed: int = 0,
                 batch_targets: int = 4000) -> dict[str, Any]:
    """Every robot: qpik on ``n`` targets; TRAC-IK and pink's loop on the first
    ``peer_targets`` of them, ikpy and pink's 500-step loop (slow) on the first
    ``ikpy_targets``; then ik_batch's
    throughput on the Panda."""
    out: dict[str, Any] = {"budget_s": budget, "tol_position_m": tol_p,
                           "tol_orientation_rad": tol_o, "robots": {}}
    for name in robots:
        robot = load_robot(name)
        chain, Ts = targets(robot, n, seed)
        rows = [run_qpik(robot, chain, Ts, tol_p, tol_o, budget)]
        sub = Ts[:peer_targets]
        rows.append({**run_qpik(robot, chain, sub, tol_p, tol_o, budget),
                     "system": "qpik (same targets)"})
        for peer, k in (("TRAC-IK", peer_targets), ("pink loop", peer_targets),
                        ("pink loop, 500 steps", ikpy_targets), ("ikpy", ikpy_targets)):
            try:
                solve = _peer(peer, chain, ROBOTS[name], tol_p, tol_o, budget)
            except ImportError as exc:
                rows.append({"system": peer, "error": f"not installed ({exc.name})"})
                continue
            rows.append(run_peer(peer, solve, chain, Ts[:k], tol_p, tol_o))
        out["robots"][name] = rows
    panda = load_robot("panda")
    _, Ts = targets(panda, batch_targets, seed + 1)
    out["throughput"] = throughput(panda, Ts, budget)
    return out


def _peer(peer: str, chain: Robot, base: str, tol_p: float, tol_o: float,
          budget: float) -> Callable[[pin.SE3], np.ndarray | None]:
    if peer == "TRAC-IK":
        return _tracik(chain, base, tol_p, tol_o, budget)
    if peer == "pink loop":
        return _pink_loop(chain, budget, tol_p, tol_o)
    if peer == "pink loop, 500 steps":
        return _pink_loop(chain, None, tol_p, tol_o, steps=500)
    return _ikpy(chain, base)


def print_ik(res: dict[str, Any]) -> None:
    print(f"\nik scenario: random reachable targets (FK of uniform random configurations), "
          f"tolerance {res['tol_position_m']:g} m / {res['tol_orientation_rad']:g} rad, "
          f"budget {res['budget_s'] * 1e3:g} ms, from home; success checked by FK")
    for name, rows in res["robots"].items():
        print(f"  {name}")
        for row in rows:
            if "error" in row:
                print(f"    {row['system']:20s} {row['error']}")
                continue
            extra = (f"   restarts mean {row['restarts_mean']:.2f} max {row['restarts_max']}"
                     if "restarts_mean" in row else "")
            if row.get("exceptions"):
                extra += f"   ({row['exceptions']} raised NoSolutionFound)"
            print(f"    {row['system']:20s} {row['solved']:6d}/{row['targets']:<6d} "
                  f"{100 * row['success']:7.2f}%   median {row['median_ms']:7.3f} ms   "
                  f"p99 {row['p99_ms']:7.3f} ms{extra}")
    print("  ik_batch throughput (Panda, start-up included)")
    for row in res["throughput"]:
        if "error" in row:
            print(f"    {row['where']:22s} {row['error']}")
        else:
            print(f"    {row['where']:22s} {row['per_s']:8.0f} targets/s   "
                  f"({row['solved']}/{row['targets']} solved)")
