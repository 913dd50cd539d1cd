"""Fast batched dynamics and RK4 rollouts (public as :mod:`dynamo.fast`).

Every function takes a ``model``: a :class:`~dynamo.systems.System` (any Lagrangian) or a
:class:`~dynamo.systems.serial_arm.SerialArm` (a chain of rigid bodies), and a ``form``:

``"engine"``
    the straightforward path of :mod:`dynamo._core.engine` (M = ∂²L/∂q̇² by forward-over-
    reverse autodiff, bias by a JVP, LAPACK Cholesky): the reference every fast form is
    tested against (to 1e-12 relative in float64).
``"linearized"``
    any Lagrangian: ``∇L`` linearized once, M's columns and ``J q̇`` pushed through it;
    unrolled Cholesky (:func:`dynamo._core.fastdyn.lagrangian_dynamics`).
``"jacobian"``
    rigid-body chains (``SerialArm``) only: M in Jacobian form and the bias in Newton–Euler
    form from forward JVPs of the body frames, no reverse mode; unrolled Cholesky
    (:func:`dynamo._core.fastdyn.rigid_body_dynamics`).
``"trigonometric"``
    natural Lagrangians whose M and V are trigonometric polynomials of degree ≤ 2 in each
    angle (and polynomials in the other coordinates): every rigid chain or linkage, e.g.
    the PHANToM and the C-arm. M and V are sampled from the Lagrangian on a small grid and
    interpolated exactly, once per parameter set; M, the bias and G are then sums of a few
    trigonometric terms, without autodiff (:mod:`dynamo._core.trigpoly`). Whether the form
    applies is checked when it is first used (an ``InputError`` says so otherwise), and the
    coefficients are a differentiable function of the parameters. Every term is written
    out: the fastest program, whose size and compile time grow with the number of terms.
``"trigonometric_compact"``
    the same plan and coefficients, the same sums evaluated as a few dense products over
    a feature vector (:func:`dynamo._core.trigpoly.dynamics` with ``compact=True``): a
    program of fixed size. For the C-arm's 378 terms it compiles 3–5× faster and runs
    2.5–7× slower than ``"trigonometric"`` (still 5× faster than ``"linearized"``).
``"aba"``
    rigid-body chains only, q̈ only (forward dynamics and rollouts; no M or bias): the
    articulated-body algorithm, O(n), unrolled over the links, no factorization
    (:func:`dynamo._core.fastdyn.articulated_body_forward_dynamics`).
``"auto"`` (default)
    for a ``SerialArm``: ``"aba"`` for q̈ and rollouts, ``"jacobian"`` for M and the bias
    (the fastest of each on the 2-core CPU, ``benchmarks/results/cpu-2026-12-18``); for
    another system ``"trigonometric"`` where it applies (the PHANToM; tried once per
    system, for up to 6 angles) — ``"trigonometric_compact"`` for plans of more than
    :data:`AUTO_TRIG_COMPACT_ABOVE_TERMS` terms (the C-arm) —, else ``"linearized"`` (the
    continuum robots, the flexible-joint manipulator). The trigonometric forms are 5–120×
    faster than the linearized one there and their programs compile faster (the
    PHANToM's in < 1 s instead of 6–17 s), after a one-time plan of 2–10 s per system.

``layout`` says where the batch axis is: ``"batch_first"`` (``q (B, n)``, vmapped, like
the rest of dynamo) or ``"batch_last"`` (``q (n, B)``: structure of arrays; the
``"jacobian"`` form then runs on the stack directly, without ``vmap``, as broadcast
products — the layout that pays off on GPUs). Unbatched ``q (n,)`` works with either.
Functions are jitted once per (model, form, layout, shapes); params default to the
model's published values and can be traced (``jax.grad`` through :func:`rollout` works).
:func:`forward_dynamics` and :func:`rollout` take ``devices=`` to split a batch over devices
(see :mod:`dynamo.sharding`; on a CPU, one device per core uses every core).
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine, fastdyn, trigpoly
from dynamo._core.sharding import Devices, batch_mesh, shard_batched
from dynamo._core.validation import is_concrete_tree, param_items
from dynamo._core.integrators import explicit_rk_step
from dynamo.errors import InputError
from dynamo.systems import System
from dynamo.systems.serial_arm import SerialArm, frames, inertial_arrays, joint_transform, motion_subspaces

Array = jax.Array

__all__ = ["FORMS", "LAYOUTS", "PLAN_CACHE_ENV", "default_plan_cache", "dynamics", "mass_matrix", "inverse_dynamics", "inverse_dynamics_function",
           "forward_dynamics", "rollout"]

FORMS = ("auto", "engine", "linearized", "jacobian", "aba", "trigonometric", "trigonometric_compact")
TRIG_FORMS = ("trigonometric", "trigonometric_compact")  # one plan and coefficients, two programs
_NATIVE_BATCH_LAST = ("jacobian", "aba") + TRIG_FORMS  # elementwise over trailing batch axes
_TRIG_KEY = "__trigonometric_coefficients__"
LAYOUTS = ("batch_first", "batch_last")


def _system(model) -> System:
    if isinstance(model, SerialArm):
        return model.system
    if isinstance(model, System):
        return model
    raise InputError(f"model must be a dynamo System or a SerialArm, got {type(model).__name__}")


_TRACED = object()  # _form's params when they will be traced (rollout_function)


def _form(model, form: str, qdd_only: bool = False, params=None) -> str:
    if form not in FORMS:
        raise InputError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    if form == "auto":
        if isinstance(model, SerialArm):
            return "aba" if qdd_only else "jacobian"
        traced = params is _TRACED or (params is not None and not is_concrete_tree(params))
        if traced and trigpoly.max_grid_samples(_system(model).n_dof) > AUTO_TRIG_TRACED_MAX_SAMPLES:
            return "linearized"  # decided without finding the plan (the C-arm's takes 5-10 s)
        form = _auto_lagrangian_form(model)
        if (form == "trigonometric" and traced
                and trig_plan(model).n_terms > AUTO_TRIG_TRACED_MAX_TERMS):
            # traced parameters put the grid sampling in the differentiated graph: cheap for
            # the PHANToM's 10 terms, over a minute of reverse-mode compile for the C-arm's 378
            return "linearized"
        if form == "trigonometric" and trig_plan(model).n_terms > AUTO_TRIG_COMPACT_ABOVE_TERMS:
            return "trigonometric_compact"
        return form
    if form in ("jacobian", "aba") and not isinstance(model, SerialArm):
        raise InputError(f"form {form!r} needs a rigid-body chain (SerialArm); "
                         f"{_system(model).name!r} is a Lagrangian only: use 'linearized'")
    return form


def _check(model, layout: str, *arrays):
    if layout not in LAYOUTS:
        raise InputError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    n = _system(model).n_dof
    out = []
    for name, a in arrays:
        a = jnp.asarray(a)
        if not jnp.issubdtype(a.dtype, jnp.floating):
            a = a.astype(float)
        axis = 0 if layout == "batch_last" else -1
        if a.ndim not in (1, 2) or a.shape[axis] != n:
            want = "(n,) or (n, B)" if layout == "batch_last" else "(n,) or (B, n)"
            raise InputError(f"{name} must have shape {want} with n = {n} ({layout}), got {a.shape}")
        out.append(a)
    shapes = {a.shape for a in out}
    if len(shapes) != 1:
        raise InputError(f"{', '.join(n for n, _ in arrays)} must have the same shape, got {sorted(shapes)}")
    dtype = jnp.result_type(*out)
    return [a.astype(dtype) for a in out]


def _params(model, params, dtype):
    p = _system(model)._host_params(params, dtype)
    return {k: v if getattr(v, "dtype", None) == dtype else jnp.asarray(v, dtype) for k, v in p.items()}


def _prepared_params(model, form, params, dtype):
    """Checked parameters in ``dtype`` with the form's extras (:func:`_prepare`); the
    published ones (``params=None``) cached per model, form and dtype: checking and
    converting each parameter costs ~50 us of dispatch, milliseconds per call."""
    if params is None:
        return dict(_default_prepared(model, form, jnp.dtype(dtype).name))
    return _prepare(model, form, _params(model, params, dtype))


@functools.lru_cache(maxsize=64)
def _default_prepared(model, form, dtype_name):
    with jax.ensure_compile_time_eval():  # constants, also when first called under a user's jit
        p = _prepare(model, form, _params(model, None, jnp.dtype(dtype_name)))
    for v in p.values():
        if isinstance(v, np.ndarray):
            v.setflags(write=False)  # shared by every call
    return p


#: Environment variable naming a folder where trigonometric plans (and the reason one does
#: not apply) and their coefficients at the published parameters are kept across processes,
#: keyed by :func:`dynamo._core.trigpoly.plan_key` (what was computed): the C-arm's take
#: 6-7 s to find, the PHANToM's 2-3 s. Unset or empty: none kept.
#: ``dynamo run`` and ``dynamo verify`` default it to :func:`default_plan_cache`.
PLAN_CACHE_ENV = "DYNAMO_PLAN_CACHE"


def default_plan_cache() -> str:
    """``$XDG_CACHE_HOME/dynamo/trig-plans`` (default ``~/.cache/dynamo/trig-plans``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "dynamo", "trig-plans")


