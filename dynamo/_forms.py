"""Forms: the exact algorithms that turn a system into M, bias, q̈ and τ (public as
:mod:`dynamo.forms`).

A form is a small immutable object, as diffrax's solvers are: ``Engine()``,
``Linearized()``, ``Jacobian()``, ``ArticulatedBody()``, ``Trigonometric()`` and
``Trigonometric(compact=True)``. Each one

* says whether it applies to a model (:meth:`Form.check`, a one-line ``InputError``),
* prepares its own typed data from the parameters (:meth:`Form.prepare` → :class:`FormData`:
  the checked parameters and, for the trigonometric forms, the plan's coefficients), and
* gives M and the bias, q̈ and τ of one state or of a batch-last stack
  (:meth:`Form.mass_matrix_and_bias`, :meth:`Form.forward_dynamics`,
  :meth:`Form.inverse_dynamics`).

:func:`auto` picks one for a model and says why when asked (``explain=True``). Every form
gives the engine's values to ~1e-12 in float64 (tests/test_fast.py,
tests/test_trigonometric.py). The figures behind ``auto``'s thresholds are in
``docs/performance.md`` (#compact-program, #traced-parameters).

A *model* is a :class:`~dynamo.systems.System` (any Lagrangian) or a
:class:`~dynamo.systems.serial_arm.SerialArm` (a chain of rigid bodies, which also has a
System).
"""

from __future__ import annotations

import dataclasses
import os
from typing import ClassVar, NamedTuple, Optional, Tuple, Union

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine, fastdyn, trigpoly
from dynamo._core.memo import per_model, weak
from dynamo._core.validation import is_concrete_tree, param_items
from dynamo.errors import InputError
from dynamo.systems import System
from dynamo.systems.rigid_tree import RigidTree
from dynamo.systems.serial_arm import SerialArm

Array = jax.Array

__all__ = [
    "Form",
    "FormData",
    "Engine",
    "Linearized",
    "Jacobian",
    "ArticulatedBody",
    "Trigonometric",
    "FORM_NAMES",
    "get",
    "auto",
    "chain_of",
    "system_of",
    "elementwise_forces",
    "trig_plan",
    "PLAN_CACHE_ENV",
    "default_plan_cache",
    "AUTO_TRIG_MAX_SAMPLES",
    "AUTO_TRIG_TRACED_MAX_TERMS",
    "AUTO_TRIG_TRACED_MAX_SAMPLES",
    "AUTO_TRIG_COMPACT_ABOVE_TERMS",
]


def system_of(model) -> System:
    """The :class:`System` of a model (a System itself, or a SerialArm's)."""
    if isinstance(model, SerialArm):
        return model.system
    if isinstance(model, System):
        return model
    raise InputError(f"model must be a dynamo System or a SerialArm, got {type(model).__name__}")


def chain_of(model) -> Optional[Union[SerialArm, RigidTree]]:
    """The rigid-body structure of a model: a SerialArm itself, or a System's ``chain`` (a
    SerialArm or a :class:`~dynamo.systems.rigid_tree.RigidTree`, e.g. read from URDF);
    ``None`` for a Lagrangian only."""
    if isinstance(model, SerialArm):
        return model
    chain = getattr(model, "chain", None)
    return chain if isinstance(chain, (SerialArm, RigidTree)) else None


class FormData(NamedTuple):
    """What a form computes with: the checked parameters (a dict of arrays) and the form's
    own prepared data (the trigonometric coefficients ``(T,)``; ``None`` for other forms).
    A pytree: it is an argument of compiled programs, so new values compile nothing."""

    params: dict
    coefficients: Optional[Array] = None
    #: a rigid tree's spatial inertias ``(n, 6, 6)`` and gravity ``(3,)`` at ``params`` (the
    #: articulated-body form; computed in the program where ``None``)
    inertias: Optional[Tuple[Array, Array]] = None


