"""C-Arm dynamics: autodiff Lagrangian vs Appendix A / eqs 2.25-2.27, MuJoCo, MJX, Pinocchio.

The Appendix and MuJoCo comparisons run once over 1000 random states (one vmapped, jitted
call in dynamo.verification.carm); MJX and Pinocchio load the MJCF that
``dynamo export-mjcf carm`` writes. Relative errors are per entry, as defined in
dynamo.verification.carm (matrices: |ΔM_ij| / √(M_ii M_jj)).
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynamo import _mjcf, errors
from dynamo._core import engine
from dynamo.cli import main
from dynamo.systems import carm, carm_kinematics
from dynamo.verification import carm as carm_checks

REL = 1e-10

AGREEMENT = [
    "M vs Appendix A.1 (legible: all but M22, M23)",
    "M vs eq 2.25 (all entries)",
    "C qd vs eq 2.26",
    "G1, G2, G5, G6 vs Appendix A.3",
    "G vs eq 2.27 (COM as a point, 4th component 1)",
    "G3, G4 corrected (CA-1: printed + frame-origin terms) vs dynamo G",
    "printed G3, G4 = eq 2.27 with COM padded by 0 (origin of CA-1)",
    "V6 as read (A.3f) vs C qd, states with qd3*qd5 = 0",
    "V6 corrected (CA-2: qd3*qd5 term doubled) vs C qd",
    "inverse dynamics vs eq 2.29 with eqs 2.25-2.27",
    "bias = C qd + G",
    "Mdot - 2C skew-symmetric",
    "M symmetric positive definite: min eigenvalue > 0 (kg, kg m^2)",
    "M vs MuJoCo mj_fullM (exported MJCF)",
    "bias vs MuJoCo qfrc_bias",
    "G vs MuJoCo qfrc_bias at qd = 0",
]
ERRATA = [
    "printed G3, G4 (A.4c, A.4d) vs dynamo G",
    "V6 as read (A.3f): qd3*qd5 term vs C qd",
    "printed G3, G4 vs MuJoCo gravity",
]


@pytest.fixture(scope="module")
def rows():
    return {r.check: r for r in carm_checks.dynamics_checks(n_states=1000, seed=0)}


def test_every_check_present(rows):
    assert sorted(rows) == sorted(AGREEMENT + ERRATA)


@pytest.mark.parametrize("check", AGREEMENT + ERRATA)
def test_check_passes(rows, check):
    row = rows[check]
    if "positive definite" not in check:
        assert row.errors.size == 1000  # one error per random state
    assert row.passed, f"{check}: max error {row.max_error:.3e} vs {row.tolerance:.0e}"


def test_tolerances_are_the_issue_s(rows):
    """Guard against loosening: 1e-10 relative for every comparison with a printed form or engine."""
    for check in AGREEMENT[:10] + AGREEMENT[13:]:
        assert rows[check].tolerance == REL, check
    assert rows["printed G3, G4 (A.4c, A.4d) vs dynamo G"].max_error > 0.1  # a gross error, not roundoff


# ---------------------------------------------------------------------------
# Independent engines on the exported MJCF
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mjcf_path(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("mjcf") / "carm.xml")
    assert main(["export-mjcf", "carm", "-o", path]) == 0
    return path


@pytest.fixture(scope="module")
def values():
    """dynamo's M, bias (and the states) at 1000 fresh states, by the verification's compiled function."""
    return {k: np.asarray(v) for k, v in carm_checks._values(jax.random.PRNGKey(3), 1000).items()}


@pytest.fixture(scope="module")
def states(values):
    return values["q"], values["qd"]


@pytest.fixture(scope="module")
def dynamo_M_bias(values):
    return values["M"], values["bias"]


def _rel_matrix(A, B, ref):
    d = np.sqrt(np.einsum("bii->bi", ref))
    return float((np.abs(A - B) / (d[:, :, None] * d[:, None, :])).max())


def _rel_vector(x, ref):
    return float((np.abs(x - ref) / np.abs(ref).max(axis=0)).max())


def test_mjx_matches_dynamo(mjcf_path, states, dynamo_M_bias):
    """MJX (mujoco-mjx 3.17 on mujoco 4.0.1) in float64: full M and qfrc_bias at 1000 states."""
    import mujoco
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_path(mjcf_path)
    mx = mjx.put_model(m)
    dx = mjx.make_data(mx)

    def one(q, qd):
        d = mjx.forward(mx, dx.replace(qpos=q, qvel=qd))
        return mjx.full_m(mx, d), d.qfrc_bias

    M_x, bias_x = jax.jit(jax.vmap(one))(*states)
    assert M_x.dtype == jnp.float64
    M, bias = dynamo_M_bias
    assert _rel_matrix(np.asarray(M_x), M, M) <= REL
    assert _rel_vector(np.asarray(bias_x), bias) <= REL


def test_pinocchio_matches_dynamo(mjcf_path, states, dynamo_M_bias):
    """Pinocchio crba / rnea on the same MJCF. Its MJCF parser ignores <option gravity>
    (pin 4.1.0 keeps (0, 0, -9.81)), so the MJCF's gravity is copied over explicitly."""
    import mujoco
    import pinocchio as pin

    model = pin.buildModelFromMJCF(mjcf_path)
    assert [model.names[i] for i in range(1, model.njoints)] == list(carm.SYSTEM.q_names)
    model.gravity.linear = np.asarray(mujoco.MjModel.from_xml_path(mjcf_path).opt.gravity)
    np.testing.assert_array_equal(model.gravity.linear, [0.0, 9.81, 0.0])
    data = model.createData()
    q, qd = (np.asarray(x) for x in states)
    M_p = np.zeros((len(q), 6, 6))
    bias_p = np.zeros((len(q), 6))
    for k in range(len(q)):
        upper = pin.crba(model, data, q[k])
        M_p[k] = np.triu(upper) + np.triu(upper, 1).T
        bias_p[k] = pin.rnea(model, data, q[k], qd[k], np.zeros(6))
    M, bias = dynamo_M_bias
    assert _rel_matrix(M_p, M, M) <= REL
    assert _rel_vector(bias_p, bias) <= REL


