"""Experiment: phantom's autodiff M and bias — vmapped as is, with every dot_general rewritten as
multiply-and-sum, and re-evaluated batch-last (structure of arrays) — against the closed form.

XLA:CPU runs each batched dot of 3x3 matrices as a small-matmul call per state; the phantom's
autodiff M has 56 such dots and its bias 165. This script re-evaluates the jaxpr of the vmapped
function with each dot_general replaced by broadcast-multiply and a sum over the contracted
axis (an exact rewrite; results agree to 1e-16), and times both at batch 1024, float64.
The batch-last evaluator (:func:`batch_last_map`) re-runs the one-state jaxpr with the batch
as every value's last axis. Each variant prints states/s, compile time, and XLA's cost
analysis per state (flops, bytes accessed), which shows how much more arithmetic the autodiff
program does than the closed form. Not used by the library. Run:
XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=-reduce python benchmarks/dot_general_rewrite.py [batch]
"""

import math
import sys
import time
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
from jax.extend import core as jcore

jax.config.update("jax_enable_x64", True)

from dynamo import _bench, forms  # noqa: E402


def _dot_as_mul_sum(lhs, rhs, dimension_numbers, preferred_element_type=None, **_):
    (lc, rc), (lb, rb) = dimension_numbers
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    L = jnp.transpose(lhs, list(lb) + lf + list(lc))
    R = jnp.transpose(rhs, list(rb) + rf + list(rc))
    batch = L.shape[: len(lb)]
    free_l = L.shape[len(lb) : len(lb) + len(lf)]
    free_r = R.shape[len(rb) : len(rb) + len(rf)]
    contracted = math.prod(L.shape[len(lb) + len(lf) :])
    L = L.reshape(batch + free_l + (1,) * len(free_r) + (contracted,))
    R = R.reshape(batch + (1,) * len(free_l) + free_r + (contracted,))
    out = jnp.sum(L * R, axis=-1)  # dot_general's output order: batch, lhs free, rhs free
    return out if preferred_element_type is None else out.astype(preferred_element_type)


def _eval(jaxpr, consts, *args):
    env = dict(zip(jaxpr.constvars, consts)) | dict(zip(jaxpr.invars, args))
    read = lambda v: v.val if isinstance(v, jcore.Literal) else env[v]  # noqa: E731
    for eqn in jaxpr.eqns:
        invals = [read(v) for v in eqn.invars]
        if eqn.primitive.name == "dot_general":
            outs = [_dot_as_mul_sum(*invals, **eqn.params)]
        elif eqn.primitive.name in ("pjit", "jit"):
            outs = _eval(eqn.params["jaxpr"].jaxpr, eqn.params["jaxpr"].consts, *invals)
        else:
            outs = eqn.primitive.bind(*invals, **eqn.params)
            outs = outs if eqn.primitive.multiple_results else [outs]
        env.update(zip(eqn.outvars, outs))
    return [read(v) for v in jaxpr.outvars]


def without_dots(f):
    def g(*args):
        closed = jax.make_jaxpr(f)(*args)
        out = _eval(closed.jaxpr, closed.consts, *args)
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(jax.eval_shape(f, *args)), out)

    return g


# ---------------------------------------------------------------------------
# batch-last (structure-of-arrays) re-evaluation of a one-state jaxpr: every batched value
# carries the batch as its LAST axis, so each scalar op of the one-state program is one
# op on a length-B vector; dot_generals become multiply-and-sum
# ---------------------------------------------------------------------------

#: primitives applied elementwise (operands of one shape, or scalars)
_ELEMENTWISE = frozenset(
    """
abs acos acosh add add_any and asin asinh atan atan2 atanh cbrt ceil clamp convert_element_type cos cosh
div eq erf erf_inv erfc exp exp2 expm1 floor ge gt integer_pow is_finite le lgamma log log1p logistic
lt max min mul ne neg nextafter not or pow reduce_precision rem round rsqrt select_n sign sin sinh
sqrt square stop_gradient sub tan tanh xor copy copy_p real imag conj
""".split()
)
#: reductions over ``axes`` of the one-state shape (the trailing batch axis is never reduced)
_REDUCTIONS = frozenset("reduce_sum reduce_max reduce_min reduce_prod reduce_and reduce_or argmax argmin".split())
#: reductions along one ``axis`` / ``dimension``
_AXIS_OPS = frozenset("cumsum cumprod cummax cummin cumlogsumexp".split())
_CALLS = (
    "pjit",
    "jit",
    "closed_call",
    "core_call",
    "remat",
    "checkpoint",
    "custom_jvp_call",
    "custom_vjp_call",
    "custom_vjp_call_jaxpr",
)


class _B:
    """A batched value: ``x`` of shape ``(*one_state_shape, B)``."""

    __slots__ = ("x",)

    def __init__(self, x):
        self.x = x


