"""A system's compiled dynamics: one object per (model, form, dtype) holding the prepared
data and the compiled programs that every public entry point calls into (public as
:func:`dynamo.compiled`).

The ``System`` methods, :mod:`dynamo.fast` and ``dynamo bench`` all reach a model's M, bias,
q̈ and τ through :func:`compiled`, so the data flows one way and the cache lives here:

* the programs are ``jax.jit`` functions whose arguments are the form's
  :class:`~dynamo.forms.FormData` (the parameters and, for the trigonometric forms, their
  coefficients) and the states, so new parameter values compile nothing; a repeat call with
  the same shapes and dtype compiles nothing either;
* the published parameters' data is prepared once per object;
* the objects are held per model in a ``WeakKeyDictionary`` and refer to their model
  weakly, so a user's system (and the closures in it) is let go when the user drops it.

States may carry any leading batch shape: ``q (..., n)`` (``layout="batch_first"``, the
default) or ``q (n, B)`` (``layout="batch_last"``, structure of arrays: the rigid-chain and
trigonometric forms then run on the stack as broadcast products, without ``vmap``).
"""

from __future__ import annotations

import threading
import warnings
import weakref
from typing import Any, Mapping, Optional, Tuple, Union

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine
from dynamo._core.validation import all_finite, is_concrete_tree, user_stacklevel
from dynamo._forms import Engine, Form, FormData, Trigonometric, chain_of, elementwise_forces, resolve, system_of
from dynamo.errors import InputError

Array = jax.Array

__all__ = ["CompiledDynamics", "batched", "compiled", "evaluate", "LAYOUTS", "state_arrays", "warn_float32"]

LAYOUTS = ("batch_first", "batch_last")

_QUANTITIES = (
    "mass_matrix",
    "bias",
    "gravity",
    "coriolis_matrix",
    "forward_dynamics",
    "inverse_dynamics",
    "energy",
    "mass_matrix_and_bias",
)


class _ModelGone(RuntimeError):
    pass


def warn_float32(dtype) -> None:
    """Warn (once per call site, Python's default filter) when float64 input is computed in
    float32 because ``jax_enable_x64`` is off."""
    warnings.warn(
        "dynamo: float64 input computed in float32 (jax_enable_x64 is off); for float64 run "
        "jax.config.update('jax_enable_x64', True) first",
        UserWarning,
        stacklevel=user_stacklevel(),
    )


def state_arrays(model, layout: str, *named) -> Tuple[list, Any]:
    """Check the states ``(name, value)`` (or ``(name, value, size)`` for an array whose
    state axis is not n long, e.g. an input ``u (..., m)``) of one model: real floating,
    finite where concrete, ``(..., n)`` (batch_first) or ``(n, B)`` (batch_last), the same
    batch shape. Returns the arrays (NumPy where they came from the host: no dispatch is
    spent on them) and their common dtype. One-line ``InputError`` otherwise."""
    if layout not in LAYOUTS:
        raise InputError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    s = system_of(model)
    n = s.n_dof
    axis = 0 if layout == "batch_last" else -1
    out, batch_shapes, dtypes, wide = [], [], [], False
    for entry in named:
        name, x = entry[0], entry[1]
        size = entry[2] if len(entry) > 2 else n
        if type(x) is np.ndarray or isinstance(x, (jax.Array, jax.core.Tracer)):
            a = x
        elif isinstance(x, (str, bytes)) or x is None:
            raise InputError(f"{name} must be a numeric array of shape (..., {size}), got {type(x).__name__} {x!r}")
        else:
            try:
                a = np.asarray(x)
            except (TypeError, ValueError):
                raise InputError(f"{name} must be a numeric array, got {type(x).__name__}") from None
        dt = a.dtype
        if dt.kind not in "iuf":
            raise InputError(f"{name} must be a real floating-point array, got dtype {dt}")
        if dt.kind != "f":
            a = a.astype(jax.dtypes.canonicalize_dtype(np.float64))
            dt = a.dtype
        if dt == np.float64 and isinstance(a, np.ndarray) and not jax.config.jax_enable_x64:
            wide = True
        shape = a.shape
        if not shape or shape[axis] != size or (axis == 0 and len(shape) > 2):
            want = f"({size},) or ({size}, B)" if layout == "batch_last" else f"({size},) or (..., {size})"
            what = f"n = {size} coordinates {', '.join(s.q_names)}" if size == n and name != "u" else f"{size} entries"
            raise InputError(f"{name} must have shape {want} ({layout}; {what}), got {tuple(shape)}")
        if not isinstance(a, jax.core.Tracer):
            host = np.asarray(a)
            if not all_finite(host):
                bad = np.argwhere(~np.isfinite(host))[0].tolist()
                raise InputError(f"{name} contains a non-finite value (NaN or inf) at index {bad}")
        out.append(a)
        dtypes.append(dt)
        batch_shapes.append(shape[1:] if axis == 0 else shape[:-1])
    if any(b != batch_shapes[0] for b in batch_shapes):
        shapes = ", ".join(f"{e[0]} {tuple(np.shape(a))}" for e, a in zip(named, out))
        raise InputError(f"{', '.join(e[0] for e in named)} must have the same batch shape, got {shapes}")
    dtype = dtypes[0] if all(d == dtypes[0] for d in dtypes) else np.result_type(*dtypes)
    dtype = np.dtype(jax.dtypes.canonicalize_dtype(dtype))
    if wide:
        warn_float32(dtype)
    return out, dtype


