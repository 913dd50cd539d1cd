"""Robots read from URDF and MJCF (dynamo.systems.from_urdf / from_mjcf / from_mujoco),
float64, against engines that read the same file themselves:

* Pinocchio builds its model from the URDF (crba, rnea, computeGeneralizedGravity, aba);
* MuJoCo compiles the same URDF (meshes stripped, its inertials as written) or MJCF
  (mj_fullM, qfrc_bias, qacc of mj_forward with qfrc_applied = τ, armature and damping
  included);

on third-party descriptions (UR5, the Panda with its two prismatic fingers — a branch —
and the SO-101, from ``example-robot-data``) and on random MJCF trees written in
tests/_trees.py (branching, hinge and slide joints along random axes, a body with two
joints, welded bodies, an offset base, armature, damping), every rigid-body form and the
engine, at random states within the joint limits: relative errors ≤ 1e-10 (seen: ~1e-14).
Coordinates are matched by joint name. Also: bad files, mimic coupling, meshes that are
missing, gravity, identification and simulation on a loaded robot.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import errors, fast, systems

from _trees import random_tree_mjcf, robot_path, urdf_for_mujoco

import mujoco  # noqa: E402  (test dependencies: a missing one fails, never skips)
import pinocchio as pin  # noqa: E402  (test dependencies: a missing one fails, never skips)

TOL = 1e-10
B = 3  # states per check


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _mujoco_reference(m, names, q, qd, tau):
    """M, bias, gravity, q̈ from MuJoCo at states given in dynamo's joint order."""
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # the free tree: no limits, no mimic equality
    d = mujoco.MjData(m)
    jn = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    qadr = [int(m.jnt_qposadr[jn.index(x)]) for x in names]
    vadr = [int(m.jnt_dofadr[jn.index(x)]) for x in names]
    out = {k: [] for k in ("M", "bias", "gravity", "qdd")}
    for k in range(len(q)):
        for vel in (np.zeros(len(names)), qd[k]):
            d.qpos[:] = 0.0
            d.qvel[:] = 0.0
            d.qfrc_applied[:] = 0.0
            d.qpos[qadr], d.qvel[vadr], d.qfrc_applied[vadr] = q[k], vel, tau[k]
            mujoco.mj_forward(m, d)
            if not vel.any():
                out["gravity"].append(d.qfrc_bias[vadr].copy())
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        out["M"].append(M[np.ix_(vadr, vadr)])
        out["bias"].append(d.qfrc_bias[vadr].copy())
        out["qdd"].append(d.qacc[vadr].copy())
    return {k: np.array(v) for k, v in out.items()}


def _pinocchio_reference(model, names, q, qd, tau):
    """M, bias, gravity, q̈ (of τ + the passive force, which Pinocchio's aba does not apply)."""
    data = model.createData()
    idx = [model.idx_qs[model.getJointId(x)] for x in names]
    out = {k: [] for k in ("M", "bias", "gravity", "qdd")}
    for k in range(len(q)):
        qp, vp, tp = np.zeros(model.nq), np.zeros(model.nv), np.zeros(model.nv)
        qp[idx], vp[idx], tp[idx] = q[k], qd[k], tau[k]
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        out["M"].append(M[np.ix_(idx, idx)])
        out["bias"].append(pin.rnea(model, data, qp, vp, np.zeros(model.nv))[idx])
        out["gravity"].append(pin.computeGeneralizedGravity(model, data, qp)[idx])
        out["qdd"].append(pin.aba(model, data, qp, vp, tp)[idx])
    return {k: np.array(v) for k, v in out.items()}


def _states(s, seed):
    rng = np.random.default_rng(seed)
    q = np.asarray(s.sample_q(jax.random.PRNGKey(seed), (B,)))
    return q, rng.uniform(-1, 1, (B, s.n_dof)), rng.uniform(-2, 2, (B, s.n_dof))


