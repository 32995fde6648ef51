"""``qpik bench stream``: what a user's own loop costs beyond the bare compiled step
(issue 25), and what a streamed feedforward buys on a plant.

The loops run on the moving-target Panda of the peer scenario (PlaCo's formulation, the
flange's pose and a posture at 1e-3, limits, dt 10 ms, the target on a 10 cm circle,
every target made beforehand), the garbage collector on, block-interleaved (each loop
runs BLOCK steps in turn) so that they share the machine's state:

- ``step``: ``ctrl.step(q)`` with the target set outside the clock, the bare step;
- ``stream``: ``hand.set_target(T)`` and ``ctrl.step(q)``, a teleoperation loop;
- ``stream, velocity``: the same with the target's twist, ``set_target(T, v)``;
- ``solve(q).qdot``: what a pink or mink user writes to get the joint velocity;
- ``step(q, out=buf)``: the step into the caller's array;
- PlaCo's own loop on the same targets (``frame.T_world_frame = T``, then its
  ``update_kinematics`` and ``solve``), in its environment;
- ``stream, bounds binding``: the target and the step together again, with the circle
  1.5 m away (the peer scenario's binding variant), the velocity bounds active, beside
  PlaCo's; both replay qpik's closed loop, so that they time the same configurations.
  (In their own closed loops both would shake toward that circle: PlaCo's formulation
  asks ṗ = e/dt without step damping, and qpik on it solves PlaCo's problem, to 1e-10;
  qpik's own hierarchy, the pose at gain 1 above the posture, follows the far circle
  without a shake, its joints below 0.11 rad/s.)

- ``user task`` against ``built-in task``: the Panda's hand pose but its height (gain 1)
  streamed on the circle, and beside it at priority 0 the height as a 1-D task, the
  posture below: a user's own (:class:`qpik.examples.height.Height`, six lines of Python
  called back by the compiled step) against a built-in z-position task in its place;
  and the user's loop against the reference engine and against the built-in one on the
  same targets (issue 25: ≤ 2x, equal to 1e-9).

qpik's loops and PlaCo's take turns ROUNDS times, each timed loop after a second of
busy CPU (scenarios.WARM_SECONDS); each row gives the median, p99 and maximum of a step
(µs) in its median round, each ratio is the median of the rounds' ratios. The plant
part: the Panda's hand on a 3-D Lissajous (8 cm, 2.1 rad/s) at acceleration level on
the MuJoCo plant, the target streamed with and without its velocity and acceleration
(gain 100).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pinocchio as pin

from ..robot import load_robot
from ..tasks import PoseTask, PostureTask
from . import peers
from .scenarios import DT, _record, _stats, circle_target, placo_controller, spin

BLOCK = 100
#: The streaming loop with the velocity bounds active (:func:`binding_replay`).
BINDING = "stream, bounds binding"


#: The qpik loops of the stream scenario (module doc), timed block-interleaved.
KINDS = ("step", "stream", "stream, velocity", "solve(q).qdot", "step(q, out=buf)")
#: qpik's loops and PlaCo's take turns this many times (demos.placo_mechanism's reason:
#: this machine's speed drifts by up to 2x for seconds at a time, and PlaCo's side runs
#: in a process of its own, so the two cannot share one clock's blocks).
ROUNDS = 5


def _median_row(system: str, rounds: list[list[float]], **extra: Any) -> dict[str, Any]:
    """A row of step times timed in several rounds: the median, p99 and maximum of the
    round whose median is the median of the rounds' medians, and every round's median."""
    medians = [float(np.median(us)) for us in rounds]
    k = int(np.argsort(medians)[len(medians) // 2])
    med, p99, top = _stats(rounds[k])
    return {"system": system, "median_us": med, "p99_us": p99, "max_us": top,
            "round_medians_us": medians, **extra}


def _paired(a: list[float], b: list[float], op: Any) -> float:
    """op of two rows' round medians, round by round (each pair ran side by side), then
    the median over the rounds both ran."""
    return float(np.median([op(x, y) for x, y in zip(a, b, strict=False)]))


def _time_loops(robot: Any, q0: np.ndarray, targets: list[pin.SE3],
                twists: list[np.ndarray], warmup: int) -> dict[str, list[float]]:
    """One round of qpik's loops (KINDS) on fresh controllers, block-interleaved: each
    kind's step times (µs) after the warm-up."""
    n = len(targets)
    runs = {}
    for kind in KINDS:
        c = placo_controller(robot, q0, targets[0], peers.FRAME)
        runs[kind] = {"c": c, "hand": c.levels[0][0], "q": q0.copy(), "us": [],
                      "bufs": (np.empty(robot.nq), np.empty(robot.nq))}
    pc = time.perf_counter
    spin()  # (PlaCo's round ran before this one: scenarios.WARM_SECONDS)
    for start in range(0, n, BLOCK):
        for kind in KINDS:
            r = runs[kind]
            c, hand, q, us, bufs = r["c"], r["hand"], r["q"], r["us"], r["bufs"]
            for k in range(start, min(start + BLOCK, n)):
                T = targets[k]
                if kind == "step":
                    hand.set_target(T)
                    t0 = pc()
                    q = c.step(q)
                elif kind == "stream":
                    t0 = pc()
                    hand.set_target(T)
                    q = c.step(q)
                elif kind == "stream, velocity":
                    v = twists[k]
                    t0 = pc()
                    hand.set_target(T, v)
                    q = c.step(q)
                elif kind == "solve(q).qdot":
                    hand.set_target(T)
                    t0 = pc()
                    qdot = c.solve(q).qdot
                    us.append((pc() - t0) * 1e6)
                    q = robot.integrate(q, qdot, DT)  # (the user's own, not timed)
                    c.time += DT
                    continue
                else:  # two buffers in turn: q and the next configuration
                    hand.set_target(T)
                    out = bufs[k % 2]
                    t0 = pc()
                    q = c.step(q, out=out)
                us.append((pc() - t0) * 1e6)
            r["q"] = q
    return {kind: runs[kind]["us"][warmup:] for kind in KINDS}


