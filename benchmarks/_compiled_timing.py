"""Shared by the XLA:CPU flag benchmarks: compile a function and time the compiled program."""

import time


def compile_and_time(fn, args, calls=10):
    """``(compiled, compile_s, best_s)``: ``jax.jit(fn).lower(*args).compile()`` and the best
    of ``calls`` runs of the compiled program alone (no Python dispatch of ``jit``), after a
    warm-up call."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    best = float("inf")
    for _ in range(calls):
        t = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t)
    return compiled, compile_s, best