@functools.lru_cache(maxsize=32)
def trig_plan(model) -> trigpoly.TrigPlan:
    """The trigonometric form's static structure for ``model`` (found and checked once, at
    the published parameters and perturbed ones; ``InputError`` if the form does not apply),
    kept in the folder :data:`PLAN_CACHE_ENV` names, if any."""
    s = _system(model)
    with jax.ensure_compile_time_eval():  # concrete work, also when first called under a user's jit
        return trigpoly.plan(s.lagrangian, s.n_dof, dict(s.params), name=repr(s.name),
                             cache_dir=os.environ.get(PLAN_CACHE_ENV) or None)


#: ``auto`` tries the trigonometric form only where its grid (5 points per coordinate at
#: most) times the ``n(n+1)/2 + 1`` sampled rates is no larger than the C-arm's (6 angles):
#: the plan samples L that often, twice; larger systems get ``linearized`` at once.
AUTO_TRIG_MAX_SAMPLES = trigpoly.max_grid_samples(6)
#: with traced parameters (``jax.grad`` with respect to them) ``auto`` keeps the
#: trigonometric form only for plans of at most this many terms.
AUTO_TRIG_TRACED_MAX_TERMS = 64
#: ... and only where its grid, sampled in the graph, is no larger than that of 4 angles
#: (the C-arm's 6 angles: 3.4e5 samples).
AUTO_TRIG_TRACED_MAX_SAMPLES = trigpoly.max_grid_samples(4)
#: ``auto`` evaluates plans of more terms than this in the compact program
#: (``"trigonometric_compact"``): the C-arm's 378 terms written out compile for 4-10 s on
#: the 2-core CPU, the compact program in 1-3 s (it runs 2.5-7x slower).
AUTO_TRIG_COMPACT_ABOVE_TERMS = 64


