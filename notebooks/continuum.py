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
# # Planar extensible continuum robot (OCTARM model)
#
# Tatlicioglu, Walker & Dawson (2006): a 3-section planar extensible continuum robot,
# `q = (d1, d2, d3, κ1, κ2, κ3)` (section lengths in m, curvatures in 1/m).
#
# * `"continuum"`: the paper's model. Its Lagrangian is the paper's kinetic energy of
#   slices (eqs 3–27), integrated by Gauss–Legendre quadrature; dynamo derives M, C by
#   autodiff. It reproduces the printed M and V (verified below) — including the paper's
#   unit convention for the length rates (erratum CO-1).
# * `"continuum_cc"`: the same robot with standard piecewise-constant-curvature
#   kinematics and consistent velocities (energy in J).
#
# The mass `m = 1 kg` and every initial state here are NOT from the paper (it publishes
# none).

# %%
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import dynamo
from dynamo import systems
from dynamo.systems import continuum as paper_model
from dynamo.systems import continuum_cc as pcc_model

paper = systems.load("continuum")
pcc = systems.load("continuum_cc")
paper, pcc, dict(paper.params)

# %% [markdown]
# ## Inertia matrix, and the closed form it is checked against
# The published closed form (Appendix A) is an oracle only; here it is used to show the
# agreement at one state in its reliable range (min |κ_i| d_i ≥ 0.1).

# %%
from dynamo.published import continuum as published

q = jnp.array([0.3, 0.25, 0.35, 2.0, -1.5, 3.0])
M = paper.mass_matrix(q)
M_printed = published.mass_matrix(q, {"m": 1.0})
dg = jnp.sqrt(jnp.diag(M_printed))
print("max |M - M_printed| / sqrt(M_ii M_jj) =", float(jnp.max(jnp.abs(M - M_printed) / jnp.outer(dg, dg))))
print("det M > 0:", bool(jnp.linalg.det(M) > 0))

# %% [markdown]
# ## Zero curvature is safe
# The printed formulas divide by κ⁴; the quadrature Lagrangian uses `sinc`/`cosc` with
# series (`dynamo/_core/series.py`), so M, C and their gradients are finite at κ = 0.

# %%
qd = jnp.array([0.1, -0.2, 0.3, 0.5, -0.4, 0.2])
kappas = jnp.array([0.0, 1e-12, 1e-6, 1e-3])
qk = jnp.stack([jnp.array([0.3, 0.3, 0.3, k, -k, k]) for k in kappas])
L, p = paper.lagrangian, {"m": jnp.asarray(1.0)}
M_k, C_k, dM_k = jax.vmap(lambda x: (
    dynamo.mass_matrix(L, x, qd, p),
    dynamo.coriolis_matrix(L, x, qd, p),
    jax.jacfwd(lambda y: dynamo.mass_matrix(L, y, qd, p))(x)))(qk)
for i, kappa in enumerate(kappas):
    print(f"kappa={float(kappa):g}: M11={float(M_k[i, 0, 0]):.15f}  all finite (M, C, dM/dq): "
          f"{bool(jnp.all(jnp.isfinite(M_k[i])) & jnp.all(jnp.isfinite(C_k[i])) & jnp.all(jnp.isfinite(dM_k[i])))}")
print("printed closed form at kappa = 0:", published.mass_matrix(jnp.array([0.3, 0.3, 0.3, 0.0, 0.0, 0.0]),
                                                              {"m": 1.0})[0, 0])

# %% [markdown]
# ## The paper's first simulation: a step on τ3 (1e-4, 5 s)
# Initial state d_i = 0.3 m, κ_i = 0.1 1/m (radius of curvature 10 m), at rest (NOT from
# the paper). The same run as `dynamo run configs/continuum_sim1.toml` (without the sweep
# over m).

# %%
from dynamo.experiments.continuum import input_policy

policy_params = {"step": jnp.array([0.0, 0.0, 1e-4, 0.0, 0.0, 0.0]), "step_on": jnp.asarray(0.0),
                 "step_off": jnp.asarray(5.0), "sine_amplitude": jnp.zeros(6),
                 "sine_frequency": jnp.asarray(0.2)}
q0 = jnp.array([0.3, 0.3, 0.3, 0.1, 0.1, 0.1])
trajs = {}
for s in (paper, pcc):
    trajs[s.name] = dynamo.simulate(s, q0, jnp.zeros(6), dt=2e-3, steps=2500, save_every=5,
                                    policy=input_policy, policy_params=policy_params)

fig, axes = plt.subplots(3, 2, figsize=(10, 6.5), sharex=True)
for j in range(6):
    ax = axes[j % 3, j // 3]
    for name, ls in (("continuum", "-"), ("continuum_cc", "--")):
        ax.plot(trajs[name].t, trajs[name].q[:, j], ls, label=name)
    ax.set_ylabel(paper.q_names[j])
axes[0, 0].legend()
axes[-1, 0].set_xlabel("t [s]")
axes[-1, 1].set_xlabel("t [s]")
fig.suptitle("step on tau3: the paper's model (solid) and the PCC model (dashed)")
fig.tight_layout()

# %% [markdown]
# Under the same number τ3 = 1e-4 the paper's model extends section 3 much more: its
# length rows of M carry the factor d_i d_j of its unit convention (erratum CO-1).
# The curvatures barely move, as the paper reports.
#
# ## The robot drawn at several instants

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
for ax, (name, draw) in zip(axes, (("continuum", paper_model.backbone), ("continuum_cc", pcc_model.backbone))):
    traj = trajs[name]
    for c, k in enumerate(np.linspace(0, len(traj.t) - 1, 5).astype(int)):
        pts = np.asarray(draw(traj.q[k], 24))
        ax.plot(pts[:, 0], pts[:, 1], color=plt.cm.viridis(c / 4), label=f"t = {float(traj.t[k]):.1f} s")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ## Bent robot: the two kinematics differ
# With finite curvatures, the paper's eq 3 makes the tangent angle jump at each section
# boundary (erratum CO-2); the PCC backbone is smooth.

# %%
qb = jnp.array([0.3, 0.3, 0.3, 2.0, -1.5, 3.0])
fig, ax = plt.subplots(figsize=(6, 4))
for name, draw in (("continuum (eq 6)", paper_model.backbone), ("continuum_cc (PCC)", pcc_model.backbone)):
    pts = np.asarray(draw(qb, 40))
    ax.plot(pts[:, 0], pts[:, 1], label=name)
pts = np.asarray(paper_model.slice_positions(qb, 40))
ax.plot(pts[:, 0], pts[:, 1], ".", ms=2, label="eq 17 slice positions P(σ)")
ax.set_aspect("equal", adjustable="datalim")
ax.legend(fontsize=8)

# %% [markdown]
# ## Energy balance
# With no potential, dE/dt = q̇·τ; unforced, E is conserved (tested in
# tests/test_continuum.py). Here: E(t) − E(0) against the input work of the step run.

# %%
for name, traj in trajs.items():
    s = systems.load(name)
    E = jax.vmap(lambda a, b: dynamo.energy(s.lagrangian, a, b, {"m": 1.0}))(traj.q, traj.qd)
    power = jnp.sum(traj.qd * traj.u, axis=1)
    work = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * (power[1:] + power[:-1]) * jnp.diff(traj.t))])
    print(f"{name}: E(T) - E(0) = {float(E[-1] - E[0]):.6e}, work = {float(work[-1]):.6e}, "
          f"max |E - E0 - W| / max E = {float(jnp.max(jnp.abs(E - E[0] - work)) / jnp.max(E)):.1e} "
          "(trapezoid on the saved samples)")