@dataclasses.dataclass(frozen=True)
class Form:
    """Base class of the forms (see the module docstring). Forms compare and hash by value,
    so they can key caches and be static arguments of ``jax.jit``."""

    #: the name ``dynamo.fast`` and ``simulate`` accept for it
    name: ClassVar[str] = ""
    #: gives M and the bias (the articulated-body algorithm gives q̈ only)
    gives_mass_matrix: ClassVar[bool] = True
    #: elementwise over trailing batch axes: a batch-last stack ``(n, B)`` runs without vmap
    native_batch_last: ClassVar[bool] = False
    #: applies the system's passive force and input map (the rigid-chain forms take τ)
    applies_forces: ClassVar[bool] = True

    def check(self, model) -> None:
        """Raise a one-line ``InputError`` where this form does not apply to ``model``."""

    def prepare(self, model, params: dict) -> FormData:
        """:class:`FormData` from checked parameters (concrete, or traced: then in the graph,
        differentiably)."""
        return FormData(params)

    def mass_matrix_and_bias(self, model, data: FormData, q: Array, qd: Array) -> Tuple[Array, Array]:
        """``(M (n, n, *b), b = C q̇ + G (n, *b))``; ``q, qd (n,)`` or, for forms that are
        :attr:`native_batch_last`, ``(n, *b)``."""
        raise NotImplementedError

    def forward_dynamics(self, model, data: FormData, q: Array, qd: Array, u: Array) -> Array:
        """``q̈ = M⁻¹ (Q(u) − b)`` (rad/s², m/s²), ``u`` the system's input."""
        M, b = self.mass_matrix_and_bias(model, data, q, qd)
        s = system_of(model)
        if not self.applies_forces:
            return fastdyn.solve(M, u - b)
        return fastdyn.solve(M, engine.generalized_force(q, qd, u, data.params, s.force, s.input_map) - b)

    def inverse_dynamics(self, model, data: FormData, q: Array, qd: Array, qdd: Array) -> Array:
        """``τ = M q̈ + b − passive force`` (N, N m)."""
        M, b = self.mass_matrix_and_bias(model, data, q, qd)
        tau = jnp.einsum("ij...,j...->i...", M, qdd) + b
        s = system_of(model)
        if not self.applies_forces or s.force is None:
            return tau
        return tau - s.force(q, qd, data.params)

    def __str__(self) -> str:
        return self.name


@dataclasses.dataclass(frozen=True)
class Engine(Form):
    """The straightforward path of :mod:`dynamo._core.engine`: ``M = ∂²L/∂q̇²`` by forward-
    over-reverse autodiff, the bias by a JVP, LAPACK Cholesky. Any Lagrangian; the reference
    every other form is tested against."""

    name: ClassVar[str] = "engine"

    def mass_matrix_and_bias(self, model, data, q, qd):
        L = system_of(model).lagrangian
        return engine.mass_matrix(L, q, qd, data.params), engine.bias(L, q, qd, data.params)

    def forward_dynamics(self, model, data, q, qd, u):
        s = system_of(model)
        return engine.forward_dynamics(s.lagrangian, q, qd, u, data.params, s.force, s.input_map)


@dataclasses.dataclass(frozen=True)
class Linearized(Form):
    """Any Lagrangian: ``∇L`` linearized once, M's columns and ``J q̇`` pushed through it;
    unrolled Cholesky (:func:`dynamo._core.fastdyn.lagrangian_dynamics`)."""

    name: ClassVar[str] = "linearized"

    def mass_matrix_and_bias(self, model, data, q, qd):
        return fastdyn.lagrangian_dynamics(system_of(model).lagrangian, q, qd, data.params)


def _need_chain(form: Form, model) -> None:
    if chain_of(model) is None:
        raise InputError(
            f"form {form.name!r} needs a rigid-body tree (a SerialArm, or a System read from URDF/MJCF); "
            f"{system_of(model).name!r} is a Lagrangian only: use 'linearized'"
        )


