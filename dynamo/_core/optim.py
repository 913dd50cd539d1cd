"""One gradient-descent loop, shared: an optax optimizer run for a fixed number of steps as
one ``lax.scan`` (jittable, differentiable; the objective is traced once)."""

from __future__ import annotations

from typing import Any, Callable, Tuple

import jax

Array = jax.Array

__all__ = ["minimize"]


def minimize(objective: Callable[[Any], Array], x0, optimizer, steps: int) -> Tuple[Any, Array]:
    """``(x, history)``: ``x0`` after ``steps`` updates of ``optimizer`` (an
    ``optax.GradientTransformation``) on the scalar ``objective``, and the objective before
    each update ``(steps,)``."""
    import optax

    def step(carry, _):
        x, state = carry
        value, grad = jax.value_and_grad(objective)(x)
        updates, state = optimizer.update(grad, state, x)
        return (optax.apply_updates(x, updates), state), value

    (x, _), history = jax.lax.scan(step, (x0, optimizer.init(x0)), None, length=steps)
    return x, history
