"""``qpik bench demos``: the cost of a step of the shipped scenes of closed chains (issues
26 and 27: mechanisms, two hands on one object, fingers on a ball), and pink on Baxter's
relative task.

- Each task file (``baxter_box``: a box in both hands, the grippers' relative pose held;
  ``allegro_ball``: a ball turned at four fingertips, the grasp's shape held;
  ``delta_circle``, ``fivebar_circle``, ``fourbar_crank``: parallel and planar closed
  mechanisms, with their closing step) runs on both engines, ``ctrl.step(q)`` from its
  q0, timed per step; the reference engine's path is compared with the compiled one's.
- ``pink``: Baxter's box problem in pink's form (one level: the grippers' relative pose
  by pink's ``RelativeFrameTask``, the left gripper's pose, a posture at 1e-2,
  configuration and velocity limits, damping 1e-12, dt 10 ms, daqp), beside qpik's
  compiled step on the same problem (tests/test_relative.py checks that the two give
  the same joint velocities).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pinocchio as pin

from ..paths import data_dir
from ..taskfile import load_task_file
from . import peers
from .scenarios import _stats, spin

FILES = ("baxter_box", "allegro_ball", "delta_circle", "fivebar_circle", "fourbar_crank")


def _time_file(name: str, engine: str, steps: int, warmup: int) -> tuple[list[float],
                                                                             np.ndarray]:
    sc = load_task_file(data_dir("tasks") / f"{name}.toml")
    c = sc.controller(engine=engine)
    q, us, path = sc.q0.copy(), [], []
    for k in range(warmup + steps):
        t0 = time.perf_counter()
        q = c.step(q)
        if k >= warmup:
            us.append((time.perf_counter() - t0) * 1e6)
            path.append(q)
    return us, np.array(path)


def _row(system: str, problem: str, us: list[float], **extra: Any) -> dict[str, Any]:
    med, p99, mx = _stats(us)
    return {"system": system, "problem": problem, "median_us": med, "p99_us": p99,
            "max_us": mx, **extra}


def pink_box(steps: int, warmup: int, reference: bool = False) -> list[dict[str, Any]]:
    """qpik compiled and pink on Baxter's box problem in pink's form (module doc), the
    left gripper rising 10 cm (a sine, period 4 s); rows of their step times, pink's
    with the largest |Δqdot| from qpik's and its failed steps. With ``reference``, qpik's
    reference engine (daqp) solves each step too, and the compiled row says by how much
    the two differ (tests/test_relative.py)."""
    import pink
    from pink.limits import ConfigurationLimit, VelocityLimit

    from ..controller import Controller
    from ..tasks import PoseTask, PostureTask, RelativePoseTask

    sc = load_task_file(data_dir("tasks") / "baxter_box.toml")
    r, q0, dt, cost = sc.robot, sc.q0.copy(), 1e-2, 1e-2
    left, right = "left_gripper", "right_gripper"
    T0 = r.frame_pose(q0, left)
    Trel = T0.actInv(r.frame_pose(q0, right))
    n = warmup + steps
    w = 2 * np.pi / 4.0
    targets = [pin.SE3(T0.rotation, T0.translation + np.array(
        [0.0, 0.0, 0.1 * np.sin(w * k * dt)])) for k in range(n)]

    def qpik_controller(engine: str) -> tuple[Controller, PoseTask]:
        c = Controller(r, dt, solver="daqp" if engine == "reference" else None,
                       limit_gain=0.5, tikhonov=1e-12, engine=engine)
        c.add_task(RelativePoseTask(right, left, Trel, gain=1 / dt, error="log"), 0, 1.0)
        hand = c.add_task(PoseTask(left, targets[0], gain=1 / dt, error="log"), 0, 1.0)
        c.add_task(PostureTask(q0, gain=1 / dt), 0, cost**2)
        return c, hand

    c, hand = qpik_controller("compiled")
    ref = qpik_controller("reference") if reference else None
    conf = pink.Configuration(r.model, r.model.createData(), q0)
    rel = pink.tasks.RelativeFrameTask(right, left, position_cost=1.0, orientation_cost=1.0)
    rel.set_target(Trel)
    hand_p = pink.tasks.FrameTask(left, position_cost=1.0, orientation_cost=1.0)
    posture = pink.tasks.PostureTask(cost=cost)
    posture.set_target(q0)
    tasks = [rel, hand_p, posture]
    limits = [ConfigurationLimit(r.model, config_limit_gain=0.5), VelocityLimit(r.model)]
    q, ours, theirs, worst, worst_ref = q0.copy(), [], [], 0.0, 0.0
    failed, failure = 0, ""
    for k in range(n):
        t0 = time.perf_counter()
        hand.set_target(targets[k])
        a = c.solve(q).qdot
        t1 = time.perf_counter()
        hand_p.set_target(targets[k])
        conf.update(q)
        try:
            b = pink.solve_ik(conf, tasks, dt, solver="daqp", limits=limits, damping=1e-12)
        except Exception as exc:  # a peer's failure is a row's, not the bench's end
            failed, failure = failed + 1, type(exc).__name__
        else:
            worst = max(worst, float(np.abs(a - b).max()))
            if k >= warmup:
                theirs.append((time.perf_counter() - t1) * 1e6)
        if k >= warmup:
            ours.append((t1 - t0) * 1e6)
        if ref is not None:
            ref[1].set_target(targets[k])
            worst_ref = max(worst_ref, float(np.abs(ref[0].solve(q).qdot - a).max()))
        q = r.integrate(q, a, dt)
    problem = "baxter box, pink's form"
    extra = {"max_reference_difference": worst_ref} if reference else {}
    return [_row("qpik compiled", problem, ours, **extra),
            _row("pink (daqp)", problem, theirs, max_velocity_difference=worst,
                 failed_steps=failed, failure=failure,
                 rise_m=float(r.frame_pose(q, left).translation[2] - T0.translation[2]))]


def placo_mechanism(name: str, steps: int, warmup: int, placo_python: str | None,
                    rounds: int = 5) -> list[dict[str, Any]]:
    """A closed mechanism's scene (``delta_circle``) in qpik's compiled loop and in PlaCo's
    cut-loop recipe (placo_worker's ``mechanism``: a hard relative-position task at each
    cut, the effector's position soft) on its own loop, both from q0 toward the scene's
    effector reference at the end of each step (PlaCo corrects the whole error at each
    step; qpik follows with its task's gain and feedforward). Rows of step times, each
    with the largest norm of the path's stacked closure residual and its effector's
    tracking error, both measured by qpik's model. The two loops take turns ``rounds``
    times: this machine's speed drifts by up to 2x for tens of seconds at a time (a numpy
    product beside the step slows as much), so each row gives the median of its rounds'
    medians, and the ratio is the median of the rounds' ratios, each of two neighbouring
    runs. A row that says why where PlaCo cannot run."""
    from ..tasks import PositionTask
    from .placo_peer import PlacoUnavailable, run_mechanism

    sc = load_task_file(data_dir("tasks") / f"{name}.toml")
    r, dt, n = sc.robot, sc.dt, warmup + steps

    def effector(c: Any) -> PositionTask:
        return next(t for lv in c.levels for t in lv if isinstance(t, PositionTask))

    primed = sc.controller()
    primed.solve(sc.q0)  # (the task holds q0's pose as its target's base)
    ref = effector(primed)
    targets = []
    for k in range(n):
        ref.set_time((k + 1) * dt)
        targets.append(ref.current_target().translation.copy())

    def ours() -> tuple[list[float], list[np.ndarray]]:
        c = sc.controller(engine="compiled")
        q, us, path = sc.q0.copy(), [], []
        spin()  # (PlaCo's round ran before this one: scenarios.WARM_SECONDS)
        for k in range(n):
            t0 = time.perf_counter()
            q = c.step(q)
            if k >= warmup:
                us.append((time.perf_counter() - t0) * 1e6)
            path.append(q)
        return us, path

    runs_ours, runs_theirs = [], []
    for _ in range(rounds):
        runs_ours.append(ours())
        try:
            runs_theirs.append(run_mechanism(placo_python, r, ref.frame, sc.q0, targets, dt))
        except (PlacoUnavailable, ValueError) as exc:  # (ValueError: a closure it cannot hold)
            return [{"system": "PlaCo", "problem": name, "unavailable": str(exc)}]

    def quality(qs: list[np.ndarray]) -> dict[str, float]:
        residual, error = 0.0, []
        for q, p in zip(qs[warmup:], targets[warmup:], strict=True):
            residual = max(residual, float(np.linalg.norm(r.closure_residual(q))))
            error.append(float(np.linalg.norm(r.frame_pose(q, ref.frame).translation - p)))
        return {"closure_residual_max": residual,
                "tracking_rms_mm": 1e3 * float(np.sqrt(np.mean(np.square(error)))),
                "tracking_max_mm": 1e3 * max(error)}

    problem = f"{name}, PlaCo's cut loop"
    med_ours = [float(np.median(us)) for us, _ in runs_ours]
    med_theirs = [float(np.median(run["us"][warmup:])) for run in runs_theirs]
    k = int(np.argsort(med_ours)[len(med_ours) // 2])  # the median round's samples
    j = int(np.argsort(med_theirs)[len(med_theirs) // 2])
    row_ours = _row("qpik compiled", problem, runs_ours[k][0], rounds=rounds,
                    round_medians_us=med_ours, **quality(runs_ours[0][1]))
    theirs = runs_theirs[j]
    row_theirs = _row(f"PlaCo {theirs['version']}", problem, theirs["us"][warmup:],
                      rounds=rounds, round_medians_us=med_theirs,
                      **quality([np.array(q) for q in runs_theirs[0]["q"]]))
    row_theirs["ratio"] = float(np.median(np.array(med_ours) / np.array(med_theirs)))
    return [row_ours, row_theirs]


def demos(steps: int = 2000, warmup: int = 100, placo_python: str | None = None,
          rounds: int = 5) -> dict[str, Any]:
    rows = []
    for name in FILES:
        us_c, path_c = _time_file(name, "compiled", steps, warmup)
        # (the reference runs 1 to 3 ms a step: a tenth of the steps, 20 at least)
        us_r, path_r = _time_file(name, "reference", min(steps, max(20, steps // 10)),
                                  warmup)
        n = len(path_r)
        diff = float(np.abs(path_c[:n] - path_r).max())
        rows.append(_row("qpik compiled", name, us_c))
        rows.append(_row("qpik reference", name, us_r, max_path_difference=diff))
    rows += placo_mechanism("delta_circle", steps, warmup, placo_python, rounds)
    if "pink" not in peers.missing():
        rows += pink_box(steps, warmup)
    return {"rows": rows}


def print_demos(res: dict[str, Any]) -> None:
    print("\nclosed chains: a step of the shipped scenes (ctrl.step(q) from q0), and pink "
          "on Baxter's box")
    for row in res["rows"]:
        if "unavailable" in row:
            print(f"  {row['system']:15s} {row['problem']:24s} not run: {row['unavailable']}")
            continue
        extra = ""
        if "max_path_difference" in row:
            extra = f"   max |Δq| vs compiled {row['max_path_difference']:.1e}"
        elif "max_velocity_difference" in row:
            extra = f"   max |Δqdot| vs qpik {row['max_velocity_difference']:.1e}"
        elif "closure_residual_max" in row:
            extra = (f"   closure max {row['closure_residual_max']:.1e} m   effector rms "
                     f"{row['tracking_rms_mm']:.2f} mm, max {row['tracking_max_mm']:.2f} mm")
            if "ratio" in row:
                extra += (f"   qpik/PlaCo {row['ratio']:.2f} (median of {row['rounds']} "
                          "rounds' ratios)")
        if row.get("failed_steps"):
            extra += f"   failed on {row['failed_steps']} steps ({row['failure']})"
        print(f"  {row['system']:15s} {row['problem']:24s} median {row['median_us']:8.2f} µs"
              f"   p99 {row['p99_us']:8.2f} µs   max {row['max_us']:8.2f} µs{extra}")