@functools.lru_cache(maxsize=32)
def _auto_lagrangian_form(model) -> str:
    """``auto`` for a Lagrangian system: ``"trigonometric"`` where its plan applies (found and
    checked once per system; M, bias and q̈ then cost a few trigonometric terms and compile in
    well under a second for the PHANToM), else ``"linearized"`` (continuum robots, the
    flexible-joint manipulator, any Lagrangian that is not natural)."""
    n = _system(model).n_dof
    if trigpoly.max_grid_samples(n) > AUTO_TRIG_MAX_SAMPLES:
        return "linearized"
    try:
        trig_plan(model)
    except InputError:
        return "linearized"
    return "trigonometric"


@functools.lru_cache(maxsize=64)
def _trig_coefficients_cached(model, dtype_name, items):
    s = _system(model)
    # sampled in float64 where JAX has it (float32 results then lose nothing to the fit)
    work = jnp.float64 if jax.config.jax_enable_x64 else dtype_name
    p = {k: np.asarray(v, work) for k, v in items}
    tp = trig_plan(model)
    with jax.ensure_compile_time_eval():  # concrete parameters: computed now, also under a user's jit
        # kept across processes only at the published values (one file per system, not one
        # per parameter set a loop visits)
        published = items == param_items(s.params)
        coef = trigpoly.checked_coefficients(tp, s.lagrangian, p, name=repr(s.name),  # checked here too
                                             cache_dir=(os.environ.get(PLAN_CACHE_ENV) or None) if published else None)
        return coef.astype(dtype_name)


