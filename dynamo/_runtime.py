"""Process-level XLA settings for dynamo's own entry points (the CLI, the test suite).

The hang these settings prevent (jaxlib 0.10.2, XLA:CPU): XLA's thunk executor runs
independent operations of one program at the same time on the client's intra-op pool
(``tf_XLAEigen``, one thread per core). A *batched* LAPACK custom call (LU, Cholesky …, which
``vmap`` makes of every ``solve``/``det``/``expm`` in a rollout) splits its batch into chunks,
schedules them onto that same pool and blocks until they are done. When every pool worker
is such a blocked LAPACK call, no worker is left to run the chunks: a deadlock, at 0 % CPU.
``benchmarks/xla_cpu_deadlock.py`` reproduces it without dynamo code (the stack traces and
runs: docs/runtime.md#lapack-deadlock).

``PJRT_NPROC=1`` sizes the intra-op pool to one thread: the LAPACK kernels then run their
batch inline (they only fan out onto a pool of several threads), so nothing can wait for a
worker. The earlier settings stay: ``--xla_cpu_multi_thread_eigen=false`` avoids the same
re-entrancy in Eigen/FFT kernels (PyAutoFit issues #1528/#1530; docs/runtime.md#eigen-pool),
and ``jax_cpu_enable_async_dispatch=False`` runs CPU computations on the calling thread
(docs/runtime.md#async-dispatch). The cost is intra-op parallelism, which the test suite gets
back from its xdist workers.

A performance setting rides along: ``--xla_cpu_experimental_ynn_fusion_type=-reduce``
(:data:`YNN_FLAG`). jaxlib 0.10.2 hands reductions to YNNPACK ("__ynn_fusion" custom
fusions). On dynamo's batch-last kernels, which are broadcast products reduced over axes of
length 3 to 6, those fusions made the compiled programs many times slower than XLA's own
loop fusions (``benchmarks/xla_cpu_ynn.py`` compares both settings:
docs/runtime.md#ynnpack-reduce-fusions). The flag keeps those reductions in XLA's loop
fusions. It changes no results beyond summation order.

Library imports never change process state; only entry points call
:func:`configure_xla_cpu`, before JAX's backend starts.
"""

from __future__ import annotations

import os
import sys

FLAG = "--xla_cpu_multi_thread_eigen=false"
YNN_FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"

__all__ = ["configure_xla_cpu", "one_cpu_device_per_core", "FLAG", "YNN_FLAG"]


def _add_flag(flag: str) -> None:
    name = flag.split("=")[0].lstrip("-")
    flags = os.environ.get("XLA_FLAGS", "")
    if name not in flags:  # a user's own setting wins
        os.environ["XLA_FLAGS"] = (flags + " " + flag).strip()


def configure_xla_cpu(threading: bool = True) -> None:
    """Add :data:`YNN_FLAG` to ``XLA_FLAGS`` and, with ``threading``, set ``PJRT_NPROC=1``
    and add :data:`FLAG` (each unless the user set it).

    ``threading`` also sets ``JAX_CPU_ENABLE_ASYNC_DISPATCH=false`` (unless set), which JAX
    reads when its CPU client is created. Must run before the first JAX computation (XLA
    reads these once, at backend start). ``threading=False`` (``dynamo bench``, which
    measures XLA's default threading) and ``DYNAMO_XLA_EIGEN_THREADS=1`` skip the three
    threading settings.
    """
    _add_flag(YNN_FLAG)
    if not threading or os.environ.get("DYNAMO_XLA_EIGEN_THREADS") == "1":
        return
    os.environ.setdefault("PJRT_NPROC", "1")
    os.environ.setdefault("JAX_CPU_ENABLE_ASYNC_DISPATCH", "false")
    if "jax" in sys.modules:  # the option was read at import: set it too (before the backend starts)
        sys.modules["jax"].config.update(
            "jax_cpu_enable_async_dispatch", os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"].lower() in ("1", "true")
        )
    _add_flag(FLAG)


def one_cpu_device_per_core() -> bool:
    """Make JAX's CPU backend one device per core (``jax_num_cpu_devices``), so that
    ``devices="all"`` splits a batch over every core (``dynamo bench``'s ``*_sharded``
    variants); XLA:CPU otherwise runs most of a small-kernel rollout on one thread.

    Leaves a user's own setting (``JAX_NUM_CPU_DEVICES`` or
    ``--xla_force_host_platform_device_count``) alone, and does nothing once JAX's backend has
    started (the option is read then). Returns whether it set the option.
    """
    if os.environ.get("JAX_NUM_CPU_DEVICES") or "xla_force_host_platform_device_count" in os.environ.get(
        "XLA_FLAGS", ""
    ):
        return False
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except RuntimeError:  # the backend has started: the device count is fixed
        return False
    return True