def _check_all_forms(s, q, qd, tau, ref, forms=("auto", "engine", "aba", "jacobian"), passive_in_qdd=True):
    """dynamo's M, bias, q̈, τ in the given forms (batch-first) and G (auto) vs a reference.
    Pinocchio's aba applies no passive force: then q̈ is compared at τ − passive force."""
    u = tau if passive_in_qdd else tau - np.asarray(jax.vmap(s.passive_force)(q, qd))
    assert _rel(s.gravity(q), ref["gravity"]) <= TOL
    for form in forms:
        M, b = fast.dynamics(s, q, qd, form=form)
        errs = {
            "M": _rel(M, ref["M"]),
            "bias": _rel(b, ref["bias"]),
            "qdd": _rel(s.forward_dynamics(q, qd, u, form=form), ref["qdd"]),
            "tau": _rel(s.inverse_dynamics(q, qd, ref["qdd"], form=form), u),
        }
        assert max(errs.values()) <= TOL, (s.name, form, errs)


@pytest.fixture(scope="module")
def ur5():
    return systems.from_urdf(robot_path("ur5"))


@pytest.fixture(scope="module")
def panda():
    return systems.from_urdf(robot_path("panda"))


@pytest.fixture(scope="module")
def so101():
    return systems.from_urdf(robot_path("so101"))


@pytest.fixture(scope="module")
def tree():
    xml = random_tree_mjcf(6, 3)
    return xml, systems.from_mjcf(xml)


@pytest.mark.parametrize("name", ["ur5", "panda", "so101"])
def test_third_party_urdf_vs_pinocchio_and_mujoco(name, request):
    s = request.getfixturevalue(name)
    path = robot_path(name)
    q, qd, tau = _states(s, 1)
    # auto (= aba): q̈ by the articulated-body algorithm, M by the composite-rigid-body
    # algorithm, bias and τ by Newton–Euler; jacobian: M in Jacobian form, the bias by JVPs
    _check_all_forms(
        s,
        q,
        qd,
        tau,
        _pinocchio_reference(pin.buildModelFromUrdf(path), s.q_names, q, qd, tau),
        forms=("auto",),
        passive_in_qdd=False,
    )
    with open(path) as f:
        m = mujoco.MjModel.from_xml_string(urdf_for_mujoco(f.read()))
    _check_all_forms(s, q, qd, tau, _mujoco_reference(m, s.q_names, q, qd, tau), forms=("jacobian",))


def test_structure_of_the_panda(panda):
    """The file's names; the fingers are a branch of two prismatic joints off the hand (the
    hand, the TCP and link8 fused into link7); the joint limits and damping are the file's."""
    t = panda.chain
    assert panda.q_names == tuple(f"panda_joint{i}" for i in range(1, 8)) + (
        "panda_finger_joint1",
        "panda_finger_joint2",
    )
    assert t.joint_types == ("revolute",) * 7 + ("prismatic",) * 2
    assert t.parent == (-1, 0, 1, 2, 3, 4, 5, 6, 6)
    assert t.frames_fixed["panda_hand"][0] == 6 and t.frames_fixed["panda_link0"][0] == -1
    assert panda.params["panda_joint1/damping"] == 0.003 and panda.params["panda_finger_joint1/damping"] == 0.3
    assert np.allclose(t.ranges[3], (-3.0718, -0.0698)) and np.allclose(t.ranges[7], (0.0, 0.04))
    assert (panda.params["gx"], panda.params["gy"], panda.params["gz"]) == (0.0, 0.0, -9.81)
    # the finger links' own inertia as written (no round trip through text)
    assert panda.params["panda_leftfinger/m"] == 0.015


def test_random_trees_vs_mujoco(tree):
    """A random tree read from MJCF text, every form, batch-first and batch-last, vs MuJoCo
    compiling the same text (armature in M, damping in q̈)."""
    xml, s = tree
    m = mujoco.MjModel.from_xml_string(xml)
    assert len(set(s.chain.joint_types)) == 2 and len(set(s.chain.parent)) < s.n_dof  # slides, branches
    q, qd, tau = _states(s, 2)
    ref = _mujoco_reference(m, s.q_names, q, qd, tau)
    _check_all_forms(s, q, qd, tau, ref)
    for form in ("aba", "jacobian"):
        M, b = fast.dynamics(s, q.T, qd.T, form=form, layout="batch_last")
        assert _rel(jnp.moveaxis(M, -1, 0), ref["M"]) <= TOL and _rel(b.T, ref["bias"]) <= TOL
        qdd = fast.forward_dynamics(s, q.T, qd.T, tau.T, form=form, layout="batch_last")
        assert _rel(qdd.T, ref["qdd"]) <= TOL
    # from_mujoco on the compiled model is the same robot
    s2 = systems.from_mujoco(m)
    assert s2.q_names == s.q_names and dict(s2.params) == dict(s.params)