def loops(steps: int = 20000, warmup: int = 500, placo_python: str | None = None,
          rounds: int = ROUNDS) -> dict[str, Any]:
    """The stream scenario's loops (module doc): qpik's and PlaCo's take turns ``rounds``
    times; each row is its median round (:func:`_median_row`), each ratio the median of
    the rounds' ratios."""
    from . import placo_peer

    robot = load_robot("panda")
    q0 = robot.home.copy()
    T0 = robot.frame_pose(q0, peers.FRAME)
    n = warmup + steps
    targets = [circle_target(T0, k * DT) for k in range(n)]
    w = 2 * np.pi / 2.0  # (scenarios.PERIOD)
    twists = [np.array([-0.1 * w * np.sin(w * k * DT), 0.1 * w * np.cos(w * k * DT), 0.0,
                        0.0, 0.0, 0.0]) for k in range(n)]
    ours: dict[str, list[list[float]]] = {kind: [] for kind in KINDS}
    theirs: list[list[float]] = []
    out: dict[str, Any] = {"scenario": "stream", "robot": "panda", "steps": steps, "dt": DT,
                           "rounds": rounds}
    version = None
    for _ in range(rounds):
        for kind, us in _time_loops(robot, q0, targets, twists, warmup).items():
            ours[kind].append(us)
        if "placo" in out:
            continue
        try:
            res = placo_peer.run_stream(placo_python, robot, peers.FRAME, q0,
                                        [T.homogeneous for T in targets], DT,
                                        peers.POSTURE_COST)
        except placo_peer.PlacoUnavailable as exc:
            out["placo"] = str(exc)
        else:
            theirs.append(res["us"][warmup:])
            version = res["version"]
    rows = [_median_row(f"qpik compiled, {kind}", ours[kind]) for kind in KINDS]
    if theirs:
        rows.append(_median_row("placo, stream", theirs, version=version))
    out["rows"] = rows
    med = {r["system"]: r["round_medians_us"] for r in rows}
    step = med["qpik compiled, step"]
    out["set_target_us"] = _paired(med["qpik compiled, stream"], step, float.__sub__)
    out["set_target_velocity_us"] = _paired(med["qpik compiled, stream, velocity"], step,
                                            float.__sub__)
    out["solve_over_step"] = _paired(med["qpik compiled, solve(q).qdot"], step,
                                     float.__truediv__)
    if theirs:
        out["stream_over_placo"] = _paired(med["qpik compiled, stream"],
                                           med["placo, stream"], float.__truediv__)
    binding_replay(out, robot, q0, T0, steps, warmup, placo_python, rounds)
    user_task(out, robot, q0, targets, warmup, rounds)
    out["p99_over_median"] = {r["system"]: r["p99_us"] / r["median_us"] for r in rows}
    return out


