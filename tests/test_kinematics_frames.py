"""Kinematics of named frames (dynamo.systems._kinematics, the System methods
forward_kinematics / frame_jacobian / analytic_jacobian / frame_jacobian_time_derivative).

Oracles: Pinocchio (framesForwardKinematics, getFrameJacobian, getFrameJacobianTimeVariation
in WORLD, LOCAL and LOCAL_WORLD_ALIGNED) and MuJoCo (mj_jacBody) on third-party URDFs
(example-robot-data: UR5, Panda, SO-101) and on arm6.xml; the registered robots' own
kinematics functions (carm_kinematics, phantom); finite differences; an independent
roll-pitch-yaw written here. Coordinates are matched by joint NAME. Each robot is loaded
once per module and its results come from one compiled program.
"""

from __future__ import annotations

import importlib.metadata
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import systems
from dynamo.errors import InputError
from dynamo.systems import _kinematics as K
from dynamo.systems import carm_kinematics, phantom, serial_arm

import pinocchio as pin  # noqa: E402  (test dependencies: a missing one fails, never skips)
import mujoco  # noqa: E402  (test dependencies: a missing one fails, never skips)

ROBOTS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp"),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
}
ARM6 = os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks", "models", "arm6.xml")
REFS = {"world": pin.WORLD, "local": pin.LOCAL, "local_world_aligned": pin.LOCAL_WORLD_ALIGNED}
N_STATES = 3
TOL = 1e-10
ERRORS = {}  # (robot, quantity) -> max relative error, printed by the last test


