"""`System`: a robot's Lagrangian, its published parameters and its non-conservative forces."""

from __future__ import annotations

import dataclasses
import types
from typing import Any, Callable, Mapping, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.validation import as_array, check_params
from dynamo.errors import InputError

Array = jax.Array

__all__ = ["System", "IdentificationSpec"]


class _StrictState:
    """A traced state ``(n,)`` that indexes like NumPy (an index past the end is an
    ``IndexError``; JAX would clamp it) and otherwise behaves as the array it wraps: the
    operators, ``jnp`` functions (``__jax_array__``) and attributes pass through."""

    __array_ufunc__ = None  # NumPy defers to our reflected operators

    def __init__(self, x):
        self._x = x

    def _check(self, index):
        first = index[0] if isinstance(index, tuple) and index else index
        n = self._x.shape[0]
        if isinstance(first, (int, np.integer)) and not isinstance(first, bool) and not -n <= first < n:
            raise IndexError(f"index {first} is out of bounds for axis 0 with size {n}")

    def __getitem__(self, index):
        self._check(index)
        return self._x[index]

    def __iter__(self):
        return (self._x[i] for i in range(self._x.shape[0]))

    def __len__(self):
        return self._x.shape[0]

    def __jax_array__(self):
        return self._x

    def __getattr__(self, name):
        return getattr(self._x, name)


def _unwrap(v):
    return v.__jax_array__() if isinstance(v, _StrictState) else v


for _name in ("add", "sub", "mul", "truediv", "floordiv", "mod", "pow", "matmul"):
    setattr(
        _StrictState,
        f"__{_name}__",
        (lambda op: lambda self, other: getattr(self._x, op)(_unwrap(other)))(f"__{_name}__"),
    )
    setattr(
        _StrictState,
        f"__r{_name}__",
        (lambda op: lambda self, other: getattr(self._x, op)(_unwrap(other)))(f"__r{_name}__"),
    )
for _name in ("lt", "le", "gt", "ge", "eq", "ne"):
    setattr(
        _StrictState,
        f"__{_name}__",
        (lambda op: lambda self, other: getattr(self._x, op)(_unwrap(other)))(f"__{_name}__"),
    )
for _name in ("neg", "pos", "abs"):
    setattr(_StrictState, f"__{_name}__", (lambda op: lambda self: getattr(self._x, op)())(f"__{_name}__"))
del _name


@dataclasses.dataclass(frozen=True, eq=False)
class IdentificationSpec:
    """How a system's torques depend linearly on a parameter vector π (for identification).

    Attributes:
      names: labels of the p entries of π (e.g. ``"m3"``, ``"m3*cx3"``, ``"I3xx"``).
      to_params: ``(π (p,), params) -> params`` — the full parameter dict with π substituted.
        Inverse dynamics must be linear (affine) in π through this map.
      from_params: ``params -> π (p,)``.
      physical: optional ``(θ (k,), params) -> π (p,)``: an unconstrained parametrization whose
        image is physically realizable (positive masses, positive definite pseudo-inertias).
      physical_inverse: optional ``params -> θ`` with ``physical(θ) ≈ from_params(params)``.
      note: what is (not) realizable, for reports.
      projection: optional ``(q (n,), params) -> P (k, n)``: for systems with unmeasured
        forces in their equations (constraint multipliers of a closed chain), rows that
        remove them (``P Aᵀ = 0``); identification then fits ``P Y π = P B u``. Without
        one, ``P = I`` (k = n).
    """

    names: Tuple[str, ...]
    to_params: Callable[[Array, Mapping[str, Any]], Mapping[str, Any]]
    from_params: Callable[[Mapping[str, Any]], Array]
    physical: Optional[Callable[[Array, Mapping[str, Any]], Array]] = None
    physical_inverse: Optional[Callable[[Mapping[str, Any]], Array]] = None
    note: str = ""
    projection: Optional[Callable[[Array, Mapping[str, Any]], Array]] = None

    @staticmethod
    def from_names(names, physical=None, physical_inverse=None, note="", projection=None) -> "IdentificationSpec":
        """π is a subset of the params themselves, in the order of ``names``."""
        names = tuple(names)

        def to_params(pi, params):
            out = dict(params)
            out.update({k: pi[i] for i, k in enumerate(names)})
            return out

        def from_params(params):
            return jnp.stack([jnp.asarray(params[k], float) for k in names])

        return IdentificationSpec(names, to_params, from_params, physical, physical_inverse, note, projection)


