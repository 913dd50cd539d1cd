"""Explicit Runge–Kutta steps for ``ẋ = f(t, x)`` (any state shape), shared by
:func:`dynamo.simulate` and :mod:`dynamo.fast`'s rollouts."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = ["TABLEAUS", "explicit_rk_step", "rk4_step"]

# Butcher tableaus (A, b, c) of the explicit Runge–Kutta methods offered by `simulate`.
TABLEAUS = {
    # classical fourth-order Runge–Kutta
    "rk4": (((0, 0, 0, 0), (0.5, 0, 0, 0), (0, 0.5, 0, 0), (0, 0, 1, 0)),
            (1 / 6, 1 / 3, 1 / 3, 1 / 6), (0, 0.5, 0.5, 1)),
    # Kutta's 3/8 rule: a different fourth-order method (used to generate data that the
    # estimators do not share an integrator with)
    "rk38": (((0, 0, 0, 0), (1 / 3, 0, 0, 0), (-1 / 3, 1, 0, 0), (1, -1, 1, 0)),
             (1 / 8, 3 / 8, 3 / 8, 1 / 8), (0, 1 / 3, 2 / 3, 1)),
    # explicit midpoint (second order)
    "midpoint": (((0, 0), (0.5, 0)), (0, 1), (0, 0.5)),
}


def explicit_rk_step(f: Callable[[Array, Array], Array], t: Array, x: Array, dt: Array,
                     method: str = "rk4", unroll: bool = False) -> Array:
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
            incr = sum((float(TABLEAUS[method][0][i][j]) * ks[j] for j in range(i)
                        if TABLEAUS[method][0][i][j]), jnp.zeros_like(x))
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