def elementwise_forces(model) -> bool:
    """Whether the system's passive force and input map act state by state on a batch-last
    stack ``(n, *b)`` (none, or a rigid tree's own joint terms), so a form that broadcasts
    over trailing axes needs no vmap."""
    s = system_of(model)
    tree = chain_of(model)
    own = isinstance(tree, RigidTree) and s.force == tree.passive_force
    return s.input_map is None and (s.force is None or own)


def _armature(tree, data: FormData, q: Array):
    """The tree's armature ``(n,)`` (a serial arm has none): the ``½ a q̇²`` terms of its
    Lagrangian, so applied whatever the System's force."""
    return tree.joint_parameters(data.params, q.dtype)[0] if isinstance(tree, RigidTree) else None


def _forces(model, data: FormData, q: Array, qd: Array, u: Array) -> Array:
    s = system_of(model)
    return engine.generalized_force(q, qd, u, data.params, s.force, s.input_map)


@dataclasses.dataclass(frozen=True)
class Jacobian(Form):
    """Rigid-body trees only: M in Jacobian form and the bias in Newton–Euler form from
    forward JVPs of the body frames (no reverse mode)
    (:func:`dynamo._core.fastdyn.rigid_body_dynamics`), plus the joints' armature."""

    name: ClassVar[str] = "jacobian"
    native_batch_last: ClassVar[bool] = True

    def check(self, model):
        _need_chain(self, model)

    def mass_matrix_and_bias(self, model, data, q, qd):
        tree = chain_of(model)
        mass, com, inertia, gravity = tree.inertial_arrays(data.params, q.dtype)
        M, b = fastdyn.rigid_body_dynamics(tree.frames, q, qd, mass, com, inertia, gravity)
        armature = _armature(tree, data, q)
        if armature is not None:
            M = M + fastdyn.tail(jnp.diag(armature), q.ndim - 1)
        return M, b


@dataclasses.dataclass(frozen=True)
class ArticulatedBody(Form):
    """Rigid-body trees only, the recursive algorithms over the tree, unrolled over the
    bodies, no derivatives (:mod:`dynamo._core.fastdyn`): q̈ by the articulated-body
    algorithm (O(n), no factorization), τ and the bias by recursive Newton–Euler, M by the
    composite-rigid-body algorithm; the joints' armature included."""

    name: ClassVar[str] = "aba"
    native_batch_last: ClassVar[bool] = True

    def check(self, model):
        _need_chain(self, model)

    def prepare(self, model, params):
        """The parameters and the tree's spatial inertias at them: computed once here, not in
        every call's program (a quarter of a 9-joint tree's single-state bias), by one
        compiled program for concrete parameters, in the graph for traced ones."""
        leaves = list(params.values())
        dtype = jnp.result_type(*leaves) if leaves else jnp.result_type(float)
        if is_concrete_tree(leaves):
            with jax.ensure_compile_time_eval():  # concrete, also when first called under a user's jit
                inertias = _spatial_inertia_program(model, jnp.dtype(dtype).name)(params)
        else:
            inertias = chain_of(model).spatial_inertias(params, dtype)
        return FormData(params, None, inertias)

    @staticmethod
    def _structure(model, data, q):
        tree = chain_of(model)
        if data.inertias is None:
            inertia6, gravity = tree.spatial_inertias(data.params, q.dtype)
        else:
            inertia6, gravity = (jnp.asarray(x, q.dtype) for x in data.inertias)
        return tree, tree.joint_transform, tree.motion_subspaces(), inertia6, gravity, _armature(tree, data, q)

    def mass_matrix_and_bias(self, model, data, q, qd):
        tree, jt, S, inertia6, gravity, armature = self._structure(model, data, q)
        M = fastdyn.mass_matrix_tree(jt, S, q, inertia6, tree.parent, armature)
        b = fastdyn.inverse_dynamics_tree(jt, S, q, qd, jnp.zeros_like(q), inertia6, gravity, tree.parent)
        return M, b

    def inverse_dynamics(self, model, data, q, qd, qdd):
        tree, jt, S, inertia6, gravity, armature = self._structure(model, data, q)
        tau = fastdyn.inverse_dynamics_tree(jt, S, q, qd, qdd, inertia6, gravity, tree.parent, armature)
        s = system_of(model)
        return tau if s.force is None else tau - s.force(q, qd, data.params)

    def forward_dynamics(self, model, data, q, qd, u):
        tree, jt, S, inertia6, gravity, armature = self._structure(model, data, q)
        tau = _forces(model, data, q, qd, u)
        return fastdyn.articulated_body_forward_dynamics(jt, S, q, qd, tau, inertia6, gravity, tree.parent, armature)