def _rel(a, b):
    """max |a − b| / max(max |b|, 1): relative for the O(1) entries of poses and Jacobians
    (m, rad, m/rad), absolute where the oracle is ~0 (rounding noise in Pinocchio's zeros)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0))


def _record(robot, quantity, err):
    ERRORS[(robot, quantity)] = max(ERRORS.get((robot, quantity), 0.0), err)
    return err


def _robot_path(rel):
    root = importlib.metadata.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots"
    )
    return str(root / rel)


def _urdf_for_mujoco(text):
    text = re.sub(r"<visual>.*?</visual>|<collision>.*?</collision>", "", text, flags=re.DOTALL)
    return text.replace(
        "</robot>",
        '<mujoco><compiler discardvisual="true" fusestatic="true" '
        'balanceinertia="false" inertiafromgeom="false"/></mujoco></robot>',
    )


def _states(system, seed, n=N_STATES):
    return np.asarray(system.sample_q(jax.random.PRNGKey(seed), (n,))), np.random.default_rng(seed).normal(
        size=(n, system.n_dof)
    )


def _all_quantities(kin, frames, detailed):
    """One program: pose and LWA Jacobian of every frame; all references, J̇ and the analytic
    Jacobian of the ``detailed`` frames. Batched over the states."""

    def run(q, qd):
        out = {}
        for f in frames:
            R, p = K.forward_kinematics(kin, q, f)
            out[f] = {"R": R, "p": p, "local_world_aligned": K.frame_jacobian(kin, q, f)}
            if f in detailed:
                for r in ("world", "local"):
                    out[f][r] = K.frame_jacobian(kin, q, f, reference=r)
                for r in REFS:
                    out[f]["d" + r] = K.frame_jacobian_time_derivative(kin, q, qd, f, reference=r)
                out[f]["analytic"] = K.analytic_jacobian(kin, q, f)
        return out

    return jax.jit(run)


@pytest.fixture(scope="module", params=list(ROBOTS))
def urdf(request):
    rel, tip = ROBOTS[request.param]
    path = _robot_path(rel)
    system = systems.from_urdf(path)
    Q, QD = _states(system, 3)
    names = system.frame_names
    detailed = (tip,)
    res = jax.device_get(_all_quantities(system.kinematics, names, detailed)(Q, QD))
    return {"key": request.param, "path": path, "system": system, "Q": Q, "QD": QD, "res": res, "tip": tip}


def _pin_state(model, system, q, qd):
    jids = [model.getJointId(n) for n in system.q_names]
    qp, vp = pin.neutral(model), np.zeros(model.nv)
    for i, j in enumerate(jids):
        a = model.idx_qs[j]
        if model.nqs[j] == 2:  # a continuous joint: (cos, sin)
            qp[a : a + 2] = np.cos(q[i]), np.sin(q[i])
        else:
            qp[a] = q[i]
        vp[model.idx_vs[j]] = qd[i]
    return qp, vp, [model.idx_vs[j] for j in jids]


def test_frame_names_are_every_link_of_the_file(urdf):
    system = urdf["system"]
    assert set(system.frame_names) == set(system.chain.frames_fixed)
    assert set(system.chain.body_names) <= set(system.frame_names)


def test_poses_and_jacobians_match_pinocchio(urdf):
    system, key, res = urdf["system"], urdf["key"], urdf["res"]
    model = pin.buildModelFromUrdf(urdf["path"])
    data = model.createData()
    for s in range(N_STATES):
        qp, vp, cols = _pin_state(model, system, urdf["Q"][s], urdf["QD"][s])
        pin.framesForwardKinematics(model, data, qp)
        pin.computeJointJacobians(model, data, qp)
        pin.computeJointJacobiansTimeVariation(model, data, qp, vp)
        pin.updateFramePlacements(model, data)
        for f in system.frame_names:
            fid = model.getFrameId(f, pin.BODY)
            assert fid < model.nframes, f"{f} is not a Pinocchio body frame"
            M, r = data.oMf[fid], res[f]
            assert _record(key, "pose", max(_rel(r["R"][s], M.rotation), _rel(r["p"][s], M.translation))) < TOL, f
            for ref, pref in REFS.items():
                if ref in r:
                    J = pin.getFrameJacobian(model, data, fid, pref)[:, cols]
                    assert _record(key, f"J {ref}", _rel(r[ref][s], J)) < TOL, (f, ref)
                if "d" + ref in r:
                    dJ = pin.getFrameJacobianTimeVariation(model, data, fid, pref)[:, cols]
                    assert _record(key, f"Jdot {ref}", _rel(r["d" + ref][s], dJ)) < TOL, (f, ref)


def _mujoco_check(system, m, Q, pose_of, jac_of, key):
    """Body poses and ``mj_jacBody`` (LWA: velocity of the body origin, world axes) of every
    MuJoCo body that is a frame of ``system``, coordinates mapped by joint name."""
    d = mujoco.MjData(m)
    jnt = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in range(m.njnt)}
    qadr = [int(m.jnt_qposadr[jnt[n]]) for n in system.q_names]
    vadr = [int(m.jnt_dofadr[jnt[n]]) for n in system.q_names]
    checked = 0
    for s in range(len(Q)):
        d.qpos[:] = 0
        d.qpos[qadr] = Q[s]
        mujoco.mj_forward(m, d)
        for b in range(1, m.nbody):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            if name not in system.frame_names:
                continue
            R, p = pose_of(name, s)
            assert _record(key, "pose (MuJoCo)", max(_rel(R, d.xmat[b].reshape(3, 3)), _rel(p, d.xpos[b]))) < TOL
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacBody(m, d, jacp, jacr, b)
            J = np.concatenate([jacp, jacr])[:, vadr]
            assert _record(key, "J (MuJoCo mj_jacBody)", _rel(jac_of(name, s), J)) < TOL, name
            checked += 1
    assert checked >= len(Q) * system.n_dof


def test_body_jacobians_match_mujoco(urdf):
    system, res = urdf["system"], urdf["res"]
    with open(urdf["path"]) as fh:
        m = mujoco.MjModel.from_xml_string(_urdf_for_mujoco(fh.read()))
    _mujoco_check(
        system,
        m,
        urdf["Q"],
        lambda f, s: (res[f]["R"][s], res[f]["p"][s]),
        lambda f, s: res[f]["local_world_aligned"][s],
        urdf["key"],
    )


def test_jacobian_dot_times_qd_matches_finite_differences(urdf):
    system, res, tip = urdf["system"], urdf["res"], urdf["tip"]
    J = jax.jit(lambda q: {r: system.frame_jacobian(q, tip, reference=r) for r in REFS})
    q, qd, h = urdf["Q"][0], urdf["QD"][0], 1e-5
    plus, minus = J(q + h * qd), J(q - h * qd)
    for r in REFS:
        fd = (np.asarray(plus[r]) - np.asarray(minus[r])) / (2 * h) @ qd
        assert _record(urdf["key"], "Jdot qd vs FD", _rel(res[tip]["d" + r][0] @ qd, fd)) < 1e-8, r


def _rpy_here(R):
    """An independent roll-pitch-yaw of R = Rz(y) Ry(p) Rx(r) (pitch by arcsin)."""
    return jnp.stack([jnp.arctan2(R[2, 1], R[2, 2]), jnp.arcsin(-R[2, 0]), jnp.arctan2(R[1, 0], R[0, 0])])


def _rate_map_here(a):
    """ω = ẏ e_z + ṗ Rz(y) e_y + ṙ Rz(y) Ry(p) e_x, as a matrix acting on (ṙ, ṗ, ẏ)."""
    _, p, y = a
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    return np.stack([Rz @ Ry @ [1, 0, 0], Rz @ [0, 1, 0], [0, 0, 1]], axis=1)


def test_analytic_jacobian(urdf):
    system, res, tip = urdf["system"], urdf["res"], urdf["tip"]

    def pose_rpy(q):  # through the System method: also checks that jacfwd passes through it
        R, p = system.forward_kinematics(q, tip)
        return jnp.concatenate([p, _rpy_here(R)])

    jac = jax.jit(jax.jacfwd(pose_rpy))
    for s in range(N_STATES):
        R, Ja = res[tip]["R"][s], res[tip]["analytic"][s]
        angles = np.asarray(K.rpy(jnp.asarray(R)))
        np.testing.assert_allclose(angles, pin.rpy.matrixToRpy(R), atol=1e-12)
        assert _record(urdf["key"], "analytic J vs jacfwd", _rel(Ja, jac(urdf["Q"][s]))) < 1e-9
        J = res[tip]["local_world_aligned"][s]
        np.testing.assert_allclose(Ja[:3], J[:3], atol=1e-14)
        np.testing.assert_allclose(_rate_map_here(angles) @ Ja[3:], J[3:], atol=1e-12)
        np.testing.assert_allclose(
            np.asarray(K.rpy_rate_matrix(jnp.asarray(angles))), _rate_map_here(angles), atol=1e-14
        )


@pytest.fixture(scope="module")
def ur5():
    system = systems.from_urdf(_robot_path(ROBOTS["ur5"][0]))
    return system, ROBOTS["ur5"][1], np.asarray(system.sample_q(jax.random.PRNGKey(9), (4,)))


def test_system_methods_batch_and_compile_once(ur5):
    system, tip, Q4 = ur5
    QD4 = np.random.default_rng(9).normal(size=Q4.shape)
    R, p = system.forward_kinematics(Q4, tip)
    J = system.frame_jacobian(Q4, tip, reference="world")
    assert R.shape == (4, 3, 3) and p.shape == (4, 3) and J.shape == (4, 6, system.n_dof)
    for s in range(4):
        np.testing.assert_allclose(J[s], system.frame_jacobian(Q4[s], tip, reference="world"), atol=1e-15)
    Jd = system.frame_jacobian_time_derivative(Q4.reshape(2, 2, -1), QD4.reshape(2, 2, -1), tip)
    assert Jd.shape == (2, 2, 6, system.n_dof)
    np.testing.assert_allclose(Jd[1, 0], system.frame_jacobian_time_derivative(Q4[2], QD4[2], tip), atol=1e-15)
    prog = K._PROGRAMS[system.kinematics][("jacobian", tip, "world")]
    before = prog._cache_size()
    system.frame_jacobian(Q4 + 0.01, tip, reference="world")  # new values, same shape: nothing compiles
    assert prog._cache_size() == before


def test_dtype_float32_and_grad(ur5):
    system, tip, Q4 = ur5
    q = Q4[0]
    R32, p32 = system.forward_kinematics(q.astype(np.float32), tip)
    assert R32.dtype == jnp.float32 and p32.dtype == jnp.float32
    np.testing.assert_allclose(p32, system.forward_kinematics(q, tip)[1], atol=1e-5)
    g = jax.jit(jax.grad(lambda x: system.forward_kinematics(x, tip)[1][0]))(jnp.asarray(q))
    np.testing.assert_allclose(g, system.frame_jacobian(q, tip)[0], atol=1e-13)


# -- serial arms (arm6.xml) and an MJCF tree of the same file ----------------------------


@pytest.mark.parametrize("kind", ["serial_arm", "mjcf_tree"])
def test_arm6_matches_mujoco(kind):
    system = serial_arm.from_mjcf(ARM6).system if kind == "serial_arm" else systems.from_mjcf(ARM6)
    assert {"l1", "l6"} <= set(system.frame_names)
    m = mujoco.MjModel.from_xml_path(ARM6)
    Q, _ = _states(system, 4)
    kin, names = system.kinematics, [f for f in system.frame_names if f != "world"]
    res = jax.device_get(
        jax.jit(lambda q: {f: (K.forward_kinematics(kin, q, f), K.frame_jacobian(kin, q, f)) for f in names})(Q)
    )
    _mujoco_check(
        system, m, Q, lambda f, s: (res[f][0][0][s], res[f][0][1][s]), lambda f, s: res[f][1][s], f"arm6 {kind}"
    )


SITES_XML = """<mujoco model="sites">
  <compiler angle="radian"/>
  <worldbody>
    <site name="fixed_site" pos="0.1 0.2 0.3" euler="0.1 0.2 0.3"/>
    <body name="a" pos="0 0 0.2" euler="0.3 -0.2 0.5">
      <joint name="ja" type="hinge" axis="0.3 0.4 0.866" pos="0.05 0 0.02"/>
      <inertial pos="0.05 0 0" mass="2" diaginertia="0.02 0.03 0.04"/>
      <site name="s_a" pos="0.1 0 0.05" quat="0.9 0.1 0.3 0.2"/>
      <body name="b" pos="0.3 0.1 0">
        <joint name="jb_slide" type="slide" axis="1 0 0.2"/>
        <joint name="jb_hinge" type="hinge" axis="0 1 0" pos="0 0 0.1"/>
        <inertial pos="0.1 0 0" mass="1" diaginertia="0.01 0.02 0.02"/>
        <body name="weld" pos="0.2 0 0.1" euler="0 0.7 0">
          <inertial pos="0 0 0" mass="0.3" diaginertia="0.001 0.001 0.001"/>
          <site name="tip" pos="0.05 0.02 0.01" euler="0.4 0 0.2"/>
          <body name="c" pos="0.1 0 0">
            <joint name="jc" type="hinge" axis="1 0 0" pos="0 0.03 0"/>
            <inertial pos="0 0.05 0" mass="0.5" diaginertia="0.003 0.002 0.003"/>
            <site name="s_c" pos="0 0.1 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


