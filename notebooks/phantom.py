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
# # PHANToM 1.5: from segment energies to M, C, G — and a check against the paper
#
# The PHANToM 1.5 haptic interface (Çavuşoğlu & Feygin 2001) has three joints.
# Its dynamics take two pages of hand-derived algebra in the paper (eqs 80–95).
# Here we write only the Lagrangian, as a sum of segment energies (paper §3).
# Autodiff then gives the rest.

# %%
import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

jax.config.update("jax_enable_x64", True)

import dynamo
from dynamo.kinematics import rotation_about

# %% [markdown]
# ## A Lagrangian in a few lines
# We write segment A explicitly: a hollow aluminium tube rotated by $e^{\hat w_1\theta_1}e^{\hat w_3\theta_3}$
# (eqs 32–37). The registered model `dynamo.systems.load("phantom")` builds all five segments
# the same way.

# %%
phantom = dynamo.systems.load("phantom")
p = phantom.check_params()          # the published values, SI, keyed by the paper's symbols
w1, w2 = jnp.array([0.0, 1.0, 0.0]), jnp.array([-1.0, 0.0, 0.0])

def segment_a_pose(q):
    R = rotation_about(w1, q[0]) @ rotation_about(w2, q[2])
    elbow = rotation_about(w1, q[0]) @ rotation_about(w2, q[1]) @ jnp.array([0.0, 0.0, p["l1"]])
    return R, elbow + R @ jnp.array([0.0, -p["l2"] / 2, 0.0])

def lagrangian_a(q, qd, params):
    inertia = jnp.diag(jnp.stack([params["Iaxx"], params["Iayy"], params["Iazz"]]))
    T, V = dynamo.rigid_body_energies(segment_a_pose, q, qd, params["ma"], jnp.zeros(3), inertia,
                                      jnp.array([0.0, -params["g"], 0.0]))
    return T - V

q = jnp.array([0.3, 0.5, -0.2]); qd = jnp.array([0.7, -0.4, 1.1])
print("M of segment A alone:\n", dynamo.mass_matrix(lagrangian_a, q, qd, p))

# %% [markdown]
# ## M, C, G of the whole device

# %%
L = phantom.lagrangian
M = dynamo.mass_matrix(L, q, qd, p)
C = dynamo.coriolis_matrix(L, q, qd, p)
G = dynamo.gravity(L, q, p)
print("M =\n", M, "\nC =\n", C, "\nG =", G)
Mdot = dynamo.mass_matrix_dot(L, q, qd, p)
print("max |(Mdot - 2C) + (Mdot - 2C)^T| =", float(jnp.max(jnp.abs((Mdot - 2 * C) + (Mdot - 2 * C).T))))

# %% [markdown]
# ## Compare with the paper, over 1000 random states
# `dynamo verify phantom` runs these comparisons. The paper's C32 has a sign error
# (erratum PH-1 in `docs/errata.md`). The printed form breaks the skew-symmetry that the
# paper claims. The corrected form agrees with autodiff to machine precision.

# %%
from dynamo import verification

rows = verification.run(["phantom"], n_states=1000)
print(verification.format_table(rows))

# %%
from dynamo.published import phantom as published

qs = phantom.sample_q(jax.random.PRNGKey(0), (1000,))
qds = jax.random.uniform(jax.random.PRNGKey(1), (1000, 3), minval=-2, maxval=2)
C_auto = phantom.coriolis_matrix(qs, qds, p)  # a batch (1000, 3) in, (1000, 3, 3) out
C_print = jax.jit(jax.vmap(lambda a, b: published.coriolis_matrix(a, b, p)))(qs, qds)
fig, ax = plt.subplots(figsize=(5, 4))
ax.scatter(C_auto[:, 2, 1], C_print[:, 2, 1], s=3, label="printed C32 (eq 92)")
ax.plot([-2e-3, 2e-3], [-2e-3, 2e-3], "k--", lw=1, label="agreement")
ax.plot([-2e-3, 2e-3], [2e-3, -2e-3], "r:", lw=1, label="sign flipped")
ax.set_xlabel("autodiff Christoffel C32"); ax.set_ylabel("printed C32"); ax.legend()
ax.set_title("PH-1: the printed C32 has the wrong sign")

# %% [markdown]
# ## A passive rollout: RK4 in `lax.scan`, batched over initial states

# %%
q0 = phantom.sample_q(jax.random.PRNGKey(2), (8,))
traj = dynamo.simulate(phantom, q0, jnp.zeros_like(q0), dt=1e-3, steps=2000, save_every=10)
drift = dynamo.energy_drift(phantom, traj)
fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
for b in range(4):
    axes[0].plot(traj.t, traj.q[b, :, 1], label=f"rollout {b}")
axes[0].set_xlabel("t [s]"); axes[0].set_ylabel("theta2 [rad]"); axes[0].legend(fontsize=7)
axes[1].semilogy(traj.t, np.maximum(np.asarray(drift).max(0), 1e-17))
axes[1].set_xlabel("t [s]"); axes[1].set_ylabel("max |E - E0| / max T")
fig.tight_layout()
print("worst relative energy drift over 2 s at dt = 1 ms:", float(drift.max()))
