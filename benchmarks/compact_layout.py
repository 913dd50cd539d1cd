"""The trigonometric forms in the batch_first layout: vmapped over states, or transposed to
the native batch-last program (what dynamo.fast does for "trigonometric_compact" since
2026-12-21). Both variants are built here side by side and timed interleaved (best of 6
rounds of 0.2 s each), RK4 rollout of 20 steps and q̈, float64, published parameters:

    python benchmarks/compact_layout.py      # ~2 min on 2 cores
"""

import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)
from dynamo import compiled, forms, systems
from dynamo._core.integrators import explicit_rk_step

steps = 20


def make(s, form, p, transposed):
    n = s.n_dof

    def one(a, b):
        return forms.get(form).forward_dynamics(s, p, a, b, jnp.zeros_like(a))

    if transposed:
        acc_fn = lambda q, qd: one(q.T, qd.T).T
    else:
        acc_fn = jax.vmap(one)

    def vf(t, x):
        return jnp.concatenate([x[:, n:], acc_fn(x[:, :n], x[:, n:])], axis=1)

    @jax.jit
    def roll(x):
        return jax.lax.scan(
            lambda x, _: (explicit_rk_step(vf, jnp.zeros((), x.dtype), x, 1e-3, "rk4"), None), x, None, length=steps
        )[0]

    @jax.jit
    def fd(x):
        return acc_fn(x[:, :n], x[:, n:])

    return roll, fd


def t1(f, a):
    t = time.perf_counter()
    n = 0
    while time.perf_counter() - t < 0.2:
        jax.block_until_ready(f(a))
        n += 1
    return (time.perf_counter() - t) / n


for name, form in [
    ("phantom", "trigonometric"),
    ("phantom", "trigonometric_compact"),
    ("carm", "trigonometric_compact"),
]:
    s = systems.load(name)
    n = s.n_dof
    p = compiled(s, form, jnp.float64).prepare()
    for B in [256, 4096]:
        x = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, size=(B, 2 * n)))
        fs = {k: make(s, form, p, k) for k in (False, True)}
        for k in fs:
            [jax.block_until_ready(f(x)) for f in fs[k]]
        best = {(k, i): 1e9 for k in fs for i in (0, 1)}
        for _ in range(6):
            for k in fs:
                for i in (0, 1):
                    best[k, i] = min(best[k, i], t1(fs[k][i], x))
        print(
            name,
            form,
            B,
            f"rollout transposed/vmapped {best[False, 0] / best[True, 0]:.2f}x  fd {best[False, 1] / best[True, 1]:.2f}x  (vmapped rollout {B * steps / best[False, 0]:.3g} steps/s)",
            flush=True,
        )
