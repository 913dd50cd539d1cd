"""Process-level XLA settings for dynamo's own entry points (the CLI, the test suite).

The hang these settings prevent (jaxlib 0.10.2, XLA:CPU): XLA's thunk executor runs
independent operations of one program at the same time on the client's intra-op pool
(``tf_XLAEigen``, one thread per core). A *batched* LAPACK custom call (LU, Cholesky …, which
``vmap`` makes of every ``solve``/``det``/``expm`` in a rollout) splits its batch into chunks,
schedules them onto that same pool and blocks until they are done. When every pool worker
is such a blocked LAPACK call, no worker is left to run the chunks: a deadlock, at 0 % CPU.
gdb on a stalled ``dynamo run configs/flexpar_ct.toml`` (2026-12-18) shows exactly that: both
``tf_XLAEigen`` workers in ``LuDecomposition::Kernel → jax::ParallelBatchMap →
BlockingCounter::Wait``, the main thread in ``CpuPjRtRawLoadedExecutable::Execute``.
``benchmarks/xla_cpu_deadlock.py`` (two independent batched solves per scan step, no dynamo
code) hangs 3 of 3 times on this 2-core machine with the default pool, and finishes 3 of 3
times in 7 s with ``PJRT_NPROC=1``.

``PJRT_NPROC=1`` sizes the intra-op pool to one thread: the LAPACK kernels then run their
batch inline (they only fan out onto a pool of several threads), so nothing can wait for a
worker. The earlier settings stay: ``--xla_cpu_multi_thread_eigen=false`` avoids the same
re-entrancy in Eigen/FFT kernels (PyAutoFit issues #1528/#1530), and
``jax_cpu_enable_async_dispatch=False`` runs CPU computations on the calling thread. The
cost is intra-op parallelism, which the test suite gets back from its xdist workers.
Library imports never change process state; only entry points call
:func:`configure_xla_cpu`, before JAX's backend starts.
"""

from __future__ import annotations

import os
import sys

FLAG = "--xla_cpu_multi_thread_eigen=false"

__all__ = ["configure_xla_cpu", "FLAG"]


def configure_xla_cpu() -> None:
    """Set ``PJRT_NPROC=1`` and add :data:`FLAG` to ``XLA_FLAGS`` (each unless the user set it).

    Also sets ``JAX_CPU_ENABLE_ASYNC_DISPATCH=false`` (unless set), which JAX reads when
    its CPU client is created. Must run before the first JAX computation (XLA reads these
    once, at backend start); ``DYNAMO_XLA_EIGEN_THREADS=1`` opts out of all three (e.g.
    for CPU benchmarks, which measure XLA's default threading).
    """
    if os.environ.get("DYNAMO_XLA_EIGEN_THREADS") == "1":
        return
    os.environ.setdefault("PJRT_NPROC", "1")
    os.environ.setdefault("JAX_CPU_ENABLE_ASYNC_DISPATCH", "false")
    if "jax" in sys.modules:  # the option was read at import: set it too (before the backend starts)
        sys.modules["jax"].config.update(
            "jax_cpu_enable_async_dispatch", os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"].lower() in ("1", "true")
        )
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + FLAG).strip()
