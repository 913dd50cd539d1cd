"""Reproducer of the XLA:CPU deadlock that dynamo._runtime works around (jaxlib 0.10.2).

Two independent batched ``solve`` calls per ``scan`` step: XLA's thunk executor runs both LU
custom calls at once on the intra-op pool, and each one fans its batch out onto that same
pool and waits for it. With every worker waiting, nothing runs: the process sits at 0 % CPU.

    python benchmarks/xla_cpu_deadlock.py            # 3 trials with the default pool, 3 with PJRT_NPROC=1
    python benchmarks/xla_cpu_deadlock.py --trials 5 --timeout 60

Each trial is a fresh process (the pool size is read once, at backend start) with
``--xla_cpu_multi_thread_eigen=false`` and ``JAX_CPU_ENABLE_ASYNC_DISPATCH=false`` set in both
arms, as dynamo's entry points had them before ``PJRT_NPROC=1`` was added. A trial that does not
finish within ``--timeout`` seconds is counted as hung. Prints one line per trial and a summary.
Measured on the 2-core development machine (2026-12-18): default 3 of 3 hung (CPU time flat at
4 s), ``PJRT_NPROC=1`` 3 of 3 finished in 6.4–8.1 s.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

BATCH, STEPS, N = 1024, 100, 12


def child() -> None:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)

    def step(x, _):
        A = jnp.eye(N) * 3.0 + 0.1 * jnp.outer(jnp.sin(x), jnp.cos(x))
        B = jnp.eye(N) * 2.0 + 0.1 * jnp.outer(jnp.cos(x), jnp.sin(x))
        return 0.5 * (jnp.linalg.solve(A, x) + jnp.linalg.solve(B, x + 1.0)), None

    run = jax.jit(jax.vmap(lambda x0: jax.lax.scan(step, x0, None, length=STEPS)[0]))
    x0 = jnp.linspace(0.1, 1.0, BATCH * N).reshape(BATCH, N)
    for i in range(5):
        run(x0 + i).block_until_ready()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a trial counts as hung")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child()
        return 0
    base = {k: v for k, v in os.environ.items() if k != "PJRT_NPROC"}
    base["XLA_FLAGS"] = (base.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
    base["JAX_CPU_ENABLE_ASYNC_DISPATCH"] = "false"
    summary = []
    for label, extra in (("default pool", {}), ("PJRT_NPROC=1", {"PJRT_NPROC": "1"})):
        finished, times = 0, []
        for trial in range(args.trials):
            t0 = time.perf_counter()
            try:
                subprocess.run(
                    [sys.executable, __file__, "--child"], env={**base, **extra}, timeout=args.timeout, check=True
                )
                finished += 1
                times.append(time.perf_counter() - t0)
                print(f"{label:14s} trial {trial + 1}: finished in {times[-1]:.1f} s", flush=True)
            except subprocess.TimeoutExpired:
                print(f"{label:14s} trial {trial + 1}: hung (> {args.timeout:g} s)", flush=True)
        summary.append(
            f"{label}: {finished}/{args.trials} finished" + (f" ({min(times):.1f}-{max(times):.1f} s)" if times else "")
        )
    print("; ".join(summary), f"[{os.cpu_count()} CPUs]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
