"""Identification from a recorded log (issue 27): ``dynamo.identify.from_log``, ``dynamo
identify``, ``dynamo excite``, the identified URDF.

No inverse crime: the "measured" log comes from MuJoCo C (``mj_step``, RK4) on the UR5 that
MuJoCo compiles from its URDF, with armature, damping and friction loss set in the MuJoCo
model, a PD loop (feed-forward from MuJoCo's ``mj_inverse``) tracking a Fourier trajectory,
and sensor noise on positions (1e-5 rad) and torques (1 % of each joint's RMS torque). It is
written to CSV and read back by ``from_log`` and the CLI.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import mujoco  # noqa: E402  (test dependencies: a missing one fails, never skips)
import pinocchio as pin  # noqa: E402  (test dependencies: a missing one fails, never skips)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import dynamo  # noqa: E402
from dynamo import identify  # noqa: E402
from dynamo import _identify_data as identify_data  # noqa: E402
from dynamo.errors import InputError  # noqa: E402

from _trees import robot_path, urdf_for_mujoco  # noqa: E402

NOISE = 0.01
RATE = 500.0
DURATION = 20.0
SUBSTEPS = 4
JOINT = {
    "armature": np.linspace(0.05, 0.01, 6),
    "damping": np.linspace(2.0, 0.3, 6),
    "frictionloss": np.array([0.2, 1.5, 0.7, 0.05, 0.05, 0.02]),
}
Q0 = np.array([0.0, -1.2, 1.0, -1.0, 0.5, 0.0])


def _fourier(coeffs, q0, omega, t):
    a, b = coeffs
    wk = omega * np.arange(1, a.shape[1] + 1)
    s, c = np.sin(t[:, None] * wk), np.cos(t[:, None] * wk)
    return q0 + s @ (a / wk).T - c @ (b / wk).T, c @ a.T + s @ b.T, -(s * wk) @ a.T + (c * wk) @ b.T


def mujoco_log(
    urdf_text,
    coeffs,
    q0,
    omega,
    joint,
    duration=DURATION,
    rate=RATE,
    substeps=SUBSTEPS,
    seed=0,
    q_noise=1e-5,
    tau_noise=NOISE,
):
    """``(t, q, tau)`` measured on MuJoCo's model of the URDF: PD + feed-forward tracking,
    torques held over each MuJoCo step (recorded at a sample: the mean of the two steps
    meeting there), noise added."""
    m = mujoco.MjModel.from_xml_string(urdf_for_mujoco(urdf_text))
    for key in ("armature", "damping", "frictionloss"):
        getattr(m, f"dof_{key}")[:] = joint[key]
    h = 1.0 / (rate * substeps)
    m.opt.timestep = h
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.disableflags |= (
        mujoco.mjtDisableBit.mjDSBL_LIMIT | mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_EQUALITY
    )  # a URDF <mimic>: independent joints, as dynamo
    m_ff = mujoco.MjModel.from_xml_string(urdf_for_mujoco(urdf_text))
    m_ff.dof_armature[:], m_ff.dof_damping[:] = joint["armature"], joint["damping"]
    d_ff = mujoco.MjData(m_ff)
    samples = int(round(duration * rate))
    rq, rv, ra = _fourier(coeffs, q0, omega, np.arange(samples * substeps + 1) * h)
    ff = np.zeros_like(rq)
    for j in range(rq.shape[0]):
        d_ff.qpos[:], d_ff.qvel[:], d_ff.qacc[:] = rq[j], rv[j], ra[j]
        mujoco.mj_inverse(m_ff, d_ff)
        ff[j] = d_ff.qfrc_inverse + joint["frictionloss"] * np.tanh(rv[j] / 0.01)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = rq[0], rv[0]
    kp, kd = 400.0, 40.0
    q = np.zeros((samples + 1, m.nv))
    u = np.zeros_like(q)
    prev = None
    for j in range(samples * substeps + 1):
        tau = ff[j] + kp * (rq[j] - d.qpos) + kd * (rv[j] - d.qvel)
        if j % substeps == 0:
            k = j // substeps
            q[k], u[k] = d.qpos, tau if prev is None else 0.5 * (prev + tau)
            if k == samples:
                break
        d.qfrc_applied[:] = tau
        mujoco.mj_step(m, d)
        prev = tau
    rng = np.random.default_rng(seed)
    t = np.arange(samples + 1) / rate
    rms = np.sqrt(np.mean(u**2, axis=0))
    return t, q + q_noise * rng.standard_normal(q.shape), u + tau_noise * rms * rng.standard_normal(u.shape)


def true_joint_params(system, joint):
    out = {}
    for k, j in enumerate(system.q_names):
        out.update(
            {
                f"{j}/armature": joint["armature"][k],
                f"{j}/damping": joint["damping"][k],
                f"{j}/friction": joint["frictionloss"][k],
            }
        )
    return out


@pytest.fixture(scope="module")
def ur5():
    return identify_data.load_robot(robot_path("ur5"))  # the System the CLI loads too (cached per file)


@pytest.fixture(scope="module")
def log_csv(ur5, tmp_path_factory):
    coeffs = np.random.default_rng(1).normal(size=(2, 6, 5)) * 0.25
    t, q, tau = mujoco_log(open(robot_path("ur5")).read(), coeffs, Q0, 2 * np.pi * 0.1, JOINT)
    path = str(tmp_path_factory.mktemp("log") / "ur5_log.csv")
    identify.write_log_csv(path, t, q, tau, ur5.q_names)
    return path


@pytest.fixture(scope="module")
def short_csv(log_csv, tmp_path_factory):
    """The first 10 s of the log (for the command-line runs)."""
    lines = open(log_csv).read().splitlines()[:5001]
    path = tmp_path_factory.mktemp("short") / "ur5_short.csv"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture(scope="module")
def result(ur5, log_csv):
    return identify.from_log(ur5, log_csv, true_params=true_joint_params(ur5, JOINT), min_speed=0.05)


def test_heldout_torque_within_noise(result):
    """The identified model predicts the held-out 20 % of the log to within 1.5x the injected
    torque noise (relative RMS against the raw measured torques), on every joint."""
    rel = result.metrics["heldout_torque_rel_rmse"]
    assert rel["overall"] < 1.5 * NOISE, rel
    for j in result.system.q_names:
        assert rel[j] < 1.5 * NOISE, (j, rel)
    assert result.metrics["heldout_torque_rel_rmse_base"]["overall"] < 1.5 * NOISE


def test_base_parameters_recovered(result):
    """The excited base parameters (>= 1 % of some joint's RMS torque) against the true ones,
    within 4 standard errors (inflated for the filtered residuals' correlation) or 1 %; those
    carrying >= 10 % of a joint's torque to 1.5 %. MuJoCo's friction loss is a soft constraint
    with stiction, not the model's tanh: that mismatch biases the friction terms by ~1 %
    (measured on this log: 3.6 % at most over the excited ones, wrist_2_link/Izz whose
    relative standard error is 13 %; 1.14 % over the strong ones)."""
    m = result.metrics
    assert m["n_excited_base_params"] >= 30
    assert m["excited_base_param_max_rel_error"] < 0.06, m["excited_base_param_max_rel_error"]
    se = dict(zip(result.base_names, result.standard_errors / np.abs(result.true_base_values)))
    for nm, share in m["base_param_torque_share"].items():
        if share >= 0.01:
            assert m["base_param_rel_errors"][nm] < max(4 * se[nm], 0.01), (nm, m["base_param_rel_errors"][nm], se[nm])
    strong = [nm for nm, s in m["base_param_torque_share"].items() if s >= 0.1]
    assert len(strong) >= 10
    assert max(m["base_param_rel_errors"][nm] for nm in strong) < 0.015


def test_parallel_filtering_reduces_the_joint_term_bias(result, ur5, log_csv):
    """``parallel_filter=True`` fits the regressor low-passed as the torque is, so the friction
    columns' jumps at velocity reversals are smoothed on both sides of the equations: the
    worst relative error of the excited friction and damping base parameters falls (on this
    log, measured 3.1 % → 2.0 %, shoulder_lift_joint/damping, at XLA's default optimization
    and at -O0), and the held-out prediction stays within 1.5x the noise."""
    pf = identify.from_log(
        ur5, log_csv, true_params=true_joint_params(ur5, JOINT), min_speed=0.05, parallel_filter=True, physical=False
    )
    assert pf.metrics["parallel_filter"] and not result.metrics["parallel_filter"]

    def joint_terms_worst(m):
        return max(
            e
            for nm, e in m["base_param_rel_errors"].items()
            if ("/friction" in nm or "/damping" in nm) and m["base_param_torque_share"][nm] >= 0.01
        )

    plain, parallel = joint_terms_worst(result.metrics), joint_terms_worst(pf.metrics)
    assert parallel < 0.025 and parallel < 0.8 * plain, (parallel, plain)
    assert pf.metrics["heldout_torque_rel_rmse"]["overall"] < 1.5 * NOISE


def test_physically_consistent_params(result, ur5):
    """The full parameters: positive masses, positive definite central inertias satisfying the
    triangle inequalities, non-negative joint terms; usable in forward dynamics."""
    p = result.params
    for b in ur5.chain.body_names:
        m = p[f"{b}/m"]
        assert m > 0
        h = np.array([p[f"{b}/m{a}"] for a in "xyz"])
        I = np.array(
            [
                [p[f"{b}/Ixx"], p[f"{b}/Ixy"], p[f"{b}/Ixz"]],
                [p[f"{b}/Ixy"], p[f"{b}/Iyy"], p[f"{b}/Iyz"]],  # noqa: E741
                [p[f"{b}/Ixz"], p[f"{b}/Iyz"], p[f"{b}/Izz"]],
            ]
        )
        c = h / m
        w = np.linalg.eigvalsh(I - m * (c @ c * np.eye(3) - np.outer(c, c)))
        assert w.min() > -1e-12 and 2 * w.max() <= w.sum() + 1e-9
    for j in ur5.q_names:
        assert all(p[f"{j}/{k}"] >= 0 for k in ("armature", "damping", "friction"))
    qdd = ur5.forward_dynamics(Q0, np.zeros(6), np.zeros(6), params=p)
    assert np.all(np.isfinite(np.asarray(qdd)))


def _pinocchio_ranks(path, vf, states=200):
    """``(rank of Pinocchio's regressor, rank with the joint-term columns)`` stacked over
    random states."""
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    rng = np.random.default_rng(0)
    blocks, joints = [], []
    for _ in range(states):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        v, a = rng.normal(size=model.nv), rng.normal(size=model.nv)
        blocks.append(np.asarray(pin.computeJointTorqueRegressor(model, data, q, v, a)))
        joints.append(np.concatenate([np.diag(a), np.diag(v), np.diag(np.tanh(v / vf)), np.eye(model.nv)], axis=1))
    Yp, J = np.concatenate(blocks), np.concatenate(joints)
    return _rank(Yp), _rank(np.concatenate([Yp, J], axis=1))


def _rank(A):
    A = A[:, np.linalg.norm(A, axis=0) > 0]
    s = np.linalg.svd(A / np.linalg.norm(A, axis=0), compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0]))


def test_base_count_equals_pinocchio_rank(result, ur5):
    """n_base_params = the numeric rank of Pinocchio's joint-torque regressor stacked over
    random states, with the joint terms fitted (armature q̈_j, viscous q̇_j, Coulomb
    tanh(q̇_j/v_f), offset 1 on joint j) as extra columns; and the inertial part alone
    (UR5: 36 inertial, 58 with the 24 joint terms)."""
    inertial_rank, full_rank = _pinocchio_ranks(robot_path("ur5"), ur5.chain.friction_velocity)
    assert result.metrics["n_base_params"] == full_rank
    names = ur5.identification.names
    cols = [k for k, nm in enumerate(names) if nm.rsplit("/", 1)[1] not in ("armature", "damping", "friction")]
    rng = np.random.default_rng(1)
    q = np.asarray(ur5.sample_q(jax.random.PRNGKey(1), (200,)))
    Y = identify_data.regressor_rows(ur5, q, rng.normal(size=(200, 6)), rng.normal(size=(200, 6)))[:, : len(names)]
    assert identify.base_parameters(Y[:, cols], [names[k] for k in cols]).rank == inertial_rank


def test_base_count_equals_pinocchio_rank_panda():
    """The same count on the Panda (7 revolute and 2 prismatic joints): 52 inertial, 86 in all."""
    panda = identify_data.load_robot(robot_path("panda"))
    inertial_rank, full_rank = _pinocchio_ranks(robot_path("panda"), panda.chain.friction_velocity)
    assert identify_data.structural_base(panda, identify.FIT_TERMS).rank == full_rank
    assert identify_data.structural_base(panda, ("inertial",)).rank == inertial_rank


def test_report_folder_and_identified_urdf(result, ur5, tmp_path):
    """write(): the files, and identified.urdf read by Pinocchio, MuJoCo and dynamo gives the
    identified M and bias (armature aside: URDF has none)."""
    out = str(tmp_path / "report")
    result.write(out)
    for name in (
        "metrics.json",
        "parameters.json",
        "summary.txt",
        "heldout_torque.png",
        "residuals.png",
        "base_parameters.png",
        "identified.urdf",
        "identified.xml",
    ):
        assert os.path.isfile(os.path.join(out, name)), name
    metrics = json.load(open(os.path.join(out, "metrics.json")))
    for key in ("n_params", "n_base_params", "heldout_torque_rel_rmse", "condition_number", "base_param_max_rel_error"):
        assert key in metrics
    params = json.load(open(os.path.join(out, "parameters.json")))
    assert len(params["base_parameters"]) == metrics["n_base_params"]
    urdf = os.path.join(out, "identified.urdf")
    back = dynamo.systems.from_urdf(urdf)
    no_arm = dict(result.params)
    no_arm.update({f"{j}/armature": 0.0 for j in ur5.q_names})
    for k in ur5.identification.names:
        if not k.endswith("/armature"):
            assert back.params[k] == pytest.approx(no_arm[k], rel=1e-9, abs=1e-12), k
    model = pin.buildModelFromUrdf(urdf)
    data = model.createData()
    m = mujoco.MjModel.from_xml_string(urdf_for_mujoco(open(urdf).read()))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = rng.uniform(-2, 2, 6), rng.normal(size=6)
        M = np.asarray(ur5.mass_matrix(q, params=no_arm))
        b = np.asarray(ur5.bias(q, v, params=no_arm))
        Mp = pin.crba(model, data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        np.testing.assert_allclose(Mp, M, atol=1e-9 * np.abs(M).max())
        np.testing.assert_allclose(pin.rnea(model, data, q, v, np.zeros(6)), b, atol=1e-9 * np.abs(b).max())
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        Mm = np.zeros((6, 6))
        mujoco.mj_fullM(m, d, Mm)
        np.testing.assert_allclose(Mm, M, atol=1e-8 * np.abs(M).max())
        np.testing.assert_allclose(d.qfrc_bias, b, atol=1e-8 * np.abs(b).max())
    mj = mujoco.MjModel.from_xml_path(os.path.join(out, "identified.xml"))
    np.testing.assert_allclose(mj.dof_armature, [result.params[f"{j}/armature"] for j in ur5.q_names], rtol=1e-9)


def test_write_is_atomic(result, tmp_path, monkeypatch):
    out = tmp_path / "failed"

    def boom(results):
        raise RuntimeError("plotting failed")

    monkeypatch.setattr(result, "_plots", boom)
    with pytest.raises(RuntimeError):
        result.write(str(out))
    assert not out.exists()
    assert not any(p.name.startswith(".failed") for p in tmp_path.iterdir())


def test_cli_identify(short_csv, tmp_path, capsys):
    from dynamo.cli import main

    out = str(tmp_path / "cli")
    rc = main(
        [
            "identify",
            "--robot",
            robot_path("ur5"),
            "--data",
            short_csv,
            "--out",
            out,
            "--min-speed",
            "0.05",
            "--no-physical",
            "--heldout",
            "0.25",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "held-out torque relative RMS error" in text
    metrics = json.load(open(os.path.join(out, "metrics.json")))
    assert metrics["heldout_torque_rel_rmse"]["overall"] < 2.5 * NOISE  # 7.5 s fitted (the full log: 1.5x)
    assert os.path.isfile(os.path.join(out, "identified.urdf"))
    assert main(["identify", "--robot", robot_path("ur5"), "--data", short_csv, "--out", out]) == 2  # exists
    assert "already exists" in capsys.readouterr().err


def test_dropped_and_jittered_samples_reported(ur5, short_csv):
    cols = identify.read_log(short_csv, ur5.q_names)
    keep = np.ones(cols["t"].size, bool)
    keep[[1000, 1001, 2500]] = False
    log = {"t": cols["t"][keep]}
    for k, j in enumerate(ur5.q_names):
        log[f"q_{j}"], log[f"tau_{j}"] = cols["q"][keep, k], cols["tau"][keep, k]
    res = identify.from_log(ur5, log, physical=False, min_speed=0.05)
    pre = res.metrics["preprocessing"]
    assert pre["dropped_samples"] == 3 and pre["resampled"]
    assert any("dropped" in w for w in pre["warnings"])
    assert res.metrics["heldout_torque_rel_rmse"]["overall"] < 2.5 * NOISE


# -- bad data: one-line errors naming the column or the row ---------------------------------


@pytest.fixture(scope="module")
def good_log(ur5, log_csv):
    cols = identify.read_log(log_csv, ur5.q_names)
    log = {"t": cols["t"][:3000].copy()}
    for k, j in enumerate(ur5.q_names):
        log[f"q_{j}"], log[f"tau_{j}"] = cols["q"][:3000, k].copy(), cols["tau"][:3000, k].copy()
    return log


def _error(ur5, log, **kw):
    with pytest.raises(InputError) as err:
        identify.from_log(ur5, log, physical=False, **kw)
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_missing_joint(ur5, good_log):
    log = dict(good_log)
    del log["tau_elbow_joint"]
    assert "tau_elbow_joint" in _error(ur5, log)


def test_nan_names_column_and_row(ur5, good_log):
    log = dict(good_log)
    log["q_wrist_1_joint"] = log["q_wrist_1_joint"].copy()
    log["q_wrist_1_joint"][1234] = np.nan
    msg = _error(ur5, log)
    assert "q_wrist_1_joint" in msg and "row 1234" in msg


def test_time_not_increasing(ur5, good_log):
    log = dict(good_log)
    log["t"] = log["t"].copy()
    log["t"][500] = log["t"][498]
    msg = _error(ur5, log)
    assert "'t'" in msg and "row 500" in msg


def test_degrees_refused(ur5, good_log):
    log = dict(good_log)
    log["q_shoulder_lift_joint"] = np.degrees(log["q_shoulder_lift_joint"]) * 20
    msg = _error(ur5, log)
    assert "q_shoulder_lift_joint" in msg and "radians" in msg


def test_too_few_samples(ur5, good_log):
    log = {k: v[:300] for k, v in good_log.items()}
    msg = _error(ur5, log)
    assert "too few" in msg and "84 parameters" in msg


def test_not_exciting(ur5, good_log):
    """A joint held still (no noise): its terms are not excited; the error names them."""
    log = dict(good_log)
    log["q_wrist_3_joint"] = np.full_like(log["q_wrist_3_joint"], 0.3)
    msg = _error(ur5, log)
    assert "does not excite" in msg and "wrist_3" in msg


def test_csv_errors(ur5, tmp_path, good_log):
    path = tmp_path / "bad.csv"
    identify.write_log_csv(str(path), good_log["t"][:400], np.zeros((400, 6)), np.zeros((400, 6)), ur5.q_names)
    lines = path.read_text().splitlines()
    lines[11] = lines[11].replace(lines[11].split(",")[3], "abc", 1)
    path.write_text("\n".join(lines) + "\n")
    msg = _error(ur5, str(path))
    assert "row 10" in msg and "line 12" in msg and "not a number" in msg


# -- excitation --------------------------------------------------------------------------------


def test_excite_cli(tmp_path, capsys):
    """An optimized trajectory within the limits, at rest at t = 0, better conditioned than its
    random start; the CSV has t and q_<joint>."""
    from dynamo.cli import main

    out = str(tmp_path / "traj.csv")
    rc = main(
        [
            "excite",
            "--robot",
            robot_path("ur5"),
            "--out",
            out,
            "--steps",
            "30",
            "--grid",
            "40",
            "--qd-max",
            "1.0",
            "--qdd-max",
            "2.0",
            "--rate",
            "100",
            "--fit",
            "inertial,viscous,coulomb",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "condition number" in text
    cond = float(text.split("condition number ")[1].split()[0])
    start = float(text.split("random start ")[1].split(")")[0])
    assert cond < start
    cols = _read_csv(out)
    assert list(cols) == ["t"] + [f"q_{j}" for j in _UR5_JOINTS]
    q = np.stack([cols[f"q_{j}"] for j in _UR5_JOINTS], axis=1)
    qd = np.gradient(q, 0.01, axis=0)
    assert np.abs(qd).max() <= 1.0 * 1.02
    ur5 = identify_data.load_robot(robot_path("ur5"))
    lo, hi = ur5.chain.ranges[:, 0], ur5.chain.ranges[:, 1]
    assert np.all(q >= lo) and np.all(q <= hi)
    assert np.allclose(qd[0], 0, atol=0.05)


_UR5_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


def _read_csv(path):
    lines = open(path).read().splitlines()
    header = lines[0].split(",")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    return {h: data[:, k] for k, h in enumerate(header)}


def test_toml_identify_data(short_csv, tmp_path):
    """``dynamo run`` with ``experiment = "identify_data"``: the same report."""
    from dynamo.experiments import run_config

    cfg = tmp_path / "ident.toml"
    cfg.write_text(
        f'experiment = "identify_data"\nrobot = "{robot_path("ur5")}"\ndata = "{short_csv}"\n'
        'fit = ["inertial", "viscous", "coulomb", "offset", "armature"]\nmin_speed = 0.05\n'
        "[filter]\ncutoff_hz = 10.0\n[physical_fit]\nenabled = false\n"
    )
    out = run_config(str(cfg), str(tmp_path / "run"), progress=False)
    metrics = json.load(open(os.path.join(out, "metrics.json")))
    assert metrics["heldout_torque_rel_rmse"]["overall"] < 2.5 * NOISE  # 8 s fitted
    for name in ("config.json", "parameters.json", "identified.urdf", "heldout_torque.png"):
        assert os.path.isfile(os.path.join(out, name))
    bad = tmp_path / "bad.toml"
    bad.write_text('experiment = "identify_data"\nrobot = "ur5.urdf"\ndata = "missing.csv"\n')
    from dynamo.errors import ConfigError

    with pytest.raises(ConfigError):
        run_config(str(bad), str(tmp_path / "run2"), progress=False)
