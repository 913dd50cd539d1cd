"""C-Arm identification: τ = Y π, the base-parameter count, the physical parametrization,
and the identify experiment on data simulated by MuJoCo (an independent engine)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynamo import errors, identify
from dynamo._core import engine, inertia
from dynamo.systems import carm, carm_kinematics

N_STATES = 100


@pytest.fixture(scope="module")
def system():
    from dynamo import systems

    return systems.load("carm")


@pytest.fixture(scope="module")
def data(system):
    """Random states in the joint limits and the stacked regressor there, ``(600, 60)``."""
    k = jax.random.split(jax.random.PRNGKey(11), 3)
    q = system.sample_q(k[0], (N_STATES,))
    qd = jax.random.normal(k[1], (N_STATES, 6))
    qdd = jax.random.normal(k[2], (N_STATES, 6))
    Y = jax.jit(lambda a, b, c: identify.stacked_regressor(system, a, b, c))(q, qd, qdd)
    return q, qd, qdd, np.asarray(Y)


@pytest.fixture(scope="module")
def tau_of(system):
    """τ of the Lagrangian at params built from π by the spec (one compiled, vmapped call)."""
    spec, p = system.identification, system.check_params()
    return jax.jit(
        jax.vmap(
            lambda pi, a, b, c: engine.inverse_dynamics(system.lagrangian, a, b, c, spec.to_params(pi, p)),
            in_axes=(None, 0, 0, 0),
        )
    )


def _random_pi(system, key):
    """π far from the published one: every entry scaled by U(0.5, 2) with a random sign for
    the first moments and products, plus an offset so that zero entries change too."""
    spec = system.identification
    pi0 = np.asarray(spec.from_params(system.check_params()))
    k1, k2, k3 = jax.random.split(key, 3)
    scale = np.asarray(jax.random.uniform(k1, (60,), minval=0.5, maxval=2.0))
    sign = np.where(np.asarray(jax.random.bernoulli(k2, 0.5, (60,))), -1.0, 1.0)
    is_mass = np.array([n.startswith("m") and "*" not in n for n in spec.names])
    sign = np.where(is_mass | np.array([n[2:] in ("xx", "yy", "zz") for n in spec.names]), 1.0, sign)
    offset = 0.01 * np.asarray(jax.random.normal(k3, (60,)))
    return jnp.asarray(pi0 * scale * sign + np.where(is_mass, 0.0, offset))


def test_names_and_roundtrip(system):
    spec = system.identification
    assert len(spec.names) == 60 and spec.names[:5] == ("m1", "m1*COM1x", "m1*COM1y", "m1*COM1z", "I1xx")
    assert spec.names[-1] == "I6yz"
    p = system.check_params()
    pi = spec.from_params(p)
    back = spec.to_params(pi, p)
    for k, v in p.items():  # COM = (m COM) / m: one rounding
        np.testing.assert_allclose(float(back[k]), float(v), rtol=1e-15, atol=1e-18, err_msg=k)


def test_torque_is_regressor_times_params(system, data, tau_of):
    """τ(π) = Y π at random π (masses, first moments and products far from the published
    ones), with Y = ∂τ/∂π taken at the PUBLISHED π: τ is linear in π (τ₀ = 0)."""
    q, qd, qdd, Y = data
    for seed in range(3):
        pi = _random_pi(system, jax.random.PRNGKey(seed))
        tau = np.asarray(tau_of(pi, q, qd, qdd)).reshape(-1)
        np.testing.assert_allclose(Y @ np.asarray(pi), tau, rtol=0, atol=1e-12 * np.abs(tau).max())
    tau0 = np.asarray(tau_of(jnp.zeros(60), q, qd, qdd))
    assert np.abs(tau0).max() == 0.0  # no spring, no passive force: τ(π = 0) = 0 exactly


def _point_mass(r):
    """The 10 parameters (m, h, I in the thesis's convention) of a unit point mass at ``r``."""
    x, y, z = r
    return np.array([1.0, x, y, z, y * y + z * z, x * x + z * z, x * x + y * y, x * y, x * z, y * z])


def test_rank_is_32_and_the_null_space_is_the_regrouping(system, data):
    """60 parameters, 32 base parameters. Derivation (Khalil-Gautier regrouping; the null
    space of Y is spanned by 28 parameter changes that move no torque):

    * link 1 only translates, along Z_B ⟂ gravity: its first moments and its whole inertia
      (9) never enter τ; only m1 does;
    * link 2 rotates about z2, whose direction is fixed (vertical) since joint 1 only
      translates: of its inertia only I2zz enters, and its ``m2*COM2z`` does not (6 zero
      columns; I2xx, I2xy, I2xz, I2yz (4) are null vectors beyond the regrouping below,
      which with link 1's zero columns also covers m2*COM2z and I2xx + I2yy);
    * for every revolute joint j = 2..6, a mass lying ON the axis z_j moves identically
      whether it belongs to link j or link j−1: unit point masses at z = 0, 1, 2 m on z_j,
      once added to link j and once subtracted from link j−1 (in its frame), change no
      torque (3 per joint, 15: Khalil's M_j, MZ_j, YY_j).
    9 + 4 + 15 = 28 independent null vectors, so rank ≤ 32; the 32nd singular value of the
    column-scaled Y is O(1), so rank = 32.
    """
    *_, Y = data
    names = system.identification.names
    col = {n: i for i, n in enumerate(names)}
    null = []
    for n in names:  # zero columns
        if n.startswith(("m1*", "I1")) or n in ("I2xx", "I2xy", "I2xz", "I2yz"):
            e = np.zeros(60)
            e[col[n]] = 1.0
            null.append(e)
    T0 = np.asarray(carm_kinematics.link_transforms(jnp.zeros(6), carm.PARAMS))
    for j in range(2, 7):  # revolute joints
        rel = np.linalg.solve(T0[j - 2], T0[j - 1])  # frame j in frame j−1 (q_j moves about z_j)
        for z in (0.0, 1.0, 2.0):
            point = np.array([0.0, 0.0, z])
            v = np.zeros(60)
            v[10 * (j - 1) : 10 * j] += _point_mass(point)
            v[10 * (j - 2) : 10 * (j - 1)] -= _point_mass(rel[:3, :3] @ point + rel[:3, 3])
            null.append(v)
    N = np.stack(null, axis=1)
    assert N.shape == (60, 28) and np.linalg.matrix_rank(N, tol=1e-9) == 28
    scale = np.linalg.norm(Y, axis=0).max()
    assert np.abs(Y @ N).max() <= 1e-12 * scale * np.abs(N).max()
    # the structurally absent columns are zero up to rounding (cos(π/2) in the DH twists)
    zero_cols = [
        col[n]
        for n in names
        if n.startswith(("m1*", "I1")) or n in ("m2*COM2z", "I2xx", "I2yy", "I2xy", "I2xz", "I2yz")
    ]
    assert len(zero_cols) == 15
    assert np.linalg.norm(Y[:, zero_cols], axis=0).max() <= 1e-25 * scale
    # rank: exactly 32 on the columns that can enter τ
    Ys = np.delete(Y, zero_cols, axis=1)
    s = np.linalg.svd(Ys / np.linalg.norm(Ys, axis=0), compute_uv=False)
    assert s[31] > 1e-2 and s[32] < 1e-12
    Yc = Y.copy()
    Yc[:, zero_cols] = 0.0
    base = identify.base_parameters(Yc, names)
    assert base.rank == 32
    assert set(base.unidentifiable) == {names[i] for i in zero_cols}
    # the total mass is one base parameter (all links share the rail's translation)
    total = [c for c in base.combinations() if "m1" in c.split()[0] or " +1*m1" in c]
    assert len(total) == 1 and all(f"m{i}" in total[0] for i in range(1, 7))


def test_physical_parametrization(system, data):
    """Any θ gives realizable links; published values round-trip (Link 1 with the export's
    I1xy flip, erratum CA-3, which changes no torque); a non-physical link is refused."""
    spec = system.identification
    p = system.check_params()
    pi0 = np.asarray(spec.from_params(p))
    *_, Y = data
    # the printed Link 1 is not realizable; links 2-6 are
    P = np.asarray(carm._pseudo_inertias(p))
    eig = np.linalg.eigvalsh(P)[:, 0]
    assert eig[0] < 0 and np.all(eig[1:] > 0)
    theta = spec.physical_inverse(p)
    pi = np.asarray(spec.physical(theta, p))
    diff = pi - pi0
    i1xy = spec.names.index("I1xy")
    np.testing.assert_allclose(np.delete(diff, i1xy), 0.0, atol=1e-12 * np.abs(pi0).max())
    np.testing.assert_allclose(pi[i1xy], -pi0[i1xy], rtol=1e-12)
    assert np.abs(Y[:, i1xy]).max() == 0.0  # the flip moves no torque: I1xy never enters τ
    # random θ: positive masses, positive definite pseudo-inertias, triangle inequalities
    fwd = jax.jit(jax.vmap(lambda th: spec.physical(th, p)))
    thetas = jax.random.normal(jax.random.PRNGKey(4), (200, 60)) * 1.5
    pis = np.asarray(fwd(thetas))
    for k in range(200):
        params = spec.to_params(jnp.asarray(pis[k]), p)
        Pk = np.asarray(carm._pseudo_inertias(params))
        assert np.all(np.linalg.eigvalsh(Pk)[:, 0] > 0)
        for i in range(1, 7):
            m, c, I = (np.asarray(x) for x in carm.link_mass_properties(params, i, jnp.float64))
            central = carm.central_inertia_eigenvalues(m, c, I)
            assert m > 0 and bool(
                inertia.satisfies_triangle_inequalities(jnp.asarray(central), tol=1e-12 * central.max())
            )
    # round trip θ -> π -> params -> θ
    back = np.asarray(spec.physical_inverse(spec.to_params(jnp.asarray(pis[0]), p)))
    np.testing.assert_allclose(back, np.asarray(thetas[0]), atol=1e-9)
    # a link that is not physical even after the Link 1 fix is refused with one line
    bad = dict(p)
    bad["I3xz"] = -p["I3xz"]  # the opposite product convention: Link 3 becomes impossible
    with pytest.raises(errors.ParameterError, match=r"carm links \[3\] are not physically realizable"):
        spec.physical_inverse(bad)


SMALL_MUJOCO = """
experiment = "identify"
system = "carm"
seed = 2
[excitation]
duration = 1.0
sample_rate = 500.0
harmonics = 3
base_frequency = 0.5
q_low = [0.2, 0.2, 0.2, -1.4, 0.2, -2.8]
q_high = [1.8, 1.35, 1.9, 1.0, 2.9, 2.8]
optimize_steps = 0
[tracking]
kp = [12000.0, 600.0, 500.0, 160.0, 8.0, 0.9]
kd = [1200.0, 60.0, 50.0, 16.0, 0.8, 0.09]
substeps = 8
engine = "mujoco"
[noise]
torque_levels = [0.0]
position_std = 0.0
seeds = 1
filter_half_window = 8
physical_noise = 0.0
[physical_fit]
steps = 20
[simulation_fit]
enabled = false
"""


def test_identify_experiment_on_mujoco_data(tmp_path):
    from dynamo import cli

    cfg = tmp_path / "idc.toml"
    cfg.write_text(SMALL_MUJOCO)
    out = tmp_path / "out"
    assert cli.main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_params"] == 60 and m["n_base_params"] == 32
    assert len(m["unidentifiable_params"]) == 15
    assert m["tracking"]["measured"]["engine"].startswith("mujoco")
    assert m["tracking"]["measured"]["within_joint_limits"]
    (s,) = m["noise_sweep"]
    assert set(s) >= {"torque_noise", "base_param_max_rel_error", "heldout_torque_rel_rmse"}
    # no noise: the held-out torques (MuJoCo's, at MuJoCo's accelerations) are predicted closely
    assert s["heldout_torque_rel_rmse"] < 1e-3
    assert m["physically_consistent_fit"]["masses_positive"]


def test_mujoco_engine_needs_an_mjcf_export(tmp_path):
    from dynamo.experiments import identify as experiment

    raw = {
        "experiment": "identify",
        "system": "phantom",
        "excitation": {"q_low": [0.0] * 3, "q_high": [1.0] * 3},
        "tracking": {"kp": [1.0] * 3, "kd": [0.1] * 3, "engine": "mujoco"},
        "noise": {"torque_levels": [0.0]},
    }
    with pytest.raises(
        errors.ConfigError,
        match="'tracking.engine' = 'mujoco' needs an MJCF export with one joint "
        "per coordinate and no constraints; 'phantom' exports 5 joints",
    ):
        experiment.prepare(raw, "x.toml")
    raw["tracking"]["engine"] = "bullet"
    with pytest.raises(errors.ConfigError, match="must be one of"):
        experiment.prepare(raw, "x.toml")
