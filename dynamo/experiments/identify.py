"""Experiment ``identify``: inertial parameters from simulated, noisy trajectories.

Pipeline (everything from the config's seed):
  1. Base parameters: the rank of the regressor stacked over random states (pivoted QR).
  2. Excitation: a finite Fourier series inside box bounds, whose coefficients are optimized
     with optax to minimize the condition number of the stacked base regressor.
  3. "Measured" data that does not share the estimator's assumptions: the system tracks the
     excitation under feed-forward + PD torques (``tracking.law = "pd"``) or computed torque
     (``"computed_torque"``, for an ill-conditioned M such as the continuum robot's). dynamo
     simulates it with Kutta's 3/8-rule integrator at a finer step (``substeps`` per sample),
     and the applied torques are recorded. A held-out trajectory (another, non-optimized
     Fourier series, shrunk into the same box) is made the same way.
     With ``tracking.engine = "mujoco"`` (systems with an MJCF export) an INDEPENDENT engine
     makes this data instead (no inverse crime): MuJoCo's RK4 on the exported model at the
     same finer step, the same feed-forward (dynamo's inverse dynamics of the reference) and
     PD feedback computed every MuJoCo step from MuJoCo's own state, torques held over a step.
  4. A noise sweep, run as ONE vmapped batch over noise levels × seeds: torque noise
     (relative to each joint's RMS torque) and position noise, then q̇, q̈ from the noisy
     positions by Savitzky–Golay filtering (never from the simulator). The torques are
     smoothed by the same filter. Then OLS and WLS on the base parameters.
  5. At ``physical_noise``: the physically consistent fit of the FULL parameters
     (unconstrained parametrization, optax).
Writes ``metrics.json`` (``n_params``, ``n_base_params``, ``noise_sweep`` …), the plots
``base_parameters.png``, ``error_vs_noise.png`` and ``heldout_torque.png``, and the
noise-free simulated data as ``trajectory.npz`` (T = duration × sample_rate + 1 samples,
n degrees of freedom, m inputs; the noise of step 4 is not in it):

    t                    (T,)     s, the sample times of both trajectories
    q, qd                (T, n)   the measured (excitation) trajectory
    u                    (T, m)   the torques applied along it
    heldout_q, heldout_qd, heldout_qdd   (T, n)   the held-out trajectory, q̈ from the
                                  forward dynamics under heldout_u (MuJoCo's qacc with
                                  tracking.engine = "mujoco")
    heldout_u            (T, m)

Relative errors of base parameters: over those whose true value is not zero (a zero one,
e.g. a product of inertia of a symmetric link, gets an absolute error). Besides the maximum
over all of them, ``excited_base_param_max_rel_error`` is the maximum over the base
parameters that carry at least ``noise.share_threshold`` (1 %) of some joint's RMS torque
on the held-out trajectory (``base_param_torque_share``): a parameter that moves 1e-5 of
the torque cannot be estimated to 1 % from data with 1 % torque noise.
Steps 4–5 and the outputs (:func:`analyse`) are shared with ``identify_flexpar``; the
estimators work on the identification equations ``P Y β = P B u``
(:func:`dynamo.identify.equations`; ``Y β = τ`` for an open chain).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dynamo import _identify as ident
from dynamo._core import engine
from dynamo._core.optim import minimize
from dynamo._core.validation import param_items
from dynamo import fast
from dynamo._forms import Trigonometric
from dynamo._simulate import simulate, simulation_form
from dynamo.errors import ConfigError
from dynamo.experiments._config import Field, resolve_system, validate

SCHEMA = {
    "experiment": Field(str, doc="experiment kind", choices=("identify",)),
    "name": Field(str, "", "free-form run name"),
    "system": Field(str, doc="registered system name or 'module:attribute'"),
    "seed": Field(int, 0, "PRNG seed"),
    "excitation": {
        "duration": Field(float, 10.0, "s", positive=True),
        "sample_rate": Field(float, 1000.0, "Hz", positive=True),
        "harmonics": Field(int, 5, "Fourier harmonics", positive=True),
        "base_frequency": Field(float, 0.1, "Hz (the series repeats every 1/f s)", positive=True),
        "q_low": Field(list, doc="box lower bounds of q"),
        "q_high": Field(list, doc="box upper bounds of q"),
        "amplitude": Field(float, 0.3, "initial coefficient scale", positive=True),
        "optimize_steps": Field(int, 300, "optax steps on the condition number"),
        "grid": Field(int, 200, "samples on which the condition number is evaluated", positive=True),
    },
    "tracking": {
        "kp": Field(list, doc="PD proportional gains of the data-generating loop"),
        "kd": Field(list, doc="PD derivative gains"),
        "substeps": Field(int, 4, "integration steps per sample (Kutta 3/8 rule)", positive=True),
        "engine": Field(
            str,
            "dynamo",
            "simulator of the measured data: dynamo (3/8 rule) or mujoco (RK4 on the exported MJCF)",
            choices=("dynamo", "mujoco"),
        ),
        "law": Field(
            str,
            "pd",
            "pd: τ_ff(reference) + diag(kp) e + diag(kd) ė (gains in N·m/rad, "
            "N·m·s/rad); computed_torque: τ = ID(q, q̇, q̈_ref + kp e + kd ė) at the "
            "measured state (gains in 1/s², 1/s; for ill-conditioned M, e.g. the "
            "continuum robot)",
            choices=("pd", "computed_torque"),
        ),
    },
    "noise": {
        "torque_levels": Field(list, doc="relative torque noise levels (σ / RMS torque)"),
        "position_std": Field(float, 1e-5, "position noise σ, rad or m"),
        "seeds": Field(int, 4, "noise seeds per level", positive=True),
        "filter_half_window": Field(int, 20, "Savitzky–Golay half window, samples", positive=True),
        "filter_order": Field(int, 4, "Savitzky–Golay polynomial order", positive=True),
        "physical_noise": Field(float, 0.01, "torque noise level of the physically consistent fit"),
        "per_parameter": Field(
            bool, False, "also report every base parameter's error, relative standard error and torque share"
        ),
        "share_threshold": Field(
            float,
            0.01,
            "a base parameter is 'excited' when it carries at "
            "least this fraction of some joint's RMS torque (held-out)",
        ),
    },
    "physical_fit": {
        "steps": Field(int, 3000, "optax Adam steps", positive=True),
        "learning_rate": Field(float, 0.02, "Adam step size", positive=True),
        "decay": Field(
            float,
            1.0,
            "final step size as a fraction of learning_rate (cosine decay; "
            "1 = constant, whose Adam jitter of ~learning_rate in θ limits the accuracy)",
            positive=True,
        ),
        "prior_weight": Field(float, 1e-6, "weight of the relative prior on the full params"),
        "prior_scale": Field(float, 1.3, "prior = published values × this (a deliberately wrong prior)", positive=True),
    },
    "simulation_fit": {
        "enabled": Field(bool, True, "run the positions-only simulation-error fit"),
        "windows": Field(int, 8, "trajectory windows (batched)", positive=True),
        "window_samples": Field(int, 100, "samples per window", positive=True),
        "steps": Field(int, 150, "optax Adam steps", positive=True),
        "learning_rate": Field(float, 0.02, "Adam step size", positive=True),
        "prior_weight": Field(float, 1e-4, "weight of the relative prior (same prior as physical_fit)"),
    },
}


#: What needs MuJoCo here (the subject of ``require``'s message).
_MUJOCO_RUNS = "runs with tracking.engine = 'mujoco'"


def prepare(raw: dict, path: str) -> dict:
    cfg = validate(raw, SCHEMA, path)
    system = resolve_system(cfg["system"], path)
    if system.identification is None:
        raise ConfigError(f"{path}: system {system.name!r} declares no identification parameters")
    if system.identification.projection is not None or system.sample_q is None:
        raise ConfigError(
            f"{path}: system {system.name!r} is a closed chain or has no sampler of "
            "configurations; the 'identify' kind drives open chains (flexpar: 'identify_flexpar')"
        )
    n = system.n_dof
    for key in ("q_low", "q_high"):
        v = cfg["excitation"][key]
        if len(v) != n or not all(isinstance(x, (int, float)) for x in v):
            raise ConfigError(f"{path}: 'excitation.{key}' must list {n} numbers")
    for key in ("kp", "kd"):
        v = cfg["tracking"][key]
        if len(v) != n or not all(isinstance(x, (int, float)) and x >= 0 for x in v):
            raise ConfigError(f"{path}: 'tracking.{key}' must list {n} non-negative numbers")
    levels = cfg["noise"]["torque_levels"]
    if not levels or not all(isinstance(x, (int, float)) and x >= 0 for x in levels):
        raise ConfigError(f"{path}: 'noise.torque_levels' must list non-negative numbers")
    if 2 * cfg["noise"]["filter_half_window"] + 1 <= cfg["noise"]["filter_order"]:
        raise ConfigError(f"{path}: the filter window must be longer than its order")
    if cfg["tracking"]["engine"] == "mujoco" and cfg["tracking"]["law"] != "pd":
        raise ConfigError(f"{path}: 'tracking.engine' = 'mujoco' supports only 'tracking.law' = 'pd'")
    if cfg["tracking"]["engine"] == "mujoco":
        from dynamo import _mjcf
        from dynamo.errors import DynamoError
        from dynamo.experiments._results import require

        try:
            require("mujoco", "mujoco", _MUJOCO_RUNS)
        except DynamoError as err:
            raise ConfigError(f"{path}: {err}") from None
        try:
            model = _mjcf.rigid_body_model_of(system)
        except DynamoError as err:
            raise ConfigError(f"{path}: 'tracking.engine' = 'mujoco' needs an MJCF export: {err}") from None
        joints = [b["joint"]["name"] for b in model["bodies"] if b.get("joint")]
        if model.get("equalities") or tuple(joints) != tuple(system.q_names):
            raise ConfigError(
                f"{path}: 'tracking.engine' = 'mujoco' needs an MJCF export with one joint per "
                f"coordinate and no constraints; {system.name!r} exports {len(joints)} joints "
                f"({', '.join(joints)}) and {len(model.get('equalities') or ())} equality constraint(s) "
                "(a closed linkage)"
            )
    return {"config": cfg, "system": system}


# ---------------------------------------------------------------------------------------
def _excitation(system, cfg, key, base, params):
    """Fourier coefficients: random start, then optax on log cond(Y_base) + box penalty."""
    import optax

    ex = cfg["excitation"]
    n, K = system.n_dof, ex["harmonics"]
    lo, hi = jnp.asarray(ex["q_low"], float), jnp.asarray(ex["q_high"], float)
    q_mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    omega = 2 * jnp.pi * ex["base_frequency"]
    t_grid = jnp.linspace(0.0, 1.0 / ex["base_frequency"], ex["grid"], endpoint=False)
    coeffs0 = ex["amplitude"] * jax.random.normal(key, (2, n, K)) * (half[None, :, None] * omega)
    idx = jnp.asarray(base.independent)

    def log_cond(coeffs):
        q, qd, qdd = ident.fourier_trajectory(coeffs, q_mid, omega, t_grid)
        Y = ident.stacked_regressor(system, q, qd, qdd, params)[:, idx]
        Y = Y / jnp.linalg.norm(Y, axis=0)
        s = jnp.linalg.svd(Y, compute_uv=False)
        over = jnp.maximum(jnp.abs(q - q_mid) - half, 0.0) / half
        return jnp.log(s[0] / s[-1]) + 1e4 * jnp.sum(over**2)

    opt = optax.adam(0.02)

    def cond(coeffs):  # the rank step's compiled regressor when grid == 200 (the default)
        q, qd, qdd = ident.fourier_trajectory(coeffs, q_mid, omega, t_grid)
        Y = np.asarray(_regressor(system, q, qd, qdd, params))[:, base.independent]
        s = np.linalg.svd(Y / np.linalg.norm(Y, axis=0), compute_uv=False)
        return s[0] / s[-1]

    run = jax.jit(lambda coeffs: minimize(log_cond, coeffs, opt, ex["optimize_steps"]))

    # Shrink the random start until it is inside the box, so both ends are feasible.
    coeffs0 = _into_box(coeffs0, q_mid, half, omega, t_grid)
    before = float(cond(coeffs0))
    coeffs, hist = run(coeffs0) if ex["optimize_steps"] > 0 else (coeffs0, jnp.zeros(0))
    q, _, _ = ident.fourier_trajectory(coeffs, q_mid, omega, t_grid)
    inside = bool(jnp.all(jnp.abs(q - q_mid) <= half * (1 + 1e-3)))
    after = float(cond(coeffs))
    return (
        coeffs,
        q_mid,
        omega,
        {"condition_before": before, "condition_after": after, "inside_bounds": inside, "history": np.asarray(hist)},
    )


def _into_box(coeffs, q_mid, half, omega, t_grid):
    """Coefficients scaled by 0.7^k (smallest k ≤ 20) so that q stays in the box on ``t_grid``."""
    for _ in range(20):
        q, _, _ = ident.fourier_trajectory(coeffs, q_mid, omega, t_grid)
        if bool(jnp.all(jnp.abs(q - q_mid) <= half)):
            break
        coeffs = 0.7 * coeffs
    return coeffs


def _heldout_coefficients(cfg, key, coeffs, q_mid, omega):
    """A random, non-optimized Fourier series of the same scale, shrunk into the box."""
    ex = cfg["excitation"]
    half = 0.5 * (jnp.asarray(ex["q_high"], float) - jnp.asarray(ex["q_low"], float))
    t_grid = jnp.linspace(0.0, 1.0 / ex["base_frequency"], 4 * ex["grid"], endpoint=False)
    held = 0.5 * jax.random.normal(key, coeffs.shape) * jnp.std(coeffs)
    return _into_box(held, q_mid, half, omega, t_grid)


def _param_items(params):
    return param_items(params)


def _form(system, cheap: bool):
    """The form ``simulate`` picks (the trigonometric one where it applies: the PHANToM's
    compiles ~10x faster than the engine's). ``cheap``: only where its plan is small (not
    the C-arm's 378 terms, whose bias compiles slower than the engine's) — for programs
    run once along a trajectory, where compile time dominates."""
    return simulation_form(system, "auto", traced=cheap)


def _tau_function(system, param_items, cheap: bool = False):
    """One-state inverse dynamics at the plant's parameters (:func:`_form`)."""
    return fast.inverse_dynamics_function(system, dict(param_items), form=_form(system, cheap))


