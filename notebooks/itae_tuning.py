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
# # Feedback gains by gradient descent on ITAE
#
# Korkmaz (2006, Table 3.1) picks the gains of the flexible-joint parallel manipulator from
# the classical ITAE standard forms. `dynamo.tune` minimizes the ITAE directly, through
# differentiable rollouts. Two parts:
#
# 1. the textbook problem the table was derived for (unit-step response of the all-pole loop
#    ω_oⁿ/(sⁿ + C1 sⁿ⁻¹ + … + Cn), ω_o = 1, Cn fixed), from an arbitrary stable start;
# 2. the thesis's own error dynamics (eq 3.39) from the initial error of its flexpar CT
#    simulations, at ω_o = 30 and 50 rad/s, tuned in one vmapped run.
#
# Stability is built in: the coefficients are products of quadratics s² + a s + b (and one
# s + c) with a, b, c > 0 and the product of the constant terms pinned to Cn — every
# iterate is Hurwitz. The full experiments are `configs/itae_textbook.toml` and
# `configs/tune_flexpar.toml`.

# %%
import jax

jax.config.update("jax_enable_x64", True)

import math
import time

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import optax

from dynamo import tune as T
from dynamo import flexpar_control as fc

# %% [markdown]
# ## 1. The textbook problem
# e = 1 − y solves the homogeneous equation from e(0) = 1, so its samples are exact (matrix
# exponential in a `lax.scan`); ITAE is the trapezoid rule over [0, 40 s].

# %%
dt, H = 0.02, 40.0
steps = int(H / dt)
t = dt * jnp.arange(steps + 1)


def itae_of(c):
    return T.itae(t, T.step_error(c, dt, steps))


start = time.time()
rows = []
for n, table in ((4, np.array(fc.ITAE_WITHOUT_INTEGRAL)), (5, np.array(fc.ITAE_WITH_INTEGRAL))):
    loss = lambda th, _, n=n: itae_of(T.hurwitz_coefficients(th, n, 1.0))  # noqa: E731
    binomial = [math.comb(n, k) for k in range(1, n + 1)]          # (s + 1)^n: arbitrary stable start
    res = T.tune(loss, jnp.asarray(T.hurwitz_parameters(binomial)), steps=300,
                 optimizer=optax.adam(optax.cosine_decay_schedule(0.05, 300, 0.01)))
    c = np.asarray(T.hurwitz_coefficients(res.params, n, 1.0))
    rows.append((n, table, c, float(itae_of(jnp.asarray(table))), float(itae_of(jnp.asarray(c))), res.loss))
    print(f"order {n}: Table 3.1 {table.tolist()}  ITAE {rows[-1][3]:.4f}")
    print(f"         tuned     {np.round(c, 4).tolist()}  ITAE {rows[-1][4]:.4f}  (Hurwitz: {T.is_hurwitz(c)})")
print(f"{time.time() - start:.1f} s")

# %%
fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
for n, table, c, Jt, Ju, hist in rows:
    axes[0].semilogy(np.asarray(hist), label=f"order {n}")
    axes[0].axhline(Jt, ls="--", color=axes[0].lines[-1].get_color())
    ax = axes[1 if n == 4 else 2]
    ax.plot(t, 1 - T.step_error(jnp.asarray(table), dt, steps), label="Table 3.1")
    ax.plot(t, 1 - T.step_error(jnp.asarray(c), dt, steps), "--", label="tuned")
    ax.set_xlim(0, 15)
    ax.set_title(f"unit-step response, order {n}")
    ax.legend()
axes[0].set_title("ITAE during tuning (dashed: Table 3.1)")
axes[0].set_xlabel("Adam step")
axes[0].legend()
fig.tight_layout()

# %% [markdown]
# ## 2. The thesis's error dynamics (eq 3.39)
# Per task coordinate, e⁗ + C1 e⃛ + C2 ë + C3 ė + C4 e = 0 from the flexpar CT runs' initial
# error: e(0) = x_d(0) − x(0), ė = ë = 0, e⃛(0) = x⃛_d(0) (the plant starts at rest), plus the
# jump of the desired jerk at T = 0.6 s. One gain set for the three coordinates, C4 = ω_o⁴
# fixed, ITAE of the l1 sum (1/m, 1/m, 1/rad). The two ω_o are one vmapped tuning run.

# %%
from dynamo.experiments.itae_textbook import thesis_initial_state, thesis_problem

e0, jump = thesis_initial_state()
dt3, H3 = 2e-4, 1.2
steps3 = int(round(H3 / dt3))
x0, kicks, off = thesis_problem(4, e0, jump, dt3, steps3, fc.PERIOD)
table = np.array(fc.ITAE_WITHOUT_INTEGRAL)


def loss3(theta, omega):
    c = T.hurwitz_coefficients(theta, 4, 1.0, omega)
    return T.linear_criterion(c, x0, dt3, steps3, kicks=kicks, output=off)


omegas = jnp.array([30.0, 50.0])
theta_table = jnp.asarray(T.hurwitz_parameters(table))
res3 = T.tune(loss3, jnp.stack([theta_table] * 2), steps=150, data=omegas, batch="independent",
              optimizer=optax.adam(optax.cosine_decay_schedule(0.05, 150, 0.01)))
for b, om in enumerate(np.asarray(omegas)):
    c = np.asarray(T.hurwitz_coefficients(res3.params[b], 4, 1.0))
    J0, J1 = float(loss3(theta_table, om)), float(loss3(res3.params[b], om))
    print(f"omega_o = {om:g}: Table ITAE {J0:.6e}, tuned {J1:.6e} ({100 * (1 - J1 / J0):.2f} % lower), "
          f"coefficients {np.round(c, 4).tolist()}")

# %% [markdown]
# The table is close to optimal for the thesis's fourth-order error dynamics (well under 1 %
# to gain), as it is for the textbook step (0.8 %). With integral action (order 5) the
# classical table is much further off: 11.6 % on the textbook step and about 25 % on eq 3.39
# (`configs/itae_textbook.toml`). On the real nonlinear plant with a 10 % modelling error,
# see `configs/tune_flexpar.toml` and the README's Tuning section.