#: The user-task loops (module doc): a user's 1-D task, and a built-in one in its place.
USER_KINDS = ("user task", "built-in task")


def _user_controller(robot: Any, kind: str, engine: str = "compiled") -> tuple[Any, Any]:
    """The Panda's hand pose but its height at gain 1, and beside it the height as the
    1-D task of ``kind``, held 5 cm above home; the posture below. (controller, hand)"""
    from ..controller import Controller
    from ..examples.height import Height
    from ..tasks import PositionTask

    c = Controller(robot, DT, engine=engine)
    hand = c.add_task(PoseTask(gain=1.0, mask=[0, 1, 3, 4, 5]), 0)
    if kind == "user task":
        c.add_task(Height(rise=0.05), 0)
    else:
        goal = robot.frame_pose(robot.home).translation + np.array([0.0, 0.0, 0.05])
        c.add_task(PositionTask(mask=[2], target=goal), 0)
    c.add_task(PostureTask(), 1)
    return c, hand


def user_task(out: dict[str, Any], robot: Any, q0: np.ndarray, targets: list[pin.SE3],
              warmup: int, rounds: int = ROUNDS, checked: int = 300) -> None:
    """The user-task rows and their ratio (module doc) added to ``out``, the two loops
    block-interleaved in each of ``rounds`` rounds; and the largest |Δq| between the
    user's compiled loop and the reference engine's, and the built-in one's, over their
    first ``checked`` steps."""
    def path(kind: str, engine: str) -> np.ndarray:
        c, hand = _user_controller(robot, kind, engine)
        q, out_q = q0.copy(), []
        for T in targets[:checked]:
            hand.set_target(T)
            q = c.step(q)
            out_q.append(q)
        return np.array(out_q)

    times: dict[str, list[list[float]]] = {kind: [] for kind in USER_KINDS}
    pc = time.perf_counter
    for _ in range(rounds):
        runs = {}
        for kind in USER_KINDS:
            c, hand = _user_controller(robot, kind)
            runs[kind] = [c, hand, q0.copy(), []]
        spin()
        for start in range(0, len(targets), BLOCK):
            for kind in USER_KINDS:
                c, hand, q, us = runs[kind]
                for T in targets[start:start + BLOCK]:
                    t0 = pc()
                    hand.set_target(T)
                    q = c.step(q)
                    us.append((pc() - t0) * 1e6)
                runs[kind][2] = q
        for kind in USER_KINDS:
            times[kind].append(runs[kind][3][warmup:])
    rows = [_median_row(f"qpik compiled, {kind}", times[kind]) for kind in USER_KINDS]
    out["rows"].extend(rows)
    out["user_task_over_builtin"] = _paired(rows[0]["round_medians_us"],
                                            rows[1]["round_medians_us"], float.__truediv__)
    out["user_task_engine_reason"] = _user_controller(robot, "user task")[0].engine_reason
    user = path("user task", "compiled")
    out["user_task_vs_reference"] = float(np.abs(user - path("user task", "reference")).max())
    out["user_task_vs_builtin"] = float(np.abs(user - path("built-in task", "compiled")).max())


