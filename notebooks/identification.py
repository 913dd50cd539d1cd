# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Identifying the PHANToM's inertial parameters from a trajectory
#
# `dynamo.identify` step by step on the PHANToM 1.5 (17 segment masses and inertias; the
# lengths and g are known):
#
# 1. the exact regressor Y = ∂τ/∂π by autodiff (τ is linear in π, so τ = Y π exactly);
# 2. base parameters: how many combinations of the 17 the torques can reveal;
# 3. an exciting Fourier trajectory, its condition number lowered by optax;
# 4. "measured" data: a feed-forward + PD tracking loop simulated with a different
#    integrator (3/8 rule) at a 4× finer step, position noise, torque noise; q̇ and q̈ from
#    Savitzky–Golay filtering of the noisy positions (never from the simulator);
# 5. weighted least squares with standard errors, a physically consistent fit of all 17
#    parameters, and the torque prediction on a held-out trajectory.
#
# This is a shortened version (4 s of data instead of 10 s, one noise level) of
# `dynamo run configs/identify_phantom.toml`, which also sweeps the noise level and does
# the same for every other system.

# %%
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import optax

import dynamo
from dynamo import identify, systems

phantom = systems.load("phantom")
spec = phantom.identification
params = phantom.check_params()
pi_true = np.asarray(identify.true_pi(phantom))
print(len(spec.names), "parameters:", ", ".join(spec.names))

# %% [markdown]
# ## 1. The regressor is exact
# Compare Y π with dynamo's inverse dynamics at random states, for a random π (not the
# published one).

# %%
keys = jax.random.split(jax.random.PRNGKey(0), 4)
q = phantom.sample_q(keys[0], (200,))
qd = jax.random.normal(keys[1], (200, 3))
qdd = jax.random.normal(keys[2], (200, 3))
Y = np.asarray(identify.stacked_regressor(phantom, q, qd, qdd))  # (600, 17)
pi = pi_true * np.asarray(jax.random.uniform(keys[3], (17,), minval=0.5, maxval=2.0))
tau = phantom.inverse_dynamics(q, qd, qdd, params=spec.to_params(jnp.asarray(pi), params))  # (200, 3)
print("max |Y π − τ| / max |τ| =", float(np.max(np.abs(Y @ pi - np.asarray(tau).ravel())) / np.max(np.abs(tau))))

# %% [markdown]
# ## 2. Base parameters
# Pivoted QR of the column-scaled regressor. The singular values drop by more than ten
# orders of magnitude after the 8th: the torques reveal 8 combinations of the 17.

# %%
base = identify.base_parameters(Y, spec.names)
print("rank", base.rank)
for c in base.combinations(3):
    print("  ", c)
plt.figure(figsize=(5, 3))
plt.semilogy(base.singular_values, "o")
plt.axvline(base.rank - 0.5, color="k", lw=0.5)
plt.xlabel("index")
plt.ylabel("singular value (scaled Y)")
plt.title("PHANToM regressor: 8 base parameters")
plt.tight_layout()

# %% [markdown]
# ## 3. Exciting trajectory
# Five harmonics of 0.5 Hz per joint (two periods in the 4 s of data) around the middle of the workspace; the coefficients
# are tuned by Adam on log cond(Y_base) over a grid of 200 samples, then scaled back into
# the box if they left it.

# %%
q_mid = jnp.array([0.0, 0.45, 0.4])
omega = 2 * jnp.pi * 0.5
t_grid = jnp.linspace(0.0, 2.0, 200)


def cond_of(coeffs):
    qg, qdg, qddg = identify.fourier_trajectory(coeffs, q_mid, omega, t_grid)
    Yb = identify.stacked_regressor(phantom, qg, qdg, qddg)[:, base.independent]
    Yb = Yb / jnp.linalg.norm(Yb, axis=0)
    s = jnp.linalg.svd(Yb, compute_uv=False)
    return s[0] / s[-1]


coeffs0 = 0.3 * jax.random.normal(jax.random.PRNGKey(1), (2, 3, 5))
opt = optax.adam(0.02)


@jax.jit
def optimize(c):
    def step(carry, _):
        c, state = carry
        value, grad = jax.value_and_grad(lambda x: jnp.log(cond_of(x)))(c)
        updates, state = opt.update(grad, state, c)
        return (optax.apply_updates(c, updates), state), value

    (c, _), history = jax.lax.scan(step, (c, opt.init(c)), None, length=60)
    return c, history


coeffs, history = optimize(coeffs0)
half = jnp.array([0.8, 0.65, 1.0])  # the box q_mid ± half is inside the workspace
q_check = identify.fourier_trajectory(coeffs, q_mid, omega, jnp.linspace(0.0, 2.0, 2000))[0]
coeffs = coeffs * jnp.minimum(1.0, jnp.min(half / jnp.max(jnp.abs(q_check - q_mid), axis=0)))
print(f"condition number {float(cond_of(coeffs0)):.3g} -> {float(cond_of(coeffs)):.3g}")

# %% [markdown]
# ## 4. Measured data
# The data-generating loop tracks the Fourier trajectory with feed-forward + PD, simulated
# with the 3/8 rule at 4 kHz; we keep the 1 kHz samples, add 1e-5 rad of position noise
# and 1 % (of each joint's RMS) torque noise. The feed-forward is `dynamo.fast`'s inverse
# dynamics at the plant's parameters (the trigonometric form: equal to the engine's to
# ~1e-15, and about 10x cheaper to compile inside the rollout).