def evaluate(
    model,
    quantity: str,
    named,
    params=None,
    form: Union[str, Form] = "auto",
    *,
    layout: str = "batch_first",
    forward_dynamics_only: bool = False,
):
    """Check the states ``named`` (see :func:`state_arrays`), pick the compiled dynamics of
    their dtype and ``form`` and run the program of ``quantity``: the path of every
    ``System`` method and :mod:`dynamo.fast` call."""
    arrays, dtype = state_arrays(model, layout, *named)
    traced = params is not None and not is_concrete_tree(params)
    key = (form if isinstance(form, (str, Form)) else None, dtype, forward_dynamics_only, traced)
    memo = _RESOLVED.get(model)
    dyn = None if memo is None or key[0] is None else memo.get(key)
    if dyn is None:
        dyn = compiled(model, form, dtype, forward_dynamics_only=forward_dynamics_only, traced=traced)
        if key[0] is not None:
            with _CACHE_LOCK:
                _RESOLVED.setdefault(model, {})[key] = dyn
    return dyn.run(quantity, layout, params, [_as(a, dtype) for a in arrays])


def batched(fn, form: Form, model, layout: str, ndim: int, uses_forces: bool = True):
    """Map a one-state function over the batch of the given layout (see the module
    docstring). A system's passive force and input map are written for one state, so a
    form runs natively on a batch-last stack only where it applies neither (a force like
    ``qd @ D`` would silently mix states)."""
    if ndim == 1:
        return fn
    native = form.native_batch_last and (not uses_forces or not form.applies_forces or elementwise_forces(model))
    if layout == "batch_first":

        def flat(*xs):  # any leading batch shape: flattened to one axis, restored after
            lead = xs[0].shape[:-1]
            flat_xs = [x.reshape((-1, x.shape[-1])) for x in xs]
            if native and form.name == "trigonometric_compact":
                # the compact program runs transposed, as its native batch-last program: the
                # C-arm's rollouts ~2x faster on CPU than vmapped (docs/performance.md#compact-layout)
                out = jax.tree_util.tree_map(lambda y: jnp.moveaxis(y, -1, 0), fn(*(x.T for x in flat_xs)))
            else:
                out = jax.vmap(fn)(*flat_xs)
            return jax.tree_util.tree_map(lambda y: y.reshape(lead + y.shape[1:]), out)

        return flat
    if native:
        return fn  # broadcast over the trailing batch axis natively
    return jax.vmap(fn, in_axes=-1, out_axes=-1)


