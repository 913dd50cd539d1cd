"""Explicit Runge–Kutta steps for ``ẋ = f(t, x)`` (any state shape), shared by
:func:`dynamo.simulate` and :mod:`dynamo.fast`'s rollouts, and the exponential integrator
ETDRK4 for ``ẋ = L x + N(t, x)`` with a stiff linear part (:mod:`dynamo.flexpar_control`)."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = ["TABLEAUS", "explicit_rk_step", "rk4_step", "etdrk4_coefficients", "etdrk4_step"]

# Butcher tableaus (A, b, c) of the explicit Runge–Kutta methods offered by `simulate`.
TABLEAUS = {
    # classical fourth-order Runge–Kutta
    "rk4": (
        ((0, 0, 0, 0), (0.5, 0, 0, 0), (0, 0.5, 0, 0), (0, 0, 1, 0)),
        (1 / 6, 1 / 3, 1 / 3, 1 / 6),
        (0, 0.5, 0.5, 1),
    ),
    # Kutta's 3/8 rule: a different fourth-order method (used to generate data that the
    # estimators do not share an integrator with)
    "rk38": (
        ((0, 0, 0, 0), (1 / 3, 0, 0, 0), (-1 / 3, 1, 0, 0), (1, -1, 1, 0)),
        (1 / 8, 3 / 8, 3 / 8, 1 / 8),
        (0, 1 / 3, 2 / 3, 1),
    ),
    # explicit midpoint (second order)
    "midpoint": (((0, 0), (0.5, 0)), (0, 1), (0, 0.5)),
}


def explicit_rk_step(
    f: Callable[[Array, Array], Array], t: Array, x: Array, dt: Array, method: str = "rk4", unroll: bool = False
) -> Array:
    """One step of an explicit Runge–Kutta method (``TABLEAUS``) for ``ẋ = f(t, x)``.

    The stages run as a ``lax.scan`` so that ``f`` is compiled once, not once per stage
    (the compile time of a rollout is dominated by the size of ``f``); ``unroll=True``
    writes the stages out instead (fewer loop iterations on a GPU, ~stages× the compile).
    ``x`` may have any shape (e.g. a batch-last ``(2n, B)`` stack).
    """
    A, b, c = (jnp.asarray(v, x.dtype) for v in TABLEAUS[method])
    stages = A.shape[0]
    if unroll:
        ks = []
        for i in range(stages):
            incr = sum(
                (float(TABLEAUS[method][0][i][j]) * ks[j] for j in range(i) if TABLEAUS[method][0][i][j]),
                jnp.zeros_like(x),
            )
            ks.append(f(t + c[i] * dt, x + dt * incr))
        return x + dt * sum(float(bj) * k for bj, k in zip(TABLEAUS[method][1], ks))

    def stage(K, inputs):
        i, a_i, c_i = inputs
        k = f(t + c_i * dt, x + dt * jnp.tensordot(a_i, K, axes=1))
        return K.at[i].set(k), None

    K0 = jnp.zeros((stages,) + x.shape, x.dtype)
    K, _ = jax.lax.scan(stage, K0, (jnp.arange(stages), A, c))
    return x + dt * jnp.tensordot(b, K, axes=1)


def rk4_step(f: Callable[[Array, Array], Array], t: Array, x: Array, dt: Array) -> Array:
    """One classical Runge–Kutta step of ``ẋ = f(t, x)``."""
    return explicit_rk_step(f, t, x, dt, "rk4")


def etdrk4_coefficients(L, h):
    """e^{hL/2}, e^{hL}, (h/2)φ1(hL/2) and the ETDRK4 weights h(φ1−3φ2+4φ3), h(φ2−2φ3), h(4φ3−φ2).

    φ-functions by one exponential of the block matrix [[A, I, 0, 0], [0, 0, I, 0],
    [0, 0, 0, I], [0, 0, 0, 0]] (top row: e^A, φ1(A), φ2(A), φ3(A)).
    """
    n = L.shape[0]

    def phis(A):
        Z, I = jnp.zeros_like(A), jnp.eye(n, dtype=A.dtype)
        big = jnp.block([[A, I, Z, Z], [Z, Z, I, Z], [Z, Z, Z, I], [Z, Z, Z, Z]])
        top = jax.scipy.linalg.expm(big)[:n]
        return top[:, :n], top[:, n : 2 * n], top[:, 2 * n : 3 * n], top[:, 3 * n :]

    E2, p1h, _, _ = phis(0.5 * h * L)
    E, p1, p2, p3 = phis(h * L)
    return E2, E, 0.5 * h * p1h, h * (p1 - 3 * p2 + 4 * p3), h * (p2 - 2 * p3), h * (4 * p3 - p2)


def etdrk4_step(nonlinear, t, x, h, coeffs):
    """One ETDRK4 step of ẋ = L x + N(t, x) (Cox & Matthews 2002, eqs 26–29).

    The four evaluations of N run as a ``lax.scan`` over the stages (stage i's argument is
    built from the earlier N's), so N is compiled once, not four times.
    """
    E2, E, Q, f1, f2, f3 = coeffs
    E2x = E2 @ x

    def stage(Ns, i):
        a = E2x + Q @ Ns[0]
        args = jnp.stack([x, a, E2x + Q @ Ns[1], E2 @ a + Q @ (2 * Ns[2] - Ns[0])])
        offset = jnp.array([0.0, 0.5, 0.5, 1.0], x.dtype)[i]
        return Ns.at[i].set(nonlinear(t + offset * h, args[i])), None

    Ns, _ = jax.lax.scan(stage, jnp.zeros((4,) + x.shape, x.dtype), jnp.arange(4))
    return E @ x + f1 @ Ns[0] + 2 * f2 @ (Ns[1] + Ns[2]) + f3 @ Ns[3]