@pytest.mark.parametrize("kind", ["mjcf_tree", "serial_arm"])
def test_sites_and_jacobian_dot_match_mujoco(kind):
    """Sites (mj_jacSite, site_xpos/xmat) and J̇ (mj_jacDot) on an MJCF with a slide joint, a
    body with two joints, a welded body, hinges off the body origin and rotated frames; and a
    site added to arm6 read as a SerialArm."""
    if kind == "mjcf_tree":
        xml = SITES_XML
        system = systems.from_mjcf(xml)
    else:
        with open(ARM6) as fh:
            xml = fh.read().replace(
                '<inertial pos="0 0.02 0" mass="0.2"',
                '<site name="flange" pos="0.02 0.03 0.08" euler="0.2 0.1 0.3"/><inertial pos="0 0.02 0" mass="0.2"',
            )
        system = serial_arm.from_mjcf(xml).system
    m = mujoco.MjModel.from_xml_string(xml)
    sites = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite)]
    assert set(sites) <= set(system.frame_names)
    kin = system.kinematics
    Q, QD = _states(system, 5, 2)
    res = jax.device_get(
        jax.jit(
            lambda q, qd: {
                f: (
                    K.forward_kinematics(kin, q, f),
                    K.frame_jacobian(kin, q, f),
                    K.frame_jacobian_time_derivative(kin, q, qd, f),
                )
                for f in sites
            }
        )(Q, QD)
    )
    d = mujoco.MjData(m)
    jnt = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in range(m.njnt)}
    vadr = [int(m.jnt_dofadr[jnt[n]]) for n in system.q_names]
    for s in range(len(Q)):
        d.qpos[[int(m.jnt_qposadr[jnt[n]]) for n in system.q_names]] = Q[s]
        d.qvel[vadr] = QD[s]
        mujoco.mj_forward(m, d)
        for i, f in enumerate(sites):
            (R, p), J, Jd = res[f]
            assert (
                _record(
                    f"sites {kind}",
                    "pose (MuJoCo)",
                    max(_rel(R[s], d.site_xmat[i].reshape(3, 3)), _rel(p[s], d.site_xpos[i])),
                )
                < TOL
            )
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jacp, jacr, i)
            assert (
                _record(f"sites {kind}", "J (MuJoCo mj_jacSite)", _rel(J[s], np.concatenate([jacp, jacr])[:, vadr]))
                < TOL
            ), f
            mujoco.mj_jacDot(m, d, jacp, jacr, d.site_xpos[i], int(m.site_bodyid[i]))
            assert (
                _record(f"sites {kind}", "Jdot (MuJoCo mj_jacDot)", _rel(Jd[s], np.concatenate([jacp, jacr])[:, vadr]))
                < TOL
            ), f