def _with_concrete_coefficients(model, form, p, raw):
    """``p`` (checked parameters, possibly tracers of constants under a caller's ``jit``)
    with the trigonometric coefficients computed from ``raw`` — the caller's parameters as
    given (``None``: the published ones) — when those are concrete scalars: once per value,
    cached, a constant of the graph. Otherwise ``p`` unchanged (:func:`_prepare` then adds
    them in the graph)."""
    if form not in TRIG_FORMS or _TRIG_KEY in p:
        return p
    raw = dict(_system(model).params) if raw is None else dict(raw)
    if not is_concrete_tree(raw) or any(np.ndim(v) for v in raw.values()):
        return p
    dtype = jnp.result_type(*jax.tree_util.tree_leaves(p))
    items = param_items({k: raw[k] for k in p})
    return dict(p, **{_TRIG_KEY: _trig_coefficients_cached(model, jnp.dtype(dtype).name, items)})


def _prepare(model, form, p):
    """Add the trigonometric form's coefficients to the parameter dict (no-op otherwise, or
    when already there). Concrete parameters: computed once per value and checked;
    traced ones: in the graph, differentiably."""
    if form not in TRIG_FORMS or _TRIG_KEY in p:
        return p
    if is_concrete_tree(p):
        out = _with_concrete_coefficients(model, form, p, p)
        if _TRIG_KEY in out:
            return out
    return dict(p, **{_TRIG_KEY: trigpoly.coefficients(trig_plan(model), _system(model).lagrangian, p)})


# ---------------------------------------------------------------------------
# One state (or a batch-last stack for the jacobian form): (M, bias)
# ---------------------------------------------------------------------------

def _M_b(model, form, q, qd, p):
    if form == "aba":
        raise InputError("form 'aba' gives q̈ only (forward_dynamics, rollout); "
                         "for M and the bias use form 'jacobian'")
    if form == "jacobian":
        mass, com, inertia, gravity = inertial_arrays(model.n_dof, p, q.dtype)
        return fastdyn.rigid_body_dynamics(lambda q_: frames(model, q_), q, qd, mass, com, inertia, gravity)
    if form in TRIG_FORMS:
        return trigpoly.dynamics(trig_plan(model), p[_TRIG_KEY], q, qd, compact=form == "trigonometric_compact")
    L = _system(model).lagrangian
    if form == "linearized":
        return fastdyn.lagrangian_dynamics(L, q, qd, p)
    return engine.mass_matrix(L, q, qd, p), engine.bias(L, q, qd, p)


def _qdd(model, form, q, qd, u, p):
    s = _system(model)
    if form == "engine":
        return engine.forward_dynamics(s.lagrangian, q, qd, u, p, s.force, s.input_map)
    if form == "aba":
        mass, com, inertia, gravity = inertial_arrays(model.n_dof, p, q.dtype)
        return fastdyn.articulated_body_forward_dynamics(
            lambda i, qi: joint_transform(model, i, qi), motion_subspaces(model), q, qd, u,
            mass, com, inertia, gravity)
    M, b = _M_b(model, form, q, qd, p)
    if form == "jacobian":
        return fastdyn.solve(M, u - b)
    return fastdyn.solve(M, engine.generalized_force(q, qd, u, p, s.force, s.input_map) - b)


