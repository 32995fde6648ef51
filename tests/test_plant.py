"""Issue 17, first slice: the MuJoCo plant and ``qpik sim`` in velocity mode.

The plant's dynamics are checked against Pinocchio's (an independent implementation of
the same URDF's rigid-body dynamics): gravity compensation holds it still, a free fall
starts with ABA's acceleration; latency and friction against their definitions.
"""

import json
import re

import numpy as np
import pinocchio as pin
import pytest
from conftest import robot
from helpers import require_peers

import qpik
from qpik.cli import main
from qpik.plant import MujocoPlant, PlantError
from qpik.sim import simulate
from qpik.taskfile import find_task_file


@pytest.fixture(autouse=True)
def _mujoco():
    require_peers()  # MuJoCo comes with the bench extra


def gravity(r, q):
    return pin.computeGeneralizedGravity(r.model, r.model.createData(), q)


def test_gravity_compensation_holds_the_arm_still():
    r = robot("panda")
    q0 = r.random_configuration(np.random.default_rng(0), margin=0.2)
    plant = MujocoPlant(r, 1e-3)
    plant.reset(q0, np.zeros(r.nv))
    for _ in range(300):
        q, _ = plant.state()
        plant.apply(gravity(r, q))
        plant.step()
    q, v = plant.state()
    assert np.abs(q - q0).max() < 1e-4 and np.abs(v).max() < 1e-3
    assert plant.time == pytest.approx(0.3)


def test_a_free_fall_starts_with_pinocchios_acceleration():
    r = robot("panda")
    q0 = r.random_configuration(np.random.default_rng(1), margin=0.2)
    a = pin.aba(r.model, r.model.createData(), q0, np.zeros(r.nv), np.zeros(r.nv))
    dt = 1e-4
    plant = MujocoPlant(r, dt)
    plant.reset(q0, np.zeros(r.nv))
    plant.apply(np.zeros(r.nv))
    plant.step()
    _, v = plant.state()
    assert np.abs(v / dt - a).max() < 2e-3 * np.abs(a).max() + 1e-2


def test_latency_delays_every_torque_by_whole_periods():
    r = robot("panda")
    rng = np.random.default_rng(2)
    taus = [gravity(r, r.home) + rng.normal(0.0, 2.0, r.nv) for _ in range(40)]
    runs = {}
    for k in (0, 2):
        plant = MujocoPlant(r, 1e-3, latency_steps=k)
        plant.reset(r.home, np.zeros(r.nv))
        states = []
        for tau in ([np.zeros(r.nv)] * (2 - k) + taus)[:40]:
            plant.apply(tau)
            plant.step()
            states.append(plant.state()[0])
        runs[k] = np.array(states)
    assert np.abs(runs[0] - runs[2]).max() < 1e-12


def test_dry_friction_holds_a_joint_against_a_smaller_torque():
    r = robot("panda")
    q0 = r.home.copy()
    moved = {}
    for friction in (0.0, 2.0):
        plant = MujocoPlant(r, 1e-3, friction=friction)
        plant.reset(q0, np.zeros(r.nv))
        for _ in range(200):
            q, _ = plant.state()
            push = np.zeros(r.nv)
            push[0] = 1.0  # joint 1 turns about the vertical: gravity does not load it
            plant.apply(gravity(r, q) + push)
            plant.step()
        moved[friction] = abs(plant.state()[0][0] - q0[0])
    # MuJoCo's frictionloss is a soft constraint: below it a joint creeps, it does not stop.
    assert moved[0.0] > 1e-2 and moved[2.0] < 0.1 * moved[0.0]


def test_torque_limits_saturate_and_are_counted():
    r = robot("panda")
    plant = MujocoPlant(r, 1e-3)
    plant.reset(r.home, np.zeros(r.nv))
    big = np.zeros(r.nv)
    big[0] = 10 * plant.tau_max[0]
    for _ in range(10):
        plant.apply(big)
        plant.step()
    assert plant.saturated_steps == 10
    assert plant.data.actuator_force[0] == pytest.approx(plant.tau_max[0])


