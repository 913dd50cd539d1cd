"""The engine's functions as public entry points: checked, then one compiled program per
Lagrangian (public as ``dynamo.mass_matrix``, ``dynamo.bias``, …).

:mod:`dynamo._core.engine` differentiates ``L`` op by op when called eagerly; these
wrappers run the same functions as a ``jax.jit`` program kept per Lagrangian (and passive
force and input map), keyed by the arguments' shapes and dtypes, so a repeat call compiles
nothing. The programs live in a per-L memo (:mod:`dynamo._core.memo`) and refer to it
weakly: a user's closure is let go when the user drops it (a bound method, which cannot be
referred to weakly, goes into a small bounded cache instead).

Inputs are checked before any work, with one-line :class:`~dynamo.errors.InputError`\\ s:
arrays must be real, finite (where concrete) and of one state ``(n,)``; a parameter that
``L`` reads but ``params`` lacks, or an ``L`` that fails on the given ``q``, is named; a
non-finite result at a finite state (a singular M: zero masses or inertias) is an error,
not silent NaN. Inside a caller's ``jit``/``vmap``/``grad`` the checks that need values are
skipped and the program is inlined.
"""

from __future__ import annotations

import warnings
from typing import Any, Callable, Optional

import jax
import numpy as np

from dynamo._core import engine
from dynamo._core.memo import per_model, weak
from dynamo._core.validation import all_finite, user_stacklevel
from dynamo.errors import InputError

__all__ = [
    "momentum",
    "mass_matrix",
    "bias",
    "gravity",
    "mass_matrix_dot",
    "coriolis_matrix",
    "inverse_dynamics",
    "forward_dynamics",
    "energy",
]


def _forces(name: str, force, input_map) -> dict:
    """The passive-force and input-map keywords the engine function ``name`` takes."""
    out = {}
    if name in ("inverse_dynamics", "forward_dynamics"):
        out["force"] = force
    if name == "forward_dynamics":
        out["input_map"] = input_map
    return out