def test_mujoco_stores_the_full_inertia_tensor(mjcf_path):
    """MuJoCo's principal inertias + body_iquat rebuild our central tensors (products included)."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(mjcf_path)
    for i, body in enumerate(carm.rigid_body_model()["bodies"]):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[i + 1])
        R = R.reshape(3, 3)
        central = R @ np.diag(m.body_inertia[i + 1]) @ R.T
        c = body["com"]
        expected = body["inertia"] - body["mass"] * (c @ c * np.eye(3) - np.outer(c, c))
        np.testing.assert_allclose(central, expected, atol=1e-14 * np.abs(expected).max())
        np.testing.assert_allclose(m.body_ipos[i + 1], c, atol=1e-15)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert np.all(m.dof_armature == 0) and np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 9.81, 0.0])


# ---------------------------------------------------------------------------
# The rigid-body description and the Link 1 erratum
# ---------------------------------------------------------------------------


def test_body_description_reproduces_link_transforms():
    """parent · (pos, rot) · Trans_z(d1) / Rot_z(θ_i) chained = carm_kinematics.link_transforms."""
    from dynamo._core.kinematics import rotation_about, transform

    bodies = carm.rigid_body_model()["bodies"]
    q = np.asarray(carm.sample_q(jax.random.PRNGKey(5), (50,)))
    p = {k: jnp.asarray(v) for k, v in carm.PARAMS.items()}
    for qk in q:
        T = np.eye(4)
        expected = np.asarray(carm_kinematics.link_transforms(jnp.asarray(qk), p))
        for i, b in enumerate(bodies):
            axis = b["joint"]["axis"]
            if b["joint"]["type"] == "slide":
                motion = np.asarray(transform(jnp.eye(3), axis * qk[i]))
            else:
                motion = np.asarray(transform(rotation_about(jnp.asarray(axis), qk[i]), jnp.zeros(3)))
            T = T @ np.asarray(transform(jnp.asarray(b["rot"]), jnp.asarray(b["pos"]))) @ motion
            np.testing.assert_allclose(T, expected[i], atol=1e-14)


def test_link1_as_printed_is_not_physical_and_the_export_fix_changes_no_dynamics(states):
    """Erratum CA-3: Link 1 (printed) has a negative central eigenvalue; flipping I1xy (the
    export's choice) or COM1x makes it physical and leaves M and the bias unchanged."""
    p = dict(carm.PARAMS)
    m, c, I = (np.asarray(x) for x in carm.link_mass_properties(p, 1, jnp.float64))
    assert carm.central_inertia_eigenvalues(m, c, I)[0] < -0.1  # kg m^2 (-102692 kg mm^2)
    model = carm.rigid_body_model()
    model["bodies"][0]["inertia"] = I
    with pytest.raises(errors.InputError, match="body 'link1' is not physical"):
        _mjcf.mjcf_from_model(model)

    # τ(q, q̇, q̈) at q̈ = 0 (the bias) and at a random q̈ (then M q̈ too): one compiled function
    L = carm.lagrangian
    f = jax.jit(jax.vmap(lambda q, qd, qdd, pp: engine.inverse_dynamics(L, q, qd, qdd, pp), in_axes=(0, 0, 0, None)))
    q, qd = (jnp.asarray(x[:64]) for x in states)
    qdd = jax.random.uniform(jax.random.PRNGKey(9), q.shape, q.dtype, -2.0, 2.0)
    base = {k: jnp.asarray(v) for k, v in p.items()}
    for key in ("I1xy", "COM1x"):
        alt = {k: jnp.asarray(-v if k == key else v) for k, v in p.items()}
        mm, cc, II = (np.asarray(x) for x in carm.link_mass_properties(alt, 1, jnp.float64))
        assert carm.central_inertia_eigenvalues(mm, cc, II)[0] > 0.06  # kg m^2: physical
        for acc in (jnp.zeros_like(qdd), qdd):
            a, b = f(q, qd, acc, alt), f(q, qd, acc, base)
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * float(jnp.abs(b).max()))