@functools.lru_cache(maxsize=None)
def _tracking_policy(system, computed_torque, param_items):
    """``policy(t, x, (coeffs, q_mid, omega, kp, kd))`` of the data-generating loop at the
    plant's parameters ``param_items``.

    One function object per (system, law, parameters), so the measured and the held-out
    rollouts share one compiled scan (everything that differs travels in the policy
    parameters).
    """
    n = system.n_dof
    tau = _tau_function(system, param_items)

    def policy(t, x, pp):
        coeffs, q_mid, omega, kp, kd = pp
        qd_, vd_, ad_ = ident.fourier_trajectory(coeffs, q_mid, omega, jnp.reshape(t, (1,)))
        q, v = x[:n], x[n:]
        if computed_torque:
            a = ad_[0] + kp * (qd_[0] - q) + kd * (vd_[0] - v)
            return tau(q, v, a)
        return tau(qd_[0], vd_[0], ad_[0]) + kp * (qd_[0] - q) + kd * (vd_[0] - v)

    return policy


def _measure(system, cfg, coeffs, q_mid, omega, params):
    """Closed-loop tracking of the Fourier trajectory, 3/8-rule at a finer step
    (``tracking.law``: feed-forward + PD, or computed torque)."""
    ex, tr = cfg["excitation"], cfg["tracking"]
    kp, kd = jnp.asarray(tr["kp"], float), jnp.asarray(tr["kd"], float)
    fs, sub = ex["sample_rate"], tr["substeps"]
    samples = int(round(ex["duration"] * fs))
    policy = _tracking_policy(system, tr["law"] == "computed_torque", _param_items(params))
    q0, v0, _ = ident.fourier_trajectory(coeffs, q_mid, omega, jnp.zeros(1))
    return simulate(
        system,
        q0[0],
        v0[0],
        dt=1.0 / (fs * sub),
        steps=samples * sub,
        save_every=sub,
        params=params,
        policy=policy,
        method="rk38",
        policy_params=(coeffs, q_mid, jnp.asarray(omega, float), kp, kd),
    )