@per_model(4)
def _spatial_inertia_program(model, dtype: str):
    """``params -> (inertia6 (n, 6, 6), gravity (3,))`` of a rigid tree, compiled once per
    model and dtype."""
    get = weak(model)
    return jax.jit(lambda params: chain_of(get()).spatial_inertias(params, jnp.dtype(dtype)))


#: Environment variable naming a folder where trigonometric plans (and the reason one does
#: not apply) and their coefficients at the published parameters are kept across processes,
#: keyed by :func:`dynamo._core.trigpoly.plan_key` (what was computed). Unset or empty: none
#: kept. ``dynamo run`` and ``dynamo verify`` default it to :func:`default_plan_cache`.
PLAN_CACHE_ENV = "DYNAMO_PLAN_CACHE"


def default_plan_cache() -> str:
    """``$XDG_CACHE_HOME/dynamo/trig-plans`` (default ``~/.cache/dynamo/trig-plans``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "dynamo", "trig-plans")


def _plan_cache_dir() -> Optional[str]:
    return os.environ.get(PLAN_CACHE_ENV) or None


@per_model(1)
def _published_key(model) -> str:
    """:func:`dynamo._core.trigpoly.plan_key` of the model's Lagrangian at its published
    parameters (the plan's and the published coefficients' files), traced once per model
    outside compile-time eval, where L's constant work would run op by op (~10x slower)."""
    s = system_of(model)
    return trigpoly.plan_key(s.lagrangian, s.n_dof, dict(s.params))


@per_model(1)
def trig_plan(model) -> trigpoly.TrigPlan:
    """The trigonometric forms' static structure for ``model`` (found and checked once, at
    the published parameters and perturbed ones; ``InputError`` where the form does not
    apply), kept in the folder :data:`PLAN_CACHE_ENV` names, if any."""
    s = system_of(model)
    cache_dir, key = _plan_cache_dir(), None
    if cache_dir is not None:
        key = _published_key(model)
        kept = trigpoly.kept_plan(key, s.n_dof, cache_dir)
        if kept is not None:
            return kept
    with jax.ensure_compile_time_eval():  # concrete work, also when first called under a user's jit
        return trigpoly.plan(s.lagrangian, s.n_dof, dict(s.params), name=repr(s.name), cache_dir=cache_dir, key=key)


@per_model(64)
def _concrete_coefficients(model, dtype_name: str, items: tuple):
    s = system_of(model)
    # sampled in float64 where JAX has it (float32 results then lose nothing to the fit)
    work = jnp.float64 if jax.config.jax_enable_x64 else dtype_name
    p = {k: np.asarray(v, work) for k, v in items}
    tp = trig_plan(model)
    # kept across processes only at the published values (one file per system, not one per
    # parameter set a loop visits), under the plan's key
    cache_dir = _plan_cache_dir() if items == param_items(s.params) else None
    key = _published_key(model) if cache_dir is not None else None
    with jax.ensure_compile_time_eval():  # concrete: computed now, also under a user's jit
        coef = trigpoly.checked_coefficients(tp, s.lagrangian, p, name=repr(s.name), cache_dir=cache_dir, key=key)
        out = np.asarray(coef, dtype_name)
    out.setflags(write=False)  # shared by every call
    return out