def _batched(fn, layout, ndim, form, forces_of=None):
    """Map a one-state function over the batch axis of the given layout. ``forces_of``: the
    model, where ``fn`` applies its passive force or input map (q̈, τ): those are written for
    one state, so a Lagrangian form then broadcasts over a batch-last stack only for a
    system that has neither (a force like ``qd @ D`` would silently mix states)."""
    if ndim == 1:
        return fn
    s = None if forces_of is None or form in ("jacobian", "aba") else _system(forces_of)
    native = form in _NATIVE_BATCH_LAST and (s is None or (s.force is None and s.input_map is None))
    if layout == "batch_first":
        if native and form == "trigonometric_compact":
            # transposed to the native batch-last program: the C-arm's RK4 rollout 1.9-2.0x
            # and q̈ 1.3-1.4x the vmapped ones at batch 256-4096 (benchmarks/compact_layout.py,
            # cpu-2026-12-21/compact_layout; the written-out form's 0.95-1.01x is not worth it)
            return lambda *xs: jax.tree_util.tree_map(lambda y: jnp.moveaxis(y, -1, 0), fn(*(x.T for x in xs)))
        return jax.vmap(fn)
    if native:
        return fn  # broadcast over the trailing batch axis natively
    return jax.vmap(fn, in_axes=-1, out_axes=-1)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _dynamics_jit(model, form, layout, q, qd, p):
    p = _prepare(model, form, p)
    return _batched(lambda a, b: _M_b(model, form, a, b, p), layout, q.ndim, form)(q, qd)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _fd_jit(model, form, layout, q, qd, u, p):
    p = _prepare(model, form, p)
    return _batched(lambda a, b, c: _qdd(model, form, a, b, c, p), layout, q.ndim, form, model)(q, qd, u)


def dynamics(model, q, qd, params=None, *, form: str = "auto", layout: str = "batch_first"):
    """``(M, bias)``: ``M (n, n)`` and ``b = C q̇ + G`` ``(n,)`` (N, N m) per state.

    Shapes: batch_first ``q, qd (B, n)`` → ``M (B, n, n)``, ``b (B, n)``; batch_last
    ``(n, B)`` → ``M (n, n, B)``, ``b (n, B)``.
    """
    form = _form(model, form, params=params)
    q, qd = _check(model, layout, ("q", q), ("qd", qd))
    p = _prepared_params(model, form, params, q.dtype)
    return _dynamics_jit(model, form, layout, q, qd, p)


def mass_matrix(model, q, params=None, *, form: str = "auto", layout: str = "batch_first"):
    """M(q) (kg, kg m²) — :func:`dynamics`'s first output (shapes there)."""
    return dynamics(model, q, jnp.zeros_like(jnp.asarray(q, float)), params, form=form, layout=layout)[0]


def _tau(model, form, q, qd, qdd, p):
    """Generalized force ``τ = M q̈ + b − passive force`` at one state (or a batch-last stack)."""
    M, b = _M_b(model, form, q, qd, p)
    tau = jnp.einsum("ij...,j...->i...", M, qdd) + b
    s = _system(model)
    if form == "jacobian" or s.force is None:
        return tau
    return tau - s.force(q, qd, p)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _id_jit(model, form, layout, q, qd, qdd, p):
    p = _prepare(model, form, p)
    return _batched(lambda a, b, c: _tau(model, form, a, b, c, p), layout, q.ndim, form, model)(q, qd, qdd)


def inverse_dynamics(model, q, qd, qdd, params=None, *, form: str = "auto", layout: str = "batch_first"):
    """``τ = M q̈ + C q̇ + G − passive force`` (N, N m): the generalized force that produces
    ``qdd`` (the jacobian form has no passive force). Shapes: as ``q`` — ``(n,)``,
    ``(B, n)`` batch_first or ``(n, B)`` batch_last."""
    form = _form(model, form, params=params)
    q, qd, qdd = _check(model, layout, ("q", q), ("qd", qd), ("qdd", qdd))
    p = _prepared_params(model, form, params, q.dtype)
    return _id_jit(model, form, layout, q, qd, qdd, p)


def inverse_dynamics_function(model, params=None, *, form: str = "auto", dtype=None):
    """A pure one-state ``tau(q (n,), qd (n,), qdd (n,)) -> (n,)`` at fixed ``params``, for
    use inside traced code (a policy of :func:`dynamo.simulate`, a loss): the parameters are
    checked and, for the trigonometric form, its coefficients computed once, here (concrete
    parameters; traced ones are carried into the graph, differentiably). ``dtype``: of the
    parameters (default: JAX's default float)."""
    form = _form(model, form, params=params)
    dtype = jnp.result_type(float) if dtype is None else dtype
    p = _prepared_params(model, form, params, dtype)

    def tau(q, qd, qdd):
        return _tau(model, form, q, qd, qdd, p)

    return tau


