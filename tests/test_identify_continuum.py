"""Continuum robot identification ("continuum" and "continuum_cc"): τ = Y π with π = (m,),
rank 1, what the data cannot reveal, and the identify experiment on a short rollout."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynamo import identify, systems
from dynamo._core import engine
from dynamo.systems import continuum as paper_model
from dynamo.systems import continuum_cc as pcc_model

MODELS = {"continuum": paper_model, "continuum_cc": pcc_model}
N_STATES = 200  # as the identify experiment's rank step: its compiled regressor is shared


@pytest.fixture(scope="module")
def states():
    k = jax.random.split(jax.random.PRNGKey(3), 3)
    q = paper_model.sample_q(k[0], (N_STATES,))
    return q, jax.random.normal(k[1], (N_STATES, 6)), jax.random.normal(k[2], (N_STATES, 6))


@pytest.mark.parametrize("name", list(MODELS))
def test_torque_is_mass_times_regressor_and_rank_is_one(name, states):
    """τ(m) = Y m at masses far from the published one (Y taken at the published m), τ₀ = 0
    exactly, one base parameter; a robot at rest (q̇ = q̈ = 0) reveals nothing: with no
    potential energy its regressor is exactly zero."""
    system = systems.load(name)
    spec = system.identification
    assert spec.names == ("m",)
    from dynamo.experiments import identify as experiment

    q, qd, qdd = states
    p = system.check_params()
    masses = jnp.array([[0.37], [2.9], [0.0]])
    tau = np.asarray(
        jax.jit(
            lambda q, qd, qdd: jax.vmap(
                lambda m: jax.vmap(
                    lambda a, b, c: engine.inverse_dynamics(system.lagrangian, a, b, c, spec.to_params(m, p))
                )(q, qd, qdd)
            )(masses)
        )(q, qd, qdd)
    )
    Y = np.asarray(experiment._regressor(system, q, qd, qdd, p))  # = identify.stacked_regressor, compiled
    Y_rest = np.asarray(experiment._regressor(system, q, jnp.zeros_like(qd), jnp.zeros_like(qdd), p))
    assert Y.shape == (6 * N_STATES, 1)
    for m, t in zip(masses[:2, 0], tau[:2]):
        t = t.reshape(-1)
        np.testing.assert_allclose(Y[:, 0] * float(m), t, rtol=0, atol=1e-12 * np.abs(t).max())
    assert np.abs(tau[2]).max() == 0.0
    assert np.abs(Y_rest).max() == 0.0
    base = identify.base_parameters(Y, spec.names)
    assert base.rank == 1 and base.base_names == ("m",) and base.unidentifiable == ()


@pytest.mark.parametrize("name", ["continuum"])  # the same holds for continuum_cc (same mass model)
def test_uniform_density_is_what_makes_the_rank_one(name, states):
    """Re-derivation from the slice velocities: L = (m/d) Σ_i K_i with K_i = ½∫_section i |v|².
    The three section terms have linearly independent regressors (rank 3): per-section line
    densities WOULD be identifiable from the same data; Property 3 (one density m/d) leaves
    one parameter. So the mass split between sections is not identifiable only because the
    model fixes it."""
    model = MODELS[name]
    system = systems.load(name)
    q, qd, qdd = states

    def section_energies(q_, qd_):
        v, w = model.slice_velocities(q_, qd_)
        return 0.5 * jnp.sum(w * jnp.sum(v * v, axis=-1), axis=1)  # (3,)

    d = jnp.sum(q[:, :3], axis=1)
    L_sys = jax.vmap(lambda a, b: system.lagrangian(a, b, system.check_params()))(q, qd)
    L_sum = jax.vmap(lambda a, b: jnp.sum(section_energies(a, b)))(q, qd) / d
    np.testing.assert_allclose(L_sum, L_sys, rtol=1e-13)

    # regressor of per-section densities ρ_i: τ = Σ_i ρ_i ID(K_i), K_i linear in ρ_i
    def tau_sections(a, b, c):
        L = lambda q_, qd_, rho: jnp.dot(rho, section_energies(q_, qd_))  # noqa: E731
        return jax.jacfwd(lambda rho: engine.inverse_dynamics(L, a, b, c, rho))(jnp.ones(3))  # (6, 3)

    Ys = np.asarray(jax.jit(jax.vmap(tau_sections))(q, qd, qdd)).reshape(-1, 3)
    s = np.linalg.svd(Ys / np.linalg.norm(Ys, axis=0), compute_uv=False)
    assert s[-1] > 1e-3


def test_physical_parametrization_is_a_positive_mass():
    spec = paper_model.IDENTIFICATION
    p = paper_model.SYSTEM.check_params({"m": 2.5})
    np.testing.assert_allclose(spec.physical(spec.physical_inverse(p), p), [2.5], rtol=1e-15)
    assert bool(jnp.all(spec.physical(jnp.linspace(-40.0, 40.0, 9)[:, None], p) > 0))
    assert pcc_model.SYSTEM.identification is spec


SMALL = """
experiment = "identify"
system = "continuum_cc"
seed = 1
[excitation]
duration = 0.6
sample_rate = 500.0
harmonics = 3
base_frequency = 0.5
q_low = [0.15, 0.15, 0.15, -8.0, -8.0, -8.0]
q_high = [0.35, 0.35, 0.35, 8.0, 8.0, 8.0]
optimize_steps = 0
[tracking]
law = "computed_torque"
kp = [400.0, 400.0, 400.0, 400.0, 400.0, 400.0]
kd = [40.0, 40.0, 40.0, 40.0, 40.0, 40.0]
substeps = 4
[noise]
torque_levels = [0.0, 0.01]
position_std = 1e-5
seeds = 2
filter_half_window = 8
physical_noise = 0.01
[physical_fit]
steps = 300
[simulation_fit]
enabled = false
"""


def test_identify_experiment_on_the_continuum_robot(tmp_path):
    """The experiment on a system without joint limits and with positive section lengths
    (box inside the sampled domain, computed-torque tracking for the ill-conditioned M)."""
    from dynamo import cli

    cfg = tmp_path / "idcc.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "out"
    assert cli.main(["run", str(cfg), "--out", str(out), "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n_params"] == 1 and m["n_base_params"] == 1 and m["base_parameters"] == ["m"]
    assert m["unidentifiable_params"] == [] and m["zero_base_params"] == []
    assert m["excitation"]["inside_bounds"]
    s0, s1 = m["noise_sweep"]
    # 0.6 s at 500 Hz with 1e-5 position noise: the mass to 0.1 %, and to 1 % at 1 % torque noise
    assert s0["base_param_max_rel_error"] < 1e-3 and s1["base_param_max_rel_error"] < 1e-2
    # one parameter: the held-out torque error is the mass error
    assert abs(s1["heldout_torque_rel_rmse"] - s1["base_param_max_rel_error"]) < 0.2 * s1["base_param_max_rel_error"]
    pf = m["physically_consistent_fit"]
    assert pf["masses_positive"] and pf["base_param_max_rel_error"] < 1e-2
