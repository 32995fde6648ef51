"""MJCF models through Pinocchio's parser (qpik.load_robot("x.xml")): the <equality>
connect and weld as closures, the actuators' joints as the motors; the four-bar written
as MJCF here, checked against Freudenstein's equation as robots/fourbar is."""

import math

import numpy as np
import pytest
from test_closures import freudenstein

import qpik
from qpik.closure import CLOSE_TOL
from qpik.tasks import LinearTask

#: robots/fourbar's home angles (crank, coupler, rocker), built into the MJCF bodies so
#: that its reference configuration qpos0 = 0 is closed (a connect holds at qpos0).
HOME = (1.0, -0.6771068525173958, 1.1122632475813838)


def fourbar_mjcf(equality: str = '<connect name="pin" body1="coupler" body2="rocker" '
                                 'anchor="0.3 0 0"/>') -> str:
    crank, coupler, rocker = HOME
    return f"""<mujoco model="fourbar_mjcf">
  <compiler angle="radian"/>
  <worldbody>
    <body name="ground">
      <body name="crank" euler="0 0 {crank!r}">
        <joint name="crank" type="hinge" axis="0 0 1" range="-12 12"/>
        <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.1"/>
        <body name="coupler" pos="0.1 0 0" euler="0 0 {coupler!r}">
          <joint name="coupler" type="hinge" axis="0 0 1" range="-12 12"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.01" mass="0.1"/>
        </body>
      </body>
      <body name="rocker" pos="0.25 0 0" euler="0 0 {rocker!r}">
        <joint name="rocker" type="hinge" axis="0 0 1" range="-3.1 3.1"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.01" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <equality>{equality}</equality>
  <actuator><motor joint="crank"/></actuator>
</mujoco>
"""


def load(tmp_path, text: str, **kw):
    path = tmp_path / "fourbar.xml"
    path.write_text(text)
    return qpik.load_robot(str(path), **kw)


def test_a_connect_is_a_point_closure_and_the_motor_is_the_actuators_joint(tmp_path):
    r = load(tmp_path, fourbar_mjcf(), end_effector="pin_a")
    (pin,) = r.closures
    assert (pin.name, pin.type, pin.frame_a, pin.frame_b) == ("pin", "point", "pin_a", "pin_b")
    assert r.actuated == ["crank"] and list(r.actuated_index) == [0]
    assert np.abs(r.closure_residual(r.home)).max() < 1e-12  # qpos0 = home: closed
    q = r.home.copy()
    for crank in np.linspace(HOME[0], HOME[0] + 2 * math.pi, 25):  # a turn, step by step
        q[0] = crank - HOME[0]
        res = qpik.close_loops(r, q)
        assert res.status == "solved"
        assert abs(HOME[2] + res.q[2] - freudenstein(crank)) < 1e-9
        q = res.q


def test_the_loop_runs_closed_on_both_engines_in_lockstep(tmp_path):
    """An MJCF robot runs compiled (the compiled step copies Pinocchio's model, frames
    added for the closures included), equal to the reference engine within 1e-9 at every
    step; its crank turns as asked with the loop closed. (The connect's third row is
    identically zero on a planar mechanism: the closure level's status reads "singular"
    for that dependent row, see the issue note.)"""
    r = load(tmp_path, fourbar_mjcf(), end_effector="pin_a", curvature=0.3)
    ref = qpik.Controller(r, 1e-2, engine="reference")
    comp = qpik.Controller(r, 1e-2, engine="compiled")
    assert r.curvature == ref.curvature == 0.3  # (an override, as a manifest's key)
    J = np.zeros((1, r.nv))
    J[0, 0] = 1.0
    for c in (ref, comp):
        c.add_task(LinearTask(J, [0.5]), 0)
    q = r.home.copy()
    for _ in range(100):
        q_ref, q = ref.step(q), comp.step(q)
        a, b = ref.last, comp.last
        np.testing.assert_allclose(b.qdot, a.qdot, rtol=0, atol=1e-9)
        np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-9)
        assert a.level_status == b.level_status
        assert a.level_status[1] == "optimal" and a.qdot[0] == pytest.approx(0.5)
        assert np.abs(r.closure_residual(q)).max() <= CLOSE_TOL
        assert abs(HOME[2] + q[2] - freudenstein(HOME[0] + q[0])) < 1e-9
    assert comp.engine == "compiled"
    assert q[0] == pytest.approx(0.5, abs=1e-9)


def test_a_weld_is_a_frame_closure(tmp_path):
    r = load(tmp_path, fourbar_mjcf('<weld name="w" body1="coupler" body2="rocker"/>'),
             end_effector="w_a")
    (weld,) = r.closures
    assert (weld.type, weld.dim) == ("frame", 6)
    assert np.abs(r.closure_residual(r.home)).max() < 1e-12
    q = r.home.copy()
    q[0] += 0.1  # the crank turned: a weld leaves the loop no closed configuration near
    assert qpik.close_loops(r, q).status == "unreachable"


@pytest.mark.parametrize("text, kw, message", [
    (fourbar_mjcf('<joint name="lock" joint1="crank" joint2="rocker"/>'), {},
     r"<equality><joint name='lock'>: qpik takes \['connect', 'weld'\]"),
    (fourbar_mjcf().replace('<body name="ground">', "").replace(
        "    </body>\n  </worldbody>", "  </worldbody>"), {},
     r"<worldbody> holds 2 bodies \(\['crank', 'rocker'\]\)"),
])
def test_bad_mjcf_is_a_named_error(tmp_path, text, kw, message):
    with pytest.raises(qpik.RobotLoadError, match=message):
        load(tmp_path, text, end_effector="pin_a", **kw)


def test_an_mjcf_needs_its_end_effector(tmp_path):
    with pytest.raises(qpik.RobotLoadError, match="needs its end-effector frame"):
        load(tmp_path, fourbar_mjcf())
