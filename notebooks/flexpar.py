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
# # flexpar: a flexible-joint planar parallel manipulator (Korkmaz 2006)
#
# The 2-RRR manipulator of Chapter 5 has five link joints θ1…θ5 (θ1, θ2, θ3 driven through
# elastic transmissions) and three rotor angles φ1…φ3. We write one Lagrangian for the open
# tree (joint F disconnected), add the two loop-closure constraints, and let autodiff do
# the rest: the mass matrix, the constrained dynamics, and the snap-level input/output
# relation of the inverse-dynamics controller (Chapter 3).

# %%
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

jax.config.update("jax_enable_x64", True)

import dynamo
from dynamo.published import flexpar as published
from dynamo.systems import flexpar as fp
from dynamo import flexpar_control as fc

system = dynamo.systems.load("flexpar")
p = system.check_params()
print(system)

# %% [markdown]
# ## The initial configuration (eqs 5.157–5.164)
# The active angles are given; the passive ones come from the loop closure
# (circle intersection, the thesis's assembly branch).

# %%
theta0 = fp.initial_configuration(p)
print("theta0 [deg] =", np.round(np.asarray(theta0) / fp.DEG, 3), " (thesis: 135, 75, -90, 51.91, -31.46)")
print("x0 =", np.round(np.asarray(fp.task_coordinates(theta0, p)), 4), " (thesis: 0.6668, 1.8563, 0.2364)")

pts = fp.joint_points(theta0, p)
fig, ax = plt.subplots(figsize=(5, 4))
for a, b in (("A", "C"), ("C", "E"), ("B", "D"), ("D", "F2"), ("E", "F1"), ("E", "P")):
    xy = np.stack([np.asarray(pts[a]), np.asarray(pts[b])])
    ax.plot(xy[:, 0], xy[:, 1], "o-")
ax.set_aspect("equal")
ax.set_title("initial configuration")
plt.show()

# %% [markdown]
# ## Mass matrix against the printed eqs 5.108–5.116

# %%
q0 = jnp.concatenate([theta0, theta0[:3]])
M = system.mass_matrix(q0)
print("max |M_links - printed| =", float(jnp.max(jnp.abs(M[:5, :5] - published.mass_matrix(theta0, p)))))
print("rotor block diag(r^2 I^r) =", np.asarray(jnp.diag(M)[5:]))

# %% [markdown]
# ## The printed initial torques need the thesis's gravity error (FP-2)
# At rest the drives hold the chain against gravity. The thesis's eq 5.68 copies the θ2
# gravity terms into the θ4 row; with that error its printed torques (eqs 5.169–5.171)
# come out exactly, with the correct gradient they do not.

# %%
for variant in ("correct", "thesis"):
    T0, phi0 = fp.static_torques(fp.make_system(variant), theta0, p)
    print(f"{variant:8s} T0 = {np.round(np.asarray(T0), 2)} N m, phi0 = {np.round(np.asarray(phi0), 4)} rad")
print("printed  T0 =", published.INITIAL_TORQUES, ", phi0 =", published.INITIAL_PHI_RAD)

# %% [markdown]
# ## Singularity margins along the desired deployment (eqs 5.152, 5.156, 5.165–5.168)

# %%
t = jnp.linspace(0.0, 0.6, 61)
xd = jax.vmap(lambda s: fc.desired_trajectory(s)[0])(t)
th = jax.vmap(lambda x: fp.inverse_kinematics(x, p))(xd)
margins = jax.vmap(lambda a: fp.singularity_margin(a, p))(th)
for name in fp.SINGULARITY_CONDITIONS:
    plt.plot(t, margins[name], label=name)
plt.xlabel("t [s]"); plt.ylabel("margin (0 = singular)"); plt.legend(); plt.title("singularity margins on x_d(t)")
plt.show()

# %% [markdown]
# ## Why the torque dynamics need an exponential integrator
# The control law sets ``T + S Ṫ = N u + P`` with ``S = D/K ≈ 7 µs``, while the published
# step is 150 µs. Explicit RK4 is stable only for ``h/S < 2.8``; ETDRK4 integrates the
# stiff linear part exactly.