def _widen(v, size):
    """Any value as a batched array of batch ``size``."""
    if isinstance(v, _B):
        return v.x
    v = jnp.asarray(v)
    return jnp.broadcast_to(v[..., None], v.shape + (size,))


def _dot_general(lhs, rhs, dimension_numbers, preferred_element_type=None, size=None, **_):
    """``dot_general`` on batch-last operands: the batch axis joins the batch dimensions."""
    (lc, rc), (lb, rb) = dimension_numbers
    L, R = _widen(lhs, size), _widen(rhs, size)
    out = _dot_as_mul_sum(
        L, R, ((lc, rc), (tuple(lb) + (L.ndim - 1,), tuple(rb) + (R.ndim - 1,))), preferred_element_type
    )
    return jnp.moveaxis(out, len(lb), -1)  # the batch comes out after the other batch dims


def _apply(eqn, invals, size):
    """Outputs (a list) of one equation, batched where any input is."""
    prim, params = eqn.primitive, dict(eqn.params)
    name = prim.name
    if name in _CALLS:
        inner = params.get("jaxpr") or params.get("call_jaxpr") or params.get("fun_jaxpr")
        if isinstance(inner, jcore.ClosedJaxpr):
            return _eval_batch_last(inner.jaxpr, inner.consts, invals, size)
        return _eval_batch_last(inner, (), invals, size)
    if not any(isinstance(v, _B) for v in invals):
        out = prim.bind(*invals, **params)
        return list(out) if prim.multiple_results else [out]
    if name == "dot_general":
        return [_B(_dot_general(*invals, size=size, **params))]
    if name in _ELEMENTWISE:
        # operands may mix one shape and rank 0 (lax broadcasts scalars): widen all to the output's
        full = tuple(eqn.outvars[0].aval.shape) + (size,)
        xs = [
            jnp.broadcast_to(v.x, full) if isinstance(v, _B) else jnp.broadcast_to(jnp.asarray(v)[..., None], full)
            for v in invals
        ]
        return [_B(prim.bind(*xs, **params))]
    (x, *rest) = invals
    if name == "broadcast_in_dim":
        params["shape"] = tuple(params["shape"]) + (size,)
        params["broadcast_dimensions"] = tuple(params["broadcast_dimensions"]) + (len(params["shape"]) - 1,)
        return [_B(prim.bind(_widen(x, size), *rest, **params))]
    if name == "reshape":
        if params.get("dimensions") is not None:
            raise NotImplementedError("batch_last_map: reshape with dimensions")
        params["new_sizes"] = tuple(params["new_sizes"]) + (size,)
        return [_B(prim.bind(_widen(x, size), *rest, **params))]
    if name == "transpose":
        perm = tuple(params["permutation"])
        params["permutation"] = perm + (len(perm),)
        return [_B(prim.bind(_widen(x, size), **params))]
    if name in ("squeeze", "expand_dims") or name in _REDUCTIONS or name in _AXIS_OPS:
        return [_B(prim.bind(_widen(x, size), **params))]
    if name in ("split", "unstack"):  # multiple results along a one-state axis
        return [_B(o) for o in prim.bind(_widen(x, size), **params)]
    if name in ("concatenate", "stack"):  # along a one-state axis: the batch stays last
        return [_B(prim.bind(*[_widen(v, size) for v in invals], **params))]
    if name == "slice":
        params["start_indices"] = tuple(params["start_indices"]) + (0,)
        params["limit_indices"] = tuple(params["limit_indices"]) + (size,)
        if params.get("strides") is not None:
            params["strides"] = tuple(params["strides"]) + (1,)
        return [_B(prim.bind(_widen(x, size), **params))]
    if name == "dynamic_slice":
        if any(isinstance(v, _B) for v in rest):
            raise NotImplementedError("batch_last_map: dynamic_slice at batched indices")
        params["slice_sizes"] = tuple(params["slice_sizes"]) + (size,)
        zero = jnp.zeros((), rest[0].dtype) if rest else 0
        return [_B(prim.bind(_widen(x, size), *rest, zero, **params))]
    if name == "dynamic_update_slice":
        update, *idx = rest
        if any(isinstance(v, _B) for v in idx):
            raise NotImplementedError("batch_last_map: dynamic_update_slice at batched indices")
        zero = jnp.zeros((), idx[0].dtype) if idx else 0
        return [_B(prim.bind(_widen(x, size), _widen(update, size), *idx, zero, **params))]
    if name == "pad":
        value = rest[0]
        if isinstance(value, _B):
            raise NotImplementedError("batch_last_map: pad with a batched padding value")
        params["padding_config"] = tuple(params["padding_config"]) + ((0, 0, 0),)
        return [_B(prim.bind(_widen(x, size), value, **params))]
    raise NotImplementedError(
        f"batch_last_map: primitive {name!r} on a batched value is not supported; "
        "use jax.vmap(fn, in_axes=-1, out_axes=-1)"
    )


