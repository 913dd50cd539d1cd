"""`System`: a robot's Lagrangian, its published parameters and its non-conservative forces."""

from __future__ import annotations

import dataclasses
import types
from typing import Any, Callable, Mapping, Optional, Tuple

import jax
import jax.numpy as jnp

from dynamo._core import engine
from dynamo._core.validation import as_array, check_params

Array = jax.Array

__all__ = ["System", "IdentificationSpec"]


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


@dataclasses.dataclass(frozen=True, eq=False)
class System:
    """A mechanical system defined by its Lagrangian.

    Attributes:
      name: registry name, e.g. ``"phantom"``.
      q_names: names of the generalized coordinates, in the source paper's order.
      lagrangian: pure function ``L(q (n,), qd (n,), params: dict) -> scalar`` (J).
      params: the published parameter values, SI units, keyed by the paper's symbols.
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

    Systems are hashable by identity, so they can be static arguments of ``jax.jit``.
    The methods below validate their inputs (shape, dtype, finiteness, parameter keys)
    and then call the engine; they act on one state — batch with ``jax.vmap``.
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

    def __post_init__(self):
        object.__setattr__(self, "q_names", tuple(self.q_names))
        object.__setattr__(self, "params", types.MappingProxyType(dict(self.params)))
        object.__setattr__(self, "param_units", types.MappingProxyType(dict(self.param_units)))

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
        probe = jax.eval_shape(
            self.input_map, jax.ShapeDtypeStruct((self.n_dof,), jnp.float32), dict(self.params)
        )
        return probe.shape[1]

    def __repr__(self) -> str:
        return f"System({self.name!r}, n_dof={self.n_dof}, q={self.q_names})"

    # -- validation ---------------------------------------------------------------
    def check_params(self, params: Optional[Mapping[str, Any]] = None) -> dict:
        """Validated parameter dict (default: the published values)."""
        return check_params(params, self.params, f"system {self.name!r}", positive=self.positive_params)

    def _params(self, params) -> dict:
        # the one-state methods: a concrete value must have its reference shape (no batch axis)
        return check_params(params, self.params, f"system {self.name!r}", positive=self.positive_params,
                            exact_shape=True)

    def _host_params(self, params, dtype) -> dict:
        # compiled programs' arguments (dynamo.fast): concrete values as NumPy arrays of dtype
        return check_params(params, self.params, f"system {self.name!r}", positive=self.positive_params,
                            dtype=dtype, as_numpy=True)

    def _state(self, q, qd=None):
        n = self.n_dof
        q = as_array(q, "q", (n,))
        if qd is None:
            return q
        qd = as_array(qd, "qd", (n,))
        dtype = jnp.result_type(q, qd)
        return q.astype(dtype), qd.astype(dtype)

    # -- dynamics (one state) -----------------------------------------------------
    def mass_matrix(self, q, qd=None, params=None) -> Array:
        """M(q) ``(n, n)``."""
        q = self._state(q)
        q, qd = self._state(q, jnp.zeros_like(q) if qd is None else qd)
        return engine.mass_matrix(self.lagrangian, q, qd, self._params(params))

    def bias(self, q, qd, params=None) -> Array:
        """C(q, q̇) q̇ + G(q) ``(n,)``."""
        q, qd = self._state(q, qd)
        return engine.bias(self.lagrangian, q, qd, self._params(params))

    def gravity(self, q, params=None) -> Array:
        """G(q) ``(n,)``."""
        return engine.gravity(self.lagrangian, self._state(q), self._params(params))

    def coriolis_matrix(self, q, qd, params=None) -> Array:
        """Christoffel C(q, q̇) ``(n, n)``."""
        q, qd = self._state(q, qd)
        return engine.coriolis_matrix(self.lagrangian, q, qd, self._params(params))

    def passive_force(self, q, qd, params=None) -> Array:
        """The system's passive non-conservative force (zeros if it has none) ``(n,)``."""
        q, qd = self._state(q, qd)
        if self.force is None:
            return jnp.zeros_like(q)
        return self.force(q, qd, self._params(params))

    def inverse_dynamics(self, q, qd, qdd, params=None) -> Array:
        """Generalized actuation force τ = M q̈ + b − passive force ``(n,)``."""
        q, qd = self._state(q, qd)
        qdd = as_array(qdd, "qdd", (self.n_dof,), dtype=q.dtype)
        return engine.inverse_dynamics(self.lagrangian, q, qd, qdd, self._params(params), self.force)

    def forward_dynamics(self, q, qd, u, params=None) -> Array:
        """q̈ ``(n,)`` under input ``u`` ``(m,)`` (τ itself when there is no input map)."""
        q, qd = self._state(q, qd)
        u = as_array(u, "u", (self.n_inputs,), dtype=q.dtype)
        return engine.forward_dynamics(
            self.lagrangian, q, qd, u, self._params(params), self.force, self.input_map
        )

    def energy(self, q, qd, params=None) -> Array:
        """Energy q̇·∂L/∂q̇ − L (J), scalar."""
        q, qd = self._state(q, qd)
        return engine.energy(self.lagrangian, q, qd, self._params(params))

    # -- unchecked kernels for hot loops (inputs already validated) --------------------
    def _qdd(self, q, qd, u, params) -> Array:
        return engine.forward_dynamics(self.lagrangian, q, qd, u, params, self.force, self.input_map)
