"""Identification: regressors, base parameters, estimators, physical consistency."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import identify
from dynamo._core import inertia
from dynamo.published import phantom as published
from dynamo.systems import phantom as phantom_model


@pytest.fixture(scope="module")
def data(phantom):
    k = jax.random.split(jax.random.PRNGKey(5), 4)
    q = phantom.sample_q(k[0], (300,))
    qd = jax.random.normal(k[1], (300, 3))
    qdd = jax.random.normal(k[2], (300, 3))
    Y = jax.jit(lambda a, b, c: identify.stacked_regressor(phantom, a, b, c))(q, qd, qdd)
    return q, qd, qdd, np.asarray(Y)


def test_torque_is_regressor_times_params(phantom, data):
    """τ(π) = Y π for random π (not just the published one): τ is linear, τ₀ = 0."""
    q, qd, qdd, Y = data
    spec = phantom.identification
    p = phantom.check_params()
    pi = spec.from_params(p) * jax.random.uniform(jax.random.PRNGKey(0), (17,), minval=0.5, maxval=2.0)
    tau = jax.jit(
        jax.vmap(lambda a, b, c: dynamo.inverse_dynamics(phantom.lagrangian, a, b, c, spec.to_params(pi, p)))
    )(q, qd, qdd)
    np.testing.assert_allclose(
        Y @ np.asarray(pi), np.asarray(tau).reshape(-1), rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(tau)))
    )
    tau0 = jax.jit(jax.vmap(lambda a, b, c: identify.torque_offset(phantom, a, b, c)))(q[:10], qd[:10], qdd[:10])
    assert float(jnp.max(jnp.abs(tau0))) == 0.0


def test_phantom_has_eight_base_parameters(data, phantom):
    """17 segment parameters, 8 identifiable combinations (the 8 distinct printed coefficients)."""
    *_, Y = data
    base = identify.base_parameters(Y, phantom.identification.names)
    assert base.rank == 8
    assert base.singular_values[7] > 1e-3 and base.singular_values[8] < 1e-12
    # the base parameters reproduce τ exactly for any π
    pi = np.random.default_rng(0).uniform(0.1, 1.0, 17)
    np.testing.assert_allclose(Y[:, base.independent] @ base.project(pi), Y @ pi, atol=1e-13)


def test_base_parameters_span_the_printed_coefficients(data, phantom):
    """Independent oracle: the paper's printed M/C/N coefficients (8 linear functionals of π)
    span exactly the same space as dynamo's base parameters."""
    *_, Y = data
    spec = phantom.identification
    base = identify.base_parameters(Y, spec.names)
    p = dict(published.MATHEMATICA_NUMERIC_PARAMS)
    keys = ["M11_const", "M11_cos2th2", "M11_cos2th3", "M11_cos_th2_sin_th3", "M22", "M33", "N2_cos_th2", "N3_sin_th3"]

    def coeffs(pi):
        pp = {**p, **{k: pi[i] for i, k in enumerate(spec.names)}}
        return jnp.stack([published.TAU_NUMERIC_COEFFICIENTS[k][1](pp) for k in keys])

    A = np.asarray(jax.jacfwd(coeffs)(spec.from_params(p)))  # (8, 17): printed functionals
    B = np.zeros((8, 17))  # dynamo's base projection
    B[np.arange(8), base.independent] = 1.0
    B[:, base.dependent] = base.K
    assert np.linalg.matrix_rank(A, tol=1e-10) == 8
    assert (
        np.linalg.matrix_rank(
            np.vstack([A / np.linalg.norm(A, axis=1, keepdims=True), B / np.linalg.norm(B, axis=1, keepdims=True)]),
            tol=1e-8,
        )
        == 8
    )


def test_savgol_is_exact_on_polynomials():
    t = jnp.arange(400) * 1e-3
    q = jnp.stack([1 + 2 * t - 3 * t**2 + 0.5 * t**3, jnp.ones_like(t)], axis=1)
    qf, qdf, qddf, (a, b) = identify.savgol_derivatives(q, 1e-3, half_window=10, order=3)
    tt = t[a:b]
    np.testing.assert_allclose(qf[:, 0], 1 + 2 * tt - 3 * tt**2 + 0.5 * tt**3, atol=1e-12)
    np.testing.assert_allclose(qdf[:, 0], 2 - 6 * tt + 1.5 * tt**2, atol=1e-9)
    np.testing.assert_allclose(qddf[:, 0], -6 + 3 * tt, atol=1e-6)


def test_fourier_derivatives_are_exact():
    c = jax.random.normal(jax.random.PRNGKey(1), (2, 3, 4))
    q0 = jnp.array([0.1, 0.2, 0.3])
    f = lambda t: identify.fourier_trajectory(c, q0, 0.7, jnp.reshape(t, (1,)))[0][0]  # noqa: E731
    q, qd, qdd = identify.fourier_trajectory(c, q0, 0.7, jnp.array([0.37]))
    np.testing.assert_allclose(jax.jacfwd(f)(0.37), qd[0], rtol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(jax.jacfwd(f))(0.37), qdd[0], rtol=1e-12)


