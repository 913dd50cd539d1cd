"""A user's robot file on the command line: ``dynamo verify --urdf/--mjcf`` (dynamo against
MuJoCo and Pinocchio reading the same file), ``dynamo export-mjcf`` of loaded and registered
rigid systems read back by MuJoCo (M and bias against dynamo's), ``dynamo systems``.

Oracles: MuJoCo's ``mj_fullM``/``qfrc_bias`` and Pinocchio's CRBA/RNEA/ABA, each parsing the
file itself. Everything in process (``cli.main``), so the loaded systems' compiled programs
are shared between verify and export (dynamo._verify_file.load keeps them per file).
"""

import importlib.metadata

import mujoco
import numpy as np
import pytest

from dynamo import _mjcf, _verify_file, cli, systems

ROBOTS = importlib.metadata.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots"
)
URDF = {
    "ur5": str(ROBOTS / "ur_description/urdf/ur5_robot.urdf"),
    "panda": str(ROBOTS / "panda_description/urdf/panda.urdf"),
}
STATES = 12

BROKEN = """<robot name="broken">
  <link name="base"/>
  <link name="arm"><inertial><mass value="-1.0"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/>
  </inertial></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="5" velocity="1"/></joint>
</robot>
"""

# armature, damping and friction loss, a joint off its body origin, a slide joint
SMALL_MJCF = """<mujoco model="small">
  <option gravity="0 -3 -9.81"/>
  <worldbody>
    <body name="a" pos="0 0 0.1" euler="0.1 0.2 0.3">
      <joint name="ja" type="hinge" axis="0 0 1" pos="0.01 0 0" armature="0.02" damping="0.3" frictionloss="0.1"
             range="-2 2"/>
      <inertial pos="0.1 0.02 0" mass="1.2" fullinertia="0.02 0.03 0.025 0.001 0 0.002"/>
      <body name="b" pos="0.3 0 0">
        <joint name="jb" type="slide" axis="1 0 0" range="-0.1 0.2" damping="1.0"/>
        <inertial pos="0.05 0 0.01" mass="0.8" diaginertia="0.01 0.012 0.011"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _table_line(out, label):
    return next(line for line in out.splitlines() if line.startswith(label))


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_verify_urdf_passes_and_prints_the_table(robot, capsys):
    assert cli.main(["verify", "--urdf", URDF[robot], "--states", str(STATES)]) == 0
    out = capsys.readouterr().out
    assert "MuJoCo" in out and "Pinocchio" in out and "PASS: 10 passed, 0 failed" in out
    for label in ("M(q)", "C(q,qd) qd + G(q)", "G(q)", "qdd (forward dynamics)", "tau (inverse dynamics)"):
        errors = [float(x) for x in _table_line(out, label)[len(label) :].split()]
        assert len(errors) == 2 and max(errors) < 1e-9, (label, errors)


def test_verify_mjcf_with_armature_damping_friction(tmp_path, capsys):
    path = tmp_path / "small.xml"
    path.write_text(SMALL_MJCF)
    assert cli.main(["verify", "--mjcf", str(path), "--states", str(STATES)]) == 0
    out = capsys.readouterr().out
    assert "friction loss zeroed in both (the file has friction)" in out and "PASS" in out


def test_verify_a_broken_file_fails_with_one_line(tmp_path, capsys):
    path = tmp_path / "broken.urdf"
    path.write_text(BROKEN)
    assert cli.main(["verify", "--urdf", str(path)]) != 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "negative mass" in err and "'arm'" in err
    assert cli.main(["verify", "--urdf", str(tmp_path / "missing.urdf")]) != 0
    assert cli.main(["verify", "phantom", "--urdf", str(path)]) != 0
    capsys.readouterr()


def _mujoco_M_bias(path, E, q, qd):
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    full = np.zeros((m.nv, m.nv))
    M, b = [], []
    for qk, vk in zip(q, qd):
        d.qpos[:], d.qvel[:] = E @ qk, E @ vk
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)
        M.append(E.T @ full @ E)
        b.append(E.T @ d.qfrc_bias)
    return m, np.array(M), np.array(b)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_export_urdf_round_trip(robot, tmp_path, capsys):
    out = str(tmp_path / f"{robot}.xml")
    assert cli.main(["export-mjcf", "--urdf", URDF[robot], "-o", out, "--check", "--states", str(STATES)]) == 0
    assert "PASS" in capsys.readouterr().out
    system = _verify_file.load(URDF[robot], "urdf")  # the object verify compiled
    rng = np.random.default_rng(1)
    lo, hi = system.chain.ranges.T
    q = rng.uniform(lo, hi, (STATES, system.n_dof))
    qd = rng.uniform(-1, 1, q.shape)
    m, M_mj, b_mj = _mujoco_M_bias(out, np.eye(system.n_dof), q, qd)
    M, b = np.asarray(system.mass_matrix(q)), np.asarray(system.bias(q, qd))
    assert np.abs(M - M_mj).max() <= 1e-10 * np.abs(M_mj).max()
    assert np.abs(b - b_mj).max() <= 1e-10 * np.abs(b_mj).max()
    assert m.nu == system.n_dof and np.all(m.actuator_gear[:, 0] == 1.0)
    # the URDF's effort limits become the motors' control ranges
    assert np.all(m.actuator_ctrllimited) and np.all(m.actuator_ctrlrange[:, 1] > 0)


def test_export_writes_given_params_and_joint_terms(tmp_path):
    system = _verify_file.load(URDF["ur5"], "urdf")
    j, b = system.q_names[1], system.chain.body_names[1]
    params = dict(system.params)
    params.update(
        {
            f"{j}/armature": 0.1,
            f"{j}/damping": 2.0,
            f"{j}/friction": 0.5,
            f"{b}/m": 2 * params[f"{b}/m"],
            **{f"{b}/m{a}": 2 * params[f"{b}/m{a}"] for a in "xyz"},
            **{f"{b}/{k}": 2 * params[f"{b}/{k}"] for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")},
        }
    )
    path = str(tmp_path / "ur5_identified.xml")
    import dynamo

    dynamo.export_mjcf(system, path, params=params)
    m = mujoco.MjModel.from_xml_path(path)
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
    dof = m.jnt_dofadr[jid]
    assert (m.dof_armature[dof], m.dof_damping[dof], m.dof_frictionloss[dof]) == (0.1, 2.0, 0.5)
    assert m.body_mass[m.jnt_bodyid[jid]] == params[f"{b}/m"]
    errors = _mjcf.check_export(system, path, params=params, n_states=STATES)
    assert max(errors.values()) <= 1e-10, errors


@pytest.mark.parametrize("name", ["carm", "phantom"])
def test_export_registered_rigid_systems_round_trip(name, tmp_path, capsys):
    out = str(tmp_path / f"{name}.xml")
    assert cli.main(["export-mjcf", name, "-o", out]) == 0
    system = systems.load(name)
    m = mujoco.MjModel.from_xml_path(out)
    E = _mjcf.coordinate_map(m, system.q_names)
    import jax

    q = np.asarray(system.sample_q(jax.random.PRNGKey(2), (STATES,)), float)
    qd = np.random.default_rng(2).uniform(-1, 1, q.shape)
    m, M_mj, b_mj = _mujoco_M_bias(out, E, q, qd)
    M = np.asarray(system.mass_matrix(q, form="engine"))
    b = np.asarray(system.bias(q, qd, form="engine"))
    assert np.abs(M - M_mj).max() <= 1e-10 * np.abs(M_mj).max()
    assert np.abs(b - b_mj).max() <= 1e-10 * np.abs(b_mj).max()
    assert m.nu == system.n_dof  # one motor per coordinate
    if name == "phantom":  # the closed linkage: two equality constraints
        assert m.neq == 2 and m.nv == 5
        # and it simulates: the loop constraints hold along a passive MuJoCo rollout
        d = mujoco.MjData(m)
        d.qpos[:] = E @ q[0]
        for _ in range(300):
            mujoco.mj_step(m, d)
        x = d.qpos[[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in system.q_names]]
        assert np.abs(d.qpos - E @ x).max() < 1e-3
    capsys.readouterr()


def test_export_refuses_what_is_not_rigid(tmp_path, capsys):
    assert cli.main(["export-mjcf", "flexpar", "-o", str(tmp_path / "f.xml")]) == 2
    assert "flexible-joint" in capsys.readouterr().err
    assert cli.main(["export-mjcf", "-o", str(tmp_path / "f.xml")]) == 2
    assert "give one of SYSTEM, --urdf PATH or --mjcf PATH" in capsys.readouterr().err


def test_systems_says_how_to_load_a_file(capsys):
    assert cli.main(["systems"]) == 0
    out = capsys.readouterr().out
    assert 'dynamo.systems.from_urdf("robot.urdf")' in out and "from_mjcf" in out and "dynamo verify --urdf" in out
    assert "phantom" in out and "carm" in out