def test_friction_loss_is_smooth_and_the_same_in_every_form():
    """Friction loss −f tanh(q̇ / v_f) (re-derived here), with damping: the engine (which
    differentiates the Lagrangian and adds the System's force) and the tree algorithms agree."""
    xml = random_tree_mjcf(5, 7, frictionloss=True)
    s = systems.from_mjcf(xml, friction_velocity=0.05)
    q, qd, tau = _states(s, 3)
    names = s.q_names
    d = np.array([s.params[f"{j}/damping"] for j in names])
    f = np.array([s.params[f"{j}/friction"] for j in names])
    assert f.min() > 0
    expected = -d * qd - f * np.tanh(qd / 0.05)
    passive = np.stack([np.asarray(s.passive_force(q[k], qd[k])) for k in range(B)])
    assert _rel(passive, expected) <= 1e-14
    ref = s.forward_dynamics(q, qd, tau, form="engine")
    for form in ("aba", "jacobian"):
        assert _rel(s.forward_dynamics(q, qd, tau, form=form), ref) <= TOL
        assert _rel(s.inverse_dynamics(q, qd, ref, form=form), tau) <= TOL


def test_auto_picks_the_tree_algorithms(panda):
    for fd_only in (True, False):
        form, why = dynamo.forms.auto(panda, forward_dynamics_only=fd_only, explain=True)
        assert form == dynamo.forms.ArticulatedBody() and "tree" in why


def test_mimic_coupling(panda):
    """mimic="couple": the follower finger's coordinate is gone and M, the bias are the
    reduced ones Eᵀ M E, Eᵀ b of the independent-coordinate robot (finger2 = finger1)."""
    coupled = systems.from_urdf(robot_path("panda"), mimic="couple")
    assert coupled.q_names == panda.q_names[:8] and coupled.chain is None
    E = np.vstack([np.eye(8), np.eye(8)[7]])
    q8 = np.asarray(coupled.sample_q(jax.random.PRNGKey(0)))
    qd8 = np.linspace(-1, 1, 8)
    M, b = fast.dynamics(panda, E @ q8, E @ qd8, form="aba")
    M8, b8 = fast.dynamics(coupled, q8, qd8, form="linearized")
    assert _rel(M8, E.T @ M @ E) <= 1e-12 and _rel(b8, E.T @ b) <= 1e-12
    R, p = coupled.forward_kinematics(q8, "panda_rightfinger")
    R9, p9 = panda.forward_kinematics(E @ q8, "panda_rightfinger")
    assert _rel(R, R9) <= 1e-15 and _rel(p, p9) <= 1e-15


def test_missing_meshes_are_no_error(tmp_path):
    """URDF meshes are never read; an MJCF whose mesh file is missing loads when its bodies
    have explicit inertials, and names the body when one took its inertia from the mesh."""
    with open(robot_path("ur5")) as f:
        text = f.read().replace("package://", "package://nowhere/")
    moved = tmp_path / "ur5.urdf"
    moved.write_text(text)
    assert systems.from_urdf(str(moved)).n_dof == 6
    mjcf = (
        '<mujoco><asset><mesh name="m" file="{}"/></asset><worldbody><body name="a">'
        '<joint name="j" axis="0 0 1"/>{}<geom type="mesh" mesh="m"/></body></worldbody></mujoco>'
    )
    ok = systems.from_mjcf(
        mjcf.format(tmp_path / "missing.stl", '<inertial pos="0.1 0 0" mass="1" diaginertia="1 1 1"/>')
    )
    assert ok.params["a/m"] == 1.0
    with pytest.raises(errors.InputError, match="body 'a' takes its inertia from a mesh"):
        systems.from_mjcf(mjcf.format(tmp_path / "missing.stl", ""))