# %%
S, h = float(fc.torque_time_constant(p)[0]), fc.STEP
coeffs = fc.etdrk4_coefficients(jnp.array([[-1.0 / S]]), h)
x, y = jnp.zeros(1), jnp.zeros(1)
for k in range(10):
    x = fc.etdrk4_step(lambda t, x: jnp.ones(1) / S, k * h, x, h, coeffs)
    y = dynamo.rk4_step(lambda t, y: (1.0 - y) / S, k * h, y, h)
print(f"h/S = {h / S:.1f}; after 10 steps towards T = 1: ETDRK4 {float(x[0]):.6f}, RK4 {float(y[0]):.3e}")

# %% [markdown]
# ## The closed-loop error dynamics of CT-1 (eq 3.39)
# Without modelling error the computed torques make the task snap equal to the command, so
# the task error solves ``e⁗ + C1 e⃛ + C2 ë + C3 ė + C4 e = 0`` from the initial error.
# (`tests/test_flexpar.py` checks the simulated closed loop against this to 1e-8; the full
# CT-1/2/3 runs are `dynamo run configs/flexpar_ct.toml`, a few minutes of CPU.)

# %%
from dynamo.experiments.flexpar import initial_error

X0 = fc.initial_state(fp.make_system("correct", fast=True), p)
e0 = initial_error(np.asarray(fc.desired_trajectory(0.0)), np.asarray(X0), p)
ts = np.linspace(0, 0.6, 301)
for w in (30.0, 50.0):
    e = fc.linear_error_solution(ts, e0, np.asarray(fc.itae_gains(w, False)))
    plt.plot(ts, e[:, 0], label=f"x1, omega_o={w:g}")
    plt.plot(ts, e[:, 2], "--", label=f"x3, omega_o={w:g}")
plt.xlabel("t [s]"); plt.ylabel("e = x_d - x"); plt.legend(); plt.title("CT-1 task errors (eq 3.39)")
plt.show()

# %% [markdown]
# ## Why CT-3 cannot run as printed (docs/errata.md)
# With integral action the error obeys the fifth-order eq 3.39. Starting with an empty
# integrator (∫e(0) = 0) from the thesis's initial error, that response overshoots by about
# 75 % of the initial error (the fourth-order CT-1 loop: 2 %). Along the *ideal* path
# x_d(t) − e(t) — no plant model involved — the leg-2 IK margin |sin θ4| collapses: to 0.097
# at ω_o = 30 and to 0 (the pose leaves the workspace) at ω_o = 50. Preloading the
# integrator with ∫e(0) = −(C4/C5) e(0) (condition "CT-3p") removes the overshoot.

# %%
ts = np.linspace(0, 0.3, 601)
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for w, style in ((30.0, "-"), (50.0, "--")):
    g = fc.itae_gains(w, True)
    runs = {"CT-1 (4th order)": (fc.itae_gains(w, False), None),
            "CT-3, empty integrator": (g, None),
            "CT-3p, preloaded": (g, fc.preloaded_integral(e0[0], g))}
    for (label, (gains, z0)), colour in zip(runs.items(), ("C0", "C3", "C2")):
        e = fc.linear_error_solution(ts, e0, gains, integral_init=z0)
        m = fc.ideal_response_margins(ts, e0, gains, p, integral_init=z0)
        axes[0].plot(ts, e[:, 0] / e0[0, 0], style, color=colour, label=f"{label}, omega_o={w:g}")
        axes[1].plot(ts, m["ik_leg2"], style, color=colour)
        print(f"omega_o={w:g} {label:24s} min e1/e1(0) = {np.min(e[:, 0] / e0[0, 0]):+.3f}, "
              f"min leg-2 margin {np.min(m['ik_leg2']):.3f} at t = {ts[np.argmin(m['ik_leg2'])]:.3f} s")
axes[0].set_ylabel("e1 / e1(0)"); axes[1].set_ylabel("leg-2 IK margin |sin theta4| along x_d - e")
for ax in axes:
    ax.set_xlabel("t [s]")
axes[0].legend(fontsize=7); axes[0].set_title("ideal error responses (eq 3.39)")
axes[1].set_title("where they take the platform")
plt.show()