class CompiledDynamics:
    """One model's dynamics in one :class:`~dynamo.forms.Form` and one float dtype, compiled.

    Get one with :func:`compiled` (cached; do not construct directly). Every method takes
    states of shape ``(n,)`` or ``(..., n)`` (``layout="batch_first"``) or ``(n, B)``
    (``layout="batch_last"``), and ``params`` (default: the model's published values), and
    returns arrays of the matching shape in this object's dtype. Each call runs one compiled
    program: a repeat call with the same shapes compiles nothing, whatever the parameter
    values. Works inside a caller's ``jit``, ``vmap``, ``grad`` and ``jvp``.
    """

    def __init__(self, model, form: Form, dtype):
        self._model = weakref.ref(model)
        self.form = form
        self.dtype = jnp.dtype(dtype)
        self._published: Optional[FormData] = None
        self._published_flat = None
        self._packing_spec = None
        self._lock = threading.Lock()
        self._programs = {}

    def __repr__(self) -> str:
        m = self._model()
        return f"CompiledDynamics({system_of(m).name if m is not None else '<gone>'!r}, {self.form.name}, {self.dtype.name})"

    @property
    def model(self):
        m = self._model()
        if m is None:
            raise _ModelGone("the model of this CompiledDynamics was garbage-collected")
        return m

    # -- data -------------------------------------------------------------------------
    def prepare(self, params: Optional[Mapping[str, Any]] = None) -> FormData:
        """The form's :class:`~dynamo.forms.FormData` at ``params`` (checked; default: the
        published values, prepared once and kept)."""
        if params is None:
            if self._published is None:
                data = self._prepare(None)  # concrete work (the forms run theirs at compile time)
                with jax.ensure_compile_time_eval():  # device arrays, also when first called under a user's jit
                    data = jax.tree_util.tree_map(lambda v: jax.device_put(np.asarray(v, self.dtype)), data)
                self._published = data
            return self._published
        return self._prepare(params)

    def _prepare(self, params):
        s = system_of(self.model)
        p = s.host_params(params, self.dtype)
        if not is_concrete_tree(p):
            p = {k: jnp.asarray(v, self.dtype) for k, v in p.items()}
        return self.form.prepare(self.model, p)

    # -- programs ---------------------------------------------------------------------
    def program(self, quantity: str, layout: str = "batch_first"):
        """The jitted ``(data, *states) -> result`` program of ``quantity`` (one of
        ``mass_matrix``, ``bias``, ``gravity``, ``coriolis_matrix``, ``forward_dynamics``,
        ``inverse_dynamics``, ``energy``, ``mass_matrix_and_bias``) in ``layout``."""
        key = (quantity, layout)
        prog = self._programs.get(key)
        if prog is None:
            if quantity not in _QUANTITIES:
                raise InputError(f"quantity must be one of {', '.join(_QUANTITIES)}, got {quantity!r}")
            with self._lock:
                prog = self._programs.get(key) or jax.jit(_program(self._model, self.form, quantity, layout))
                self._programs[key] = prog
        return prog

    def packed_program(self, quantity: str, layout: str = "batch_first"):
        """:meth:`program` with the form's data packed into one vector: ``(flat, *states)``,
        ``flat`` of this object's dtype as :meth:`pack` makes it. Each leaf of an argument costs
        dispatch (~0.4 µs on CPU; a URDF tree's data has over a hundred), so the public methods
        pass one."""
        key = ("packed", quantity, layout)
        prog = self._programs.get(key)
        if prog is None:
            run = _program(self._model, self.form, quantity, layout)
            packing = self._packing()

            def run_packed(flat, *states):
                return run(packing.unpack(flat), *states)

            with self._lock:
                prog = self._programs.get(key) or jax.jit(run_packed)
                self._programs[key] = prog
        return prog

    def _packing(self) -> "_Packing":
        if self._packing_spec is None:
            self._packing_spec = _Packing.of(self.prepare(None), self.dtype)
        return self._packing_spec

    def pack(self, params: Optional[Mapping[str, Any]] = None):
        """The form's data at ``params`` (default: the published values, packed once) as the
        one vector :meth:`packed_program` takes, or ``None`` where it does not pack (leaves of
        another dtype or structure)."""
        if params is None:
            if self._published_flat is None:
                packing = self._packing()
                flat = packing.pack(self.prepare(None))
                with jax.ensure_compile_time_eval():
                    self._published_flat = jax.device_put(np.asarray(flat))
            return self._published_flat
        return self._packing().pack(self.prepare(params))

    def run(self, quantity: str, layout: str, params, arrays):
        """The result of ``quantity`` at ``params`` for checked state ``arrays`` (see
        :func:`state_arrays`), through the packed program where the data packs."""
        flat = self.pack(params) if self._packing().packs else None
        if flat is None:
            return self.program(quantity, layout)(self.prepare(params), *arrays)
        return self.packed_program(quantity, layout)(flat, *arrays)

    def _call(self, quantity, layout, params, *named):
        arrays, _ = state_arrays(self.model, layout, *named)
        return self.run(quantity, layout, params, [_as(a, self.dtype) for a in arrays])

    def mass_matrix(self, q, params=None, *, layout: str = "batch_first") -> Array:
        """M(q) ``(..., n, n)`` (batch_last: ``(n, n, B)``), kg, kg m²."""
        return self._call("mass_matrix", layout, params, ("q", q))

    def bias(self, q, qd, params=None, *, layout: str = "batch_first") -> Array:
        """``C(q, q̇) q̇ + G(q)`` ``(..., n)`` (N, N m)."""
        return self._call("bias", layout, params, ("q", q), ("qd", qd))

    def mass_matrix_and_bias(self, q, qd, params=None, *, layout: str = "batch_first") -> Tuple[Array, Array]:
        """``(M, bias)`` from one program (shapes as :meth:`mass_matrix` and :meth:`bias`)."""
        return self._call("mass_matrix_and_bias", layout, params, ("q", q), ("qd", qd))

    def gravity(self, q, params=None, *, layout: str = "batch_first") -> Array:
        """G(q) ``(..., n)``: the bias at rest."""
        return self._call("gravity", layout, params, ("q", q))

    def coriolis_matrix(self, q, qd, params=None, *, layout: str = "batch_first") -> Array:
        """The Christoffel C(q, q̇) ``(..., n, n)`` (Ṁ − 2C skew-symmetric): ``½ ∂b/∂q̇`` of
        this form's bias for a natural Lagrangian (forward JVPs in q̇), by the engine otherwise."""
        return self._call("coriolis_matrix", layout, params, ("q", q), ("qd", qd))

    def forward_dynamics(self, q, qd, u, params=None, *, layout: str = "batch_first") -> Array:
        """q̈ ``(..., n)`` under the input ``u`` (the generalized force when the system has no
        input map; the rigid-chain forms take τ and have no passive force)."""
        m = system_of(self.model).n_inputs
        return self._call("forward_dynamics", layout, params, ("q", q), ("qd", qd), ("u", u, m))

    def inverse_dynamics(self, q, qd, qdd, params=None, *, layout: str = "batch_first") -> Array:
        """``τ = M q̈ + b − passive force`` ``(..., n)``."""
        return self._call("inverse_dynamics", layout, params, ("q", q), ("qd", qd), ("qdd", qdd))

    def energy(self, q, qd, params=None, *, layout: str = "batch_first") -> Array:
        """``q̇·∂L/∂q̇ − L`` (J), shape ``(...)``, by the engine whatever the form."""
        return self._call("energy", layout, params, ("q", q), ("qd", qd))


