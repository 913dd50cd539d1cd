"""Fixed-step RK4 rollouts in ``lax.scan``, batched with ``vmap``, differentiable end to end."""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._compiled import batched
from dynamo._core import engine
from dynamo._core.extras import require
from dynamo._core.memo import per_model, weak
from dynamo._core.integrators import TABLEAUS, explicit_rk_step, rk4_step
from dynamo._core.sharding import Devices, batch_mesh, shard_batched
from dynamo._core.validation import as_array, is_concrete, is_concrete_tree
from dynamo._forms import FORM_NAMES, ArticulatedBody, Engine, Form, FormData, Trigonometric, auto, resolve
from dynamo.errors import InputError, NonFiniteStateError
from dynamo.systems import System
from dynamo.systems.serial_arm import SerialArm

Array = jax.Array
Policy = Callable[[Array, Array, Any], Array]

__all__ = [
    "simulate",
    "Trajectory",
    "rk4_step",
    "explicit_rk_step",
    "energy_drift",
    "TABLEAUS",
    "SIMULATE_FORMS",
    "simulation_form",
]

#: The form names :func:`simulate` accepts (an alias of :data:`dynamo.forms.FORM_NAMES`; a
#: :class:`dynamo.forms.Form` object works too). ``"jacobian"`` and ``"aba"`` need a rigid
#: chain (a ``SerialArm``).
SIMULATE_FORMS = FORM_NAMES


class Trajectory(NamedTuple):
    """A rollout sampled every ``save_every`` steps (``T = steps // save_every + 1`` samples).

    Attributes:
      t: ``(T,)`` sample times, s.
      q, qd: ``(*batch, T, n)`` coordinates and velocities.
      u: ``(*batch, T, m)`` the input at each sample (zeros for a passive rollout).
    """

    t: Array
    q: Array
    qd: Array
    u: Array


def _input(system: System, policy: Optional[Policy], t, x, policy_params):
    if policy is None:
        return jnp.zeros((system.n_inputs,), x.dtype)
    return jnp.asarray(policy(t, x, policy_params), x.dtype)