@functools.lru_cache(maxsize=64)
def _sharded_fd_fn(model, form, layout):
    """q̈ of batch-first ``(B, n)`` stacks (what ``shard_batched`` splits), one object per
    configuration so that its compilation is reused."""
    def fn(p, q, qd, u):
        p = _prepare(model, form, p)
        if layout == "batch_last":
            return _batched(lambda a, b, c: _qdd(model, form, a, b, c, p), layout, 2, form, model)(q.T, qd.T, u.T).T
        return _batched(lambda a, b, c: _qdd(model, form, a, b, c, p), layout, 2, form, model)(q, qd, u)

    return fn


def _check_devices(devices, ndim, layout):
    if devices is None:
        return
    batch_mesh(devices)  # validate before any work
    if ndim != 2:
        want = "(n, B)" if layout == "batch_last" else "(B, n)"
        raise InputError(f"devices= shards a batch: give states of shape {want}, got a single state")


def forward_dynamics(model, q, qd, u, params=None, *, form: str = "auto", layout: str = "batch_first",
                     devices: Devices = None):
    """``q̈ = M⁻¹ (Q − b)`` (rad/s²), ``u`` the generalized force (or the system's input,
    through its input map; the jacobian and aba forms take τ and have no passive force).
    Shapes: as ``q``. ``devices``: split the batch over devices, as in :func:`rollout`."""
    form = _form(model, form, qdd_only=True, params=params)
    q, qd, u = _check(model, layout, ("q", q), ("qd", qd), ("u", u))
    _check_devices(devices, q.ndim, layout)
    p = _prepared_params(model, form, params, q.dtype)
    if devices is None:
        return _fd_jit(model, form, layout, q, qd, u, p)
    args = (q, qd, u) if layout == "batch_first" else (q.T, qd.T, u.T)
    out = shard_batched(_sharded_fd_fn(model, form, layout), (p,) + args, (False, True, True, True), devices)
    return out.T if layout == "batch_last" else out


# ---------------------------------------------------------------------------
# RK4 rollouts
# ---------------------------------------------------------------------------

def _rollout_fn(model, form, layout, steps, unroll_stages, save, ndim):
    n = _system(model).n_dof

    def run(p, x0, dt):
        p = _prepare(model, form, p)
        if layout == "batch_last" or ndim == 1:
            def vf(t, x):
                q, qd = x[:n], x[n:]
                acc = _batched(lambda a, b: _qdd(model, form, a, b, jnp.zeros_like(a), p),
                               layout, ndim, form, model)(q, qd)
                return jnp.concatenate([qd, acc], axis=0)
        else:
            def vf(t, x):
                q, qd = x[:, :n], x[:, n:]
                acc = _batched(lambda a, b: _qdd(model, form, a, b, jnp.zeros_like(a), p), layout, 2, form, model)(q, qd)
                return jnp.concatenate([qd, acc], axis=1)

        def step(x, _):
            x = explicit_rk_step(vf, jnp.zeros((), x.dtype), x, dt, "rk4", unroll=unroll_stages)
            return x, (x if save else None)

        xT, xs = jax.lax.scan(step, x0, None, length=steps)
        return (xT, xs) if save else (xT, None)

    return run


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3, 4, 5))
def _rollout_jit(model, form, layout, steps, unroll_stages, save, p, x0, dt):
    return _rollout_fn(model, form, layout, steps, unroll_stages, save, x0.ndim)(p, x0, dt)


@functools.lru_cache(maxsize=64)
def _sharded_rollout_fn(model, form, layout, steps, unroll_stages, save):
    """The rollout as a function of a batch-first ``x0 (B, 2n)`` whose outputs all lead with
    the batch axis (what :func:`~dynamo._core.sharding.shard_batched` splits and gathers);
    one object per configuration, so that its compilation is reused."""
    run = _rollout_fn(model, form, layout, steps, unroll_stages, save, 2)

    def fn(p, x0, dt):
        if layout == "batch_last":
            xT, xs = run(p, x0.T, dt)
            return xT.T, (None if xs is None else jnp.transpose(xs, (2, 0, 1)))
        xT, xs = run(p, x0, dt)
        return xT, (None if xs is None else jnp.swapaxes(xs, 0, 1))

    return fn