class _Packing:
    """How a form's data (a pytree of float arrays of one dtype) packs into one vector and
    back: the tree's structure and leaf shapes, fixed by the published data (checked
    parameters always have the published shapes)."""

    def __init__(self, treedef, shapes, dtype, packs: bool):
        self.treedef, self.shapes, self.dtype, self.packs = treedef, shapes, dtype, packs
        self.sizes = [int(np.prod(s, dtype=np.int64)) for s in shapes]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(int).tolist()

    @classmethod
    def of(cls, data, dtype) -> "_Packing":
        leaves, treedef = jax.tree_util.tree_flatten(data)
        packs = bool(leaves) and all(
            jnp.dtype(v.dtype if hasattr(v, "dtype") else np.asarray(v).dtype) == dtype for v in leaves
        )
        return cls(treedef, [tuple(np.shape(v)) for v in leaves], dtype, packs)

    def pack(self, data):
        leaves, treedef = jax.tree_util.tree_flatten(data)
        if treedef != self.treedef or [tuple(np.shape(v)) for v in leaves] != self.shapes:
            return None
        if is_concrete_tree(leaves):
            return np.concatenate([np.ravel(np.asarray(v, self.dtype)) for v in leaves])
        return jnp.concatenate([jnp.ravel(jnp.asarray(v, self.dtype)) for v in leaves])

    def unpack(self, flat):
        leaves = [flat[o : o + n].reshape(s) for o, n, s in zip(self.offsets, self.sizes, self.shapes)]
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


def _as(a, dtype):
    """``a`` (a NumPy array, a JAX array or a tracer) in ``dtype``, without a copy if it is."""
    return a if a.dtype == dtype else a.astype(dtype)


def christoffel_from_bias(bias, qd: Array) -> Array:
    """The Christoffel C ``(n, n)`` at one state from ``v ↦ b(q, v) = C(q, v) v + G(q)`` (q
    fixed) of a natural Lagrangian ``L = ½ q̇ᵀMq̇ − V``: ``C_ij = Σ_k Γ_ijk q̇_k`` with
    ``Γ_ijk`` symmetric in ``j, k``, so ``∂b_i/∂q̇_j = 2 C_ij`` and ``C = ½ ∂b/∂q̇``: n forward
    JVPs of the bias in q̇ alone (the kinematics of q is shared; about half the cost of
    differentiating M in q on a 7-DOF tree)."""
    return 0.5 * jax.jacfwd(bias)(qd)