def test_export_cli_errors(tmp_path, capsys):
    assert main(["export-mjcf", "flexpar", "-o", str(tmp_path / "p.xml")]) == 2
    err = capsys.readouterr().err
    assert "system 'flexpar' cannot be exported to MJCF" in err and "exportable systems: carm, phantom" in err
    assert not os.path.exists(tmp_path / "p.xml")
    assert main(["export-mjcf", "nosuch", "-o", str(tmp_path / "p.xml")]) == 2
    assert "unknown system 'nosuch'" in capsys.readouterr().err
    assert main(["export-mjcf", "carm", "-o", str(tmp_path / "missing" / "c.xml")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_registry_and_sampler():
    from dynamo import systems

    s = systems.load("carm")
    assert s is carm.SYSTEM and s.n_dof == 6 and s.q_names[0] == "d1"
    q = s.sample_q(jax.random.PRNGKey(0), (2000,))
    assert q.dtype == jnp.float64
    assert bool(jnp.all(carm_kinematics.within_limits(q)))
    with pytest.raises(errors.ParameterError, match="miss key"):
        s.mass_matrix(jnp.zeros(6), params={"g": 9.81})


# ---------------------------------------------------------------------------
# Torque study (a short version of configs/carm_torques.toml)
# ---------------------------------------------------------------------------


def test_torque_trajectory_is_consistent():
    """Continuation IK on the Table 3.5 path: exact pose, q̇/q̈ consistent with q(t), and the
    torques equal MuJoCo's inverse dynamics."""
    from dynamo.experiments import carm_torques as ct

    p = {k: jnp.asarray(v) for k, v in carm.PARAMS.items()}
    corners = np.asarray(ct.TABLE_3_5_ORDERED_MM) * 1e-3
    t, pos, vel, acc = ct.task_trajectory(corners, 14.0, 100)
    R = carm_kinematics.forward_kinematics(jnp.zeros(6), p)[:3, :3]
    q0 = jnp.array([corners[0, 2], 0.0, 0.0, 0.0, 0.0, 0.0])  # zero pose at d1 = Z; Newton does the rest
    q, qd, qdd, resid = (np.asarray(x) for x in ct.joint_trajectory(q0, pos, vel, acc, R, p))
    assert np.abs(resid).max() < 1e-12
    np.testing.assert_allclose(q[:, 0], pos[:, 2], atol=1e-12)  # d1 = Z when θ2 = 0 (Section 3.3.2)
    np.testing.assert_allclose(q[:, [1, 4]], 0.0, atol=1e-12)  # θ2 = θ5 = 0 (Figure 3.12)
    # 5-point central differences (error ~ dt⁴), away from the corners where the jerk jumps
    near_corner = np.zeros(len(t), bool)
    for c in range(0, len(t), 100):
        near_corner[max(c - 2, 0) : c + 3] = True
    inner = np.where(~near_corner)[0]
    dt = t[1] - t[0]

    def ddt(x):
        return (-x[inner + 2] + 8 * x[inner + 1] - 8 * x[inner - 1] + x[inner - 2]) / (12 * dt)

    np.testing.assert_allclose(ddt(q), qd[inner], atol=1e-4 * np.abs(qd).max())
    np.testing.assert_allclose(ddt(qd), qdd[inner], atol=1e-4 * np.abs(qdd).max())
    # the torques against MuJoCo's inverse dynamics (mj_inverse) on the exported MJCF
    import mujoco

    tau, grav, _ = (np.asarray(x) for x in ct.torques_along(q, qd, qdd, p))
    m = _mjcf.mujoco_model("carm")
    d = mujoco.MjData(m)
    tau_mj = np.zeros_like(tau)
    for k in range(len(t)):
        d.qpos[:], d.qvel[:], d.qacc[:] = q[k], qd[k], qdd[k]
        mujoco.mj_inverse(m, d)
        tau_mj[k] = d.qfrc_inverse
    assert _rel_vector(tau, tau_mj) <= REL
    assert np.abs(grav[:, :2]).max() < 1e-12  # the rail and θ2 axes are perpendicular / parallel to gravity
