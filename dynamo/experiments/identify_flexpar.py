"""Experiment ``identify_flexpar``: identification of the flexible-joint parallel manipulator.

The closed chain's equations contain the loop-closure forces λ at F, which no sensor
measures. The identification therefore uses ``P = Wᵀ`` (``flexpar.identification_projection``):
``P Y(q, q̇, q̈) π = P B u``, three link-side rows with right side 0 and three rotor rows
with right side u (the motor torques after reduction). Measured: all 8 positions
(link-side and motor-side encoders, θ4 and θ5 at the passive joints), with noise; q̇, q̈
by Savitzky–Golay filtering; and the torques u, with noise.

Pipeline (everything from the config's seed):
  1. Base parameters of P Y over random assembled states with consistent velocities and
     accelerations (``flexpar.consistent_motion``): 30 parameters, 25 identifiable.
  2. Excitation: a random finite Fourier series of the actuated link angles θ1..θ3 around
     ``center_deg``, shrunk until the singularity margin (``flexpar.singularity_margin``)
     along it stays above ``min_margin``. Not optimized (the regressor depends on the rotor
     angles, i.e. on the dynamics); its condition number is reported.
  3. "Measured" data: dynamo's closed-chain dynamics (Lagrange multipliers with Baumgarte
     stabilisation) under motor-side PD + static-torque feed-forward, integrated with
     Kutta's 3/8 rule at ``substeps`` steps per sample, with the planar form of L
     (``lagrangian_planar``: the estimator uses the rigid-body form; they agree to rounding).
     A held-out trajectory (another random series) is made the same way.
  4.–5. As in ``identify`` (shared code: :func:`dynamo.experiments.identify.analyse`): one
     vmapped noise sweep (OLS/WLS on the base parameters) and the physically consistent fit.
Writes ``metrics.json`` (``n_params``, ``n_base_params``, ``noise_sweep`` …), the plots, and
the noise-free simulated data as ``trajectory.npz`` (written by ``identify.analyse``; T
samples): ``t (T,)``; ``q, qd (T, 8)`` (θ1..θ5, φ1..φ3) and ``u (T, 3)`` (motor torques after
reduction) of the measured trajectory; ``heldout_q, heldout_qd, heldout_qdd (T, 8)`` and
``heldout_u (T, 3)`` of the held-out one.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from dynamo import _identify as ident
from dynamo._core.integrators import explicit_rk_step
from dynamo._simulate import Trajectory
from dynamo.errors import ConfigError, DynamoError
from dynamo.experiments import identify as base_kind
from dynamo.experiments._config import Field, validate

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("identify_flexpar",)),
    "name": Field(str, "", "free-form run name"),
    "seed": Field(int, 0, "PRNG seed"),
    "excitation": {
        "duration": Field(float, 10.0, "s", positive=True),
        "sample_rate": Field(float, 1000.0, "Hz", positive=True),
        "harmonics": Field(int, 5, "Fourier harmonics", positive=True),
        "base_frequency": Field(float, 0.2, "Hz (the series repeats every 1/f s)", positive=True),
        "center_deg": Field(list, [124.25, 63.23, -110.74], "θ1..θ3 at the centre of the motion, deg"),
        "amplitude": Field(float, 0.15, "largest deviation of θ1..θ3 from the centre, rad", positive=True),
        "min_margin": Field(float, 0.2, "smallest singularity margin allowed along the reference", positive=True),
    },
    "tracking": {
        "kp": Field(list, doc="motor-side PD proportional gains (3), N·m/rad"),
        "kd": Field(list, doc="motor-side PD derivative gains (3), N·m·s/rad"),
        "substeps": Field(int, 10, "integration steps per sample (Kutta 3/8 rule)", positive=True),
        "baumgarte": Field(float, 50.0, "constraint stabilisation frequency, rad/s"),
    },
    "noise": base_kind.SCHEMA["noise"],
    "physical_fit": base_kind.SCHEMA["physical_fit"],
}


def prepare(raw: dict, path: str) -> dict:
    from dynamo.systems import flexpar as fp

    cfg = validate(raw, SCHEMA, path)
    for key, n in (("excitation.center_deg", 3), ("tracking.kp", 3), ("tracking.kd", 3)):
        table, name = key.split(".")
        v = cfg[table][name]
        if len(v) != n or not all(isinstance(x, (int, float)) for x in v):
            raise ConfigError(f"{path}: '{key}' must list {n} numbers")
    levels = cfg["noise"]["torque_levels"]
    if not levels or not all(isinstance(x, (int, float)) and x >= 0 for x in levels):
        raise ConfigError(f"{path}: 'noise.torque_levels' must list non-negative numbers")
    if 2 * cfg["noise"]["filter_half_window"] + 1 <= cfg["noise"]["filter_order"]:
        raise ConfigError(f"{path}: the filter window must be longer than its order")
    p = {k: jnp.asarray(v) for k, v in fp.PARAMS.items()}
    center = jnp.asarray(cfg["excitation"]["center_deg"], float) * fp.DEG
    q0 = fp.forward_kinematics(center, p)
    margin = float(fp.singularity_margin(jnp.concatenate([q0, q0[:3]]), p)["min"])
    if not margin > cfg["excitation"]["min_margin"]:
        raise ConfigError(
            f"{path}: 'excitation.center_deg' is too close to a singularity (margin {margin:.3g} <= min_margin)"
        )
    return {"config": cfg, "system": fp.SYSTEM}


def _consistent_states(p, key, count):
    """Random assembled states with consistent q̇, q̈ ``(count, 8)`` each."""
    from dynamo.systems import flexpar as fp

    k1, k2, k3 = jax.random.split(key, 3)
    q = fp.sample_configurations(k1, (count,))
    v = jax.random.normal(k2, (count, 6))
    a = jax.random.normal(k3, (count, 6))
    qd, qdd = jax.vmap(lambda q_, v_, a_: fp.consistent_motion(q_, v_, a_, p))(q, v, a)
    return q, qd, qdd


def _reference(coeffs, center, omega, t, p):
    """Full reference ``θ (T, 5)``, ``θ̇_a, θ̈_a (T, 3)`` of a Fourier series of θ1..θ3."""
    from dynamo.systems import flexpar as fp

    th_a, thd_a, thdd_a = ident.fourier_trajectory(coeffs, center, omega, t)
    theta = jax.vmap(lambda a: fp.forward_kinematics(a, p))(th_a)
    return theta, thd_a, thdd_a


def _excitation(cfg, key, p):
    """Random Fourier coefficients ``(2, 3, K)``, scaled to the amplitude and shrunk until
    the singularity margin along one period stays above ``min_margin``."""
    from dynamo.systems import flexpar as fp

    ex = cfg["excitation"]
    K = ex["harmonics"]
    omega = 2 * jnp.pi * ex["base_frequency"]
    center = jnp.asarray(ex["center_deg"], float) * fp.DEG
    t = jnp.linspace(0.0, 1.0 / ex["base_frequency"], 400, endpoint=False)
    coeffs = jax.random.normal(key, (2, 3, K)) * omega
    q, _, _ = ident.fourier_trajectory(coeffs, center, omega, t)
    coeffs = coeffs * ex["amplitude"] / jnp.max(jnp.abs(q - center))

    @jax.jit
    def margins(c):
        theta, _, _ = _reference(c, center, omega, t, p)
        return jax.vmap(lambda th: fp.singularity_margin(jnp.concatenate([th, th[:3]]), p)["min"])(theta)

    def margin(c):
        return float(jnp.min(margins(c)))

    for _ in range(20):
        m = margin(coeffs)
        if m > ex["min_margin"]:
            return coeffs, center, omega, m
        coeffs = 0.8 * coeffs
    raise DynamoError("no excitation inside the singularity margin; lower 'excitation.amplitude'")


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _rollout(plant, samples, substeps, coeffs, center, omega, kp, kd, baumgarte, dt, p):
    """Closed-chain rollout under motor PD + static feed-forward; 3/8 rule at ``dt``.

    Returns ``(q, q̇, u, q̈)`` at the samples ``(samples + 1, ·)``."""
    from dynamo.systems import flexpar as fp

    def control(t, x):
        theta, thd_a, _ = _reference(coeffs, center, omega, jnp.reshape(t, (1,)), p)
        T_ff, phi_ref = fp.static_torques(plant, theta[0], p)
        return T_ff + kp * (phi_ref - x[5:8]) + kd * (thd_a[0] - x[13:16])

    def field(t, x):
        u = control(t, x)
        qdd, _ = fp.constrained_qdd(plant, x[:8], x[8:], u, p, baumgarte)
        return jnp.concatenate([x[8:], qdd])

    def sample(t, x):
        u = control(t, x)
        return x, u, fp.constrained_qdd(plant, x[:8], x[8:], u, p, baumgarte)[0]

    theta0, thd0, _ = _reference(coeffs, center, omega, jnp.zeros(1), p)
    _, phi0 = fp.static_torques(plant, theta0[0], p)
    q0 = jnp.concatenate([theta0[0], phi0])
    qd0, _ = fp.consistent_motion(q0, jnp.concatenate([thd0[0], thd0[0]]), jnp.zeros(6), p)
    x0 = jnp.concatenate([q0, qd0])

    def inner(carry, _):
        t, x = carry
        return (t + dt, explicit_rk_step(field, t, x, dt, "rk38")), None

    def outer(carry, _):
        carry, _ = jax.lax.scan(inner, carry, None, length=substeps)
        return carry, sample(*carry)

    _, (xs, us, qdds) = jax.lax.scan(outer, (jnp.zeros((), x0.dtype), x0), None, length=samples)
    x_first, u_first, qdd_first = sample(jnp.zeros((), x0.dtype), x0)
    xs = jnp.concatenate([x_first[None], xs])
    return xs[:, :8], xs[:, 8:], jnp.concatenate([u_first[None], us]), jnp.concatenate([qdd_first[None], qdds])


def _measure(cfg, coeffs, center, omega, p):
    from dynamo.systems import flexpar as fp

    ex, tr = cfg["excitation"], cfg["tracking"]
    fs, sub = ex["sample_rate"], tr["substeps"]
    samples = int(round(ex["duration"] * fs))
    plant = fp.make_system("correct", fast=True)  # the planar form of the same L
    q, qd, u, qdd = _rollout(
        plant,
        samples,
        sub,
        coeffs,
        center,
        jnp.asarray(omega, float),
        jnp.asarray(tr["kp"], float),
        jnp.asarray(tr["kd"], float),
        jnp.asarray(tr["baumgarte"], float),
        jnp.asarray(1.0 / (fs * sub)),
        p,
    )
    if not bool(jnp.all(jnp.isfinite(q))):
        raise DynamoError("the flexpar tracking simulation diverged; lower the PD gains or add substeps")
    margins = jax.vmap(lambda q_: fp.singularity_margin(q_, p)["min"])(q)
    drift = jax.vmap(lambda q_: jnp.max(jnp.abs(fp.constraints(q_, p))))(q)
    info = {
        "engine": f"dynamo closed chain (Baumgarte {tr['baumgarte']:g} rad/s), 3/8 rule at "
        f"{1.0 / (fs * sub):.3g} s, planar L",
        "singularity_margin_min": float(margins.min()),
        "constraint_drift_max_m": float(drift.max()),
        "deflection_max_rad": np.abs(np.asarray(q[:, 5:] - q[:, :3])).max(axis=0).tolist(),
        "torque_rms": np.sqrt(np.mean(np.asarray(u) ** 2, axis=0)).tolist(),
    }
    traj = Trajectory(jnp.arange(samples + 1) / fs, q, qd, u)
    return traj, qdd, info


def run(prepared: dict, results, progress: bool = True) -> dict:
    cfg, system = prepared["config"], prepared["system"]
    params = system.check_params()
    key = jax.random.PRNGKey(cfg["seed"])
    k_rank, k_exc, k_held, k_noise, k_prior = jax.random.split(key, 5)
    t_start = time.perf_counter()

    def say(msg):
        if progress:
            print(f"[identify_flexpar {time.perf_counter() - t_start:6.1f}s] {msg}", flush=True)

    # 1. base parameters of the projected equations on consistent random motions
    q, qd, qdd = _consistent_states(params, k_rank, 200)
    Y_rand, _ = base_kind.regression_equations(system, q, qd, qdd, jnp.zeros((q.shape[0], 3)), params)
    base = base_kind.clean_base(system, Y_rand)
    say(f"{system.name}: {len(system.identification.names)} parameters, {base.rank} base parameters")

    # 2.-3. excitation, measured and held-out trajectories
    p = {k: jnp.asarray(v) for k, v in params.items()}
    coeffs, center, omega, margin = _excitation(cfg, k_exc, p)
    held_coeffs, _, _, held_margin = _excitation(cfg, k_held, p)
    traj, qdd_m, info = _measure(cfg, coeffs, center, omega, p)
    held, qdd_h, held_info = _measure(cfg, held_coeffs, center, omega, p)
    say("measured and held-out trajectories simulated")
    Y, _ = base_kind.regression_equations(system, traj.q, traj.qd, qdd_m, traj.u, params)
    Yb = np.asarray(Y)[:, base.independent]
    s = np.linalg.svd(Yb / np.linalg.norm(Yb, axis=0), compute_uv=False)
    exc = {
        "condition": float(s[0] / s[-1]),
        "optimized": False,
        "reference_singularity_margin_min": [margin, held_margin],
    }
    extra = {
        "tracking": {"measured": info, "heldout": held_info},
        "equations": "P Y pi = P B u with P = W^T (flexpar.identification_projection): "
        "3 link rows (= 0) and 3 rotor rows (= u); no constraint forces",
    }
    heldout = (held.q, held.qd, qdd_h, held.u)
    return base_kind.analyse(system, cfg, results, base, traj, heldout, exc, extra, k_noise, k_prior, say)
