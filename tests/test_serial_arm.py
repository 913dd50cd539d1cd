"""Serial arms (dynamo.systems.serial_arm): the Lagrangian's M and bias against MuJoCo
(mj_fullM, qfrc_bias) and Pinocchio (crba, rnea) on the same MJCF, float64.

Models: the benchmark's reference arm6.xml (read as MJCF) and generated arms of 2 and 12
links (written as MJCF, read back through MuJoCo's compiler). Errors are relative to the
largest entry: |ΔM_ij| / max|M|, |Δb_i| / max|b| per state.
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from dynamo import errors
from dynamo._core import engine
from dynamo.systems import serial_arm

REL = 1e-12
ARM6 = os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks", "models", "arm6.xml")
N_STATES = 16


def _arm(key):
    if key == "arm6":
        return serial_arm.from_mjcf(ARM6)
    return serial_arm.generate(int(key[3:]), seed=3)


@pytest.fixture(scope="module", params=["arm6", "arm2", "arm12"])
def case(request):
    arm = _arm(request.param)
    s = arm.system
    p = s.check_params()
    rng = np.random.default_rng(7)
    q = rng.uniform(-np.pi, np.pi, (N_STATES, arm.n_dof))
    qd = rng.uniform(-3, 3, (N_STATES, arm.n_dof))
    f = jax.jit(jax.vmap(lambda a, b: (engine.mass_matrix(s.lagrangian, a, b, p), engine.bias(s.lagrangian, a, b, p))))
    M, b = (np.asarray(x) for x in f(jnp.asarray(q), jnp.asarray(qd)))
    return arm, q, qd, M, b


def _rel(A, B):
    scale = np.abs(B).reshape(len(B), -1).max(1)
    return float((np.abs(A - B).reshape(len(B), -1).max(1) / scale).max())


def test_mujoco_agrees(case):
    arm, q, qd, M, b = case
    m = arm.mujoco_model()
    d = mujoco.MjData(m)
    n = arm.n_dof
    M_m, b_m = np.zeros((N_STATES, n, n)), np.zeros((N_STATES, n))
    for k in range(N_STATES):
        d.qpos[:], d.qvel[:] = q[k], qd[k]
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M_m[k])
        b_m[k] = d.qfrc_bias
    assert _rel(M, M_m) <= REL
    assert _rel(b, b_m) <= REL


def test_pinocchio_agrees(case):
    import pinocchio as pin

    arm, q, qd, M, b = case
    model = arm.pinocchio_model()
    assert model.nq == arm.n_dof
    data = model.createData()
    M_p, b_p = np.zeros_like(M), np.zeros_like(b)
    for k in range(N_STATES):
        upper = pin.crba(model, data, q[k])
        M_p[k] = np.triu(upper) + np.triu(upper, 1).T
        b_p[k] = pin.rnea(model, data, q[k], qd[k], np.zeros(arm.n_dof))
    assert _rel(M, M_p) <= REL
    assert _rel(b, b_p) <= REL


def test_arm6_reads_the_reference_numbers():
    arm = serial_arm.from_mjcf(ARM6)
    assert arm.n_dof == 6 and arm.system.name == "arm6"
    p = arm.system.params
    assert p["m2"] == 8.4 and p["c2x"] == 0.21 and p["gz"] == -9.81
    np.testing.assert_allclose(arm.jpos[5], [0, 0.01, 0])  # j6's offset hinge anchor
    # l4's inertia is rotated by its quat: the tensor has a product of inertia
    assert abs(p["I4xy"]) > 1e-5


def test_generated_mjcf_is_the_benchmark_style():
    arm = serial_arm.generate(7, seed=1)
    m = arm.mujoco_model()
    assert m.nv == 7 and m.opt.timestep == 1e-3
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert "fullinertia" in arm.mjcf
    assert serial_arm.generate(7, seed=1).mjcf == arm.mjcf  # deterministic in the seed
    assert serial_arm.generate(7, seed=2).mjcf != arm.mjcf


@pytest.mark.parametrize("n", [1, 13, 2.5, True])
def test_generate_rejects_bad_n(n):
    with pytest.raises(errors.InputError, match="n must be an integer in 2..12"):
        serial_arm.generate(n)


@pytest.mark.parametrize(
    "xml, match",
    [
        (
            "<mujoco><worldbody><body><joint type='slide'/><inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/>"
            "</body></worldbody></mujoco>",
            "not a hinge",
        ),
        (
            "<mujoco><worldbody><body><joint/><inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/></body>"
            "<body><joint/><inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/></body></worldbody></mujoco>",
            "serial chain",
        ),
        (
            "<mujoco><worldbody><body><joint damping='1'/><inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/>"
            "</body></worldbody></mujoco>",
            "damping",
        ),
        ("<mujoco><worldbody><body>", "cannot compile"),
        ("/no/such/file.xml", "does not exist"),
    ],
)
def test_from_mjcf_rejects_what_it_cannot_model(xml, match):
    with pytest.raises(errors.InputError, match=match):
        serial_arm.from_mjcf(xml)
