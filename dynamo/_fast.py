"""Fast batched dynamics and RK4 rollouts (public as :mod:`dynamo.fast`).

Every function takes a ``model``: a :class:`~dynamo.systems.System` (any Lagrangian) or a
:class:`~dynamo.systems.serial_arm.SerialArm` (a chain of rigid bodies), and a ``form``: a
:class:`dynamo.forms.Form` object (``forms.Engine()``, ``forms.Linearized()``,
``forms.Jacobian()``, ``forms.ArticulatedBody()``, ``forms.Trigonometric(compact=...)``),
its name (``"engine"``, ``"linearized"``, ``"jacobian"``, ``"aba"``, ``"trigonometric"``,
``"trigonometric_compact"``) or ``"auto"`` (:func:`dynamo.forms.auto`, which says why it
picks what it picks). Each call runs the model's compiled programs (:func:`dynamo.compiled`):
the same ones as the ``System`` methods.

``layout`` says where the batch axis is: ``"batch_first"`` (``q (B, n)``, vmapped, like
the rest of dynamo) or ``"batch_last"`` (``q (n, B)``: structure of arrays; the
``"jacobian"`` form then runs on the stack directly, without ``vmap``, as broadcast
products — the layout that pays off on GPUs). Unbatched ``q (n,)`` works with either.
Programs are compiled once per (model, form, dtype, layout, shapes); params default to the
model's published values and can be traced (``jax.grad`` through :func:`rollout` works).
:func:`forward_dynamics` and :func:`rollout` take ``devices=`` to split a batch over devices
(see :mod:`dynamo.sharding`; on a CPU, one device per core uses every core).
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np

from dynamo._compiled import LAYOUTS, batched, compiled, evaluate, state_arrays
from dynamo._core.integrators import explicit_rk_step
from dynamo._core.sharding import Devices, batch_mesh, shard_batched
from dynamo._core.validation import is_concrete_tree
from dynamo._core.memo import per_model, weak
from dynamo._forms import PLAN_CACHE_ENV, FORM_NAMES, Form, default_plan_cache, resolve, system_of, trig_plan
from dynamo.errors import InputError

Array = jax.Array

__all__ = [
    "FORMS",
    "LAYOUTS",
    "PLAN_CACHE_ENV",
    "default_plan_cache",
    "dynamics",
    "mass_matrix",
    "inverse_dynamics",
    "inverse_dynamics_function",
    "forward_dynamics",
    "rollout",
    "rollout_function",
    "trig_plan",
    "batched",
    "rollout_program",
    "sharded_forward_dynamics_program",
    "sharded_rollout_program",
]

#: the form names ``form=`` accepts (an alias of :data:`dynamo.forms.FORM_NAMES`)
FORMS = FORM_NAMES


def _traced(params) -> bool:
    return params is not None and not is_concrete_tree(params)


def dynamics(model, q, qd, params=None, *, form="auto", layout: str = "batch_first"):
    """``(M, bias)``: ``M (n, n)`` and ``b = C q̇ + G`` ``(n,)`` (N, N m) per state.

    Shapes: batch_first ``q, qd (..., n)`` → ``M (..., n, n)``, ``b (..., n)``; batch_last
    ``(n, B)`` → ``M (n, n, B)``, ``b (n, B)``.
    """
    return evaluate(model, "mass_matrix_and_bias", (("q", q), ("qd", qd)), params, form, layout=layout)


def mass_matrix(model, q, params=None, *, form="auto", layout: str = "batch_first"):
    """M(q) (kg, kg m²) — :func:`dynamics`'s first output (shapes there)."""
    return evaluate(model, "mass_matrix", (("q", q),), params, form, layout=layout)


def inverse_dynamics(model, q, qd, qdd, params=None, *, form="auto", layout: str = "batch_first"):
    """``τ = M q̈ + C q̇ + G − passive force`` (N, N m): the generalized force that produces
    ``qdd`` (the jacobian form has no passive force). Shapes: as ``q``."""
    return evaluate(model, "inverse_dynamics", (("q", q), ("qd", qd), ("qdd", qdd)), params, form, layout=layout)


