"""flexpar identification: τ = Y π of the tree (30 parameters), the projection that removes
the loop-closure forces, the ranks (tree 26, closed chain 25) with their null vectors
derived by hand, exact recovery from closed-chain data, and the identify_flexpar experiment."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynamo import identify
from dynamo._core import engine
from dynamo.systems import flexpar as fp

N_STATES = 200  # the identify_flexpar experiment's rank step uses 200 too: one compile for both


@pytest.fixture(scope="module")
def system():
    return fp.SYSTEM


@pytest.fixture(scope="module")
def params(system):
    return system.check_params()


@pytest.fixture(scope="module")
def states(params):
    """Assembled configurations with consistent velocities and accelerations."""
    from dynamo.experiments import identify_flexpar as experiment

    q, qd, qdd = experiment._consistent_states(params, jax.random.PRNGKey(8), N_STATES)
    A = jax.vmap(lambda q_: jax.jacfwd(fp.constraints)(q_, params))(q)
    assert np.abs(np.asarray(jnp.einsum("nij,nj->ni", A, qd))).max() < 1e-12  # A q̇ = 0
    return q, qd, qdd


@pytest.fixture(scope="module")
def regressors(system, params, states):
    """Tree regressor ``(8N, 30)`` and projected equations ``(6N, 30)``, ``(6N,)`` (at u = 0,
    the experiment's rank step; P B u checked on its own), P Y checked against NumPy."""
    from dynamo.experiments import identify as base_kind

    q, qd, qdd = states
    Y = np.asarray(jax.jit(lambda a, b, c: identify.stacked_regressor(system, a, b, c, params))(q, qd, qdd))
    A, b = (np.asarray(x) for x in base_kind.regression_equations(system, q, qd, qdd, jnp.zeros((N_STATES, 3)), params))
    P = np.asarray(jax.jit(jax.vmap(lambda q_: fp.identification_projection(q_, params)))(q))
    np.testing.assert_allclose(
        A,
        np.einsum("nij,njp->nip", P, Y.reshape(N_STATES, 8, 30)).reshape(-1, 30),
        rtol=0,
        atol=1e-12 * np.abs(A).max(),
    )
    assert np.abs(b).max() == 0.0
    u = jax.random.normal(jax.random.PRNGKey(9), (3,))
    Pu = identify.projected_input(system, q[0], u, params)
    np.testing.assert_allclose(np.asarray(Pu), np.concatenate([np.zeros(3), np.asarray(u)]), atol=0)
    return Y, A


def test_spec_roundtrip(system, params):
    spec = system.identification
    assert len(spec.names) == 30 and spec.projection is fp.identification_projection
    back = spec.to_params(spec.from_params(params), params)
    for k, v in params.items():
        np.testing.assert_allclose(float(back[k]), float(v), rtol=1e-14, atol=1e-16, err_msg=k)


def test_torque_is_regressor_times_params(system, params, states, regressors):
    """τ(π) = Y π of the tree at random π (link 5's COM moved: g5, β change), Y at the
    published π; τ₀ = 0 exactly. Checked with both forms of L (rigid-body and planar)."""
    q, qd, qdd = states
    Y, _ = regressors
    spec = system.identification
    pi0 = np.asarray(spec.from_params(params))
    pi = pi0 * np.asarray(jax.random.uniform(jax.random.PRNGKey(1), (30,), minval=0.5, maxval=2.0))
    pi[spec.names.index("h5y")] *= -1.0  # centre of mass below EF
    fast = fp.make_system("correct", fast=True)
    tau_of = jax.jit(
        lambda sysL, pi_: jax.vmap(
            lambda a, b, c: engine.inverse_dynamics(sysL, a, b, c, spec.to_params(pi_, params), system.force)
        )(q, qd, qdd),
        static_argnums=0,
    )
    for L in (system.lagrangian, fast.lagrangian):
        tau = np.asarray(tau_of(L, jnp.asarray(pi))).reshape(-1)
        np.testing.assert_allclose(Y @ pi, tau, rtol=0, atol=1e-12 * np.abs(tau).max())
    assert np.abs(np.asarray(tau_of(system.lagrangian, jnp.zeros(30)))).max() == 0.0


def test_projection_removes_the_constraint_forces(params, states):
    """P Aᵀ = 0 (no λ in the equations) and P B = [0; I] (link rows 0, rotor rows u)."""
    q = states[0]
    P = jax.vmap(lambda q_: fp.identification_projection(q_, params))(q)
    A = jax.vmap(lambda q_: jax.jacfwd(fp.constraints)(q_, params))(q)
    B = fp.input_map(q[0], params)
    assert np.abs(np.asarray(jnp.einsum("nij,nkj->nik", P, A))).max() < 1e-13
    np.testing.assert_allclose(np.asarray(P @ B)[0], np.vstack([np.zeros((3, 3)), np.eye(3)]), atol=0)


def _vector(names, **entries):
    v = np.zeros(len(names))
    for k, x in entries.items():
        v[names.index(k)] = x
    return v


def test_ranks_and_null_vectors(system, regressors):
    """Tree: 26 of 30; closed chain: 25. The null space, derived by hand (L1..L4 = 1 m,
    L5 = 1.5 m; a rod with its centre of mass at mid-length changed by (δm = 2δ,
    δI_zz = δL²/2) is a point mass δ at each of its ends):

    * m1A, m2A: rotors 1, 2 sit on the base (zero columns);
    * (a) rotor 3's carrier m3A is a point mass at C, the end of link 1: +1 kg of m3A and
      a rod change of link 1 with δ = −1 kg (the mass at A does not move);
    * (b) m5L is a point mass at E (link 5's COM enters through h5): onto link 3's rod
      (δ = −1: −1 kg at E and at C) and the mass at C onto link 1's rod (δ = +1);
    * (c) closed chain only: 1/L5 kg moved from E to F on the platform (δh5x = 1 kg·m,
      δI5E = L5 kg·m²); F is also the end of link 4 (leg 2), E the end of link 3:
      link 4 δ = −1/L5, link 2 δ = +1/L5 (the D part), link 3 δ = +1/L5, link 1 δ = −1/L5.
    """
    Y, A = regressors
    names = system.identification.names
    va = _vector(names, m3A=1.0, m1L=-2.0, I1zz=-0.5)
    vb = _vector(names, m5L=1.0, m3L=-2.0, I3zz=-0.5, m1L=2.0, I1zz=0.5)
    d = 1.0 / 1.5
    vc = _vector(
        names,
        h5x=1.0,
        I5E=1.5,
        m4L=-2 * d,
        I4zz=-d / 2,
        m2L=2 * d,
        I2zz=d / 2,
        m3L=2 * d,
        I3zz=d / 2,
        m1L=-2 * d,
        I1zz=-d / 2,
    )
    zero = [_vector(names, m1A=1.0), _vector(names, m2A=1.0)]
    scale_Y, scale_A = np.abs(Y).max(), np.abs(A).max()
    for v in zero + [va, vb]:
        assert np.abs(Y @ v).max() <= 1e-12 * scale_Y
    assert np.abs(Y @ vc).max() > 1e-6 * scale_Y  # not a null vector of the tree (1e6 x the tolerance)
    for v in zero + [va, vb, vc]:
        assert np.abs(A @ v).max() <= 1e-12 * scale_A
    assert np.linalg.matrix_rank(np.stack(zero + [va, vb, vc]), tol=1e-9) == 5
    tree = identify.base_parameters(Y, names)
    chain = identify.base_parameters(A, names)
    assert tree.rank == 26 and chain.rank == 25
    assert set(chain.unidentifiable) == {"m1A", "m2A"}
    for sv, r in ((tree.singular_values, 26), (chain.singular_values, 25)):
        assert sv[r - 1] > 1e-3 and sv[r] < 1e-12


def test_physical_parametrization(system, params):
    """Any θ: positive masses, inertias, springs and dampers, and a realizable platform
    (positive centroidal I5zz); the published values round-trip."""
    spec = system.identification
    theta = spec.physical_inverse(params)
    np.testing.assert_allclose(spec.physical(theta, params), spec.from_params(params), rtol=1e-12)
    thetas = jax.random.normal(jax.random.PRNGKey(2), (50, 30)) * 2.0
    for th in thetas:
        out = spec.to_params(spec.physical(th, params), params)
        for k in spec.names:
            if k not in ("h5x", "h5y", "I5E"):
                assert float(out[k]) > 0, k
        assert float(out["I5zz"]) > 0 and float(out["g5"]) >= 0


SMALL = """
experiment = "identify_flexpar"
seed = 0
[excitation]
duration = 1.0
sample_rate = 500.0
harmonics = 3
base_frequency = 0.5
[tracking]
kp = [2000.0, 2000.0, 2000.0]
kd = [50.0, 50.0, 50.0]
substeps = 10
[noise]
torque_levels = [0.0]
position_std = 0.0
seeds = 1
filter_half_window = 5
physical_noise = 0.0
[physical_fit]
steps = 50
"""


def test_exact_closed_chain_data_give_the_base_parameters(system, params, regressors):
    """Data of the constrained dynamics (multipliers by the Schur complement, Baumgarte;
    planar L; 3/8 rule at 0.2 ms): with the simulator's q, q̇, q̈ and u the projected
    equations hold to the integration error and least squares returns every base
    parameter — the dampers included — to 1e-5."""
    import tomllib

    from dynamo.experiments import identify as base_kind
    from dynamo.experiments import identify_flexpar as experiment

    prep = experiment.prepare(tomllib.loads(SMALL), "small.toml")
    p = {k: jnp.asarray(v) for k, v in params.items()}
    coeffs, center, omega, _ = experiment._excitation(prep["config"], jax.random.PRNGKey(5), p)
    traj, qdd, info = experiment._measure(prep["config"], coeffs, center, omega, p)
    assert info["constraint_drift_max_m"] < 1e-10 and info["singularity_margin_min"] > 0.2
    A, b = base_kind.regression_equations(
        system, traj.q, traj.qd, qdd, traj.u, params
    )  # compiled once (the experiment's)
    base = base_kind.clean_base(system, regressors[1])
    beta = base.project(np.asarray(system.identification.from_params(params)))
    A = np.asarray(A)[:, base.independent]
    est = np.linalg.lstsq(A, np.asarray(b), rcond=None)[0]
    assert np.max(np.abs(est - beta) / np.abs(beta)) < 1e-5


def test_identify_flexpar_experiment(tmp_path):
    from dynamo import cli

    cfg = tmp_path / "idfp.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "out"
    assert cli.main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_params"] == 30 and m["n_base_params"] == 25
    assert set(m["unidentifiable_params"]) == {"m1A", "m2A"}
    (s,) = m["noise_sweep"]
    assert set(s) >= {"torque_noise", "base_param_max_rel_error", "heldout_torque_rel_rmse"}
    # exact positions, filtered derivatives: the held-out rotor torques to 1e-3
    assert s["heldout_torque_rel_rmse"] < 1e-3
    assert m["tracking"]["measured"]["constraint_drift_max_m"] < 1e-10
    assert m["physically_consistent_fit"]["masses_positive"]
    for png in ("base_parameters.png", "error_vs_noise.png", "heldout_torque.png"):
        assert (out / png).stat().st_size > 5000
