"""Inertial-parameter identification: exact regressors, base parameters, estimators.

For dynamics linear in a chosen set of parameters π (masses, first moments, inertias,
spring and damper constants …), inverse dynamics is ``τ = Y(q, q̇, q̈) π + τ₀(q, q̇, q̈)``
with ``Y = ∂τ/∂π``. dynamo gets ``Y`` by forward-mode autodiff of its inverse dynamics with
respect to the parameters — exact, because τ is linear in π — and ``τ₀`` (the part that does
not depend on π, e.g. a known spring) by evaluating τ at π = 0.

Pieces (pure functions; batch with vmap):
  regressor              Y at one state, (n, p)
  equations              (P Y, P B u) at one state: the identification equations of
                         systems with unmeasured forces (closed chains), see
                         IdentificationSpec.projection
  base_parameters        identifiable combinations by QR with column pivoting
  least_squares          OLS / WLS on the base parameters with standard errors
  savgol_derivatives     q, q̇, q̈ from noisy positions (Savitzky–Golay, batched)
  fourier_trajectory     finite Fourier series excitation (q, q̇, q̈ analytic)
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, NamedTuple, Optional, Sequence, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core import engine, trigpoly
from dynamo._core.memo import per_model, weak
from dynamo._core.optim import minimize
from dynamo._core.validation import is_concrete_tree, param_items
from dynamo._core.sharding import Devices, shard_batched
from dynamo._forms import Engine, FormData, Trigonometric, trig_plan
from dynamo._simulate import simulation_form
from dynamo.errors import InputError, ParameterError
from dynamo.systems import IdentificationSpec, System

Array = jax.Array

__all__ = [
    "true_pi",
    "CoefficientMap",
    "coefficient_map",
    "regressor",
    "torque_offset",
    "stacked_regressor",
    "equations",
    "projected_input",
    "stacked_equations",
    "BaseParameters",
    "base_parameters",
    "LeastSquaresResult",
    "least_squares",
    "savgol_derivatives",
    "fourier_trajectory",
    "physically_consistent_fit",
    "simulation_error_fit",
]


def _spec(system: System) -> IdentificationSpec:
    if not isinstance(system, System):
        raise InputError(
            f"identification needs a dynamo.System, got {type(system).__name__}: wrap a Lagrangian as "
            "dynamo.System(L, q_names=(...), params={...}, identification=...)"
        )
    if system.identification is None:
        raise ParameterError(f"system {system.name!r} declares no identification parameters")
    return system.identification


def regressor_form(system: System):
    """The trigonometric form where it applies with traced parameters (π is traced under
    ``jacfwd``; plans of at most 64 terms, e.g. the PHANToM's 10), else the engine. The
    trigonometric τ(π) samples L on its grid once per call (not per state) and is far
    cheaper to compile than the engine's Hessian, also when differentiated again along
    the trajectory (excitation design)."""
    return simulation_form(system, "auto", traced=True)


def _tau_of_pi(system: System, params, q, qd, qdd):
    spec = _spec(system)
    form = regressor_form(system)

    def tau(pi):
        p = spec.to_params(pi, params)
        if form == Engine():
            return engine.inverse_dynamics(system.lagrangian, q, qd, qdd, p, system.force)
        return form.inverse_dynamics(system, form.prepare(system, p), q, qd, qdd)

    return tau


def true_pi(system: System, params: Optional[Mapping] = None) -> Array:
    """π ``(p,)`` of the given (default: published) parameters."""
    return _spec(system).from_params(system.check_params(params))


class CoefficientMap(NamedTuple):
    """The trigonometric coefficients as the affine function of π they are,
    ``c(π) = c0 + K π`` (at the other parameters held fixed).

    Attributes:
      c0: ``(T,)`` the coefficients at π = 0.
      K: ``(T, p)`` their derivative with respect to π.
      pi: ``(p,)`` π at the given parameters (the point the differences were taken about).
      steps: ``(p,)`` the difference step of each column (its rounding is that of the
        coefficients divided by the step).
    """

    c0: np.ndarray
    K: np.ndarray
    pi: np.ndarray
    steps: np.ndarray


AFFINE_RTOL = 1e-10  # c0 + K π against the coefficients at a random π, relative to their largest
_AFFINE_RTOL_FLOAT32 = 1e-4  # float32 coefficients: ~1e-7 rounding, divided by the steps


def coefficient_map(system: System, items) -> CoefficientMap:
    """:class:`CoefficientMap` of ``system``'s trigonometric plan at the other parameters
    ``items`` (concrete, sorted ``(name, value)`` pairs, π's own values included: the
    differences are taken about π there, with steps sized so that each column is resolved
    to rounding; about π = 0 a parametrization such as a first moment over a mass would
    divide by zero). Checked at a random π: an InputError where the coefficients are not
    affine in π.

    Args:
      system: a System with an identification spec whose trigonometric plan applies.
      items: every parameter as sorted ``(name, value)`` pairs (``param_items(params)``),
        concrete.

    Returns:
      :class:`CoefficientMap` (cached per system, parameters and float width).
    """
    return _coefficient_map(system, items, np.float64 if jax.config.jax_enable_x64 else np.float32)


@per_model(32)
def _coefficient_map(system: System, items, dtype) -> CoefficientMap:
    spec, tp = _spec(system), trig_plan(system)
    params = dict(items)

    def coef(pi):
        full = spec.to_params(jnp.asarray(pi, dtype), params)
        return np.asarray(
            trigpoly.coefficients(tp, system.lagrangian, {k: np.asarray(v, dtype) for k, v in full.items()}), float
        )

    with jax.ensure_compile_time_eval():  # concrete work, also when first called under a jit
        pi_star = np.asarray(spec.from_params(params), float)
        c_star = coef(pi_star)
        scale_c = max(np.abs(c_star).max(), 1e-300)
        typical = max(np.abs(pi_star).max(), 1.0)
        p = len(pi_star)
        K, steps = np.zeros((len(c_star), p)), np.zeros(p)
        for j in range(p):
            step = max(abs(pi_star[j]), 1e-3 * typical)
            for _ in range(2):  # a second pass where the first step moved c too little to resolve K_j
                e = pi_star.copy()
                e[j] += step
                K[:, j] = (coef(e) - c_star) / step
                size = np.abs(K[:, j]).max() * step
                if size == 0.0 or size >= 1e-2 * scale_c:
                    break
                step = scale_c / np.abs(K[:, j]).max()
            steps[j] = step
        c0 = c_star - K @ pi_star
        rng = np.random.default_rng(0)
        pi_test = pi_star * (1 + 0.3 * rng.uniform(-1, 1, p)) + 0.01 * typical * rng.uniform(-1, 1, p) * (pi_star == 0)
        ref = coef(pi_test)
    rtol = AFFINE_RTOL if dtype == np.float64 else _AFFINE_RTOL_FLOAT32
    if np.abs(c0 + K @ pi_test - ref).max() > rtol * max(np.abs(ref).max(), 1e-300):
        raise InputError(
            f"the trigonometric coefficients of {system.name!r} are not affine in its identification parameters"
        )
    return CoefficientMap(c0, K, pi_star, steps)


def regressor(system: System, q, qd, qdd, params: Optional[Mapping] = None) -> Array:
    """Regressor ``Y = ∂τ/∂π`` ``(n, p)`` at one state, π as the system's
    :class:`~dynamo.systems.IdentificationSpec` defines it.

    Exact when τ is affine in π (``τ = Y π + τ₀``, tested). ``params`` fixes every parameter
    that is not part of π (default: the published values).

    Where the trigonometric form applies (:func:`regressor_form`) and ``params`` are
    concrete, ``Y = (∂τ/∂c) K`` with the coefficients' affine map ``c = c0 + K π``
    (:func:`coefficient_map`, once per parameter set) and τ linear in c: no derivative
    of L is compiled at all. Otherwise ``jax.jacfwd`` of τ(π).
    """
    raw = params
    params = system.check_params(params)
    spec = _spec(system)
    form = regressor_form(system)
    raw = system.params if raw is None else raw
    if isinstance(form, Trigonometric) and is_concrete_tree(raw) and not any(np.ndim(v) for v in raw.values()):
        dtype = jnp.result_type(q)
        c0, K = coefficient_map(system, param_items(raw))[:2]
        p = {k: jnp.asarray(v, dtype) for k, v in params.items()}
        Y = jax.jacfwd(lambda c: form.inverse_dynamics(system, FormData(p, c), q, qd, qdd))(
            jnp.asarray(c0, dtype)
        ) @ jnp.asarray(K, dtype)
        if system.force is not None:  # −∂(passive force)/∂π
            pi = spec.from_params(params).astype(dtype)
            Y = Y - jax.jacfwd(lambda v: system.force(q, qd, spec.to_params(v, p)))(pi)
        return Y
    pi = spec.from_params(params).astype(jnp.result_type(q))
    return jax.jacfwd(_tau_of_pi(system, params, q, qd, qdd))(pi)


def torque_offset(system: System, q, qd, qdd, params: Optional[Mapping] = None) -> Array:
    """``τ₀ = τ(π = 0)`` ``(n,)``: the torque that does not depend on π."""
    params = system.check_params(params)
    p = len(_spec(system).names)
    return _tau_of_pi(system, params, q, qd, qdd)(jnp.zeros(p, jnp.result_type(q)))


@per_model(1)
def _batched_regressor(system: System):
    model = weak(system)
    return jax.vmap(lambda a, b, c, p: regressor(model(), a, b, c, p), in_axes=(0, 0, 0, None))


def stacked_regressor(system: System, q, qd, qdd, params=None, devices: Devices = None) -> Array:
    """Regressors of a trajectory stacked row-wise: ``q, qd, qdd: (N, n)`` → ``(N·n, p)``.

    ``devices``: shard the N samples over devices (``"all"``, a list, or a ``Mesh``; see
    :func:`dynamo.sharding.batch_mesh`); equal to the unsharded result to the last bit.
    """
    params = system.check_params(params)
    fn = _batched_regressor(system)
    if devices is None:
        Y = fn(q, qd, qdd, params)
    else:
        Y = shard_batched(fn, (q, qd, qdd, params), (True, True, True, False), devices)
    return Y.reshape(-1, Y.shape[-1])


def equations(system: System, q, qd, qdd, u, params: Optional[Mapping] = None):
    """The identification equations ``(P Y (k, p), P B u (k,))`` at one state.

    ``Y`` is the regressor of the (tree) inverse dynamics, ``B`` the input map (identity
    without one) and ``P = spec.projection(q, params)`` removes the forces no sensor
    measures, e.g. the multipliers of loop constraints (``P Aᵀ = 0``); without a
    projection ``P = I`` and this is ``(Y, u)``. ``u: (m,)``.
    """
    params = system.check_params(params)
    Y = regressor(system, q, qd, qdd, params)
    projection = _spec(system).projection
    return (Y if projection is None else projection(q, params) @ Y), projected_input(system, q, u, params)


def projected_input(system: System, q, u, params: Optional[Mapping] = None) -> Array:
    """The right side ``P B u`` ``(k,)`` of :func:`equations` at one state (``u: (m,)``)."""
    params = system.check_params(params)
    tau = u if system.input_map is None else system.input_map(q, params) @ u
    projection = _spec(system).projection
    return tau if projection is None else projection(q, params) @ tau


def stacked_equations(system: System, q, qd, qdd, u, params=None):
    """:func:`equations` of a trajectory stacked row-wise: ``(N·k, p)`` and ``(N·k,)``."""
    params = system.check_params(params)
    A, b = jax.vmap(lambda a, v, c, w: equations(system, a, v, c, w, params))(q, qd, qdd, u)
    return A.reshape(-1, A.shape[-1]), b.reshape(-1)


@dataclasses.dataclass(frozen=True)
class BaseParameters:
    """Identifiable (base) parameters ``β = π_I + K π_D`` of a regressor ``Y``.

    Attributes:
      names: the full parameter names (p of them).
      rank: number of base parameters r (numerical rank of Y at ``tolerance``).
      independent: indices I (r,) of the columns kept; dependent: the others D.
      K: ``(r, p − r)`` so that ``Y π = Y_I (π_I + K π_D)`` for every π.
      singular_values: of the column-scaled Y, descending (for the rank decision).
      tolerance: relative threshold on the pivoted R diagonal.
    """

    names: Tuple[str, ...]
    rank: int
    independent: np.ndarray
    dependent: np.ndarray
    K: np.ndarray
    singular_values: np.ndarray
    tolerance: float

    @property
    def base_names(self) -> Tuple[str, ...]:
        return tuple(self.names[i] for i in self.independent)

    @property
    def unidentifiable(self) -> Tuple[str, ...]:
        """Parameters that appear in no base combination at all (zero regressor column)."""
        used = set(self.independent.tolist())
        for j, d in enumerate(self.dependent):
            if np.any(np.abs(self.K[:, j]) > 1e-12):
                used.add(int(d))
        return tuple(self.names[i] for i in range(len(self.names)) if i not in used)

    def project(self, pi) -> np.ndarray:
        """β from a full parameter vector π ``(p,)`` (or ``(..., p)``)."""
        pi = np.asarray(pi)
        return pi[..., self.independent] + pi[..., self.dependent] @ self.K.T

    def combinations(self, digits: int = 4) -> Tuple[str, ...]:
        """Each base parameter as a readable linear combination of the full ones."""
        out = []
        for r, i in enumerate(self.independent):
            terms = [self.names[i]]
            for j, d in enumerate(self.dependent):
                c = self.K[r, j]
                if abs(c) > 1e-10:
                    terms.append(f"{c:+.{digits}g}*{self.names[d]}")
            out.append(" ".join(terms))
        return tuple(out)


def base_parameters(Y, names: Sequence[str], tolerance: float = 1e-9) -> BaseParameters:
    """Base parameters of a stacked regressor ``Y`` ``(rows, p)`` by pivoted QR.

    Columns are scaled to unit norm first so that the rank decision does not depend on
    units; a column is independent when its pivoted ``|R_kk|`` exceeds ``tolerance`` times
    the largest. Zero columns (parameters that never enter τ) are always dependent.
    """
    import scipy.linalg

    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2 or Y.shape[1] != len(names):
        raise InputError(f"Y must have shape (rows, {len(names)}), got {Y.shape}")
    norms = np.linalg.norm(Y, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    Ys = Y / scale
    _, R, piv = scipy.linalg.qr(Ys, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > tolerance * diag[0])) if diag.size else 0
    independent, dependent = piv[:rank], piv[rank:]
    # Y_D = Y_I K  (least squares in the unscaled columns: exact when rank-deficient)
    K, *_ = np.linalg.lstsq(Y[:, independent], Y[:, dependent], rcond=None)
    order = np.argsort(independent)
    independent, K = independent[order], K[order]
    singular_values = np.linalg.svd(Ys, compute_uv=False)
    return BaseParameters(tuple(names), rank, independent, dependent, K, singular_values, tolerance)


class LeastSquaresResult(NamedTuple):
    """``estimate`` (r,), ``standard_error`` (r,), ``residual_rms``, ``condition`` of Y_I."""

    estimate: Array
    standard_error: Array
    residual_rms: Array
    condition: Array


def least_squares(Y_base: Array, tau: Array, weights: Optional[Array] = None) -> LeastSquaresResult:
    """(Weighted) least squares ``min ‖W^½ (Y β − τ)‖²`` with standard errors.

    ``Y_base: (rows, r)``, ``tau: (rows,)``, ``weights: (rows,)`` (inverse noise variances;
    default all ones = OLS). The standard errors use the residual variance
    ``σ² = ‖W^½ r‖² / (rows − r)``: ``SE = sqrt(diag(σ² (Yᵀ W Y)⁻¹))``. jit/vmap friendly.
    """
    w = jnp.ones_like(tau) if weights is None else weights
    sw = jnp.sqrt(w)
    A = Y_base * sw[:, None]
    b = tau * sw
    U, s, Vt = jnp.linalg.svd(A, full_matrices=False)
    beta = Vt.T @ ((U.T @ b) / s)
    resid = A @ beta - b
    dof = jnp.maximum(A.shape[0] - A.shape[1], 1)
    sigma2 = jnp.sum(resid**2) / dof
    cov = (Vt.T / s**2) @ Vt * sigma2
    return LeastSquaresResult(
        beta, jnp.sqrt(jnp.diag(cov)), jnp.sqrt(jnp.mean((Y_base @ beta - tau) ** 2)), s[0] / s[-1]
    )


def _savgol_coefficients(half_window: int, order: int) -> np.ndarray:
    """``(3, 2h+1)`` kernels for the value, 1st and 2nd derivative (per sample²) at the centre."""
    x = np.arange(-half_window, half_window + 1, dtype=float)
    V = np.vander(x, order + 1, increasing=True)  # columns x^0 .. x^order
    pinv = np.linalg.pinv(V)  # (order+1, 2h+1)
    return np.stack([pinv[0], pinv[1], 2.0 * pinv[2]])


def savgol_derivatives(q: Array, dt: float, half_window: int = 25, order: int = 3):
    """Smoothed ``q``, ``q̇``, ``q̈`` from sampled positions ``q: (N, n)`` (Savitzky–Golay).

    A local polynomial of degree ``order`` fitted over ``2·half_window + 1`` samples; the
    ``half_window`` samples at each end are dropped (returned arrays have ``N − 2h`` rows)
    so that no edge extrapolation enters the estimates. Returns ``(q, qd, qdd)`` and the
    index range ``(h, N − h)`` of the original samples they correspond to.
    """
    if order < 2 or 2 * half_window + 1 <= order:
        raise InputError(f"need order >= 2 and a window longer than the order, got h={half_window}, order={order}")
    per_sample = jnp.asarray(_savgol_coefficients(half_window, order), q.dtype)
    kernels = per_sample * jnp.stack([jnp.ones((), q.dtype), 1.0 / dt, 1.0 / dt**2])[:, None]
    N = q.shape[0]
    idx = jnp.arange(half_window, N - half_window)[:, None] + jnp.arange(-half_window, half_window + 1)[None, :]
    windows = q[idx]  # (N − 2h, 2h + 1, n)
    out = jnp.einsum("kw,twn->ktn", kernels, windows)
    return out[0], out[1], out[2], (half_window, N - half_window)


def fourier_trajectory(coeffs: Array, q_offset: Array, omega: float, t: Array):
    """Finite Fourier series excitation (Swevers et al.) and its exact derivatives.

    ``q_j(t) = q0_j + Σ_k [a_jk/(ω k) sin(ω k t) − b_jk/(ω k) cos(ω k t)]`` with
    ``coeffs = (a, b)`` of shape ``(2, n, K)``. Returns ``(q, qd, qdd)`` each ``(len(t), n)``.
    """
    a, b = coeffs[0], coeffs[1]
    K = a.shape[-1]
    k = jnp.arange(1, K + 1, dtype=a.dtype)
    wk = omega * k  # (K,)
    arg = t[:, None] * wk[None, :]  # (T, K)
    s, c = jnp.sin(arg), jnp.cos(arg)
    q = q_offset[None, :] + s @ (a / wk).T - c @ (b / wk).T
    qd = c @ a.T + s @ b.T
    qdd = -(s * wk) @ a.T + (c * wk) @ b.T
    return q, qd, qdd


def physically_consistent_fit(
    Y: Array,
    tau: Array,
    to_params,
    theta0: Array,
    *,
    prior: Optional[Array] = None,
    prior_weight: float = 1e-6,
    weights: Optional[Array] = None,
    steps: int = 2000,
    learning_rate: float = 0.02,
):
    """Fit the FULL parameters through a parametrization that is physical by construction.

    Minimizes ``mean(w (Y π(θ) − τ)²) / mean(w τ²) + prior_weight · mean(((π(θ) − π_prior)/π_prior)²)``
    over unconstrained ``θ`` with optax Adam (``learning_rate``: a float or an optax schedule). ``to_params(θ) -> π (p,)`` maps to the columns of
    ``Y`` (``rows, p``) and guarantees positive masses and realizable inertias; the small prior
    term picks one member of the family of full parameters that share the same base parameters
    (only those are identifiable). Returns ``(θ, π, history)`` with the objective per step.
    """
    import optax

    w = jnp.ones_like(tau) if weights is None else weights
    denom = jnp.mean(w * tau**2)
    prior_scale = None if prior is None else jnp.where(jnp.abs(prior) > 0, jnp.abs(prior), 1.0)

    def objective(theta):
        pi = to_params(theta)
        fit = jnp.mean(w * (Y @ pi - tau) ** 2) / denom
        if prior is None:
            return fit
        return fit + prior_weight * jnp.mean(((pi - prior) / prior_scale) ** 2)

    theta, history = minimize(objective, theta0, optax.adam(learning_rate), steps)
    return theta, to_params(theta), history


def simulation_error_fit(
    system: System,
    q_measured: Array,
    u_measured: Array,
    qd0_guess: Array,
    dt: float,
    to_params,
    theta0: Array,
    *,
    steps: int = 200,
    learning_rate: float = 0.02,
    prior_params: Optional[Array] = None,
    prior_weight: float = 0.0,
):
    """Fit parameters to MEASURED POSITIONS ONLY, by gradient descent through rollouts.

    ``q_measured: (W, T, n)`` — W windows of T position samples ``dt`` apart; ``u_measured:
    (W, T, m)`` the inputs applied (linear interpolation between samples inside a step);
    ``qd0_guess: (W, n)`` starting velocities (e.g. from filtered positions) — they are
    fitted too, so no velocity is ever taken as measured. ``to_params(θ) -> params`` builds
    the system's parameter dict from the unconstrained ``θ``. Each window is simulated with
    dynamo's RK4 at ``dt`` from ``(q_measured[:, 0], qd0)``; the loss is the mean squared
    position error (normalised by the position variance), plus an optional relative prior on
    ``prior_params`` (a vector compared with ``to_params``'s π through ``prior``). Batched
    over windows with vmap; optax Adam. Returns ``(θ, qd0, history)``.
    """
    import optax

    from dynamo._simulate import simulate

    W, T, n = q_measured.shape
    scale = jnp.var(q_measured)

    def interp(t, x, u):
        s = jnp.clip(t / dt, 0.0, T - 1.0)
        i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, T - 2)
        frac = s - i
        return (1.0 - frac) * u[i] + frac * u[i + 1]

    def rollout(params, q0, v0, u):
        return simulate(
            system, q0, v0, dt=dt, steps=T - 1, params=params, policy=interp, policy_params=u, check_finite=False
        ).q

    def loss(variables):
        theta, v0 = variables
        params, pi = to_params(theta)
        q_sim = jax.vmap(rollout, in_axes=(None, 0, 0, 0))(params, q_measured[:, 0], v0, u_measured)
        value = jnp.mean((q_sim - q_measured) ** 2) / scale
        if prior_params is not None:
            value = value + prior_weight * jnp.mean(((pi - prior_params) / jnp.abs(prior_params)) ** 2)
        return value

    opt = optax.adam(learning_rate)

    def step(carry, _):
        variables, state = carry
        value, grad = jax.value_and_grad(loss)(variables)
        updates, state = opt.update(grad, state, variables)
        return (optax.apply_updates(variables, updates), state), value

    variables = (theta0, qd0_guess)
    (variables, _), history = jax.lax.scan(step, (variables, opt.init(variables)), None, length=steps)
    return variables[0], variables[1], history