def _feedforward(system, q, qd, qdd, params):
    """Inverse dynamics along a reference ``(T, n)``, in batches (bounded memory for long T)."""
    return _feedforward_fn(system, _param_items(params))(q, qd, qdd)


@functools.lru_cache(maxsize=None)
def _feedforward_fn(system, param_items):
    tau = _tau_function(system, param_items, cheap=True)
    return jax.jit(lambda a, b, c: jax.lax.map(lambda r: tau(*r), (a, b, c), batch_size=2048))


def _measure_mujoco(system, cfg, coeffs, q_mid, omega, params):
    """The same closed loop as :func:`_measure`, simulated by MuJoCo (an independent engine).

    MuJoCo's RK4 on the exported MJCF at ``dt / substeps``; every MuJoCo step applies
    (``qfrc_applied``, held over the step) the feed-forward ``τ_ff(t)`` — dynamo's inverse
    dynamics of the Fourier reference, precomputed at the step times — plus PD feedback
    from MuJoCo's own state. Joint-limit constraints are switched off (dynamo's model has
    none; whether the trajectory stays inside the limits is reported). Returns the
    :class:`~dynamo._simulate.Trajectory` sampled every ``substeps`` steps (``u`` = the
    applied torque at the sample: the mean of the two held values that meet there, at
    t = 0 extrapolated from the first two), MuJoCo's ``qacc`` at the samples under that
    torque ``(T, n)`` and a dict of diagnostics.
    """
    from dynamo import _mjcf
    from dynamo._simulate import Trajectory
    from dynamo.errors import DynamoError
    from dynamo.experiments._results import require

    mujoco = require("mujoco", "mujoco", _MUJOCO_RUNS)

    ex, tr = cfg["excitation"], cfg["tracking"]
    n = system.n_dof
    kp, kd = np.asarray(tr["kp"], float), np.asarray(tr["kd"], float)
    fs, sub = ex["sample_rate"], tr["substeps"]
    samples = int(round(ex["duration"] * fs))
    h = 1.0 / (fs * sub)
    m = _mjcf.mujoco_model(system, params)
    joints = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt))
    if m.nq != n or m.nv != n or joints != system.q_names:
        raise DynamoError(f"MuJoCo model joints {joints} do not match {system.name}'s q {system.q_names}")
    limits = np.asarray(m.jnt_range).copy() if bool(np.all(m.jnt_limited)) else None
    m.opt.timestep = h
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
    d = mujoco.MjData(m)

    t_fine = jnp.arange(samples * sub + 1) * h
    ref_q, ref_v, ref_a = ident.fourier_trajectory(coeffs, q_mid, omega, t_fine)
    ff = _feedforward(system, ref_q, ref_v, ref_a, params)
    ref_q, ref_v, ff = (np.asarray(x, float) for x in (ref_q, ref_v, ff))

    # Gravity direction and joint order must be dynamo's: M and the bias at the start state.
    d.qpos[:], d.qvel[:] = ref_q[0], ref_v[0]
    mujoco.mj_forward(m, d)
    M_mj = np.zeros((n, n))
    mujoco.mj_fullM(m, d, M_mj)
    q0, v0 = jnp.asarray(ref_q[0]), jnp.asarray(ref_v[0])
    M_dy, b_dy = (np.asarray(x) for x in _engine_mass_and_bias(system, q0, v0, params))
    if (
        np.abs(M_mj - M_dy).max() > 1e-9 * np.abs(M_dy).max()
        or np.abs(d.qfrc_bias - b_dy).max() > 1e-9 * np.abs(b_dy).max()
    ):
        raise DynamoError(f"MuJoCo model of {system.name} disagrees with dynamo's M or bias (gravity, joint order?)")

    q = np.zeros((samples + 1, n))
    qd, u, qacc = np.zeros_like(q), np.zeros_like(q), np.zeros_like(q)
    tau_prev, tau_first = None, []
    for j in range(samples * sub + 1):
        tau = ff[j] + kp * (ref_q[j] - d.qpos) + kd * (ref_v[j] - d.qvel)
        if j % sub == 0:
            # The torque is a staircase (held over each step): its value at t_k is taken as
            # the mean of the two steps that meet there (centred on t_k, error O(h²));
            # the step's own value would lag the state by h/2. qacc is MuJoCo's under it.
            k = j // sub
            u[k] = tau if tau_prev is None else 0.5 * (tau_prev + tau)
            d.qfrc_applied[:] = u[k]
            mujoco.mj_forward(m, d)
            q[k], qd[k], qacc[k] = d.qpos, d.qvel, d.qacc
            if k == samples:
                break
        d.qfrc_applied[:] = tau
        mujoco.mj_step(m, d)
        tau_prev = tau
        if j < 2:
            tau_first.append(tau)
    # t_0 has no step before it: extrapolate the held values linearly to the same centring.
    u[0] = 1.5 * tau_first[0] - 0.5 * tau_first[1]
    d.qpos[:], d.qvel[:], d.qfrc_applied[:] = q[0], qd[0], u[0]
    mujoco.mj_forward(m, d)
    qacc[0] = d.qacc
    if not np.all(np.isfinite(q)):
        raise DynamoError("the MuJoCo tracking simulation diverged; lower the PD gains or add substeps")
    info = {
        "engine": f"mujoco {mujoco.__version__}, RK4 at {h:.6g} s, torques held over each step "
        "(recorded: mean of the two steps meeting at the sample)",
        "tracking_error_max": np.abs(q - ref_q[::sub]).max(axis=0).tolist(),
        "within_joint_limits": None if limits is None else bool(np.all((q >= limits[:, 0]) & (q <= limits[:, 1]))),
    }
    dtype = jnp.result_type(float)
    traj = Trajectory(jnp.arange(samples + 1) / fs, *(jnp.asarray(x, dtype) for x in (q, qd, u)))
    return traj, jnp.asarray(qacc, dtype), info