def test_least_squares_standard_errors():
    """Synthetic y = X β + σ ε: estimate, and SEs against the textbook σ²(XᵀX)⁻¹."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(500, 3))
    beta = np.array([1.0, -2.0, 0.5])
    y = X @ beta + 0.1 * rng.normal(size=500)
    res = identify.least_squares(jnp.asarray(X), jnp.asarray(y))
    b_np, *_ = np.linalg.lstsq(X, y, rcond=None)
    np.testing.assert_allclose(res.estimate, b_np, rtol=1e-12)
    s2 = np.sum((X @ b_np - y) ** 2) / (500 - 3)
    np.testing.assert_allclose(res.standard_error, np.sqrt(np.diag(s2 * np.linalg.inv(X.T @ X))), rtol=1e-10)


def test_log_cholesky_roundtrip_and_realizability():
    theta = jax.random.normal(jax.random.PRNGKey(2), (10,))
    P = inertia.log_cholesky_to_pseudo_inertia(theta)
    assert float(jnp.min(jnp.linalg.eigvalsh(P))) > 0
    np.testing.assert_allclose(inertia.pseudo_inertia_to_log_cholesky(P), theta, atol=1e-12)
    m, h, I = inertia.from_pseudo_inertia(P)
    np.testing.assert_allclose(inertia.pseudo_inertia(m, h, I), P, atol=1e-14)
    # centroidal principal moments of a realizable body satisfy the triangle inequalities
    c = h / m
    Ic = I - m * (jnp.dot(c, c) * jnp.eye(3) - jnp.outer(c, c))
    assert bool(inertia.satisfies_triangle_inequalities(jnp.linalg.eigvalsh(Ic), tol=1e-15))


def test_phantom_physical_parametrization(phantom):
    """Published values are reproduced; any θ gives a realizable rigid part."""
    p = phantom.check_params()
    spec = phantom.identification
    theta = spec.physical_inverse(p)
    np.testing.assert_allclose(spec.physical(theta, p), spec.from_params(p), rtol=1e-12)
    for seed in range(5):
        th = jax.random.normal(jax.random.PRNGKey(seed), (phantom_model.N_PHYSICAL_THETA,)) * 2 - 8
        out = phantom_model.physical_parameters(th, p)
        for keys in (("Iaxx", "Iayy", "Iazz"), ("Icxx", "Icyy", "Iczz")):
            assert bool(inertia.satisfies_triangle_inequalities(jnp.stack([out[k] for k in keys])))
        assert all(float(out[k]) > 0 for k in ("ma", "mc", "mbe", "mdf"))


def test_physically_consistent_fit_recovers_base_parameters(phantom, data):
    """Noise-free torques, a prior 30 % off: the fit's base parameters are the true ones."""
    q, qd, qdd, Y = data
    spec = phantom.identification
    p = phantom.check_params()
    pi_true = np.asarray(spec.from_params(p))
    tau = Y @ pi_true
    base = identify.base_parameters(Y, spec.names)
    prior = spec.from_params(p) * 1.3
    theta0 = spec.physical_inverse(spec.to_params(prior, p))
    fit = jax.jit(
        lambda th: identify.physically_consistent_fit(
            jnp.asarray(Y),
            jnp.asarray(tau),
            lambda t: spec.physical(t, p),
            th,
            prior=prior,
            prior_weight=1e-8,
            steps=4000,
            learning_rate=0.02,
        )
    )
    _, pi, hist = fit(theta0)
    beta, beta_true = base.project(np.asarray(pi)), base.project(pi_true)
    assert float(hist[-1]) < 1e-3 * float(hist[0])
    assert np.max(np.abs(beta - beta_true) / np.abs(beta_true)) < 1e-2


SMALL = """
experiment = "identify"
system = "phantom"
seed = 1
[excitation]
duration = 2.0
sample_rate = 500.0
harmonics = 3
base_frequency = 0.5
q_low = [-0.8, -0.2, -0.6]
q_high = [0.8, 1.1, 1.4]
optimize_steps = 3
grid = 40
[tracking]
kp = [2.0, 2.0, 1.0]
kd = [0.05, 0.05, 0.02]
substeps = 2
[noise]
torque_levels = [0.0, 0.01]
position_std = 1e-6
seeds = 2
filter_half_window = 10
physical_noise = 0.0
[physical_fit]
steps = 200
[simulation_fit]
enabled = false   # tested on its own above (test_simulation_error_fit_from_positions_only)
"""