def inverse_dynamics_function(model, params=None, *, form="auto", dtype=None):
    """A pure one-state ``tau(q (n,), qd (n,), qdd (n,)) -> (n,)`` at fixed ``params``, for
    use inside traced code (a policy of :func:`dynamo.simulate`, a loss): the parameters are
    checked and the form's data prepared once, here (concrete parameters; traced ones are
    carried into the graph, differentiably). ``dtype``: of the parameters (default: JAX's
    default float)."""
    dyn = compiled(model, form, dtype, traced=_traced(params))
    data = dyn.prepare(params)
    f = dyn.form

    def tau(q, qd, qdd):
        return f.inverse_dynamics(model, data, q, qd, qdd)

    return tau


@per_model(16)
def sharded_forward_dynamics_program(model, form: Form, layout: str):
    """q̈ of batch-first ``(B, n)`` stacks as ``(data, q, qd, u) -> q̈`` (what
    ``shard_batched`` splits), one object per configuration so that its compilation is
    reused; kept per model, referring to it weakly."""
    get = weak(model)

    def fn(data, q, qd, u):
        m = get()
        one = lambda a, b, c: form.forward_dynamics(m, data, a, b, c)  # noqa: E731
        if layout == "batch_last":
            return batched(one, form, m, layout, 2)(q.T, qd.T, u.T).T
        return batched(one, form, m, layout, 2)(q, qd, u)

    return fn


def _check_devices(devices, ndim, layout):
    if devices is None:
        return
    batch_mesh(devices)  # validate before any work
    if ndim != 2:
        want = "(n, B)" if layout == "batch_last" else "(B, n)"
        raise InputError(f"devices= shards a batch: give states of shape {want}, got a single state")


def forward_dynamics(
    model, q, qd, u, params=None, *, form="auto", layout: str = "batch_first", devices: Devices = None
):
    """``q̈ = M⁻¹ (Q − b)`` (rad/s²), ``u`` the generalized force (or the system's input,
    through its input map; the jacobian and aba forms take τ and have no passive force).
    Shapes: as ``q``. ``devices``: split a ``(B, n)`` batch over devices, as in :func:`rollout`."""
    if devices is None:
        return evaluate(
            model,
            "forward_dynamics",
            (("q", q), ("qd", qd), ("u", u)),
            params,
            form,
            layout=layout,
            forward_dynamics_only=True,
        )
    (q, qd, u), dtype = state_arrays(model, layout, ("q", q), ("qd", qd), ("u", u))
    _check_devices(devices, np.ndim(q), layout)
    dyn = compiled(model, form, dtype, forward_dynamics_only=True, traced=_traced(params))
    data = dyn.prepare(params)
    args = (q, qd, u) if layout == "batch_first" else (q.T, qd.T, u.T)
    args = tuple(jnp.asarray(a, dtype) for a in args)
    out = shard_batched(
        sharded_forward_dynamics_program(model, dyn.form, layout), (data,) + args, (False, True, True, True), devices
    )
    return out.T if layout == "batch_last" else out


# ---------------------------------------------------------------------------
# RK4 rollouts
# ---------------------------------------------------------------------------


def rollout_program(model, form: Form, layout: str, steps: int, unroll_stages: bool, save: bool, ndim: int):
    """The pure passive RK4 rollout ``(data, x0, dt) -> (x_T, xs or None)`` of ``model`` in
    ``form`` (``data``: the form's :class:`~dynamo.forms.FormData`; ``x0 = concat(q0, qd0)``
    on the state axis of ``layout``; ``ndim`` of ``x0``)."""
    n = system_of(model).n_dof

    def run(data, x0, dt):
        def acc(q, qd):
            one = lambda a, b: form.forward_dynamics(model, data, a, b, jnp.zeros_like(a))  # noqa: E731
            return batched(one, form, model, layout, ndim)(q, qd)

        if layout == "batch_last" or ndim == 1:

            def vf(t, x):
                return jnp.concatenate([x[n:], acc(x[:n], x[n:])], axis=0)
        else:

            def vf(t, x):
                return jnp.concatenate([x[:, n:], acc(x[:, :n], x[:, n:])], axis=1)

        def step(x, _):
            x = explicit_rk_step(vf, jnp.zeros((), x.dtype), x, dt, "rk4", unroll=unroll_stages)
            return x, (x if save else None)

        xT, xs = jax.lax.scan(step, x0, None, length=steps)
        return (xT, xs) if save else (xT, None)

    return run