@dataclasses.dataclass(frozen=True, eq=False, init=False)
class System:
    """A mechanical system defined by its Lagrangian: the way in for a user's own robot.

        import dynamo, jax.numpy as jnp

        def L(q, qd, p):                       # a pendulum: T - V (J)
            return 0.5 * p["m"] * p["l"] ** 2 * qd[0] ** 2 + p["m"] * 9.81 * p["l"] * jnp.cos(q[0])

        pendulum = dynamo.System(L, q_names=("phi",), params={"m": 1.0, "l": 0.5})
        pendulum.mass_matrix([0.3])             # (1, 1)
        pendulum.forward_dynamics(q, qd, tau)   # q, qd, tau: (n,) or (..., n)

    Args / attributes:
      lagrangian: pure function ``L(q (n,), qd (n,), params: dict) -> scalar`` (J).
      q_names: names of the generalized coordinates (n of them); checked against
        ``lagrangian`` at construction (it must accept ``q`` of that length and return a
        scalar).
      params: the parameter values, SI units (default: none).
      name: a name for reports and errors (default ``"system"``).
      param_units: unit of each parameter (strings, for reports).
      force: optional passive generalized force ``(q, qd, params) -> (n,)`` (damping…).
      input_map: optional actuation map ``(q, params) -> B (n, m)``; without one the input
        ``u`` is the generalized force ``τ`` itself (m = n).
      positive_params: names that must be strictly positive (masses, lengths).
      description: one line for reports.
      sample_q: optional ``(key, shape) -> q (*shape, n)`` drawing configurations from the
        system's valid domain (joint limits, workspace), for experiments and tests.
      identification: optional :class:`IdentificationSpec` (which parameters enter τ
        linearly, and a physically consistent parametrization of them).
      chain: optional rigid-chain structure the Lagrangian was built from (a
        :class:`~dynamo.systems.serial_arm.SerialArm`, set by its readers): with one, ``auto``
        runs the rigid-body forms (articulated-body q̈, Jacobian M and Newton–Euler bias).
      kinematics: optional named frames (a
        :class:`~dynamo.systems._kinematics.FrameKinematics`) for :meth:`forward_kinematics`,
        :meth:`frame_jacobian`, :meth:`analytic_jacobian`,
        :meth:`frame_jacobian_time_derivative` and :attr:`frame_names`; made from ``chain``
        when that is a RigidTree or SerialArm and none is given.

    The older positional order ``System(name, q_names, lagrangian, params, ...)`` is still
    accepted (a first argument that is a string is the name).

    Systems are hashable by identity, so they can be static arguments of ``jax.jit``.
    The dynamics methods check their input (shape, dtype, finiteness, parameter keys) and
    then run one compiled program (:func:`dynamo.compiled`): a repeat call compiles
    nothing, also for new parameter values. They take one state ``(n,)`` or any leading
    batch ``(..., n)`` and return matching shapes; ``form=`` picks the algorithm
    (:mod:`dynamo.forms`; default ``"auto"``). They work inside ``jit``, ``vmap``,
    ``grad`` and ``jvp``.
    """

    name: str
    q_names: Tuple[str, ...]
    lagrangian: Callable[[Array, Array, Any], Array]
    params: Mapping[str, float]
    param_units: Mapping[str, str] = dataclasses.field(default_factory=dict)
    force: Optional[Callable[[Array, Array, Any], Array]] = None
    input_map: Optional[Callable[[Array, Any], Array]] = None
    positive_params: Tuple[str, ...] = ()
    description: str = ""
    sample_q: Optional[Callable[..., Array]] = None
    identification: Optional[IdentificationSpec] = None
    chain: Any = None
    kinematics: Any = None

    def __init__(self, *args, **kwargs):
        if args and isinstance(args[0], str):  # the older order: (name, q_names, lagrangian, params, ...)
            order = (
                "name",
                "q_names",
                "lagrangian",
                "params",
                "param_units",
                "force",
                "input_map",
                "positive_params",
                "description",
                "sample_q",
                "identification",
                "chain",
                "kinematics",
            )
        else:
            order = (
                "lagrangian",
                "q_names",
                "params",
                "name",
                "param_units",
                "force",
                "input_map",
                "positive_params",
                "description",
                "sample_q",
                "identification",
                "chain",
                "kinematics",
            )
        if len(args) > len(order):
            raise TypeError(f"System takes at most {len(order)} positional arguments, got {len(args)}")
        given = dict(zip(order, args))
        dup = sorted(set(given) & set(kwargs))
        if dup:
            raise TypeError(f"System got multiple values for {', '.join(dup)}")
        given.update(kwargs)
        unknown = sorted(set(given) - set(order))
        if unknown:
            raise TypeError(f"System got unexpected argument(s) {', '.join(unknown)}")
        for f in ("lagrangian", "q_names"):
            if f not in given:
                raise InputError(f"System needs {f}: System(L, q_names=(...), params={{...}})")
        values = dict(
            name="system",
            params={},
            param_units={},
            force=None,
            input_map=None,
            positive_params=(),
            description="",
            sample_q=None,
            identification=None,
            chain=None,
            kinematics=None,
        )
        values.update(given)
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen)
        for k, v in values.items():
            set_(k, v)
        self.__post_init__()

    def __post_init__(self):
        if not isinstance(self.name, str):
            raise InputError(f"System name must be a string, got {type(self.name).__name__}")
        if isinstance(self.q_names, str) or not all(isinstance(n, str) for n in self.q_names) or not self.q_names:
            raise InputError(
                f"q_names must be a non-empty sequence of coordinate names (strings), got {self.q_names!r}"
            )
        if not callable(self.lagrangian):
            raise InputError(
                f"lagrangian must be a function L(q, qd, params) -> scalar, got {type(self.lagrangian).__name__}"
            )
        if not isinstance(self.params, Mapping):
            raise InputError(f"params must be a mapping of name to value, got {type(self.params).__name__}")
        object.__setattr__(self, "q_names", tuple(self.q_names))
        object.__setattr__(self, "params", types.MappingProxyType(dict(self.params)))
        object.__setattr__(self, "param_units", types.MappingProxyType(dict(self.param_units)))
        object.__setattr__(self, "positive_params", tuple(self.positive_params))
        if self.kinematics is None and self.chain is not None:
            from dynamo.systems import _kinematics  # it imports the chain modules, which import this one

            object.__setattr__(self, "kinematics", _kinematics.for_chain(self.chain, self.name))
        if self.kinematics is not None and getattr(self.kinematics, "n_dof", self.n_dof) != self.n_dof:
            raise InputError(
                f"system {self.name!r}: its kinematics has {self.kinematics.n_dof} coordinates, q_names {self.n_dof}"
            )
        self._check_lagrangian()

    def _check_lagrangian(self) -> None:
        # abstractly first (no FLOPs): L must take q, qd of len(q_names) and return a scalar
        n = self.n_dof
        x = jax.ShapeDtypeStruct((n,), jnp.result_type(float))
        where = f"on q, qd of shape ({n},) (q_names has {n} name(s): {', '.join(self.q_names)})"
        try:
            out = jax.eval_shape(self.lagrangian, x, x, dict(self.params))
        except KeyError as err:
            raise InputError(
                f"system {self.name!r}: the Lagrangian reads parameter {err}, which params "
                f"lacks (has: {', '.join(sorted(self.params)) or 'none'})"
            ) from None
        except Exception as err:  # noqa: BLE001  (any failure of the user's function)
            first = (str(err).splitlines() or [type(err).__name__])[0][:200]
            raise InputError(
                f"system {self.name!r}: the Lagrangian fails {where}: {type(err).__name__}: {first}"
            ) from None
        if getattr(out, "shape", None) != ():
            raise InputError(
                f"system {self.name!r}: the Lagrangian must return a scalar {where}, got shape "
                f"{getattr(out, 'shape', type(out).__name__)}"
            )
        # JAX clamps a static index past the end (q[1] of a (1,) array reads q[0]), so a
        # q_names one short passes the check above: trace again with states that index
        # strictly (abstract again, no FLOPs)
        try:
            jax.eval_shape(
                lambda a, b, p: self.lagrangian(_StrictState(a), _StrictState(b), p), x, x, dict(self.params)
            )
        except IndexError as err:
            first = (str(err).splitlines() or [type(err).__name__])[0][:200]
            raise InputError(
                f"system {self.name!r}: the Lagrangian indexes past the state {where}: IndexError: {first}"
            ) from None
        except Exception:  # noqa: BLE001  (L may need a true JAX array, e.g. in lax.scan: the check above stands)
            return

    # -- metadata -----------------------------------------------------------------
    @property
    def n_dof(self) -> int:
        """Number of generalized coordinates n."""
        return len(self.q_names)

    @property
    def n_inputs(self) -> int:
        """Length m of the input vector u."""
        if self.input_map is None:
            return self.n_dof
        probe = jax.eval_shape(self.input_map, jax.ShapeDtypeStruct((self.n_dof,), jnp.float32), dict(self.params))
        return probe.shape[1]

    def __repr__(self) -> str:
        return f"System({self.name!r}, n_dof={self.n_dof}, q={self.q_names})"

    # -- validation ---------------------------------------------------------------
    def check_params(self, params: Optional[Mapping[str, Any]] = None) -> dict:
        """Validated parameter dict (default: the published values)."""
        return check_params(params, self.params, f"system {self.name!r}", positive=self.positive_params)

    def one_state_params(self, params) -> dict:
        """:meth:`check_params` for one state: a concrete value must have its reference shape
        (no batch axis)."""
        return check_params(
            params, self.params, f"system {self.name!r}", positive=self.positive_params, exact_shape=True
        )

    def host_params(self, params, dtype) -> dict:
        """:meth:`check_params` for arguments of compiled programs: concrete values as NumPy
        arrays of ``dtype`` (no dispatch per value), tracers passed through."""
        return check_params(
            params,
            self.params,
            f"system {self.name!r}",
            positive=self.positive_params,
            dtype=dtype,
            as_numpy=True,
            exact_shape=True,
        )

    # -- dynamics: one state (n,) or a batch (..., n), compiled once -----------------
    def _evaluate(self, quantity, params, form, named, forward_dynamics_only=False):
        from dynamo._compiled import evaluate  # the compiled layer (it imports this module)

        return evaluate(self, quantity, named, params, form, forward_dynamics_only=forward_dynamics_only)

    def mass_matrix(self, q, qd=None, params=None, *, form="auto") -> Array:
        """M(q) ``(..., n, n)`` (kg, kg m²); ``qd`` is ignored (M depends on q only)."""
        return self._evaluate("mass_matrix", params, form, (("q", q),))

    def bias(self, q, qd, params=None, *, form="auto") -> Array:
        """C(q, q̇) q̇ + G(q) ``(..., n)``."""
        return self._evaluate("bias", params, form, (("q", q), ("qd", qd)))

    def gravity(self, q, params=None, *, form="auto") -> Array:
        """G(q) ``(..., n)``."""
        return self._evaluate("gravity", params, form, (("q", q),))

    def coriolis_matrix(self, q, qd, params=None, *, form="auto") -> Array:
        """Christoffel C(q, q̇) ``(..., n, n)`` (Ṁ − 2C skew-symmetric). Where the form gives
        the bias of a natural Lagrangian (``"auto"`` picks it: the trigonometric form, or a
        rigid tree's ``"aba"`` / ``"jacobian"``), C comes from that bias,
        ``C = ½ ∂b/∂q̇`` (b = C q̇ + G is quadratic in q̇ with Christoffel symbols symmetric in
        their last two indices), by forward JVPs in q̇; otherwise (``"engine"``,
        ``"linearized"``, and ``"auto"`` where neither applies) from the engine's third
        derivatives of L. The two agree to ~1e-13 (tests/test_api.py, tests/test_loaders.py)."""
        return self._evaluate("coriolis_matrix", params, form, (("q", q), ("qd", qd)))

    def passive_force(self, q, qd, params=None) -> Array:
        """The system's passive non-conservative force (zeros if it has none) ``(n,)``."""
        q, qd = self._state(q, qd)
        if self.force is None:
            return jnp.zeros_like(q)
        return self.force(q, qd, self.one_state_params(params))

    def inverse_dynamics(self, q, qd, qdd, params=None, *, form="auto") -> Array:
        """Generalized actuation force τ = M q̈ + b − passive force ``(..., n)``."""
        return self._evaluate("inverse_dynamics", params, form, (("q", q), ("qd", qd), ("qdd", qdd)))

    def forward_dynamics(self, q, qd, u, params=None, *, form="auto") -> Array:
        """q̈ ``(..., n)`` under input ``u`` ``(..., m)`` (τ itself when there is no input map)."""
        return self._evaluate(
            "forward_dynamics",
            params,
            form,
            (("q", q), ("qd", qd), ("u", u, self.n_inputs)),
            forward_dynamics_only=True,
        )

    def energy(self, q, qd, params=None) -> Array:
        """Energy q̇·∂L/∂q̇ − L (J), shape ``(...)``."""
        return self._evaluate("energy", params, "engine", (("q", q), ("qd", qd)))

    # -- kinematics of named frames (dynamo.systems._kinematics) ---------------------------
    @property
    def frame_names(self) -> tuple[str, ...]:
        """Names of the frames the kinematics methods take (InputError without kinematics)."""
        from dynamo.systems import _kinematics

        return tuple(_kinematics.require(self).frame_names)

    def _frame_quantity(self, quantity, frame, params, named, reference=None):
        from dynamo.systems import _kinematics

        return _kinematics.evaluate(self, quantity, frame, params, named, reference)

    def forward_kinematics(self, q, frame, params=None) -> tuple[Array, Array]:
        """Pose of the named ``frame`` in the world: ``(R (..., 3, 3), p (..., 3))`` (m) with
        ``x_world = R x_frame + p``, for ``q (n,)`` or ``(..., n)``."""
        return self._frame_quantity("pose", frame, params, (("q", q),))

    def frame_jacobian(self, q, frame, params=None, *, reference="local_world_aligned") -> Array:
        """Geometric Jacobian ``(..., 6, n)`` of ``frame``, linear part first, in Pinocchio's
        ``reference``: ``"local_world_aligned"`` ``(ṗ, ω)`` world axes (default), ``"world"``
        (the spatial twist ``(ṗ − ω × p, ω)``) or ``"local"`` (frame axes)."""
        return self._frame_quantity("jacobian", frame, params, (("q", q),), reference)

    def analytic_jacobian(self, q, frame, params=None) -> Array:
        """``d(p, rpy)/dq`` ``(..., 6, n)`` of ``frame``: position, then roll-pitch-yaw
        ``R = Rz(y) Ry(p) Rx(r)`` (singular at pitch = ±π/2)."""
        return self._frame_quantity("analytic_jacobian", frame, params, (("q", q),))

    def frame_jacobian_time_derivative(self, q, qd, frame, params=None, *, reference="local_world_aligned") -> Array:
        """``J̇(q, q̇)`` ``(..., 6, n)`` of :meth:`frame_jacobian` in the same ``reference``."""
        return self._frame_quantity("jacobian_dot", frame, params, (("q", q), ("qd", qd)), reference)

    def _state(self, q, qd=None):
        n = self.n_dof
        q = as_array(q, "q", (n,))
        if qd is None:
            return q
        qd = as_array(qd, "qd", (n,))
        dtype = jnp.result_type(q, qd)
        return q.astype(dtype), qd.astype(dtype)
