"""Sharding a batch axis over devices, on JAX's own machinery (``Mesh``, ``shard_map``).

Every batched computation in dynamo (rollouts of many states or parameter sets, stacked
regressors, tuning sweeps) is a ``vmap`` over a leading batch axis whose elements are
independent. :func:`shard_batched` runs such a function with that axis split over the
devices of a one-dimensional mesh (axis name ``"batch"``): each device runs the same
program on its slice, and no communication is needed. A batch that does not divide by the
number of devices is padded with copies of its last element, and the padding is cut from
the result, so any batch size works.

Several hosts: call ``jax.distributed.initialize()`` on every host first (see the JAX
multi-process guide); ``jax.devices()`` then lists the devices of all hosts, and
``batch_mesh()`` spans them. Each host must pass the same global inputs (dynamo's
functions take host arrays); the results are global arrays, addressable shard by shard.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Sequence, Union

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from dynamo.errors import InputError

__all__ = ["batch_mesh", "shard_batched", "Devices"]

AXIS = "batch"

#: ``None`` (no sharding), ``"all"`` (every local device), a list of devices, or a Mesh.
Devices = Union[None, str, Sequence[Any], Mesh]


def batch_mesh(devices: Devices = "all") -> Mesh:
    """One-dimensional mesh with axis ``"batch"`` over ``devices``.

    ``"all"``: every device of the default backend (all hosts after
    ``jax.distributed.initialize``); a list of devices; or a ready ``Mesh`` with a
    ``"batch"`` axis (returned as is).
    """
    if isinstance(devices, Mesh):
        if AXIS not in devices.axis_names:
            raise InputError(f"the mesh needs an axis named {AXIS!r}, got axes {devices.axis_names}")
        return devices
    if isinstance(devices, str):
        if devices != "all":
            raise InputError(f"devices must be None, 'all', a list of devices or a Mesh, got {devices!r}")
        devices = jax.devices()
    devices = list(devices)
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise InputError("devices must be a non-empty list of jax devices (e.g. jax.devices())")
    return Mesh(np.array(devices), (AXIS,))


def _pad_rows(x, total):
    extra = total - x.shape[0]
    if extra == 0:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)], axis=0)


@functools.lru_cache(maxsize=64)
def sharded_program(fn, mesh, batched):
    specs = tuple(PartitionSpec(AXIS) if b else PartitionSpec() for b in batched)
    # check_vma=False: the per-device program is an ordinary vmapped function (scans with
    # replicated initial carries, e.g. RK stages); no collectives are involved
    return jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=PartitionSpec(AXIS), check_vma=False))


def shard_batched(fn: Callable, args: Sequence[Any], batched: Sequence[bool], devices: Devices = "all"):
    """``fn(*args)`` with the leading axis of the ``batched`` args split over ``devices``.

    Args:
      fn: a function of ``args`` that maps over their leading axis independently (a
        ``vmap``): every output leaf has that leading batch axis. Pass the same (hashable)
        function object on every call so that its compilation is reused.
      args: pytrees; where ``batched[i]`` every leaf of ``args[i]`` has the batch axis
        ``(B, ...)``, the others are replicated on every device.
      batched: one bool per argument.
      devices: see :func:`batch_mesh`.

    Returns:
      ``fn(*args)``, equal to the unsharded call (each device runs the same per-element
      program; the batch is padded to a multiple of the device count and cut back).
    """
    mesh = batch_mesh(devices)
    batched = tuple(bool(b) for b in batched)
    if len(batched) != len(args) or not any(batched):
        raise InputError("shard_batched needs one 'batched' flag per argument, at least one True")
    sizes = {leaf.shape[0] for a, b in zip(args, batched) if b for leaf in jax.tree_util.tree_leaves(a)}
    if len(sizes) != 1:
        raise InputError(f"the batched arguments disagree on the batch size: {sorted(sizes)}")
    (size,) = sizes
    n_dev = mesh.devices.size
    total = -(-size // n_dev) * n_dev
    padded = [
        jax.tree_util.tree_map(lambda x: _pad_rows(jnp.asarray(x), total), a) if b else a for a, b in zip(args, batched)
    ]
    out = sharded_program(fn, mesh, batched)(*padded)
    if total == size:
        return out  # stays sharded over the devices
    return jax.tree_util.tree_map(lambda x: x[:size], out)