def test_gravity_default_file_and_override(tree):
    xml, s = tree
    assert (s.params["gx"], s.params["gy"], s.params["gz"]) == (0.3, -0.2, -9.81)  # the MJCF's option
    s2 = systems.from_mjcf(xml, gravity=(0.0, 0.0, -1.62))
    assert s2.params["gz"] == -1.62
    q = np.asarray(s.sample_q(jax.random.PRNGKey(5)))
    g1 = np.asarray(s.gravity(q, params={**s.params, "gx": 0.0, "gy": 0.0, "gz": -1.62}))
    assert _rel(s2.gravity(q), g1) <= 1e-14


def test_identification_and_simulation_work_on_a_loaded_robot(ur5):
    """The attached identification spec: τ = Y(q, q̇, q̈) π exactly (τ is linear in the 10
    inertial parameters of each body and the joint terms); and dynamo.simulate matches
    MuJoCo's own RK4 on the same file step for step."""
    q, qd, tau = _states(ur5, 4)
    qdd = np.asarray(ur5.forward_dynamics(q, qd, tau))
    Y = dynamo.identify.regressor(ur5, jnp.asarray(q[0]), jnp.asarray(qd[0]), jnp.asarray(qdd[0]))
    pi = dynamo.identify.true_pi(ur5)
    assert Y.shape == (6, 6 * 10 + 6 * 3)
    assert _rel(Y @ pi, tau[0]) <= 1e-12
    with open(robot_path("ur5")) as f:
        text = urdf_for_mujoco(f.read()).replace("<compiler", '<option integrator="RK4" timestep="0.002"/><compiler')
    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q[0], qd[0]  # UR5: MuJoCo's joint order is the file's, as dynamo's
    for _ in range(50):
        mujoco.mj_step(m, d)
    traj = dynamo.simulate(ur5, jnp.asarray(q[0]), jnp.asarray(qd[0]), dt=0.002, steps=50, method="rk4")
    assert _rel(traj.q[-1], d.qpos) <= 1e-9 and _rel(traj.qd[-1], d.qvel) <= 1e-9


URDF = """<robot name="r">
  <link name="base"/>
  <link name="a"><inertial><mass value="{mass}"/><inertia ixx="{ixx}" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j" type="{jtype}"><parent link="{parent}"/><child link="a"/><axis xyz="0 0 1"/></joint>
</robot>"""


@pytest.mark.parametrize(
    "text, match",
    [
        (URDF.format(mass=-1, ixx=1, jtype="revolute", parent="base"), "link 'a' has negative mass"),
        (URDF.format(mass=1, ixx=5, jtype="revolute", parent="base"), "link 'a' has a non-physical inertia"),
        (URDF.format(mass=1, ixx=1, jtype="floating", parent="base"), "joint 'j' is floating"),
        (URDF.format(mass=1, ixx=1, jtype="spherical", parent="base"), "joint 'j' has type 'spherical'"),
        (URDF.format(mass=1, ixx=1, jtype="revolute", parent="nowhere"), "its parent link 'nowhere' is not"),
        (URDF.format(mass=1, ixx=1, jtype="fixed", parent="base"), "has no revolute, continuous or prismatic joint"),
        (
            URDF.format(mass=1, ixx=1, jtype="revolute", parent="base").replace(
                '<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>', ""
            ),
            "M is singular",
        ),
        (
            URDF.replace('<link name="base"/>', '<link name="base"/><link name="other"/>').format(
                mass=1, ixx=1, jtype="revolute", parent="base"
            ),
            "expected one root link, found 2",
        ),
        ("<robot name='r'><link name='a'>", "is not valid XML"),
        ("<mujoco/>", "expected <robot>"),
    ],
)
def test_bad_urdf_is_one_line(text, match):
    with pytest.raises(errors.InputError, match=match) as info:
        systems.from_urdf(text)
    assert "\n" not in str(info.value)