def binding_replay(out: dict[str, Any], robot: Any, q0: np.ndarray, T0: pin.SE3,
                   steps: int, warmup: int, placo_python: str | None,
                   rounds: int = ROUNDS) -> None:
    """The streaming loop with the bounds binding (module doc), its rows and ratio added
    to ``out``; qpik's loop and PlaCo's take turns ``rounds`` times (as in :func:`loops`).

    The timed loop is the user's: ``set_target`` and ``step``, the returned configuration
    kept, nothing else between steps. What the row reports beside the time (the joint
    velocities compared with PlaCo's, the share of steps with a bound active) is read in
    a separate, untimed pass of another controller over the same configurations and
    targets, which steps exactly as the timed one: reading a Solution between timed
    steps (``c.last.active_lower`` builds the hierarchy's result) leaves the caches and
    branch predictors cold for the next step and added 3-5 µs to each here. PlaCo's
    side likewise only keeps its answer between steps (placo_worker.replay)."""
    from . import placo_peer

    n = warmup + steps
    qs, targets, _ = _record(placo_controller(robot, q0, T0, peers.FRAME), T0, n,
                             "binding")
    seen = placo_controller(robot, q0, targets[0], peers.FRAME)
    seen_hand, active, qdots, seen_q = seen.levels[0][0], 0, [], []
    for k, (q, T) in enumerate(zip(qs, targets, strict=True)):
        seen_hand.set_target(T)
        seen_q.append(seen.step(q))
        qdots.append(seen.last.qdot)
        active += k >= warmup and bool(seen.last.active_lower.size
                                       or seen.last.active_upper.size)
    out["binding_active_fraction"] = active / steps
    ours, theirs, version, difference, placo = [], [], None, 0.0, True
    pc = time.perf_counter
    for _ in range(rounds):
        c = placo_controller(robot, q0, targets[0], peers.FRAME)
        hand, us, outs = c.levels[0][0], [], []
        spin()
        for q, T in zip(qs, targets, strict=True):
            t0 = pc()
            hand.set_target(T)
            outs.append(c.step(q))
            us.append((pc() - t0) * 1e6)
        if max(float(np.abs(a - b).max()) for a, b in zip(outs, seen_q, strict=True)) > 1e-12:
            raise RuntimeError("the binding replay's timed and untimed passes differ")
        ours.append(us[warmup:])
        if not placo:
            continue
        try:
            res = placo_peer.run(placo_python, robot, peers.FRAME, qs,
                                 [T.homogeneous for T in targets], DT, peers.POSTURE_COST,
                                 target_in_clock=True)
        except placo_peer.PlacoUnavailable:
            placo = False  # (out["placo"] says why already)
            continue
        theirs.append(res["us"][warmup:])
        version = res["version"]
        # the same problem on both sides: PlaCo's answers against qpik's
        difference = max(difference, float(np.abs(np.asarray(res["qdot"])
                                                   - np.asarray(qdots)).max()))
    row = _median_row(f"qpik compiled, {BINDING}", ours)
    out["rows"].append(row)
    if theirs:
        row_p = _median_row(f"placo, {BINDING}", theirs, version=version,
                            max_velocity_difference=difference)
        out["rows"].append(row_p)
        out["stream_over_placo_binding"] = _paired(row["round_medians_us"],
                                                   row_p["round_medians_us"],
                                                   float.__truediv__)


def lissajous(T0: pin.SE3, t: float, amplitude: float = 0.08, w: float = 2.1
              ) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
    """The target, its twist and its acceleration [a; α] (base axes) at time t."""
    k = np.array([1.0, 2.0, 3.0])
    p = amplitude * np.sin(k * w * t) / k
    v = amplitude * w * np.cos(k * w * t)
    a = -amplitude * w * w * k * np.sin(k * w * t)
    return (pin.SE3(T0.rotation, T0.translation + p), np.concatenate([v, np.zeros(3)]),
            np.concatenate([a, np.zeros(3)]))