def test_identify_experiment_writes_metrics(tmp_path):
    import json

    from dynamo import cli

    cfg = tmp_path / "id.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "out"
    assert cli.main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_params"] == 17 and m["n_base_params"] == 8
    assert [s["torque_noise"] for s in m["noise_sweep"]] == [0.0, 0.01]
    for s in m["noise_sweep"]:
        assert set(s) >= {"torque_noise", "base_param_max_rel_error", "heldout_torque_rel_rmse"}
    # without torque noise (positions nearly exact) the base parameters come back closely,
    # and more noise does not make the held-out prediction better
    assert m["noise_sweep"][0]["base_param_max_rel_error"] < 0.05
    assert m["noise_sweep"][0]["heldout_torque_rel_rmse"] < 0.02
    assert m["excitation"]["condition_after"] <= m["excitation"]["condition_before"]
    assert m["physically_consistent_fit"]["masses_positive"]
    assert m["simulation_error_fit"] is None
    for png in ("base_parameters.png", "error_vs_noise.png", "heldout_torque.png"):
        assert (out / png).stat().st_size > 5000


def test_simulation_error_fit_from_positions_only():
    """Pendulum with unknown mass and damping: fitted from noisy positions through rollouts
    (data from the 3/8-rule at a 4x finer step; the estimator assumes RK4 at the sample step)."""
    from dynamo import System

    L = lambda q, qd, p: 0.5 * p["m"] * p["l"] ** 2 * qd[0] ** 2 + p["m"] * 9.81 * p["l"] * jnp.cos(q[0])  # noqa: E731
    pend = System("pendulum_id", ("phi",), L, {"m": 1.0, "l": 0.5, "c": 0.2}, force=lambda q, qd, p: -p["c"] * qd)
    true = {"m": 1.3, "l": 0.5, "c": 0.35}
    drive = lambda t, x, a: a * jnp.sin(3.0 * t + jnp.arange(1.0))  # noqa: E731
    dt, T, W = 0.01, 80, 4
    q0 = jnp.array([[0.2], [-0.5], [1.0], [0.0]])
    fine = dynamo.simulate(
        pend,
        q0,
        jnp.zeros_like(q0),
        dt=dt / 4,
        steps=4 * (T - 1),
        save_every=4,
        params=true,
        policy=drive,
        policy_params=2.0,
        method="rk38",
    )
    q_meas = fine.q + 1e-4 * jax.random.normal(jax.random.PRNGKey(0), fine.q.shape)

    def to_params(theta):
        pi = jnp.exp(theta)
        return {"m": pi[0], "l": 0.5, "c": pi[1]}, pi

    theta0 = jnp.log(jnp.array([1.0, 0.2]))
    fit = jax.jit(
        lambda th, v: identify.simulation_error_fit(
            pend, q_meas, fine.u, v, dt, to_params, th, steps=300, learning_rate=0.05
        )
    )
    theta, v0, hist = fit(theta0, jnp.zeros((W, 1)))
    np.testing.assert_allclose(jnp.exp(theta), [1.3, 0.35], rtol=2e-2)
    assert float(hist[-1]) < 1e-3 * float(hist[0])


def test_regressor_paths_match_the_closed_form():
    """A damped pendulum with π = (m, c): Y = [l² q̈ + g l sin q, q̇] by hand. The
    regressor's trigonometric path with concrete parameters (affine coefficient map, and
    the passive force's column), its path with traced parameters (under jit) and the
    engine's (a Lagrangian with a q⁴ term, which the trigonometric form refuses) all give it."""
    from dynamo import System
    from dynamo.systems import IdentificationSpec

    l, g = 0.7, 9.81
    spec = IdentificationSpec.from_names(("m", "c"))
    L = lambda q, qd, p: 0.5 * p["m"] * p["l"] ** 2 * qd[0] ** 2 + p["m"] * g * p["l"] * jnp.cos(q[0])  # noqa: E731
    pend = System(
        "pendulum_regressor",
        ("phi",),
        L,
        {"m": 1.3, "l": l, "c": 0.2},
        force=lambda q, qd, p: -p["c"] * qd,
        identification=spec,
    )
    # the same pendulum with a quartic spring k q⁴ (k not in π): the trigonometric form
    # refuses V of degree 4, so its regressor takes the engine path; the spring adds only
    # τ₀ = 4 k q³, so Y is the same
    quartic = System(
        "pendulum_quartic",
        ("phi",),
        lambda q, qd, p: L(q, qd, p) - p["k"] * q[0] ** 4,
        {"m": 1.3, "l": l, "c": 0.2, "k": 0.05},
        force=lambda q, qd, p: -p["c"] * qd,
        identification=spec,
    )
    rng = np.random.default_rng(3)
    q, qd, qdd = (jnp.asarray(rng.uniform(-1.5, 1.5, (20, 1))) for _ in range(3))
    expected = np.stack([l**2 * qdd[:, 0] + g * l * np.sin(q[:, 0]), qd[:, 0]], axis=1)
    concrete = identify.stacked_regressor(pend, q, qd, qdd)
    traced = jax.jit(lambda p: identify.stacked_regressor(pend, q, qd, qdd, p))(dict(pend.params))
    engine_path = identify.stacked_regressor(quartic, q, qd, qdd)
    assert dynamo.forms.auto(quartic, traced=True) == dynamo.forms.Linearized()  # no plan: engine path
    for Y in (concrete, traced, engine_path):
        np.testing.assert_allclose(np.asarray(Y), expected, rtol=1e-13, atol=1e-13)