# -- the registered rigid robots ---------------------------------------------------------


def test_carm_frames_match_its_kinematics_module():
    system = systems.load("carm")
    assert system.frame_names == ("base", "link1", "link2", "link3", "link4", "link5", "link6", "wrist", "port")
    params = dict(system.params)
    Q = np.asarray(carm_kinematics.sample_q(jax.random.PRNGKey(1), (2,)))
    names, with_j = system.frame_names, ("wrist", "port")
    run = jax.jit(
        lambda q: (
            {f: system.forward_kinematics(q, f) for f in names},
            {f: system.frame_jacobian(q, f) for f in with_j},
        )
    )
    poses, jacs = jax.device_get(run(Q))

    def oracle(q):
        port = lambda x: carm_kinematics.base_to_port(x, params)
        return (
            carm_kinematics.link_transforms(q, params),
            carm_kinematics.forward_kinematics(q, params),
            port(q),
            carm_kinematics.jacobian(q, params),
            jax.jacfwd(port)(q)[:3, 3],
        )

    links, wrist, port, J_wrist, dp_port = jax.device_get(jax.jit(jax.vmap(oracle))(Q))
    for s in range(len(Q)):
        want = {
            "base": np.eye(4),
            **{f"link{i + 1}": links[s, i] for i in range(6)},
            "wrist": wrist[s],
            "port": port[s],
        }
        for f, T in want.items():
            np.testing.assert_allclose(poses[f][0][s], T[:3, :3], atol=1e-14)
            np.testing.assert_allclose(poses[f][1][s], T[:3, 3], atol=1e-14)
        # the module's own wrist Jacobian (its eq 2.19 convention is LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(jacs["wrist"][s], J_wrist[s], atol=1e-13)
        np.testing.assert_allclose(jacs["port"][s][:3], dp_port[s], atol=1e-13)


