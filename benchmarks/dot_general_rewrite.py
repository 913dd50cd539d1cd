"""Experiment: phantom's engine M and bias with every dot_general rewritten as multiply-and-sum.

XLA:CPU runs each batched dot of 3x3 matrices as a small-matmul call per state; the phantom's
autodiff M has 56 such dots and its bias 165. This script re-evaluates the jaxpr of the vmapped
function with each dot_general replaced by broadcast-multiply and a sum over the contracted
axis (an exact rewrite; results agree to 1e-16), and times both at batch 1024, float64.
Not used by the library. Run: XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type=-reduce
python benchmarks/dot_general_rewrite.py
"""
import math
import time

import jax
import jax.numpy as jnp
from jax.extend import core as jcore

jax.config.update("jax_enable_x64", True)

from dynamo import _bench, _fast  # noqa: E402


def _dot_as_mul_sum(lhs, rhs, dimension_numbers, preferred_element_type=None, **_):
    (lc, rc), (lb, rb) = dimension_numbers
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    L = jnp.transpose(lhs, list(lb) + lf + list(lc))
    R = jnp.transpose(rhs, list(rb) + rf + list(rc))
    batch = L.shape[:len(lb)]
    free_l = L.shape[len(lb):len(lb) + len(lf)]
    free_r = R.shape[len(rb):len(rb) + len(rf)]
    contracted = math.prod(L.shape[len(lb) + len(lf):])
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
    def g(x):
        closed = jax.make_jaxpr(f)(x)
        return _eval(closed.jaxpr, closed.consts, x)[0]
    return g


def main(batch=1024):
    model, system, _ = _bench._model("phantom")
    p = _fast._params(model, None, jnp.float64)
    q, _ = _bench._states(system, batch, jnp.float64)
    for name, fn in [("M", lambda a: _fast._M_b(model, "engine", a, jnp.zeros_like(a), p)[0]),
                     ("bias", lambda a: _fast._M_b(model, "engine", a, a, p)[1])]:
        ref = jax.jit(jax.vmap(fn))(q)
        for tag, f in (("dot_general", jax.jit(jax.vmap(fn))), ("multiply-sum", jax.jit(without_dots(jax.vmap(fn))))):
            t0 = time.time()
            c = f.lower(q).compile()
            tc = time.time() - t0
            err = float(jnp.max(jnp.abs(c(q) - ref)) / jnp.max(jnp.abs(ref)))
            best, t1 = 1e9, time.time()
            while time.time() - t1 < 1.5:
                t = time.time()
                c(q).block_until_ready()
                best = min(best, time.time() - t)
            hlo = c.as_text()
            print(f"phantom {name:4} {tag:12}: {batch / best:.3g} states/s, compile {tc:.1f} s, "
                  f"fusions {hlo.count(' fusion(')}, dots {hlo.count(' dot(')}, rel. diff {err:.1e}", flush=True)


if __name__ == "__main__":
    main()
