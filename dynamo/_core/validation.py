"""Input checks that run before any work starts and fail with one-line messages."""

from __future__ import annotations

import math
from typing import Any, Mapping, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from dynamo.errors import InputError, ParameterError

__all__ = [
    "all_finite",
    "as_array",
    "check_params",
    "is_concrete",
    "is_concrete_tree",
    "param_items",
    "user_stacklevel",
]


def is_concrete(x: Any) -> bool:
    """True when ``x`` holds values (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def all_finite(host: np.ndarray) -> bool:
    """Whether every entry of the host array is finite. Small arrays (a state, a parameter)
    are checked in Python: a NumPy ufunc on them costs ~10 µs more in the call that follows
    than its own ~2 µs (measured before a jitted call on the 2-core CPU; docs/performance.md#call-latency)."""
    if host.size <= 64 and host.dtype.kind in "biuf":
        return all(map(math.isfinite, host.ravel().tolist()))
    return bool(np.isfinite(host).all())


def is_concrete_tree(tree: Any) -> bool:
    """True when every leaf of the pytree ``tree`` holds values (none is a tracer)."""
    return all(is_concrete(v) for v in jax.tree_util.tree_leaves(tree))


def param_items(params) -> tuple:
    """Concrete scalar parameters as sorted ``(name, float)`` pairs: a hashable key for caches
    and static arguments of compiled programs."""
    return tuple(sorted((k, float(v)) for k, v in params.items()))


def as_array(
    x: Any,
    name: str,
    trailing: Sequence[int],
    *,
    batch: Optional[bool] = False,
    dtype: Any = None,
) -> jax.Array:
    """Convert ``x`` to a real floating array of shape ``(*trailing)`` or ``(B, *trailing)``.

    ``batch``: False → exactly ``trailing``; True → exactly one leading batch axis;
    None → either. Integers are promoted to the default float dtype; complex, boolean and
    non-numeric input is rejected. Concrete arrays are checked for NaN/inf.
    """
    if isinstance(x, jax.core.Tracer):
        arr = x
    elif isinstance(x, (str, bytes)):  # jnp.asarray would try to parse it (SyntaxError)
        raise InputError(f"{name} must be a numeric array, got {type(x).__name__} {x!r}")
    else:
        try:
            arr = jnp.asarray(x)
        except (TypeError, ValueError) as err:
            raise InputError(f"{name} must be a numeric array, got {type(x).__name__}") from err
    kind = np.dtype(arr.dtype).kind
    if kind in "iu":
        arr = arr.astype(dtype or jnp.result_type(float))
    elif kind != "f":
        raise InputError(f"{name} must be a real floating-point array, got dtype {arr.dtype}")
    elif dtype is not None:
        arr = arr.astype(dtype)
    trailing = tuple(trailing)
    shape = tuple(arr.shape)
    ok_single = shape == trailing
    ok_batch = len(shape) == len(trailing) + 1 and shape[1:] == trailing
    allowed = {False: ok_single, True: ok_batch, None: ok_single or ok_batch}[batch]
    if not allowed:
        want = {
            False: f"{trailing}",
            True: f"(batch, {', '.join(map(str, trailing))})",
            None: f"{trailing} or (batch, {', '.join(map(str, trailing))})",
        }[batch]
        raise InputError(f"{name} must have shape {want}, got {shape}")
    # numpy, not jnp: inside a jit trace even a constant becomes a tracer under jnp ops.
    if is_concrete(arr) and not all_finite(np.asarray(arr)):
        bad = np.argwhere(~np.isfinite(np.asarray(arr)))[0].tolist()
        raise InputError(f"{name} contains a non-finite value (NaN or inf) at index {bad}")
    return arr


def check_params(
    params: Optional[Mapping[str, Any]],
    reference: Mapping[str, Any],
    owner: str,
    *,
    dtype: Any = None,
    positive: Sequence[str] = (),
    exact_shape: bool = False,
    as_numpy: bool = False,
) -> dict:
    """Return ``params`` (default: ``reference``) as a dict of arrays, after checking keys.

    Missing and unknown keys are errors naming them; values must be finite real numbers
    (or arrays of them, for batched parameters); names in ``positive`` must be > 0.
    ``exact_shape``: concrete values must have the shape of their reference value (one
    state, no batch axis). ``as_numpy``: concrete values as NumPy arrays (for arguments of a
    compiled program: a JAX array per value costs ~30-50 us of dispatch, milliseconds for
    a few dozen parameters); tracers pass through either way.
    """
    if params is None:
        params = reference
    if not isinstance(params, Mapping):
        raise ParameterError(f"params for {owner} must be a mapping of name to value, got {type(params).__name__}")
    missing = sorted(set(reference) - set(params))
    if missing:
        raise ParameterError(f"params for {owner} miss key(s): {', '.join(missing)}")
    extra = sorted(set(params) - set(reference))
    if extra:
        raise ParameterError(
            f"params for {owner} have unknown key(s): {', '.join(extra)}; known keys: {', '.join(sorted(reference))}"
        )
    out = {}
    for key in reference:
        value = params[key]
        if isinstance(value, jax.core.Tracer):
            out[key] = value
            continue
        try:
            host = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise ParameterError(f"param {key!r} of {owner} must be a real number, got {value!r}") from err
        if not all_finite(host):
            raise ParameterError(f"param {key!r} of {owner} must be finite, got {value!r}")
        if key in positive and not (host > 0).all():
            raise ParameterError(f"param {key!r} of {owner} must be positive, got {value!r}")
        if exact_shape and host.shape != np.shape(reference[key]):
            raise ParameterError(
                f"param {key!r} of {owner} must have shape {np.shape(reference[key])} for one state, "
                f"got shape {host.shape}; batch with jax.vmap or simulate(..., batch_params=True)"
            )
        dtype_ = dtype or jnp.result_type(float)
        out[key] = np.asarray(host, dtype_) if as_numpy else jnp.asarray(value, dtype=dtype_)
    return out


def user_stacklevel() -> int:
    """The ``stacklevel`` for ``warnings.warn`` that names the first caller outside dynamo."""
    import inspect
    import os

    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # .../dynamo
    frame, level = inspect.currentframe().f_back, 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep):
        frame, level = frame.f_back, level + 1
    return level