def _eval_batch_last(jaxpr, consts, args, size):
    env = {}
    read = lambda v: v.val if isinstance(v, jcore.Literal) else env[v]  # noqa: E731
    env.update(zip(jaxpr.constvars, consts))
    env.update(zip(jaxpr.invars, args))
    for eqn in jaxpr.eqns:
        outs = _apply(eqn, [read(v) for v in eqn.invars], size)
        env.update(zip(eqn.outvars, outs))
    return [read(v) for v in jaxpr.outvars]


def batch_last_map(fn: Callable, batched: Sequence[bool]) -> Callable:
    """``fn`` mapped over a trailing batch axis, as structure of arrays.

    Args:
      fn: a function of one state, ``fn(*args)`` → a pytree of arrays.
      batched: one bool per argument; every leaf of a batched argument has the batch as
        its last axis ``(..., B)``, the others are passed to every element as they are.

    Returns:
      ``g(*args)`` with every output leaf of shape ``(*one_state_shape, B)`` — what
      ``jax.vmap(fn, in_axes=(-1 or None, ...), out_axes=-1)(*args)`` returns.
    """
    batched = tuple(bool(b) for b in batched)

    def mapped(*args):
        if len(args) != len(batched):
            raise TypeError(f"batch_last_map: {len(batched)} batched flags for {len(args)} arguments")
        sizes = {jnp.shape(leaf)[-1] for a, b in zip(args, batched) if b for leaf in jax.tree_util.tree_leaves(a)}
        if len(sizes) != 1:
            raise ValueError(f"batch_last_map: the batched arguments disagree on the batch size: {sorted(sizes)}")
        (size,) = sizes
        one = [
            jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(jnp.shape(x)[:-1], jnp.result_type(x)), a) if b else a
            for a, b in zip(args, batched)
        ]
        # trace with the one-state shapes; unbatched arguments stay inputs of the jaxpr
        closed, out_shape = jax.make_jaxpr(fn, return_shape=True)(*one)
        flat = [(_B(leaf) if b else leaf) for a, b in zip(args, batched) for leaf in jax.tree_util.tree_leaves(a)]
        outs = _eval_batch_last(closed.jaxpr, closed.consts, flat, size)
        outs = [_widen(o, size) for o in outs]  # an output that does not depend on the batch
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(out_shape), outs)

    return mapped


def _per_state_cost(compiled, batch):
    ca = compiled.cost_analysis()
    ca = ca[0] if isinstance(ca, list) else ca
    return ca.get("flops", float("nan")) / batch, ca.get("bytes accessed", float("nan")) / batch


def main(batch=1024):
    model, system, _ = _bench._model("phantom")
    p = forms.FormData({k: jnp.asarray(v, jnp.float64) for k, v in model.params.items()})
    q, qd = _bench._states(system, batch, jnp.float64)
    closed_M, closed_bias = _bench._closed_form("phantom")
    cases = [
        (
            "M",
            lambda a, b: forms.Engine().mass_matrix_and_bias(model, p, a, jnp.zeros_like(a))[0],
            lambda a, b: closed_M(a, p.params),
        ),
        (
            "bias",
            lambda a, b: forms.Engine().mass_matrix_and_bias(model, p, a, b)[1],
            lambda a, b: closed_bias(a, b, p.params),
        ),
        ("M+bias linearized", lambda a, b: forms.Linearized().mass_matrix_and_bias(model, p, a, b), None),
    ]
    for name, fn, closed in cases:
        ref = jax.jit(jax.vmap(fn))(q, qd)
        variants = [
            ("dot_general", jax.jit(jax.vmap(fn)), (q, qd), lambda y: y),
            ("multiply-sum", jax.jit(without_dots(jax.vmap(fn))), (q, qd), lambda y: y),
            (
                "batch-last",
                jax.jit(batch_last_map(fn, (True, True))),
                (q.T, qd.T),
                lambda y: jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, -1, 0), y),
            ),
        ]
        if closed is not None:
            variants.append(("closed form", jax.jit(jax.vmap(closed)), (q, qd), lambda y: y))
        for tag, f, args, back in variants:
            t0 = time.time()
            c = f.lower(*args).compile()
            tc = time.time() - t0
            out = back(c(*args))
            err = max(
                float(jnp.max(jnp.abs(o - r)) / jnp.max(jnp.abs(r)))
                for o, r in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(ref))
            )
            best, t1 = 1e9, time.time()
            while time.time() - t1 < 1.5:
                t = time.time()
                jax.block_until_ready(c(*args))
                best = min(best, time.time() - t)
            hlo = c.as_text()
            flops, nbytes = _per_state_cost(c, batch)
            print(
                f"phantom {name:17} {tag:12}: {batch / best:.3g} states/s, compile {tc:.1f} s, "
                f"{flops:.3g} flops and {nbytes:.3g} bytes per state, fusions {hlo.count(' fusion(')}, "
                f"dots {hlo.count(' dot(')}, rel. diff {err:.1e}",
                flush=True,
            )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1024)