@per_model(16)
def sharded_rollout_program(model, form: Form, layout: str, steps: int, unroll_stages: bool, save: bool):
    """The rollout as a function of a batch-first ``x0 (B, 2n)`` whose outputs all lead with
    the batch axis (what :func:`~dynamo._core.sharding.shard_batched` splits and gathers);
    one object per configuration, so that its compilation is reused; kept per model,
    referring to it weakly."""
    get = weak(model)

    def fn(data, x0, dt):
        run = rollout_program(get(), form, layout, steps, unroll_stages, save, 2)
        if layout == "batch_last":
            xT, xs = run(data, x0.T, dt)
            return xT.T, (None if xs is None else jnp.transpose(xs, (2, 0, 1)))
        xT, xs = run(data, x0, dt)
        return xT, (None if xs is None else jnp.swapaxes(xs, 0, 1))

    return fn


def rollout(
    model,
    q0,
    qd0,
    *,
    dt: float,
    steps: int,
    params=None,
    form="auto",
    layout: str = "batch_first",
    unroll_stages: bool = False,
    save: bool = False,
    devices: Devices = None,
):
    """Passive (``u = 0``) classical RK4 rollout of ``steps`` steps of ``dt`` s: a thin alias of
    :func:`dynamo.simulate` (the one rollout) that keeps this module's form choice
    (``"auto"``: :func:`dynamo.forms.auto`) and returns the final state.

    Args:
      model: a system (see the module docstring).
      form: a form name or object of :mod:`dynamo.forms` (see the module docstring).
      layout: ``"batch_first"`` or ``"batch_last"`` (see the module docstring).
      q0: initial state, ``(n,)``, ``(B, n)`` (batch_first) or ``(n, B)`` (batch_last).
      qd0: initial velocities, the shape of ``q0``.
      params: parameter dict (traceable: ``jax.grad`` of a loss on the result works).
      unroll_stages: write the four RK4 stages out instead of scanning over them.
      save: also return every state.
      devices: split the batch over devices (``"all"``, a list of devices or a ``Mesh``
        with a ``"batch"`` axis, see :func:`dynamo.sharding.batch_mesh`), as in
        :func:`dynamo.simulate`.

    Returns:
      ``(q_T, qd_T)`` shaped like ``q0``; with ``save=True`` ``(q_T, qd_T, q_traj, qd_traj)``
      with the trajectories stacked on a new leading axis of length ``steps``.
    """
    from dynamo._simulate import simulate  # the applications layer (it imports this one's layer)

    if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
        raise InputError(f"steps must be a positive integer, got {steps!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be a positive finite time step in s, got {dt!r}")
    (q0, qd0), _ = state_arrays(model, layout, ("q0", q0), ("qd0", qd0))
    if np.ndim(q0) > 2:
        raise InputError(f"q0 must have shape (n,) or (B, n) for a rollout, got {tuple(np.shape(q0))}")
    ndim = np.ndim(q0)
    _check_devices(devices, ndim, layout)
    form = resolve(model, form, forward_dynamics_only=True, traced=_traced(params))
    traj = simulate(
        model,
        q0,
        qd0,
        dt=dt,
        steps=int(steps),
        params=params,
        form=form,
        layout=layout,
        unroll_stages=bool(unroll_stages),
        save_every=1 if save else int(steps),
        devices=devices,
        check_finite=False,
    )
    if ndim == 1 or layout == "batch_last":  # (T, n) or (T, n, B)
        qT, qdT = traj.q[-1], traj.qd[-1]
        trajs = (traj.q[1:], traj.qd[1:])
    else:  # (B, T, n)
        qT, qdT = traj.q[:, -1], traj.qd[:, -1]
        trajs = (jnp.swapaxes(traj.q[:, 1:], 0, 1), jnp.swapaxes(traj.qd[:, 1:], 0, 1))
    return (qT, qdT) + (trajs if save else ())


def rollout_function(model, *, steps: int, form="auto", layout: str = "batch_first", unroll_stages: bool = False):
    """The unjitted pure rollout ``(params, x0, dt) -> (x_T, None)`` behind :func:`rollout`,
    for composing under ``jax.grad``/``jit`` (``x0 = concat(q0, qd0)`` on the state axis of a
    ``(B, 2n)`` or ``(2n, B)`` stack; params a full dict of arrays, traced or not)."""
    form = resolve(model, form, forward_dynamics_only=True, traced=True)
    run = rollout_program(model, form, layout, int(steps), bool(unroll_stages), False, 2)

    def fn(params, x0, dt):
        return run(form.prepare(model, dict(params)), x0, dt)

    return fn