def _accelerations(system, q, qd, u, params):
    """Forward dynamics along a trajectory ``(T, n)``, in the form ``simulate`` picks."""
    form = _form(system, cheap=True)
    if isinstance(form, Trigonometric):
        return fast.forward_dynamics(system, q, qd, u, params, form=form)
    return _engine_accelerations(system, q, qd, u, params)


@functools.partial(jax.jit, static_argnums=0)
def _engine_mass_and_bias(system, q, qd, params):
    """The engine's ``(M (n, n), bias (n,))`` at one state (compiled: the C-arm's eager
    Hessian dispatches op by op, ~11 s against ~3 s to compile)."""
    return (engine.mass_matrix(system.lagrangian, q, qd, params), engine.bias(system.lagrangian, q, qd, params))


@functools.partial(jax.jit, static_argnums=0)
def _engine_accelerations(system, q, qd, u, params):
    """The engine's forward dynamics along a trajectory (compiled: eager vmap is slow)."""
    return jax.vmap(
        lambda a, b, c: engine.forward_dynamics(system.lagrangian, a, b, c, params, system.force, system.input_map)
    )(q, qd, u)


# The parameters enter these compiled programs as static (name, value) pairs, not as
# arguments: concrete parameters let the regressor take its trigonometric form with the
# coefficients' affine map computed once (dynamo.identify.regressor), ~10x cheaper to
# compile than the engine's Hessian. They are the plant's, fixed for a whole run.