def test_bad_files_and_joints_are_one_line(tmp_path):
    with pytest.raises(errors.InputError, match="does not exist"):
        systems.from_urdf(str(tmp_path / "nope.urdf"))
    ball = '<mujoco><worldbody><body name="a"><joint name="sph" type="ball"/><geom size="0.1"/></body></worldbody></mujoco>'
    with pytest.raises(errors.InputError, match="joint 'sph' of body 'a' is a ball joint"):
        systems.from_mjcf(ball)
    free = '<mujoco><worldbody><body name="a"><freejoint name="fj"/><geom size="0.1"/></body></worldbody></mujoco>'
    with pytest.raises(errors.InputError, match="joint 'fj' of body 'a' is a free joint"):
        systems.from_mjcf(free)
    with pytest.raises(errors.InputError, match="MuJoCo cannot compile"):
        systems.from_mjcf("<mujoco><worldbody><body><joint type='hinge' axis='0 0 0'/></body></worldbody></mujoco>")
    with pytest.raises(errors.InputError, match="mimic must be"):
        systems.from_urdf(robot_path("panda"), mimic="yes")
    assert not os.listdir(tmp_path)  # nothing half-written


def test_mjcf_joint_ref_and_degrees():
    """MuJoCo turns a joint by qpos − ref (ref in the compiler's unit, degrees by default):
    dynamo's q is MuJoCo's qpos itself."""
    xml = """<mujoco><worldbody><body name="a" pos="0 0 1">
      <joint name="j1" type="hinge" axis="0 1 0" pos="0.1 0 0" ref="40"/>
      <inertial pos="0.3 0 0" mass="1" diaginertia="0.1 0.2 0.3"/>
      <body name="b" pos="0.5 0 0"><joint name="j2" type="slide" axis="1 0 0.5" ref="0.2"/>
        <inertial pos="0.1 0.1 0" mass="2" diaginertia="0.1 0.2 0.25"/></body></body></worldbody></mujoco>"""
    s = systems.from_mjcf(xml)
    m = mujoco.MjModel.from_xml_string(xml)
    assert np.allclose(m.qpos0, (np.deg2rad(40), 0.2))
    q = np.array([[0.3, -0.1], [1.0, 0.4]])
    qd = np.array([[0.5, 0.2], [-0.3, 0.1]])
    ref = _mujoco_reference(m, s.q_names, q, qd, np.zeros_like(q))
    assert _rel(s.mass_matrix(q, form="aba"), ref["M"]) <= TOL and _rel(s.bias(q, qd, form="aba"), ref["bias"]) <= TOL


def test_coriolis_from_the_tree_bias(tree):
    """C from the Newton–Euler bias (``½ ∂b/∂q̇``, forward JVPs in q̇) = the engine's
    Christoffel C (third derivatives of L), and Ṁ − 2C is skew with the composite-rigid-body M."""
    _, s = tree
    q, qd, _ = _states(s, 6)
    C_engine = np.asarray(s.coriolis_matrix(q, qd, form="engine"))
    C_tree = np.asarray(s.coriolis_matrix(q, qd, form="aba"))
    assert _rel(C_tree, C_engine) <= 1e-12
    M_dot = np.asarray(jax.vmap(lambda a, b: jax.jvp(lambda x: s.mass_matrix(x, form="aba"), (a,), (b,))[1])(q, qd))
    skew = M_dot - 2 * C_tree
    assert _rel(skew, -np.swapaxes(skew, 1, 2)) <= 1e-12


def test_tuning_through_a_loaded_robot(ur5):
    """Gains by gradient descent through differentiable rollouts of a robot read from URDF
    (the articulated-body algorithm under forward-mode jax derivatives): the ITAE of a PD
    regulation with gravity compensation falls."""
    q_goal = jnp.asarray(ur5.sample_q(jax.random.PRNGKey(8)))
    q0 = q_goal + 0.2
    G = ur5.gravity(q_goal)

    def policy(t, x, gains):
        q, qd = x[: ur5.n_dof], x[ur5.n_dof :]
        return G + jnp.exp(gains[0]) * (q_goal - q) - jnp.exp(gains[1]) * qd

    def loss(gains, _):
        traj = dynamo.simulate(
            ur5, q0, jnp.zeros_like(q0), dt=2e-3, steps=40, policy=policy, policy_params=gains, check_finite=False
        )
        return dynamo.tune.itae(traj.t, traj.q - q_goal)

    result = dynamo.tune.tune(loss, jnp.array([3.0, 1.0]), steps=3, learning_rate=0.3, grad="forward")
    assert np.isfinite(np.asarray(result.loss)).all() and float(result.best_loss) < float(result.loss[0])