def test_bad_robots_and_inputs_are_named(tmp_path):
    with pytest.raises(PlantError, match=r"link 'link1' .* has no inertia"):
        MujocoPlant(robot("planar3r"), 1e-3)
    with pytest.raises(PlantError, match="fixed-base"):
        MujocoPlant(robot("talos"), 1e-3)
    panda = robot("panda")
    urdf = panda.urdf_path.read_text()
    zero = re.sub(r'(<joint name="panda_joint3".*?effort=")[0-9.]+', r"\g<1>0", urdf,
                  count=1, flags=re.S)
    path = tmp_path / "panda_zero.urdf"
    path.write_text(zero)
    r = qpik.load_robot(path, end_effector="panda_hand_tcp",
                        locked_joints=dict(panda.locked_joints))
    with pytest.raises(PlantError, match=r"panda_joint3.*torque_limits=False"):
        MujocoPlant(r, 1e-3)
    MujocoPlant(r, 1e-3, torque_limits=False)  # the way out it names
    named = r"panda_joint3.*Controller\(\.\.\., torque_limits=False\)"
    with pytest.raises(PlantError, match=named):  # the acceleration level's torques
        qpik.Controller(r, 1e-3, level="acceleration")
    c = qpik.Controller(r, 1e-3, level="acceleration", torque_limits=False)
    c.add_task(qpik.PoseTask(gain=5.0))
    assert np.isfinite(c.solve(r.home, np.zeros(r.nv)).tau).all()
    plant = MujocoPlant(panda, 1e-3)
    with pytest.raises(ValueError, match="tau"):
        plant.apply(np.zeros(3))
    with pytest.raises(ValueError, match="latency_steps"):
        MujocoPlant(panda, 1e-3, latency_steps=-1)
    with pytest.raises(ValueError, match="friction"):
        MujocoPlant(panda, 1e-3, friction=-1.0)


def test_sim_tracks_the_task_on_the_plant():
    sc = qpik.load_task_file(find_task_file("panda_elbow"))
    m = simulate(sc, steps=1500)
    assert m["tracking_error_rms"] < 1e-3 and m["tracking_error_max"] < 2e-3
    # the sine starts at full speed: the joint PD's feedforward asks that step from rest
    # in one period, and only that first step saturates a motor
    assert m["limit_violations"] == 0 and m["torque_saturation_fraction"] <= 1 / 1500
    late = simulate(sc, steps=1500, latency_steps=2)
    # two periods of delay stay stable and within 3 mm (the joint PD's 20 rad/s leave
    # margin); with the feedforward the error is not monotonic in the delay
    assert late["tracking_error_rms"] < 3e-3


def test_cli_sim(capsys):
    assert main(["sim", "panda_elbow", "--steps", "300", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    for key in ("tracking_error_max", "tracking_error_rms", "limit_violations",
                "torque_saturation_fraction"):
        assert key in m
    assert main(["sim", "planar3r_redundant", "--steps", "10"]) == 2
    assert "has no inertia" in capsys.readouterr().err


def test_the_live_plant_run_steps_the_loop_and_reports_as_qpik_sim():
    """PlantRun (qpik sim --viz) without a browser: its steps are the plant's, its
    plant_state what the dashboard plots, its metrics simulate()'s report."""
    from qpik.demo import PlantRun

    sc = qpik.load_task_file(find_task_file("panda_circle"))
    live = PlantRun(sc, realtime=False, plant={"mode": "acceleration"})
    live.run(300)
    state = live.plant_state()
    assert state["mode"] == "acceleration" and 0 < state["tracking_error_m"] < 1e-3
    assert 0 < state["torque_share"] < 1
    np.testing.assert_allclose(live.q, live.loop.plant.state()[0])
    m = simulate(sc, mode="acceleration", steps=300)
    assert live.metrics()["tracking_error_rms"] == pytest.approx(m["tracking_error_rms"],
                                                                 rel=1e-9)
    live.reset()
    assert live.loop.steps == 0 and np.allclose(live.q, sc.q0)
