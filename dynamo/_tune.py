"""Feedback-gain tuning by gradient descent on ITAE-type criteria through closed-loop rollouts.

Three pieces, all pure JAX and differentiable:

* **Criteria** (:func:`criterion`, :func:`itae`, …): ``J = ∫ w(t) ρ(e(t)) dt`` by the
  trapezoid rule on the rollout's time grid, with ``w = t`` (ITAE, ITSE) or 1 (IAE, ISE) and
  ``ρ = |e|`` (IAE, ITAE) or ``e²`` (ISE, ITSE). A vector error ``e (T, k)`` is reduced per
  sample by a stated norm: ``"l1"`` (``Σ_i w_i |e_i|``, the default: the sum of the
  per-coordinate criteria), ``"l2"`` (``(Σ_i w_i e_i²)^½``); for ISE/ITSE always
  ``Σ_i w_i e_i²``. ``smooth = ε > 0`` replaces ``|x|`` by the surrogate ``√(x² + ε²) − ε``
  (within ε of ``|x|``, smooth at 0) — for gradients only; reported values use ``ε = 0``
  on a fine grid.
* **Stable parametrization** (:func:`hurwitz_coefficients`): the monic polynomial
  ``sⁿ + C1 sⁿ⁻¹ + … + Cn`` as a product of quadratics ``s² + a_i s + b_i`` (and one
  ``s + c`` for odd n) with ``a_i = softplus(·) > 0`` and ``b_i, c = exp(·) > 0`` whose
  product is pinned to the fixed last coefficient ``Cn`` (the bandwidth constraint:
  ``Cn = ω_oⁿ`` as in Korkmaz's Table 3.1). Every such product is Hurwitz and every Hurwitz
  polynomial with that ``Cn`` is one (pair complex roots, and real roots two by two), so
  the parametrization is unconstrained, exact and complete; gradient steps can never leave
  the stable set. :func:`hurwitz_parameters` inverts it (start from a table).
* **Tuner** (:func:`tune`): optax over a parameter pytree, gradients by reverse mode
  (``jax.value_and_grad`` through the ``lax.scan`` rollout) or forward mode (``jax.jacfwd``,
  cheaper in memory and time for a handful of gains through a long, heavy rollout).
  ``batch="independent"`` tunes a batch (e.g. several ω_o) in one vmapped run;
  ``batch="mean"`` / ``"max"`` tunes ONE parameter set for the mean / worst case over a
  batch of data (robust tuning over sampled modelling errors).

Linear error dynamics (:func:`companion`, :func:`linear_response`) are rolled out exactly:
``x_{k+1} = e^{A h} x_k`` in ``lax.scan`` (the samples are exact; only the quadrature of J
has an error, O(h²)).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Optional

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from dynamo.errors import InputError

Array = jax.Array

__all__ = [
    "CRITERIA",
    "criterion",
    "itae",
    "iae",
    "ise",
    "itse",
    "hurwitz_coefficients",
    "hurwitz_parameters",
    "is_hurwitz",
    "companion",
    "linear_response",
    "step_error",
    "linear_criterion",
    "TuneResult",
    "tune",
]

CRITERIA = ("itae", "iae", "ise", "itse")
NORMS = ("l1", "l2")


# ---------------------------------------------------------------------------- criteria
def _abs(x, smooth):
    if smooth:
        return jnp.sqrt(x * x + smooth * smooth) - smooth
    return jnp.abs(x)


def criterion(t, e, kind: str = "itae", *, norm: str = "l1", weights=None, smooth: float = 0.0) -> Array:
    """``∫ w(t) ρ(e(t)) dt`` over the grid ``t`` by the trapezoid rule (scalar).

    Args:
      t: ``(T,)`` sample times, s (any grid, ascending; the criterion weights by t itself, so
        start it at the instant the error dynamics start).
      e: ``(T,)`` or ``(T, k)`` error samples (any units; J has units of e·s² for ITAE).
      kind: ``"itae"`` ∫t|e|, ``"iae"`` ∫|e|, ``"ise"`` ∫e², ``"itse"`` ∫t e².
      norm: vector reduction per sample for |e|: ``"l1"`` Σ w_i|e_i| or ``"l2"``
        (Σ w_i e_i²)^½. ISE/ITSE use Σ w_i e_i² in either case.
      weights: ``(k,)`` positive per-coordinate weights (default ones), e.g. 1/unit.
      smooth: ε ≥ 0 of the surrogate |x| ≈ √(x² + ε²) − ε (gradients only).
    """
    if kind not in CRITERIA:
        raise InputError(f"criterion kind must be one of {', '.join(CRITERIA)}, got {kind!r}")
    if norm not in NORMS:
        raise InputError(f"norm must be one of {', '.join(NORMS)}, got {norm!r}")
    t = jnp.asarray(t)
    e = jnp.asarray(e)
    if e.ndim == 1:
        e = e[:, None]
    if t.ndim != 1 or e.ndim != 2 or e.shape[0] != t.shape[0]:
        raise InputError(f"criterion needs t (T,) and e (T,) or (T, k); got {t.shape} and {e.shape}")
    w = jnp.ones(e.shape[1], e.dtype) if weights is None else jnp.asarray(weights, e.dtype)
    if kind in ("ise", "itse"):
        rho = (e * e) @ w
    elif norm == "l1":
        rho = _abs(e, smooth) @ w
    else:
        s2 = (e * e) @ w
        if smooth:
            rho = jnp.sqrt(s2 + smooth * smooth) - smooth
        else:  # √ with a finite gradient at e = 0
            pos = s2 > 0
            rho = jnp.where(pos, jnp.sqrt(jnp.where(pos, s2, 1.0)), 0.0)
    if kind in ("itae", "itse"):
        rho = t * rho
    return jnp.sum(0.5 * (rho[1:] + rho[:-1]) * jnp.diff(t))


def itae(t, e, **kw) -> Array:
    """∫ t |e| dt (see :func:`criterion`)."""
    return criterion(t, e, "itae", **kw)


def iae(t, e, **kw) -> Array:
    """∫ |e| dt (see :func:`criterion`)."""
    return criterion(t, e, "iae", **kw)


def ise(t, e, **kw) -> Array:
    """∫ e² dt (see :func:`criterion`)."""
    return criterion(t, e, "ise", **kw)


def itse(t, e, **kw) -> Array:
    """∫ t e² dt (see :func:`criterion`)."""
    return criterion(t, e, "itse", **kw)


# ------------------------------------------------------------ Hurwitz parametrization
def _n_params(n: int) -> int:
    return n - 1


def hurwitz_coefficients(theta, n: int, last=1.0, omega=1.0) -> Array:
    """Coefficients ``(C1, …, Cn)`` (n,) of a Hurwitz ``sⁿ + C1 sⁿ⁻¹ + … + Cn``.

    ``theta`` (n − 1,) is unconstrained: the first ``⌊n/2⌋`` entries give the quadratics'
    damping terms ``a_i = softplus(θ_i)``; the remaining ``⌈n/2⌉ − 1`` give the log constant
    terms of all factors but one, the last factor's constant term making the product equal
    ``last`` (> 0). This is the normalized polynomial ``c``; ``omega`` (rad/s) scales its
    roots: ``C_k = c_k ω^k`` (so ``Cn = last·ωⁿ``, e.g. ``ω_oⁿ`` of Table 3.1 with last = 1).
    Tuning the normalized theta keeps the problem well scaled for any ω.
    """
    theta = jnp.asarray(theta)
    if n < 1 or theta.shape != (_n_params(n),):
        raise InputError(f"hurwitz_coefficients: theta must have shape ({n - 1},) for n = {n}, got {theta.shape}")
    nq, odd = n // 2, n % 2
    n_factors = nq + odd
    a = jax.nn.softplus(theta[:nq])
    log_last = jnp.log(jnp.asarray(last, theta.dtype))
    logs_free = theta[nq:]  # (n_factors − 1,)
    logs = jnp.concatenate([logs_free, (log_last - jnp.sum(logs_free))[None]]) if n_factors > 1 else log_last[None]
    consts = jnp.exp(logs)
    poly = jnp.ones((1,), theta.dtype)
    for i in range(nq):
        poly = jnp.convolve(poly, jnp.stack([jnp.ones((), theta.dtype), a[i], consts[i]]))
    if odd:
        poly = jnp.convolve(poly, jnp.stack([jnp.ones((), theta.dtype), consts[nq]]))
    return poly[1:] * jnp.asarray(omega, theta.dtype) ** jnp.arange(1, n + 1)


def hurwitz_parameters(coefficients) -> np.ndarray:
    """Inverse of :func:`hurwitz_coefficients` (numpy): theta (n − 1,) of a Hurwitz polynomial.

    Roots are paired into real quadratics (complex pairs; real roots two by two, the
    fastest real root left over as the linear factor for odd n). Raises InputError if the
    polynomial is not Hurwitz.
    """
    c = np.asarray(coefficients, float)
    n = c.shape[0]
    if not is_hurwitz(c):
        raise InputError(f"polynomial with coefficients {c.tolist()} is not Hurwitz")
    roots = np.roots(np.concatenate([[1.0], c]))
    cplx = sorted([r for r in roots if r.imag > 1e-12], key=lambda r: r.real)
    real = sorted([r.real for r in roots if abs(r.imag) <= 1e-12])
    quads, linear = [], None
    for r in cplx:
        quads.append((-2.0 * r.real, abs(r) ** 2))
    if n % 2:
        linear = real.pop(0)  # most negative
    for i in range(0, len(real), 2):
        r1, r2 = real[i], real[i + 1]
        quads.append((-(r1 + r2), r1 * r2))
    a = np.array([q[0] for q in quads])
    b = [q[1] for q in quads] + ([-linear] if linear is not None else [])
    theta_a = np.log(np.expm1(a))  # softplus⁻¹
    return np.concatenate([theta_a, np.log(b[:-1])]) if len(b) > 1 else theta_a


def is_hurwitz(coefficients) -> bool:
    """True when every root of ``sⁿ + C1 sⁿ⁻¹ + … + Cn`` has a negative real part (numpy)."""
    c = np.asarray(coefficients, float)
    if not np.all(np.isfinite(c)):
        return False
    return bool(np.all(np.roots(np.concatenate([[1.0], c])).real < 0))


# ------------------------------------------------------------ linear error dynamics
def companion(coefficients) -> Array:
    """Companion matrix (n, n) of ``x⁽ⁿ⁾ + C1 x⁽ⁿ⁻¹⁾ + … + Cn x = 0`` for the state (x, ẋ, …, x⁽ⁿ⁻¹⁾)."""
    c = jnp.asarray(coefficients)
    n = c.shape[0]
    top = jnp.eye(n - 1, n, 1, dtype=c.dtype)
    return jnp.concatenate([top, -c[::-1][None]], axis=0)


def linear_response(coefficients, x0, dt, steps: int, kicks=None) -> Array:
    """Exact samples ``(steps + 1, n)`` of ``ẋ = A x`` (A = :func:`companion`) from x0 (n,).

    ``x_{k+1} = e^{A dt} x_k + kicks[k]`` in ``lax.scan``; ``kicks (steps, n)`` (default zero)
    adds state jumps at sample instants (e.g. a jump of the desired jerk).
    """
    A = companion(coefficients)
    x0 = jnp.asarray(x0, A.dtype)
    Phi = jax.scipy.linalg.expm(A * dt)

    def step(x, kick):
        x = Phi @ x + kick
        return x, x

    kicks = jnp.zeros((steps,) + x0.shape, A.dtype) if kicks is None else jnp.asarray(kicks, A.dtype)
    _, xs = jax.lax.scan(step, x0, kicks)
    return jnp.concatenate([x0[None], xs])


def step_error(coefficients, dt, steps: int) -> Array:
    """Error ``e = 1 − y`` (steps + 1,) of the unit-step response of ``Cn / (sⁿ + C1 sⁿ⁻¹ + … + Cn)``.

    With the DC gain 1, e solves the homogeneous equation from ``e(0) = 1``,
    ``e⁽ᵏ⁾(0) = 0`` (k = 1 … n − 1), so its samples are exact.
    """
    n = jnp.shape(coefficients)[0]
    x0 = jnp.zeros(n).at[0].set(1.0)
    return linear_response(coefficients, x0, dt, steps)[:, 0]


def linear_criterion(
    coefficients,
    x0,
    dt,
    steps: int,
    *,
    kicks=None,
    output: int = 0,
    kind: str = "itae",
    norm: str = "l1",
    weights=None,
    smooth: float = 0.0,
) -> Array:
    """Criterion of the linear error dynamics ``x⁽ⁿ⁾ + C1 x⁽ⁿ⁻¹⁾ + … + Cn x = 0`` (scalar).

    ``x0`` (n,) or (n, k) (k decoupled coordinates sharing the gains, e.g. a task-space
    error); the error is state component ``output`` (0: x itself; 1: ẋ, e.g. e when x = ∫e).
    Samples are exact (:func:`linear_response`) on the grid ``t = k·dt``, k = 0 … steps.
    """
    xs = linear_response(coefficients, x0, dt, steps, kicks)
    t = jnp.asarray(dt, xs.dtype) * jnp.arange(steps + 1, dtype=xs.dtype)
    return criterion(t, xs[:, output], kind, norm=norm, weights=weights, smooth=smooth)


# ------------------------------------------------------------------------------ tuner
class TuneResult(NamedTuple):
    """Outcome of :func:`tune` (a leading batch axis with ``batch="independent"``).

    params: the best parameters seen (lowest loss). loss: ``(steps + 1,)`` loss before each
    update and after the last. best_loss: scalar. best_step: index into ``loss``.
    grad_norm: ``(steps,)`` global gradient norm at each update.
    """

    params: Any
    loss: Array
    best_loss: Array
    best_step: Array
    grad_norm: Array


def _value_and_grad(f, grad_mode):
    if grad_mode == "reverse":
        return jax.value_and_grad(f)
    if grad_mode == "forward":

        def vg(p):  # one JVP per parameter, vmapped: no residuals stored (unlike reverse mode)
            flat, unravel = jax.flatten_util.ravel_pytree(p)
            g = lambda x: f(unravel(x))  # noqa: E731
            basis = jnp.eye(flat.shape[0], dtype=flat.dtype)
            values, grads = jax.vmap(lambda v: jax.jvp(g, (flat,), (v,)))(basis)
            return values[0], unravel(grads)

        return vg
    raise InputError(f"grad must be 'reverse' or 'forward', got {grad_mode!r}")


def tune(
    loss: Callable[[Any, Any], Array],
    params0,
    *,
    steps: int = 200,
    optimizer=None,
    learning_rate: float = 0.05,
    grad: str = "reverse",
    data=None,
    batch: Optional[str] = None,
    callback: Optional[Callable[[int, Any], None]] = None,
) -> TuneResult:
    """Minimize ``loss(params, data)`` with optax; keep the best parameters seen.

    Args:
      loss: scalar loss of a parameter pytree and a data pytree (e.g. a rollout's ITAE).
      params0: initial parameter pytree (unconstrained, e.g. :func:`hurwitz_parameters`).
      steps: number of optimizer updates.
      optimizer: an ``optax.GradientTransformation`` (default ``optax.adam(learning_rate)``).
      grad: ``"reverse"`` (value_and_grad through the scan) or ``"forward"`` (one JVP per
        parameter, vmapped; better for a few gains through a long, heavy rollout).
      data: passed to ``loss``; with ``batch`` it has a leading batch axis (B, …).
      batch: ``None``; ``"independent"`` (params0 and data batched, B tunings in one vmapped
        run); ``"mean"`` or ``"max"`` (one params, the mean / worst case of the loss over
        the data batch: robust tuning).
      callback: ``callback(i, loss_i)`` after each update (progress).

    Returns: :class:`TuneResult`.
    """
    import optax

    if not isinstance(steps, (int, np.integer)) or steps < 0:
        raise InputError(f"steps must be a non-negative integer, got {steps!r}")
    if batch not in (None, "independent", "mean", "max"):
        raise InputError(f"batch must be None, 'independent', 'mean' or 'max', got {batch!r}")
    opt = optimizer if optimizer is not None else optax.adam(learning_rate)

    if batch in ("mean", "max"):
        reduce = jnp.mean if batch == "mean" else jnp.max
        objective = lambda p, d: reduce(jax.vmap(loss, in_axes=(None, 0))(p, d))  # noqa: E731
    else:
        objective = loss

    def one_step(p, state, d):
        value, g = _value_and_grad(lambda q: objective(q, d), grad)(p)
        updates, state = opt.update(g, state, p)
        return optax.apply_updates(p, updates), state, value, optax.tree.norm(g)

    def init(p):
        return opt.init(p)

    def value_only(p, d):
        return objective(p, d)

    if batch == "independent":
        one_step = jax.vmap(one_step)
        init = jax.vmap(init)
        value_only = jax.vmap(value_only)
    one_step, value_only = jax.jit(one_step), jax.jit(value_only)

    p = params0
    state = init(p)
    losses, norms = [], []
    best_p, best_v = p, None
    for i in range(steps):
        p_new, state, value, gnorm = one_step(p, state, data)
        losses.append(value)
        norms.append(gnorm)
        best_p, best_v = _keep_best(best_p, best_v, p, value)
        p = p_new
        if callback is not None:
            callback(i, value)
    value = value_only(p, data)
    losses.append(value)
    best_p, best_v = _keep_best(best_p, best_v, p, value)
    loss_hist = jnp.stack(losses, axis=-1)
    grad_hist = jnp.stack(norms, axis=-1) if norms else jnp.zeros(loss_hist.shape[:-1] + (0,))
    best_step = jnp.argmin(jnp.where(jnp.isfinite(loss_hist), loss_hist, jnp.inf), axis=-1)
    return TuneResult(best_p, loss_hist, best_v, best_step, grad_hist)


def _keep_best(best_p, best_v, p, value):
    ok = jnp.isfinite(value)
    if best_v is None:
        return p, jnp.where(ok, value, jnp.inf)
    better = ok & (value < best_v)
    pick = lambda a, b: jnp.where(jnp.reshape(better, better.shape + (1,) * (jnp.ndim(a) - better.ndim)), a, b)  # noqa: E731
    return jax.tree_util.tree_map(pick, p, best_p), jnp.where(better, value, best_v)
