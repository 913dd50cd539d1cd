"""Per-call cost of dynamo.fast's public functions outside a jit, at one state (where the
compiled kernel takes microseconds, so this is the Python-side checking and dispatch), with
the published parameters (params=None) and with them given explicitly, float64:

    python benchmarks/call_overhead.py        # ~30 s
"""

import time

import jax
import jax.numpy as jnp

jax.config.update("jax_enable_x64", True)

from dynamo import fast, systems  # noqa: E402


def per_call_ms(f, calls=300):
    jax.block_until_ready(f())
    t = time.perf_counter()
    for _ in range(calls):
        jax.block_until_ready(f())
    return (time.perf_counter() - t) / calls * 1e3


print("| system | function | params=None | explicit params |")
print("|---|---|---|---|")
for name in ("phantom", "carm"):
    s = systems.load(name)
    q = jnp.full((s.n_dof,), 0.3)
    given = dict(s.params)
    for label, call in (
        ("dynamics", lambda p: fast.dynamics(s, q, q, p)),
        ("forward_dynamics", lambda p: fast.forward_dynamics(s, q, q, q, p)),
        ("inverse_dynamics", lambda p: fast.inverse_dynamics(s, q, q, q, p)),
    ):
        print(
            f"| {name} | {label} | {per_call_ms(lambda: call(None)):.3f} ms | "
            f"{per_call_ms(lambda: call(given)):.3f} ms |",
            flush=True,
        )