@dataclasses.dataclass(frozen=True)
class Trigonometric(Form):
    """Natural Lagrangians whose M and V are trigonometric polynomials of degree ≤ 2 in each
    angle (polynomials in the other coordinates): every rigid chain or linkage. M and V are
    sampled from L on a small grid and interpolated exactly, once per parameter set (the
    coefficients: concrete ones computed once and cached, traced ones in the graph, so
    gradients flow); M, the bias and G are then sums of a few trigonometric terms
    (:mod:`dynamo._core.trigpoly`). ``compact=False`` writes every term out (the fastest
    program; its size grows with the number of terms); ``compact=True`` evaluates the same
    sums as a few dense products over a feature vector (a program of fixed size)."""

    compact: bool = False
    native_batch_last: ClassVar[bool] = True

    @property
    def name(self) -> str:  # type: ignore[override]
        return "trigonometric_compact" if self.compact else "trigonometric"

    def check(self, model):
        trig_plan(model)  # InputError where the form does not apply

    def prepare(self, model, params):
        if is_concrete_tree(params) and not any(np.ndim(v) for v in params.values()):
            leaves = jax.tree_util.tree_leaves(params)
            dtype = jnp.result_type(*leaves) if leaves else jnp.result_type(float)  # a system may have none
            return FormData(params, _concrete_coefficients(model, jnp.dtype(dtype).name, param_items(params)))
        return FormData(params, trigpoly.coefficients(trig_plan(model), system_of(model).lagrangian, params))

    def mass_matrix_and_bias(self, model, data, q, qd):
        return trigpoly.dynamics(trig_plan(model), jnp.asarray(data.coefficients, q.dtype), q, qd, compact=self.compact)


#: the forms by name (what ``form="..."`` accepts besides ``"auto"`` and a Form object)
_BY_NAME = {
    f.name: f
    for f in (Engine(), Linearized(), Jacobian(), ArticulatedBody(), Trigonometric(), Trigonometric(compact=True))
}
FORM_NAMES = ("auto",) + tuple(_BY_NAME)


def get(form: Union[str, Form]) -> Union[str, Form]:
    """A :class:`Form` for a form name or object (``"auto"`` passes through); one-line
    ``InputError`` for anything else."""
    if isinstance(form, Form):
        return form
    if isinstance(form, str) and form == "auto":
        return form
    if isinstance(form, str) and form in _BY_NAME:
        return _BY_NAME[form]
    raise InputError(f"form must be one of {', '.join(FORM_NAMES)} or a dynamo.forms.Form, got {form!r}")


#: ``auto`` tries the trigonometric form only where its grid (5 points per coordinate at
#: most) times the ``n(n+1)/2 + 1`` sampled rates is no larger than the C-arm's (6 angles):
#: the plan samples L that often, twice; larger systems get ``linearized`` at once.
AUTO_TRIG_MAX_SAMPLES = trigpoly.max_grid_samples(6)
#: with traced parameters (``jax.grad`` with respect to them) ``auto`` keeps the
#: trigonometric form only for plans of at most this many terms: the grid is then sampled in
#: the differentiated graph, cheap for the PHANToM's 10 terms, slow to compile for the
#: C-arm's 378 (docs/performance.md#traced-parameters).
AUTO_TRIG_TRACED_MAX_TERMS = 64
#: ... and only where that grid is no larger than that of 4 angles.
AUTO_TRIG_TRACED_MAX_SAMPLES = trigpoly.max_grid_samples(4)
#: ``auto`` evaluates plans of more terms than this in the compact program: written out,
#: the C-arm's 378 terms compile several times slower (docs/performance.md#compact-program).
AUTO_TRIG_COMPACT_ABOVE_TERMS = 64