# %%
fs, sub, duration = 1000.0, 4, 4.0
kp, kd = jnp.array([2.0, 2.0, 1.0]), jnp.array([0.05, 0.05, 0.02])
feedforward = dynamo.fast.inverse_dynamics_function(phantom, params)


def tracking(t, x, c):
    qr, vr, ar = identify.fourier_trajectory(c, q_mid, omega, jnp.reshape(t, (1,)))
    ff = feedforward(qr[0], vr[0], ar[0])
    return ff + kp * (qr[0] - x[:3]) + kd * (vr[0] - x[3:])


def measure(c):
    q0, v0, _ = identify.fourier_trajectory(c, q_mid, omega, jnp.zeros(1))
    return dynamo.simulate(phantom, q0[0], v0[0], dt=1.0 / (fs * sub), steps=int(duration * fs) * sub,
                           save_every=sub, policy=tracking, policy_params=c, method="rk38")


def noisy(traj, key, torque_noise):
    kq, ku = jax.random.split(key)
    q_meas = traj.q + 1e-5 * jax.random.normal(kq, traj.q.shape)
    u_rms = jnp.sqrt(jnp.mean(traj.u**2, axis=0))
    u_meas = traj.u + torque_noise * u_rms * jax.random.normal(ku, traj.u.shape)
    qf, qdf, qddf, (a, b) = identify.savgol_derivatives(q_meas, 1.0 / fs, half_window=50, order=4)
    return qf, qdf, qddf, u_meas[a:b], u_rms


traj = measure(coeffs)
qf, qdf, qddf, u_meas, u_rms = noisy(traj, jax.random.PRNGKey(2), 0.01)
print("samples:", traj.q.shape[0], "→ after filtering:", qf.shape[0])

# %% [markdown]
# ## 5. Estimators
# WLS on the 8 base parameters (each joint weighted by its inverse noise variance), with
# standard errors; the truth is known here, so we can report the relative errors.

# %%
Yd = np.asarray(identify.stacked_regressor(phantom, qf, qdf, qddf))
Yb = Yd[:, base.independent]
weights = np.tile(1.0 / np.asarray(0.01 * u_rms) ** 2, qf.shape[0])
fit = identify.least_squares(jnp.asarray(Yb), jnp.asarray(u_meas).ravel(), jnp.asarray(weights))
beta_true = base.project(pi_true)
rel = np.abs(np.asarray(fit.estimate) - beta_true) / np.abs(beta_true)
for name, b_true, b_hat, se, r in zip(base.base_names, beta_true, np.asarray(fit.estimate), np.asarray(fit.standard_error), rel):
    print(f"{name:>8}: true {b_true: .5e}  fit {b_hat: .5e} ± {se:.1e}  rel. error {r:.1e}")
print("max relative error of the base parameters:", f"{rel.max():.2e}")

# %% [markdown]
# A physically consistent fit of all 17 parameters: positive masses and realizable
# inertias by construction (the system's parametrization), a weak prior picking one member
# of the family that shares the identified base parameters.

# %%
prior = jnp.asarray(pi_true) * 1.3  # start and prior 30 % off the truth
theta0 = spec.physical_inverse(spec.to_params(prior, params))
theta, pi_phys, hist = identify.physically_consistent_fit(
    jnp.asarray(Yd), jnp.asarray(u_meas).ravel(), lambda t: spec.physical(t, params), theta0,
    prior=prior, prior_weight=1e-6, weights=jnp.asarray(weights), steps=10000, learning_rate=0.05)
rel_phys = np.abs(base.project(np.asarray(pi_phys)) - beta_true) / np.abs(beta_true)
print(f"objective {float(hist[0]):.3g} -> {float(hist[-1]):.3g}")
print("physically consistent fit: relative errors of the base parameters", " ".join(f"{r:.1e}" for r in rel_phys))
print("all masses positive:", bool(np.all(np.asarray(pi_phys)[[i for i, n in enumerate(spec.names) if n.startswith("m")]] > 0)))

# %% [markdown]
# ## Held-out trajectory
# A different Fourier trajectory, simulated the same way; the WLS estimate predicts its
# (noise-free) torques from the filtered positions.

# %%
held_coeffs = coeffs[:, ::-1, :]  # the joints' excitations swapped: a different path in the same box
held = measure(held_coeffs)
qh, qdh, qddh, _, _ = noisy(held, jax.random.PRNGKey(3), 0.0)
a = 50
u_true_h = np.asarray(held.u[a:a + qh.shape[0]])
Yh = np.asarray(identify.stacked_regressor(phantom, qh, qdh, qddh))[:, base.independent]
u_pred = (Yh @ np.asarray(fit.estimate)).reshape(-1, 3)
rmse = np.sqrt(np.mean((u_pred - u_true_h) ** 2)) / np.sqrt(np.mean(u_true_h**2))
print(f"held-out torque relative RMSE: {rmse:.2e}")

t_h = np.arange(qh.shape[0]) / fs
fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
axes[0].bar(np.arange(base.rank), rel, label="WLS")
axes[0].bar(np.arange(base.rank), rel_phys, alpha=0.5, label="physically consistent")
axes[0].set_yscale("log")
axes[0].set_xticks(np.arange(base.rank), base.base_names, rotation=45)
axes[0].set_ylabel("relative error")
axes[0].legend()
for j in range(3):
    axes[1].plot(t_h, u_true_h[:, j], lw=1.5, label=f"τ{j + 1} true")
    axes[1].plot(t_h, u_pred[:, j], "--", lw=1, label=f"τ{j + 1} predicted")
axes[1].set_xlabel("t (s)")
axes[1].set_ylabel("torque (N m)")
axes[1].legend(fontsize=7, ncol=2)
plt.tight_layout()