def test_phantom_frames_match_its_module():
    system = systems.load("phantom")
    p = dict(system.params)
    Q = np.asarray(phantom.workspace_sample(jax.random.PRNGKey(2), (2,)))
    names = system.frame_names
    tip = "end_effector"
    run = jax.jit(
        lambda q: (
            {f: system.forward_kinematics(q, f) for f in names},
            system.frame_jacobian(q, tip),
            system.frame_jacobian(q, tip, reference="local"),
        )
    )
    poses, J, J_local = jax.device_get(run(Q))

    def oracle(q):
        fk = lambda x: phantom.forward_kinematics(x, p)
        return fk(q), jax.jacfwd(fk)(q), {k: f(q) for k, f in phantom.segment_poses(q, p).items()}

    T, dT, segments = jax.device_get(jax.jit(jax.vmap(oracle))(Q))
    shift = np.array([0.0, p["l2"], -p["l1"]])  # dynamics frame origin in the kinematics frame
    for s in range(len(Q)):
        R, x = poses[tip][0][s], poses[tip][1][s]
        np.testing.assert_allclose(R, T[s][:3, :3], atol=1e-14)
        np.testing.assert_allclose(x, T[s][:3, 3], atol=1e-14)
        np.testing.assert_allclose(J[s][:3], dT[s][:3, 3], atol=1e-14)
        omega = np.stack([(dT[s][:3, :3, k] @ R.T)[[2, 0, 1], [1, 2, 0]] for k in range(3)], 1)
        np.testing.assert_allclose(J[s][3:], omega, atol=1e-14)
        np.testing.assert_allclose(J_local[s], np.concatenate([R.T @ J[s][:3], R.T @ J[s][3:]]), atol=1e-14)
        for name, (Rs, xs) in segments.items():
            np.testing.assert_allclose(poses[name][0][s], Rs[s], atol=1e-14)
            np.testing.assert_allclose(poses[name][1][s], xs[s] + shift, atol=1e-14)
        # the tip is the end of segment A, whose frame sits at its middle
        np.testing.assert_allclose(x, poses["A"][1][s] + poses["A"][0][s] @ [0.0, -p["l2"] / 2, 0.0], atol=1e-14)