def _rollout_one(
    model, policy, steps, save_every, method, form: Form, params, coefficients, policy_params, q0, qd0, t0, dt
):
    system = model.system if isinstance(model, SerialArm) else model
    n = system.n_dof
    # concrete parameters come prepared (the coefficients computed once, before tracing);
    # traced ones (batch_params, jax.grad) are prepared here, differentiably, once per rollout
    data = (
        form.prepare(model, params)
        if coefficients is None and isinstance(form, Trigonometric)
        else FormData(params, coefficients)
    )

    def vector_field(t, x):
        q, qd = x[:n], x[n:]
        u = _input(system, policy, t, x, policy_params)
        return jnp.concatenate([qd, form.forward_dynamics(model, data, q, qd, u)])

    def inner(carry, _):
        t, x = carry
        return (t + dt, explicit_rk_step(vector_field, t, x, dt, method)), None

    def outer(carry, _):
        carry, _ = jax.lax.scan(inner, carry, None, length=save_every)
        t, x = carry
        return carry, (x, _input(system, policy, t, x, policy_params))

    x0 = jnp.concatenate([q0, qd0])
    u0 = _input(system, policy, t0, x0, policy_params)
    _, (xs, us) = jax.lax.scan(outer, (t0, x0), None, length=steps // save_every)
    xs = jnp.concatenate([x0[None], xs], axis=0)
    us = jnp.concatenate([u0[None], us], axis=0)
    return xs[:, :n], xs[:, n:], us


def _rollout_stack(
    model,
    policy,
    steps,
    save_every,
    method,
    form: Form,
    layout,
    unroll,
    params,
    coefficients,
    policy_params,
    q0,
    qd0,
    t0,
    dt,
):
    """A batch of states under one parameter set, as one stack: ``q0 (B, n)`` (batch_first)
    or ``(n, B)`` (batch_last); q̈ by :func:`dynamo._compiled.batched` (the native batch-last
    program of the rigid-chain and trigonometric forms where they apply, else vmapped).
    Returns ``q, qd (B, T, n)``, ``u (B, T, m)``."""
    system = model.system if isinstance(model, SerialArm) else model
    n = system.n_dof
    axis = 0 if layout == "batch_last" else 1  # the state axis (the batch axis is the other)
    data = (
        form.prepare(model, params)
        if coefficients is None and isinstance(form, Trigonometric)
        else FormData(params, coefficients)
    )
    acc = batched(lambda q, qd, u: form.forward_dynamics(model, data, q, qd, u), form, model, layout, 2)

    def inputs(t, x):
        if policy is None:
            shape = (system.n_inputs, x.shape[1]) if layout == "batch_last" else (x.shape[0], system.n_inputs)
            return jnp.zeros(shape, x.dtype)
        one = lambda x_: jnp.asarray(policy(t, x_, policy_params), x.dtype)  # noqa: E731
        return jax.vmap(one, in_axes=1 - axis, out_axes=1 - axis)(x)  # over the batch axis

    def split(x):
        return jax.lax.slice_in_dim(x, 0, n, axis=axis), jax.lax.slice_in_dim(x, n, 2 * n, axis=axis)

    def vector_field(t, x):
        q, qd = split(x)
        return jnp.concatenate([qd, acc(q, qd, inputs(t, x))], axis=axis)

    def inner(carry, _):
        t, x = carry
        return (t + dt, explicit_rk_step(vector_field, t, x, dt, method, unroll=unroll)), None

    def outer(carry, _):
        carry, _ = jax.lax.scan(inner, carry, None, length=save_every)
        t, x = carry
        return carry, (x, inputs(t, x))

    x0 = jnp.concatenate([q0, qd0], axis=axis)
    u0 = inputs(t0, x0)
    _, (xs, us) = jax.lax.scan(outer, (t0, x0), None, length=steps // save_every)
    xs = jnp.concatenate([x0[None], xs], axis=0)  # (T, B, 2n) or (T, 2n, B)
    us = jnp.concatenate([u0[None], us], axis=0)
    if layout == "batch_last":
        xs, us = jnp.transpose(xs, (2, 0, 1)), jnp.transpose(us, (2, 0, 1))
    else:
        xs, us = jnp.swapaxes(xs, 0, 1), jnp.swapaxes(us, 0, 1)
    return xs[..., :n], xs[..., n:], us


def _rollout_batch(
    model, policy, steps, save_every, method, form, layout, unroll, params, coefficients, policy_params, q0, qd0, t0, dt
):
    # q0 arrives batch-first (B, n) in either layout (so that shard_batched can split it)
    if layout == "batch_last":
        q0, qd0 = q0.T, qd0.T
    return _rollout_stack(
        model,
        policy,
        steps,
        save_every,
        method,
        form,
        layout,
        unroll,
        params,
        coefficients,
        policy_params,
        q0,
        qd0,
        t0,
        dt,
    )


def _rollout(
    system,
    policy,
    steps,
    save_every,
    method,
    form,
    batch_states,
    batch_params,
    params,
    coefficients,
    policy_params,
    q0,
    qd0,
    t0,
    dt,
):
    fn = functools.partial(_rollout_one, system, policy, steps, save_every, method, form)
    if batch_states or batch_params:
        in_axes = (
            0 if batch_params else None,
            None,
            None,
            0 if batch_states else None,
            0 if batch_states else None,
            None,
            None,
        )
        fn = jax.vmap(fn, in_axes=in_axes)
    return fn(params, coefficients, policy_params, q0, qd0, t0, dt)


@per_model(64)
def _rollout_fn(
    system, policy, steps, save_every, method, form, batch_states, batch_params, layout="batch_first", unroll=False
):
    """One function object per static configuration (so a sharded compile is reused), kept
    per system and referring to it weakly."""
    model = weak(system)
    if batch_states and not batch_params:

        def fn(params, coefficients, policy_params, q0, qd0, t0, dt):
            return _rollout_batch(
                model(),
                policy,
                steps,
                save_every,
                method,
                form,
                layout,
                unroll,
                params,
                coefficients,
                policy_params,
                q0,
                qd0,
                t0,
                dt,
            )
    else:

        def fn(params, coefficients, policy_params, q0, qd0, t0, dt):
            return _rollout(
                model(),
                policy,
                steps,
                save_every,
                method,
                form,
                batch_states,
                batch_params,
                params,
                coefficients,
                policy_params,
                q0,
                qd0,
                t0,
                dt,
            )

    return jax.jit(fn)  # jitted here, not with the system as a static argument: JAX's caches would hold it


def simulate(
    system: System,
    q0,
    qd0,
    *,
    dt: float,
    steps: int,
    params=None,
    policy: Optional[Policy] = None,
    policy_params: Any = None,
    save_every: int = 1,
    batch_params: bool = False,
    t0: float = 0.0,
    check_finite: bool = True,
    progress: bool = False,
    method: str = "rk4",
    devices: Devices = None,
    form: str = "auto",
    layout: str = "batch_first",
    unroll_stages: bool = False,
) -> Trajectory:
    """Roll out ``system`` with fixed-step RK4 (or another ``method``) from ``(q0, qd0)``.

    The input is ``u = policy(t, x, policy_params)`` with ``x = concat(q, q̇)`` ``(2n,)``,
    evaluated at every RK4 stage (a continuous-time controller); without a policy the
    rollout is passive (``u = 0``). The whole rollout is one ``lax.scan`` under ``jit``;
    ``jax.grad`` of any loss on the returned trajectory with respect to ``params``,
    ``policy_params`` or the initial state works.

    Args:
      system: a :class:`~dynamo.systems.System` (a user's own: ``dynamo.System(L,
        q_names=(...), params={...})``), or a ``SerialArm`` (a rigid chain read from MJCF).
      q0: ``(n,)`` or ``(B, n)`` initial state; with ``layout="batch_last"``
        ``(n,)`` or ``(n, B)``.
      qd0: initial velocities, the shape of ``q0``.
      dt: step, s.
      steps: number of RK4 steps (a multiple of ``save_every``).
      params: parameter dict (default: the system's published values). With
        ``batch_params=True`` every value has a leading batch axis ``(P,)`` and the rollout
        is vmapped over it — together with a state batch, ``B`` must equal ``P``.
      save_every: keep every k-th state.
      check_finite: when the result is concrete, raise :class:`NonFiniteStateError` naming
        the first non-finite sample and batch index.
      progress: show a progress bar (runs the rollout in chunks; not under ``jax.grad``).
      method: explicit Runge–Kutta method, one of ``TABLEAUS`` (``"rk4"``, ``"rk38"``,
        ``"midpoint"``).
      devices: shard the batch (states and/or parameter sets) over devices: ``"all"``,
        a list of devices or a ``Mesh`` with a ``"batch"`` axis (see
        :func:`dynamo.sharding.batch_mesh`); ``None`` runs on the default device. The
        result equals the unsharded one (bit-identical, or within one ulp where XLA
        vectorises the per-device batch shape differently); any batch size works.
      form: how q̈ is computed: a :class:`dynamo.forms.Form` or its name (``SIMULATE_FORMS``).
        ``"auto"`` (default) takes a
        trigonometric form of :mod:`dynamo.fast` where it applies (natural Lagrangians of
        rigid bodies: the PHANToM; for plans of more than 64 terms, such as the C-arm's, its
        compact program; with traced or batched parameters only plans of at most 64 terms)
        and the ``"engine"`` elsewhere; every form gives the
        engine's q̈ to ~1e-12 in float64 (tested), the trigonometric one compiles and runs
        far faster (docs/performance.md#simulate-first-call).
      layout: ``"batch_first"`` (default) or ``"batch_last"``: a batch of states as one
        ``(n, B)`` stack (structure of arrays), which the rigid-chain and trigonometric forms
        run as broadcast products without ``vmap`` (the layout meant for GPUs). Not with
        ``batch_params``.
      unroll_stages: write the Runge–Kutta stages out instead of scanning over them (fewer
        loop iterations, a larger program).

    Returns:
      :class:`Trajectory` with ``q, qd: (*batch, T, n)``, ``u: (*batch, T, m)``; with
      ``layout="batch_last"`` and a batch, ``q, qd: (T, n, B)`` and ``u: (T, m, B)``.
    """
    model = system
    if isinstance(system, SerialArm):
        system = system.system
    if not isinstance(system, System):
        raise InputError(
            f"simulate needs a dynamo.System, got {type(system).__name__}: wrap a Lagrangian as "
            "dynamo.System(L, q_names=(...), params={...})"
        )
    n = system.n_dof
    if layout not in ("batch_first", "batch_last"):
        raise InputError(f"layout must be one of batch_first, batch_last, got {layout!r}")
    if layout == "batch_last":
        for name, x in (("q0", q0), ("qd0", qd0)):
            if np.ndim(x) not in (1, 2) or np.shape(x)[0] != n:
                raise InputError(f"{name} must have shape ({n},) or ({n}, B) (batch_last), got {np.shape(x)}")
        if batch_params:
            raise InputError("batch_params=True takes batch_first states: layout='batch_last' is for one parameter set")
        q0, qd0 = jnp.asarray(q0).T, jnp.asarray(qd0).T  # batch-first inside; the program runs batch-last
    q0 = as_array(q0, "q0", (n,), batch=None)
    qd0 = as_array(qd0, "qd0", (n,), batch=None, dtype=q0.dtype)
    if q0.shape != qd0.shape:
        raise InputError(f"q0 and qd0 must have the same shape, got {q0.shape} and {qd0.shape}")
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InputError(f"steps must be a positive integer, got {steps!r}")
    if not isinstance(save_every, (int, np.integer)) or save_every < 1 or steps % save_every:
        raise InputError(f"save_every must be a positive divisor of steps={steps}, got {save_every!r}")
    if is_concrete(dt) and not _positive_finite_scalar(dt):
        raise InputError(f"dt must be a positive finite time step in s, got {dt!r}")
    if method not in TABLEAUS:
        raise InputError(f"method must be one of {', '.join(TABLEAUS)}, got {method!r}")
    params_in = params
    params = system.check_params(params) if batch_params else system.one_state_params(params)
    batch_states = q0.ndim == 2
    if batch_params:
        sizes = {jnp.shape(v)[0] if jnp.ndim(v) else None for v in params.values()}
        if len(sizes) != 1 or None in sizes:
            raise InputError("with batch_params=True every param needs the same leading batch axis")
        (size,) = sizes
        if batch_states and q0.shape[0] != size:
            raise InputError(f"state batch {q0.shape[0]} and parameter batch {size} differ")
    dtype = q0.dtype
    # the caller's values decide (check_params makes tracers of constants under a jit)
    traced = batch_params or not is_concrete_tree(system.params if params_in is None else params_in)
    form = simulation_form(model, form, traced)
    if policy is not None:
        _check_policy(system, policy, policy_params, dtype)
    coefficients = None
    if not traced and isinstance(form, Trigonometric):  # concrete: computed once, cached
        raw = system.params if params_in is None else params_in
        coefficients = form.prepare(model, {k: np.asarray(raw[k], dtype) for k in params}).coefficients
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), params)
    dt = jnp.asarray(dt, dtype)
    t0 = jnp.asarray(t0, dtype)

    if devices is not None:
        batch_mesh(devices)  # validate before any work
        if not (batch_states or batch_params):
            raise InputError("devices= shards a batch: give q0, qd0 of shape (B, n) or batch_params=True")

    def run(q_start, qd_start, t_start, n_steps):
        fn = _rollout_fn(
            model,
            policy,
            int(n_steps),
            int(save_every),
            method,
            form,
            batch_states,
            batch_params,
            layout,
            bool(unroll_stages),
        )
        args = (params, coefficients, policy_params, q_start, qd_start, t_start, dt)
        if devices is None:
            return fn(*args)
        return shard_batched(fn, args, (batch_params, False, False, batch_states, batch_states, False, False), devices)

    if progress and is_concrete(q0):
        tqdm = require("tqdm.auto", "progress", alternative="pass progress=False").tqdm

        samples = steps // save_every
        chunk = max(1, samples // 20) * save_every
        pieces_q, pieces_qd, pieces_u = [], [], []
        q_start, qd_start, done = q0, qd0, 0
        with tqdm(total=steps, desc=f"{system.name} rollout", unit="step") as bar:
            while done < steps:
                k = min(chunk, steps - done)
                q_c, qd_c, u_c = run(q_start, qd_start, t0 + done * dt, k)
                keep = slice(None) if done == 0 else slice(1, None)
                pieces_q.append(q_c[..., keep, :])
                pieces_qd.append(qd_c[..., keep, :])
                pieces_u.append(u_c[..., keep, :])
                q_start, qd_start = q_c[..., -1, :], qd_c[..., -1, :]
                done += k
                bar.update(k)
        q, qd, u = (jnp.concatenate(p, axis=-2) for p in (pieces_q, pieces_qd, pieces_u))
    else:
        q, qd, u = run(q0, qd0, t0, steps)
    t = t0 + dt * save_every * jnp.arange(steps // save_every + 1, dtype=dtype)
    if check_finite and is_concrete(q):
        _raise_if_non_finite(system, q, qd, save_every)
    if layout == "batch_last" and batch_states:
        q, qd, u = (jnp.transpose(x, (1, 2, 0)) for x in (q, qd, u))
    return Trajectory(t=t, q=q, qd=qd, u=u)


def simulation_form(model, form, traced: bool) -> Form:
    """The :class:`~dynamo.forms.Form` :func:`simulate` uses for ``form`` (a name, a Form or
    ``"auto"``): ``auto`` takes :func:`dynamo.forms.auto`'s choice where that is a
    trigonometric form (the compact program for large plans: the C-arm, the 6-DOF reference
    arm's 971 terms) or a rigid-chain form, else the engine (the continuum robots, the
    flexible-joint manipulator; ``traced``: parameters traced or batched)."""
    if form == "auto":
        chosen = auto(model, forward_dynamics_only=True, traced=traced)
        return chosen if isinstance(chosen, (Trigonometric, ArticulatedBody)) else Engine()
    return resolve(model, form, forward_dynamics_only=True, traced=traced)


def _positive_finite_scalar(x) -> bool:
    if isinstance(x, (str, bytes, bool)) or np.ndim(x) != 0:
        return False
    try:
        value = float(x)
    except (TypeError, ValueError):
        return False
    return bool(np.isfinite(value) and value > 0)


def _check_policy(system: System, policy, policy_params, dtype) -> None:
    """The policy must map ``(t (), x (2n,), policy_params)`` to ``u (m,)`` (checked abstractly)."""
    m = system.n_inputs
    want = f"policy(t, x, policy_params) must return the input u of shape ({m},)"
    t = jax.ShapeDtypeStruct((), dtype)
    x = jax.ShapeDtypeStruct((2 * system.n_dof,), dtype)
    try:
        out = jax.eval_shape(lambda t_, x_, p_: jnp.asarray(policy(t_, x_, p_)), t, x, policy_params)
    except (TypeError, ValueError) as err:
        first = (str(err).splitlines() or [type(err).__name__])[0]
        raise InputError(f"{want}: {first}") from None
    if tuple(out.shape) != (m,):
        raise InputError(f"{want}, got shape {tuple(out.shape)}")


def _raise_if_non_finite(system: System, q, qd, save_every: int) -> None:
    finite = np.isfinite(np.asarray(q)).all(-1) & np.isfinite(np.asarray(qd)).all(-1)
    if finite.all():
        return
    finite = finite.reshape(-1, finite.shape[-1])  # (batch, T)
    first_sample = np.where(~finite.all(0))[0][0]
    batch_index = int(np.where(~finite[:, first_sample])[0][0])
    where = f" in batch element {batch_index}" if q.ndim == 3 else ""
    if save_every == 1:
        at = f"step {first_sample}"
    else:
        at = f"sample {first_sample} (between steps {(first_sample - 1) * save_every} and {first_sample * save_every})"
    raise NonFiniteStateError(
        f"{system.name} rollout produced its first non-finite state at {at}{where}; "
        "reduce dt or check the parameters and inputs"
    )


def energy_drift(system: System, trajectory: Trajectory, params=None, batch_params: bool = False) -> Array:
    """Relative energy drift ``|E(t) − E(0)| / max_t T(t)`` along a rollout, ``(*batch, T)``.

    The scale is the largest kinetic energy ``½ q̇ᵀ M q̇`` along the rollout — the energy the
    integrator actually moves around (the potential's zero is arbitrary, so ``|E(0)|`` is
    no scale). ``params`` as given to :func:`simulate` (batched with ``batch_params``).
    """
    params = system.check_params(params)
    return _energy_drift(system, trajectory.q.ndim == 3, batch_params, trajectory.q, trajectory.qd, params)


@per_model(8)
def _energy_drift_program(system, batch_states, batch_params):
    model = weak(system)

    def drift(q, qd, params):
        L = model().lagrangian

        def one(q, qd, p):  # (T, n): one rollout
            E = jax.vmap(lambda a, b: engine.energy(L, a, b, p))(q, qd)
            T = jax.vmap(lambda a, b: 0.5 * b @ engine.mass_matrix(L, a, b, p) @ b)(q, qd)
            return jnp.abs(E - E[0]) / jnp.maximum(jnp.max(T), jnp.finfo(q.dtype).tiny)

        if not batch_states:
            return one(q, qd, params)
        return jax.vmap(one, in_axes=(0, 0, 0 if batch_params else None))(q, qd, params)

    return jax.jit(drift)


def _energy_drift(system, batch_states, batch_params, q, qd, params):
    return _energy_drift_program(system, batch_states, batch_params)(q, qd, params)