@per_model(64)
def _program(L: Callable, name: str, force, input_map):
    """The jitted engine function ``name`` of ``L`` (kept per L, referring to it weakly)."""
    fn = getattr(engine, name)
    extra = _forces(name, force, input_map)
    lagrangian = weak(L)

    def run(*args):
        return fn(lagrangian(), *args, **extra)

    return jax.jit(run)


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _check_array(x, name: str):
    if _is_traced(x):
        return x
    if isinstance(x, (str, bytes)) or x is None:
        raise InputError(f"{name} must be a numeric array of shape (n,), got {type(x).__name__}")
    try:
        a = x if isinstance(x, jax.Array) else np.asarray(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a numeric array of shape (n,), got {type(x).__name__}") from None
    kind = np.dtype(a.dtype).kind
    if kind not in "iuf" or kind == "b":
        raise InputError(f"{name} must be a real floating-point array, got dtype {a.dtype}")
    if kind in "iu":
        a = np.asarray(a, float)
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and not jax.config.jax_enable_x64:
        warnings.warn(
            "dynamo: float64 input computed in float32 (jax_enable_x64 is off); for float64 run "
            "jax.config.update('jax_enable_x64', True) first",
            UserWarning,
            stacklevel=user_stacklevel(),
        )
    if a.ndim != 1:
        raise InputError(
            f"{name} must have shape (n,) for one state, got shape {tuple(a.shape)}; "
            "batch with jax.vmap (or use a System's methods, which take (..., n))"
        )
    host = np.asarray(a)
    if not all_finite(host):
        raise InputError(
            f"{name} contains a non-finite value (NaN or inf) at index {int(np.argwhere(~np.isfinite(host))[0][0])}"
        )
    return a


def _call(name: str, L: Callable, arrays, params, force=None, input_map=None):
    if not callable(L):
        raise InputError(f"{name}: L must be a function L(q, qd, params) -> scalar, got {type(L).__name__}")
    checked = [_check_array(x, label) for label, x in arrays]
    shapes = {tuple(np.shape(a)) for (label, _), a in zip(arrays, checked) if label != "u"}
    if len(shapes) > 1:
        raise InputError(
            f"{name}: {', '.join(label for label, _ in arrays if label != 'u')} must have the same "
            f"shape (n,), got {', '.join(f'{lb} {tuple(np.shape(a))}' for (lb, _), a in zip(arrays, checked))}"
        )
    if name == "forward_dynamics" and input_map is None:
        u_shape, q_shape = tuple(np.shape(checked[2])), tuple(np.shape(checked[0]))
        if u_shape != q_shape:
            raise InputError(
                f"forward_dynamics: u (the generalized force, no input map given) must have shape "
                f"{q_shape} like q, got {u_shape}"
            )
    prog = _program(L, name, force, input_map)
    concrete = not any(_is_traced(x) for x in jax.tree_util.tree_leaves((checked, params)))
    try:
        out = prog(*checked, params)
    except KeyError as err:
        have = ", ".join(sorted(map(str, params))) if isinstance(params, dict) else type(params).__name__
        raise InputError(f"{name}: L reads parameter {err}, which params lacks (has: {have or 'none'})") from None
    except jax.errors.ConcretizationTypeError:
        # L branches in Python on values: it cannot be compiled; run it op by op (slow)
        warnings.warn(
            f"dynamo.{name}: L branches on values (Python if/while on arrays), so it runs op by op "
            "without compiling; use jnp.where for a compiled program",
            UserWarning,
            stacklevel=3,
        )
        out = getattr(engine, name)(L, *checked, params, **_forces(name, force, input_map))
    except (TypeError, ValueError, IndexError) as err:
        if isinstance(err, InputError):
            raise
        first = (str(err).splitlines() or [type(err).__name__])[0][:200]
        shape = tuple(np.shape(checked[0]))
        raise InputError(f"{name}: L fails on q of shape {shape}: {type(err).__name__}: {first}") from None
    if concrete:
        host = np.asarray(out)
        if not all_finite(host):
            raise InputError(
                f"{name}: the result is not finite at this finite state: M(q) is singular or not "
                "positive definite there (zero masses or inertias?), or L overflows"
            )
    return out


def momentum(L: Callable, q, qd, params: Any):
    """Generalized momentum ``p = ∂L/∂q̇`` ``(n,)``; ``q, qd (n,)``."""
    return _call("momentum", L, (("q", q), ("qd", qd)), params)


def mass_matrix(L: Callable, q, qd, params: Any):
    """Inertia matrix ``M = ∂²L/∂q̇²`` ``(n, n)`` (kg, kg m²); ``q, qd (n,)``."""
    return _call("mass_matrix", L, (("q", q), ("qd", qd)), params)


def bias(L: Callable, q, qd, params: Any):
    """Bias ``b = (∂²L/∂q̇∂q) q̇ − ∂L/∂q`` ``(n,)`` (= C q̇ + G for a natural system)."""
    return _call("bias", L, (("q", q), ("qd", qd)), params)


def gravity(L: Callable, q, params: Any):
    """Gravity vector ``G = ∂V/∂q = −∂L/∂q`` at ``q̇ = 0`` ``(n,)``."""
    return _call("gravity", L, (("q", q),), params)


def mass_matrix_dot(L: Callable, q, qd, params: Any):
    """``Ṁ(q, q̇) = Σ_k ∂M/∂q_k q̇_k`` ``(n, n)``."""
    return _call("mass_matrix_dot", L, (("q", q), ("qd", qd)), params)


def coriolis_matrix(L: Callable, q, qd, params: Any):
    """Christoffel Coriolis matrix ``C(q, q̇)`` ``(n, n)``, with ``Ṁ − 2C`` skew-symmetric."""
    return _call("coriolis_matrix", L, (("q", q), ("qd", qd)), params)


def inverse_dynamics(L: Callable, q, qd, qdd, params: Any, force: Optional[Callable] = None):
    """Actuation ``τ = M q̈ + b − force(q, q̇)`` ``(n,)`` that produces ``qdd``."""
    return _call("inverse_dynamics", L, (("q", q), ("qd", qd), ("qdd", qdd)), params, force=force)


def forward_dynamics(
    L: Callable, q, qd, u, params: Any, force: Optional[Callable] = None, input_map: Optional[Callable] = None
):
    """``q̈ = M⁻¹ (B u + force − b)`` ``(n,)``; ``u (m,)`` (τ itself without an input map)."""
    return _call("forward_dynamics", L, (("q", q), ("qd", qd), ("u", u)), params, force=force, input_map=input_map)


def energy(L: Callable, q, qd, params: Any):
    """Energy ``q̇·∂L/∂q̇ − L`` (J), scalar."""
    return _call("energy", L, (("q", q), ("qd", qd)), params)


for _f in (
    momentum,
    mass_matrix,
    bias,
    gravity,
    mass_matrix_dot,
    coriolis_matrix,
    inverse_dynamics,
    forward_dynamics,
    energy,
):
    _f.__doc__ += (
        "\n\n    Checked, then one compiled program per Lagrangian (cached; see "
        ":mod:`dynamo._core.cached`). Works inside ``jit``, ``vmap``, ``grad``, ``jvp``."
    )
del _f