def _regressor(system, q, qd, qdd, params):
    """:func:`dynamo.identify.stacked_regressor`, compiled once per system, parameters and shape."""
    return _regressor_jit(system, _param_items(params), q, qd, qdd)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _regressor_jit(system, param_items, q, qd, qdd):
    return ident.stacked_regressor(system, q, qd, qdd, dict(param_items))


def regression_equations(system, q, qd, qdd, u, params):
    """:func:`dynamo.identify.stacked_equations`, compiled once per system, parameters and shape."""
    return _equations_jit(system, _param_items(params), q, qd, qdd, u)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _equations_jit(system, param_items, q, qd, qdd, u):
    return ident.stacked_equations(system, q, qd, qdd, u, dict(param_items))


def _row_scale(rhs_rows, terms):
    """Per equation row ``(k,)``: the RMS of its measured right side, or — for rows whose
    right side is zero (a closed chain's link rows) — the RMS of its largest term."""
    rms = jnp.sqrt(jnp.mean(rhs_rows**2, axis=0))
    return jnp.where(rms > 0, rms, jnp.max(terms, axis=-1))


def _sweep(system, half_window, order, q, u, heldout, levels, keys, position_std, dt, params, idx, beta_true):
    return _sweep_jit(
        system, half_window, order, _param_items(params), q, u, heldout, levels, keys, position_std, dt, idx, beta_true
    )


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _sweep_jit(system, half_window, order, param_items, q, u, heldout, levels, keys, position_std, dt, idx, beta_true):
    """OLS and WLS base-parameter estimates for every (level, key): one vmapped batch.

    On the identification equations ``P Y β = P B u`` (:func:`dynamo.identify.equations`;
    ``Y β = u`` for systems without a projection), ``k`` rows per sample. Also the torque
    share of every base parameter on the held-out trajectory ``(r,)``:
    ``max_j RMS_t(Y_jk β_k) / scale_j`` over rows j (see :func:`_row_scale`; for
    an open chain, scale_j is the RMS torque of joint j): how much of some joint's torque
    the parameter carries. A parameter with a share far below the noise level cannot be
    estimated to a small relative error from any amount of such data. The held-out error
    is over the rows with a measured (nonzero) right side."""
    params = dict(param_items)
    r = beta_true.shape[0]
    Y_true_h, tau_h = ident.stacked_equations(system, *heldout, params)
    Y_true_h = Y_true_h[:, idx]
    k = Y_true_h.shape[0] // heldout[0].shape[0]
    part = jnp.sqrt(jnp.mean((Y_true_h * beta_true).reshape(-1, k, r) ** 2, axis=0))  # (k, r)
    scale = _row_scale(tau_h.reshape(-1, k), part)
    share = jnp.max(part / scale[:, None], axis=0)
    measured_rows = jnp.tile(jnp.sqrt(jnp.mean(tau_h.reshape(-1, k) ** 2, axis=0)) > 0, tau_h.shape[0] // k)
    rms = jnp.sqrt(jnp.mean(u**2, axis=0))  # per-input RMS torque

    def one(level, key):
        kq, ku = jax.random.split(key)
        q_meas = q + position_std * jax.random.normal(kq, q.shape, q.dtype)
        u_meas = u + level * rms * jax.random.normal(ku, u.shape, u.dtype)
        qf, qdf, qddf, (a, b) = ident.savgol_derivatives(q_meas, dt, half_window, order)
        uf = ident.savgol_derivatives(u_meas, dt, half_window, order)[0]
        Y, tau = ident.stacked_equations(system, qf, qdf, qddf, uf, params)
        Y = Y[:, idx]
        ols = ident.least_squares(Y, tau)
        # WLS: per-row noise variance from the OLS residuals
        res = (Y @ ols.estimate - tau).reshape(-1, k)
        w = jnp.tile(1.0 / jnp.var(res, axis=0), res.shape[0])
        wls = ident.least_squares(Y, tau, w)
        pred = Y_true_h @ wls.estimate
        err = jnp.where(measured_rows, pred - tau_h, 0.0)
        return (
            ols.estimate,
            ols.standard_error,
            wls.estimate,
            wls.standard_error,
            jnp.sqrt(jnp.sum(err**2) / jnp.sum(tau_h**2)),
            pred,
        )

    return jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(levels, keys), share


def clean_base(system, Y_rand):
    """Base parameters of a regressor stacked over random states (zero-column cleanup)."""
    # A parameter that cannot enter τ may still get a column of rounding residue (carm: ~1e-32
    # through cos(π/2) of a DH twist); base_parameters scales columns to unit norm, which
    # would make such noise "independent". Columns below 1e-10 of the largest are zeros.
    Y_rand = np.asarray(Y_rand)
    norms = np.linalg.norm(Y_rand, axis=0)
    Y_rand = np.where(norms <= 1e-10 * norms.max(), 0.0, Y_rand)
    return ident.base_parameters(Y_rand, system.identification.names)


def run(prepared: dict, results, progress: bool = True) -> dict:
    cfg, system = prepared["config"], prepared["system"]
    spec = system.identification
    params = system.check_params()
    key = jax.random.PRNGKey(cfg["seed"])
    k_rank, k_exc, k_held, k_noise, k_prior = jax.random.split(key, 5)
    n, p = system.n_dof, len(spec.names)
    import time

    t_start = time.perf_counter()

    def say(msg):
        if progress:
            print(f"[identify {time.perf_counter() - t_start:6.1f}s] {msg}", flush=True)

    # 1. base parameters from random states
    qs = system.sample_q(k_rank, (200,))
    qds = jax.random.normal(jax.random.fold_in(k_rank, 1), (200, n))
    qdds = jax.random.normal(jax.random.fold_in(k_rank, 2), (200, n))
    base = clean_base(system, _regressor(system, qs, qds, qdds, params))
    say(f"{system.name}: {p} parameters, {base.rank} base parameters")

    # 2. excitation
    coeffs, q_mid, omega, exc = _excitation(system, cfg, k_exc, base, params)
    say(f"excitation: cond {exc['condition_before']:.3g} -> {exc['condition_after']:.3g}")

    # 3. measured and held-out trajectories (3/8 rule at a finer step, or MuJoCo)
    held_coeffs = _heldout_coefficients(cfg, k_held, coeffs, q_mid, omega)
    tracking = None
    if cfg["tracking"]["engine"] == "mujoco":
        traj, _, info = _measure_mujoco(system, cfg, coeffs, q_mid, omega, params)
        held, qdd_h, held_info = _measure_mujoco(system, cfg, held_coeffs, q_mid, omega, params)
        tracking = {"measured": info, "heldout": held_info}
    else:
        traj = _measure(system, cfg, coeffs, q_mid, omega, params)
        held = _measure(system, cfg, held_coeffs, q_mid, omega, params)
        qdd_h = _accelerations(system, held.q, held.qd, held.u, params)
    heldout = (held.q, held.qd, qdd_h, held.u)
    say("measured and held-out trajectories simulated")
    extra = {} if tracking is None else {"tracking": tracking}
    return analyse(system, cfg, results, base, traj, heldout, exc, extra, k_noise, k_prior, say)


def analyse(system, cfg, results, base, traj, heldout, exc, extra, k_noise, k_prior, say) -> dict:
    """Steps 4–5 and the outputs, shared with other identification kinds (``identify_flexpar``).

    ``traj``: the measured :class:`~dynamo._simulate.Trajectory` (noise-free; the sweep adds
    the noise); ``heldout = (q, q̇, q̈, u)`` of the held-out trajectory; ``exc``: excitation
    diagnostics; ``extra``: more entries for ``metrics.json``.
    """
    spec = system.identification
    params = system.check_params()
    p = len(spec.names)
    idx = jnp.asarray(base.independent)
    beta_true = base.project(np.asarray(spec.from_params(params)))
    # 4. noise sweep, one vmapped batch
    nz = cfg["noise"]
    levels = jnp.asarray(nz["torque_levels"], float)
    keys = jax.random.split(k_noise, nz["seeds"])
    dt = 1.0 / cfg["excitation"]["sample_rate"]
    (ols, ols_se, wls, wls_se, held_rmse, pred), share = _sweep(
        system,
        nz["filter_half_window"],
        nz["filter_order"],
        traj.q,
        traj.u,
        heldout,
        levels,
        keys,
        jnp.asarray(nz["position_std"]),
        jnp.asarray(dt),
        params,
        idx,
        jnp.asarray(beta_true),
    )
    share = np.asarray(share)
    zero = _zero_base(beta_true)
    ols_err, wls_err = _rel_error(ols, beta_true), _rel_error(wls, beta_true)  # (levels, seeds, r)
    wls_abs = np.abs(np.asarray(wls) - beta_true)
    excited = ~zero & (share >= nz["share_threshold"])
    sweep = []
    for i, level in enumerate(np.asarray(levels)):
        entry = {
            "torque_noise": float(level),
            "base_param_max_rel_error": float(np.nanmax(wls_err[i], -1).mean()),
            "base_param_max_rel_error_worst_seed": float(np.nanmax(wls_err[i])),
            "ols_base_param_max_rel_error": float(np.nanmax(ols_err[i], -1).mean()),
            "heldout_torque_rel_rmse": float(np.asarray(held_rmse[i]).mean()),
            "excited_base_param_max_rel_error": float(wls_err[i][:, excited].max(-1).mean()) if excited.any() else None,
        }
        if zero.any():
            entry["zero_base_param_max_abs_error"] = float(wls_abs[i][:, zero].max(-1).mean())
        sweep.append(entry)

    say("noise sweep done")
    # 5. physically consistent fit of the full parameters at one noise level
    phys = None
    if spec.physical is not None:
        phys = _physical_fit(system, cfg, traj, params, base, beta_true, k_prior, dt, excited)

    sim_fit = None
    if spec.physical is not None and cfg.get("simulation_fit", {}).get("enabled", False):
        sim_fit = _simulation_fit(system, cfg, traj, params, base, beta_true, k_prior, dt)
        say("simulation-error fit done")

    metrics = {
        "system": system.name,
        "n_params": p,
        "n_base_params": base.rank,
        "param_names": list(spec.names),
        "base_parameters": list(base.combinations()),
        "unidentifiable_params": list(base.unidentifiable),
        "base_param_true": beta_true.tolist(),
        # a base parameter whose true value is zero (up to rounding: a symmetric link's
        # product of inertia, a centred COM) has no relative error; the relative errors
        # are over the others, these get an absolute one (zero_base_param_max_abs_error)
        "zero_base_params": [c for c, z in zip(base.combinations(), zero) if z],
        # excited_base_param_max_rel_error (noise_sweep) is over the nonzero base parameters
        # that carry at least share_threshold of some joint's RMS torque on the held-out run
        "base_param_torque_share": share.tolist(),
        "share_threshold": nz["share_threshold"],
        "n_excited_base_params": int(excited.sum()),
        "rank_tolerance": base.tolerance,
        "excitation": {k: v for k, v in exc.items() if k != "history"},
        "samples": int(traj.q.shape[0]),
        "position_noise_std": nz["position_std"],
        "estimator_of_noise_sweep": "WLS (per-row variances from OLS residuals); OLS also reported",
        "noise_sweep": sweep,
        "physically_consistent_fit": phys,
        "simulation_error_fit": sim_fit,
    }
    metrics.update(extra)
    if nz["per_parameter"]:
        metrics["base_param_detail"] = _per_parameter(base, beta_true, share, levels, wls, wls_se, wls_err)
    _plots(results, system, base, beta_true, wls, levels, wls_err, heldout, pred, sweep)
    results.write_npz(
        "trajectory.npz",
        t=traj.t,
        q=traj.q,
        qd=traj.qd,
        u=traj.u,
        heldout_q=heldout[0],
        heldout_qd=heldout[1],
        heldout_qdd=heldout[2],
        heldout_u=heldout[3],
    )
    results.write_json("metrics.json", metrics)
    return metrics


def _zero_base(beta_true):
    """Base parameters whose true value is zero up to rounding (``(r,)`` bool)."""
    beta_true = np.asarray(beta_true)
    return np.abs(beta_true) <= 1e-12 * np.abs(beta_true).max()


def _rel_error(est, beta_true):
    """``|β̂ − β| / |β|`` (``(..., r)``), NaN where β is zero (see :func:`_zero_base`)."""
    zero = _zero_base(beta_true)
    err = np.abs(np.asarray(est) - beta_true) / np.where(zero, 1.0, np.abs(beta_true))
    return np.where(zero, np.nan, err)


def _per_parameter(base, beta_true, share, levels, wls, wls_se, wls_err):
    """Per base parameter: true value, torque share on the held-out trajectory (see
    :func:`_sweep`), and per noise level the WLS relative error and relative standard
    error (means over seeds; ``None`` where the true value is zero)."""
    zero = _zero_base(beta_true)
    out = []
    for k, combination in enumerate(base.combinations()):
        rel_se = np.asarray(wls_se)[:, :, k].mean(-1) / np.abs(beta_true[k])
        out.append(
            {
                "combination": combination,
                "true": float(beta_true[k]),
                "torque_share": float(share[k]),
                "rel_error": None if zero[k] else wls_err[:, :, k].mean(-1).tolist(),
                "rel_standard_error": None if zero[k] else rel_se.tolist(),
                "abs_error": np.abs(np.asarray(wls)[:, :, k] - beta_true[k]).mean(-1).tolist(),
            }
        )
    return {"torque_levels": np.asarray(levels).tolist(), "estimator": "WLS", "parameters": out}


def _physical_fit(system, cfg, traj, params, base, beta_true, key, dt, excited):
    spec = system.identification
    nz, pf = cfg["noise"], cfg["physical_fit"]
    rms = jnp.sqrt(jnp.mean(traj.u**2, axis=0))
    kq, ku = jax.random.split(key)
    q_meas = traj.q + nz["position_std"] * jax.random.normal(kq, traj.q.shape)
    u_meas = traj.u + nz["physical_noise"] * rms * jax.random.normal(ku, traj.u.shape)
    h, o = nz["filter_half_window"], nz["filter_order"]
    qf, qdf, qddf, _ = ident.savgol_derivatives(q_meas, dt, h, o)
    uf = ident.savgol_derivatives(u_meas, dt, h, o)[0]
    Y, tau = regression_equations(system, qf, qdf, qddf, uf, params)
    prior = spec.from_params(params) * pf["prior_scale"]
    # weights: 1 / (row scale)² per equation row — the RMS torque of each joint for an open
    # chain (the noise-free torque; the noise is relative to it), for rows with a zero
    # right side the RMS of their largest term at the prior
    k = Y.shape[0] // qf.shape[0]
    tau_true = jax.vmap(lambda a, b: ident.projected_input(system, a, b, params))(traj.q, traj.u).reshape(-1)
    terms = jnp.sqrt(jnp.mean((Y * prior).reshape(-1, k, Y.shape[1]) ** 2, axis=0))
    w = jnp.tile(1.0 / _row_scale(tau_true.reshape(-1, k), terms) ** 2, qf.shape[0])
    theta0 = spec.physical_inverse(spec.to_params(prior, params))
    import optax

    lr = (
        pf["learning_rate"]
        if pf["decay"] == 1.0
        else optax.cosine_decay_schedule(pf["learning_rate"], pf["steps"], alpha=pf["decay"])
    )
    fit = jax.jit(
        lambda th: ident.physically_consistent_fit(
            Y,
            tau,
            lambda t: spec.physical(t, params),
            th,
            prior=prior,
            prior_weight=pf["prior_weight"],
            weights=w,
            steps=pf["steps"],
            learning_rate=lr,
        )
    )
    theta, pi, hist = fit(theta0)
    pi = np.asarray(pi)
    beta = base.project(pi)
    rel = _rel_error(beta, beta_true)
    return {
        "torque_noise": nz["physical_noise"],
        "prior": f"published values x {pf['prior_scale']}",
        "steps": pf["steps"],
        "learning_rate": pf["learning_rate"],
        "decay": pf["decay"],
        "base_param_max_rel_error": float(np.nanmax(rel)),
        "excited_base_param_max_rel_error": float(rel[excited].max()) if excited.any() else None,
        "objective_first_last": [float(hist[0]), float(hist[-1])],
        "full_params": dict(zip(spec.names, pi.tolist())),
        "masses_positive": bool(
            all(pi[i] > 0 for i, k in enumerate(spec.names) if k.startswith("m") and "*" not in k)
        ),  # not "m3*COM3x"
        "note": spec.note,
    }


def _simulation_fit(system, cfg, traj, params, base, beta_true, key, dt):
    """Positions-only fit through differentiable RK4 rollouts, batched over windows."""
    spec = system.identification
    nz, sf, pf = cfg["noise"], cfg["simulation_fit"], cfg["physical_fit"]
    rms = jnp.sqrt(jnp.mean(traj.u**2, axis=0))
    kq, ku = jax.random.split(jax.random.fold_in(key, 7))
    q_meas = traj.q + nz["position_std"] * jax.random.normal(kq, traj.q.shape)
    u_meas = traj.u + nz["physical_noise"] * rms * jax.random.normal(ku, traj.u.shape)
    h, o = nz["filter_half_window"], nz["filter_order"]
    _, qd_f, _, (a, _) = ident.savgol_derivatives(q_meas, dt, h, o)
    W, T = sf["windows"], sf["window_samples"]
    usable = q_meas.shape[0] - 2 * h - T
    if usable <= 0:
        raise ConfigError("simulation_fit windows do not fit in the excitation; shorten window_samples")
    starts = a + (jnp.arange(W) * usable) // max(W - 1, 1)
    idx = starts[:, None] + jnp.arange(T)[None, :]
    qw, uw, v0 = q_meas[idx], u_meas[idx], qd_f[starts - a]
    prior = spec.from_params(params) * pf["prior_scale"]
    theta0 = spec.physical_inverse(spec.to_params(prior, params))

    def to_params(theta):
        pi = spec.physical(theta, params)
        return spec.to_params(pi, params), pi

    fit = jax.jit(
        lambda th, v: ident.simulation_error_fit(
            system,
            qw,
            uw,
            v,
            dt,
            to_params,
            th,
            steps=sf["steps"],
            learning_rate=sf["learning_rate"],
            prior_params=prior,
            prior_weight=sf["prior_weight"],
        )
    )
    theta, _, hist = fit(theta0, v0)
    beta0 = base.project(np.asarray(spec.physical(theta0, params)))
    beta = base.project(np.asarray(spec.physical(theta, params)))
    err = lambda b: float(np.nanmax(_rel_error(b, beta_true)))  # noqa: E731
    return {
        "torque_noise": nz["physical_noise"],
        "position_noise_std": nz["position_std"],
        "windows": W,
        "window_samples": T,
        "measurements": "positions only (velocities of the window starts are fitted)",
        "base_param_max_rel_error_start": err(beta0),
        "base_param_max_rel_error": err(beta),
        "loss_first_last": [float(hist[0]), float(hist[-1])],
    }


def _plots(results, system, base, beta_true, wls, levels, wls_err, heldout, pred, sweep):
    from dynamo.experiments._results import pyplot

    plt = pyplot()

    i1 = int(np.argmin(np.abs(np.asarray(levels) - 0.01)))
    est = np.asarray(wls[i1])  # (seeds, r)
    r = base.rank
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * r + 2), 3.5))
    x = np.arange(r)
    ax.bar(x - 0.2, np.ones(r), 0.4, label="true", color="0.7")
    ratio = 1.0 + (est - beta_true) / np.where(_zero_base(beta_true), 1.0, beta_true)  # zero β: 1 + abs. error
    ax.errorbar(x + 0.2, ratio.mean(0), yerr=ratio.std(0), fmt="o", label="identified (WLS)")
    ax.set_xticks(x, [f"β{k}" for k in range(r)])
    ax.set_ylabel("identified / true (β = 0: 1 + error)")
    ax.set_title(f"{system.name}: base parameters at torque noise {float(levels[i1]):g}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    results.savefig("base_parameters.png", fig)

    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    lv = [s["torque_noise"] for s in sweep]
    ax.plot(lv, [s["base_param_max_rel_error"] for s in sweep], "o-", label="max rel. error of β (WLS)")
    ax.plot(lv, [s["heldout_torque_rel_rmse"] for s in sweep], "s-", label="held-out torque rel. RMSE")
    ax.set_xlabel("relative torque noise")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title(f"{system.name}: identification error vs noise")
    fig.tight_layout()
    results.savefig("error_vs_noise.png", fig)

    # the rows with a measured right side (all joints of an open chain)
    spec = system.identification
    tau_h = np.asarray(
        jax.vmap(lambda a, b: ident.projected_input(system, a, b, system.check_params()))(heldout[0], heldout[3])
    )
    rows = [j for j in range(tau_h.shape[1]) if np.any(tau_h[:, j] != 0)]
    predicted = np.asarray(pred[i1, 0]).reshape(tau_h.shape)
    t = np.arange(tau_h.shape[0]) / 1.0
    fig, axes = plt.subplots(len(rows), 1, figsize=(7, 1.6 * len(rows) + 0.8), sharex=True)
    label = (lambda j: f"(Pu){j + 1}") if spec.projection is not None else (lambda j: f"τ{j + 1}")  # noqa: E731
    for j, axj in zip(rows, np.atleast_1d(axes)):
        axj.plot(t, tau_h[:, j], lw=1, label="true torque")
        axj.plot(t, predicted[:, j], lw=1, ls="--", label="predicted (identified)")
        axj.set_ylabel(label(j))
    np.atleast_1d(axes)[0].legend(fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("sample")
    fig.suptitle(f"{system.name}: held-out trajectory")
    fig.tight_layout()
    results.savefig("heldout_torque.png", fig)