def plant_tracking(feedforward: bool, steps: int = 3000, settle: int = 500,
                   dt: float = 1e-3) -> dict[str, float]:
    """The Panda's hand streamed along the Lissajous at acceleration level on the MuJoCo
    plant (PoseTask gain 100: K_p 1e4, K_d 200; a posture below), with or without the
    target's velocity and acceleration: the rms and largest position error (m) after
    ``settle`` steps, measured against the target of the step's end."""
    from ..controller import Controller
    from ..plant import MujocoPlant

    robot = load_robot("panda")
    c = Controller(robot, dt, level="acceleration")
    hand = c.add_task(PoseTask(gain=100.0), 0)
    c.add_task(PostureTask(gain=10.0), 1)
    T0 = robot.frame_pose(robot.home)
    plant = MujocoPlant(robot, dt)
    q, v = robot.home.copy(), np.zeros(robot.nv)
    plant.reset(q, v)
    errors = []
    for k in range(steps):
        T, vel, acc = lissajous(T0, k * dt)
        if feedforward:
            hand.set_target(T, vel, acc)
        else:
            hand.set_target(T)
        c.time = k * dt
        plant.apply(c.solve(q, v).tau)
        plant.step()
        q, v = plant.state()
        if k >= settle:
            goal = lissajous(T0, (k + 1) * dt)[0]
            errors.append(float(np.linalg.norm(robot.frame_pose(q).translation
                                               - goal.translation)))
    e = np.asarray(errors)
    return {"rms_m": float(np.sqrt(np.mean(e * e))), "max_m": float(e.max())}


def stream(steps: int = 20000, placo_python: str | None = None) -> dict[str, Any]:
    out = loops(steps, placo_python=placo_python)
    try:
        out["plant"] = {"with feedforward": plant_tracking(True),
                        "without": plant_tracking(False)}
    except Exception as exc:  # MuJoCo missing: the row says so
        out["plant"] = f"{type(exc).__name__}: {exc}"
    return out


def print_stream(res: dict[str, Any]) -> None:
    print(f"\nstream scenario (Panda, PlaCo's formulation, target on a 10 cm circle, "
          f"{res['steps']} steps of {res['dt'] * 1e3:g} ms, the garbage collector on; "
          f"each row the median of {res['rounds']} rounds, qpik's and PlaCo's in turn)")
    print(f"  {'loop':36s} {'median µs':>10s} {'p99 µs':>10s} {'max µs':>10s}  p99/median")
    for row in res["rows"]:
        print(f"  {row['system']:36s} {row['median_us']:10.2f} {row['p99_us']:10.2f} "
              f"{row['max_us']:10.2f}  {row['p99_us'] / row['median_us']:8.2f}")
    print(f"  set_target adds {res['set_target_us']:.2f} µs, with a velocity "
          f"{res['set_target_velocity_us']:.2f} µs; solve(q).qdot / step(q) = "
          f"{res['solve_over_step']:.2f}")
    if "stream_over_placo" in res:
        print(f"  the streaming loop / PlaCo's = {res['stream_over_placo']:.2f}")
    if "stream_over_placo_binding" in res:
        print(f"  bounds binding (a bound active on {100 * res['binding_active_fraction']:.0f}%"
              f" of the steps): the streaming loop / PlaCo's = "
              f"{res['stream_over_placo_binding']:.2f}")
    if "user_task_over_builtin" in res:
        print(f"  a user's own 1-D task (called back) / a built-in one in its place = "
              f"{res['user_task_over_builtin']:.2f}; max |Δq| against the reference "
              f"engine {res['user_task_vs_reference']:.1e}, against the built-in task "
              f"{res['user_task_vs_builtin']:.1e}")
    if "placo" in res:
        print(f"  placo: {res['placo']}")
    plant = res.get("plant")
    if isinstance(plant, dict):
        for name, m in plant.items():
            print(f"  on the MuJoCo plant, streamed {name}: rms {1e3 * m['rms_m']:.3f} mm, "
                  f"max {1e3 * m['max_m']:.3f} mm")
    elif plant:
        print(f"  plant: {plant}")