def _program(model_ref, form: Form, quantity: str, layout: str):
    """The function that ``jax.jit`` compiles: the model is read through its weak reference
    at trace time only, so the compiled program does not keep it alive."""

    def one_state(model, data):
        s = system_of(model)
        L = s.lagrangian
        if quantity == "mass_matrix":
            return lambda q: form.mass_matrix_and_bias(model, data, q, jnp.zeros_like(q))[0], False
        if quantity == "bias":
            return lambda q, qd: form.mass_matrix_and_bias(model, data, q, qd)[1], False
        if quantity == "mass_matrix_and_bias":
            return lambda q, qd: form.mass_matrix_and_bias(model, data, q, qd), False
        if quantity == "gravity":
            return lambda q: form.mass_matrix_and_bias(model, data, q, jnp.zeros_like(q))[1], False
        if quantity == "forward_dynamics":
            return lambda q, qd, u: form.forward_dynamics(model, data, q, qd, u), True
        if quantity == "inverse_dynamics":
            return lambda q, qd, qdd: form.inverse_dynamics(model, data, q, qd, qdd), True
        if quantity == "coriolis_matrix":
            natural = isinstance(form, Trigonometric) or chain_of(model) is not None
            if natural and form.gives_mass_matrix and not isinstance(form, Engine):
                # L = ½ q̇ᵀMq̇ − V (a rigid tree, or checked by the trigonometric plan): the
                # Christoffel C from the form's bias, no derivative of L
                return lambda q, qd: christoffel_from_bias(
                    lambda v: form.mass_matrix_and_bias(model, data, q, v)[1], qd
                ), None
            return lambda q, qd: engine.coriolis_matrix(L, q, qd, data.params), None
        return lambda q, qd: engine.energy(L, q, qd, data.params), None  # energy

    def run(data, *states):
        model = model_ref()
        if model is None:
            raise _ModelGone("the model of this program was garbage-collected")
        fn, uses_forces = one_state(model, data)
        if uses_forces is None:  # engine quantities: vmapped in either layout
            if states[0].ndim == 1:
                return fn(*states)
            if layout == "batch_last":
                return jax.vmap(fn, in_axes=-1, out_axes=-1)(*states)
            lead = states[0].shape[:-1]
            out = jax.vmap(fn)(*[x.reshape((-1, x.shape[-1])) for x in states])
            return out.reshape(lead + out.shape[1:])
        return batched(fn, form, model, layout, states[0].ndim, uses_forces)(*states)

    return run


_CACHE: "weakref.WeakKeyDictionary[Any, dict]" = weakref.WeakKeyDictionary()
# (form as given, dtype, forward_dynamics_only, traced) -> the CompiledDynamics it resolved
# to, per model: a repeat call skips resolving "auto" (tens of µs)
_RESOLVED: "weakref.WeakKeyDictionary[Any, dict]" = weakref.WeakKeyDictionary()
_CACHE_LOCK = threading.Lock()


def compiled(
    model, form: Union[str, Form] = "auto", dtype=None, *, forward_dynamics_only: bool = False, traced: bool = False
) -> CompiledDynamics:
    """The :class:`CompiledDynamics` of ``model`` in ``form`` and ``dtype`` (one object per
    triple, kept while the model lives).

    Args:
      model: a :class:`~dynamo.systems.System` or a ``SerialArm``.
      form: a form name, a :class:`~dynamo.forms.Form`, or ``"auto"``
        (:func:`dynamo.forms.auto`, with ``forward_dynamics_only`` and ``traced``).
      dtype: ``float32`` or ``float64`` (default: JAX's default float).
    """
    form = resolve(model, form, forward_dynamics_only=forward_dynamics_only, traced=traced)
    dtype = jnp.dtype(jax.dtypes.canonicalize_dtype(jnp.result_type(float) if dtype is None else dtype))
    if dtype.kind != "f":
        raise InputError(f"dtype must be a floating-point type, got {dtype}")
    with _CACHE_LOCK:
        per_model = _CACHE.setdefault(model, {})
        key = (form, dtype.name)
        obj = per_model.get(key)
        if obj is None:
            obj = per_model[key] = CompiledDynamics(model, form, dtype)
    return obj