def rollout(model, q0, qd0, *, dt: float, steps: int, params=None, form: str = "auto",
            layout: str = "batch_first", unroll_stages: bool = False, save: bool = False,
            devices: Devices = None):
    """Passive (``u = 0``) classical RK4 rollout of ``steps`` steps of ``dt`` s, one ``lax.scan``.

    Args:
      model, form, layout: see the module docstring.
      q0, qd0: initial state, ``(n,)``, ``(B, n)`` (batch_first) or ``(n, B)`` (batch_last).
      params: parameter dict (traceable: ``jax.grad`` of a loss on the result works).
      unroll_stages: write the four RK4 stages out instead of scanning over them.
      save: also return every state.
      devices: split the batch over devices (``"all"``, a list of devices or a ``Mesh``
        with a ``"batch"`` axis, see :func:`dynamo.sharding.batch_mesh`); ``None``: the
        default device. Each device runs the same program on its slice, without
        communication; any batch size works (padded, then cut). On a CPU, JAX makes one
        device unless ``jax.config.update("jax_num_cpu_devices", K)`` runs before its
        first computation (or ``XLA_FLAGS=--xla_force_host_platform_device_count=K`` is
        set); with one device per core this is how a rollout uses every core (``dynamo
        bench``'s ``*_sharded`` variants).

    Returns:
      ``(q_T, qd_T)`` shaped like ``q0``; with ``save=True`` ``(q_T, qd_T, q_traj, qd_traj)``
      with the trajectories stacked on a new leading axis of length ``steps``.
    """
    form = _form(model, form, qdd_only=True, params=params)
    q0, qd0 = _check(model, layout, ("q0", q0), ("qd0", qd0))
    if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
        raise InputError(f"steps must be a positive integer, got {steps!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be a positive finite time step in s, got {dt!r}")
    _check_devices(devices, q0.ndim, layout)
    n = _system(model).n_dof
    axis = 0 if (layout == "batch_last" or q0.ndim == 1) else 1
    x0 = jnp.concatenate([q0, qd0], axis=axis)
    p = _prepared_params(model, form, params, q0.dtype)
    dt_arr = jnp.asarray(dt, q0.dtype)
    if devices is None:
        xT, xs = _rollout_jit(model, form, layout, int(steps), bool(unroll_stages), bool(save), p, x0, dt_arr)
    else:
        fn = _sharded_rollout_fn(model, form, layout, int(steps), bool(unroll_stages), bool(save))
        xT, xs = shard_batched(fn, (p, x0.T if layout == "batch_last" else x0, dt_arr), (False, True, False), devices)
        if layout == "batch_last":
            xT, xs = xT.T, (None if xs is None else jnp.transpose(xs, (1, 2, 0)))
        elif xs is not None:
            xs = jnp.swapaxes(xs, 0, 1)
    split = lambda x, ax: (jax.lax.slice_in_dim(x, 0, n, axis=ax), jax.lax.slice_in_dim(x, n, 2 * n, axis=ax))  # noqa: E731
    qT, qdT = split(xT, axis)
    if not save:
        return qT, qdT
    q_traj, qd_traj = split(xs, axis + 1)
    return qT, qdT, q_traj, qd_traj


def rollout_function(model, *, steps: int, form: str = "auto", layout: str = "batch_first",
                     unroll_stages: bool = False):
    """The unjitted pure rollout ``(params, x0, dt) -> (x_T, None)`` behind :func:`rollout`,
    for composing under ``jax.grad``/``jit`` (``x0 = concat(q0, qd0)`` on the state axis;
    params must already be a full dict of arrays)."""
    form = _form(model, form, qdd_only=True, params=_TRACED)
    ndim = 2
    return _rollout_fn(model, form, layout, int(steps), bool(unroll_stages), False, ndim)