def test_params_enter_function_kinematics_and_are_differentiable():
    system = systems.load("phantom")
    q = np.array([0.2, 0.4, 0.5])
    p = dict(system.params)

    def both(l2):
        mine = system.forward_kinematics(q, "end_effector", {**p, "l2": l2})[1][1]
        theirs = phantom.forward_kinematics(jnp.asarray(q), {**p, "l2": l2})[1, 3]
        return mine, theirs

    g_mine, g_theirs = jax.jit(jax.jacfwd(both))(p["l2"])
    np.testing.assert_allclose(g_mine, g_theirs, atol=1e-14)


# -- errors --------------------------------------------------------------------------------


def test_errors(ur5):
    system, tip, Q4 = ur5
    q = Q4[0]
    with pytest.raises(InputError, match=r"has no frame 'nope'.*include"):
        system.forward_kinematics(q, "nope")
    with pytest.raises(InputError, match="reference"):
        system.frame_jacobian(q, tip, reference="spatial")
    with pytest.raises(InputError, match="shape"):
        system.frame_jacobian(q[:-1], tip)
    with pytest.raises(InputError, match="non-finite"):
        system.forward_kinematics(np.full_like(q, np.nan), tip)
    with pytest.raises(InputError, match="same batch shape"):
        system.frame_jacobian_time_derivative(q, np.stack([q, q]), tip)
    pendulum = dynamo.System(lambda q, qd, p: 0.5 * qd[0] ** 2 + jnp.cos(q[0]), q_names=("phi",), name="pendulum")
    for call in (
        lambda: pendulum.forward_kinematics([0.1], "tip"),
        lambda: pendulum.frame_names,
        lambda: pendulum.frame_jacobian([0.1], "tip"),
    ):
        with pytest.raises(InputError, match="system 'pendulum' has no kinematics"):
            call()


def test_report_errors():
    """Prints the largest relative errors measured above (run with -s to see them)."""
    for (robot, quantity), err in sorted(ERRORS.items()):
        print(f"{robot:18s} {quantity:24s} {err:.2e}")
    assert all(e < 1e-8 for e in ERRORS.values())