@per_model(1)
def _lagrangian_choice(model) -> Tuple[Form, str]:
    n = system_of(model).n_dof
    if trigpoly.max_grid_samples(n) > AUTO_TRIG_MAX_SAMPLES:
        return Linearized(), (
            f"{n} coordinates: the trigonometric plan's grid would exceed "
            f"{AUTO_TRIG_MAX_SAMPLES} samples, so it is not tried"
        )
    try:
        tp = trig_plan(model)
    except InputError as err:
        return Linearized(), f"the trigonometric form does not apply ({err})"
    if tp.n_terms > AUTO_TRIG_COMPACT_ABOVE_TERMS:
        return Trigonometric(compact=True), (
            f"M and V are trigonometric polynomials ({tp.n_terms} terms, more "
            f"than {AUTO_TRIG_COMPACT_ABOVE_TERMS}: the compact program)"
        )
    return Trigonometric(), f"M and V are trigonometric polynomials ({tp.n_terms} terms, written out)"


def auto(
    model, *, forward_dynamics_only: bool = False, traced: bool = False, explain: bool = False
) -> Union[Form, Tuple[Form, str]]:
    """The form ``form="auto"`` stands for.

    * a rigid-body tree (a ``SerialArm``, or a System read from MJCF or URDF):
      :class:`ArticulatedBody` (q̈ by the articulated-body algorithm, M by the composite-
      rigid-body algorithm, the bias and τ by Newton–Euler: 5–17× faster than the Jacobian
      form's M and bias at batch 1024 on arm6, the UR5, the Panda and the Allegro hand,
      docs/performance.md);
    * another system: :class:`Trigonometric` where its plan applies (tried once per system,
      for up to 6 angles; the compact program for plans of more than
      :data:`AUTO_TRIG_COMPACT_ABOVE_TERMS` terms), else :class:`Linearized` (continuum
      robots, the flexible-joint manipulator, any Lagrangian that is not natural);
    * with ``traced=True`` (parameters that will be traced, e.g. under ``jax.grad`` with
      respect to them) the trigonometric form only for plans of at most
      :data:`AUTO_TRIG_TRACED_MAX_TERMS` terms, else :class:`Linearized`.

    ``explain=True`` returns ``(form, reason)``, the reason one line of text.
    """
    if chain_of(model) is not None:
        form, why = (
            ArticulatedBody(),
            (
                "a rigid-body tree: the articulated-body algorithm for q̈"
                if forward_dynamics_only
                else "a rigid-body tree: M by the composite-rigid-body algorithm, the bias by Newton–Euler"
            ),
        )
    else:
        n = system_of(model).n_dof
        if traced and trigpoly.max_grid_samples(n) > AUTO_TRIG_TRACED_MAX_SAMPLES:
            form, why = (
                Linearized(),
                (
                    f"traced parameters and {n} coordinates: the trigonometric plan's "
                    "grid is too large to sample in the graph"
                ),
            )
        else:
            form, why = _lagrangian_choice(model)
            if traced and isinstance(form, Trigonometric) and trig_plan(model).n_terms > AUTO_TRIG_TRACED_MAX_TERMS:
                form, why = (
                    Linearized(),
                    (
                        f"traced parameters and {trig_plan(model).n_terms} trigonometric terms "
                        f"(more than {AUTO_TRIG_TRACED_MAX_TERMS}): sampled in the graph "
                        "they would dominate the compile"
                    ),
                )
    return (form, why) if explain else form


def resolve(model, form: Union[str, Form], *, forward_dynamics_only: bool = False, traced: bool = False) -> Form:
    """``form`` (a name, a Form or ``"auto"``) as a Form that applies to ``model``."""
    form = get(form)
    if form == "auto":
        return auto(model, forward_dynamics_only=forward_dynamics_only, traced=traced)
    form.check(model)  # (a form without M, asked for M, says so when its program is traced)
    return form
