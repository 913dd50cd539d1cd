"""Exact trigonometric-polynomial form of a natural Lagrangian ``L = ½ q̇ᵀ M(q) q̇ − V(q)``.

For a chain of rigid bodies (and for linkages built of them, like the PHANToM's) every entry
of M(q) is a trigonometric polynomial of degree ≤ 2 in each revolute angle and an ordinary
polynomial of degree ≤ 2 in each prismatic coordinate, and V(q) is one too (of degree ≤ 1
under uniform gravity). Such a function is fixed by its values on a small tensor grid:
5 equispaced angles per periodic coordinate (the 5 functions 1, cos q, sin q, cos 2q,
sin 2q), 3 points per other coordinate (1, x, x²). This module samples the autodiff M and
V of the Lagrangian on that grid, interpolates them exactly (a Kronecker product of 5×5 and
3×3 inverses) and keeps the coefficients that are not zero for generic parameters. What
remains is typically a handful of terms: 8 for the PHANToM's M and 2 for its V, where the
autodiff M costs XLA orders of magnitude more flops (docs/performance.md#trigonometric-form).

The dynamics then follow without further autodiff: ``∂M/∂q_k`` and ``∂V/∂q_k`` are again
sums of the same kind of terms (``d cos(mq)/dq = −m sin(mq)``, ``d x^m/dx = m x^(m−1)``), and

    bias_i = (Ṁ q̇)_i − ½ q̇ᵀ (∂M/∂q_i) q̇ + ∂V/∂q_i,   Ṁ = Σ_k q̇_k ∂M/∂q_k,

all written out term by term as elementwise products, so one state and a batch-last stack
``q (n, *b)`` run the same code. ``compact=True`` evaluates the same sums as a few dense
products over a feature vector instead (:func:`_compact_dynamics`): a program whose size
does not grow with the number of terms.

Applicability is established, not assumed: :func:`plan` checks, at the published and at
randomly perturbed parameters, that each coordinate is periodic (2π) or treats it as
polynomial, and that the interpolated M, bias and V reproduce the engine's
(:mod:`dynamo._core.engine`) at random states to 1e-10 relative; otherwise it raises. The
coefficients are a differentiable function of the parameters (:func:`coefficients`); the
set of terms kept (the *plan*) is static.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import os
import tempfile
from typing import Any, Callable, Dict, Optional, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.memo import per_model, weak
from dynamo._core.validation import is_concrete_tree
from dynamo.errors import InputError

Array = jax.Array

__all__ = [
    "TrigPlan",
    "plan",
    "plan_key",
    "kept_plan",
    "check",
    "coefficients",
    "checked_coefficients",
    "dynamics",
    "mass_matrix",
    "potential",
    "max_grid_samples",
]

# Per-coordinate bases and the derivative of each basis function as (index, factor).
_PERIODIC = 5  # 1, cos q, sin q, cos 2q, sin 2q
_POLY = 3  # 1, x, x²
_D_PERIODIC = {1: (2, -1.0), 2: (1, 1.0), 3: (4, -2.0), 4: (3, 2.0)}
_D_POLY = {1: (0, 1.0), 2: (1, 2.0)}
_POLY_NODES = np.array([-0.5, 0.0, 0.5])  # m or rad: any three distinct points interpolate exactly
# A coefficient is kept when above this fraction of the largest coefficient of M (or of V):
# interpolated structural zeros come out at ~1e-16 of it.
_KEEP = 1e-13
_CHECK_RTOL = 1e-10
_CHECK_RTOL_FLOAT32 = 1e-4  # float32 samples: ~1e-7 rounding, amplified by the polarization
_RATE = 1e3  # rad/s (m/s): see _sampler


@dataclasses.dataclass(frozen=True)
class TrigPlan:
    """The static structure of a trigonometric-polynomial Lagrangian.

    Attributes:
      n: number of coordinates.
      periodic: per coordinate, True for the trigonometric basis (angle), False for the
        polynomial one.
      terms: one ``(entry, multi_index)`` per kept coefficient; ``entry`` indexes the upper
        triangle of M row by row (``0 … n(n+1)/2 − 1``) and then V (``n(n+1)/2``);
        ``multi_index[i]`` is the basis function of coordinate i.
    """

    n: int
    periodic: Tuple[bool, ...]
    terms: Tuple[Tuple[int, Tuple[int, ...]], ...]

    @property
    def n_terms(self) -> int:
        return len(self.terms)


def max_grid_samples(n: int) -> int:
    """Evaluations of L in one sampling of the grid, at most (every coordinate periodic):
    ``5**n`` configurations times ``n(n+1)/2 + 1`` rates."""
    return _PERIODIC**n * (n * (n + 1) // 2 + 1)


def upper_entries(n):
    """``(i, j)`` with ``i <= j``, row by row: the order of M's entries in a plan's terms."""
    return [(i, j) for i in range(n) for j in range(i, n)]


def _basis_matrix(periodic: bool) -> Tuple[np.ndarray, np.ndarray]:
    """(nodes, B) with ``B[m, k]`` basis function k at node m (square, invertible)."""
    if periodic:
        t = 2 * np.pi * np.arange(_PERIODIC) / _PERIODIC
        return t, np.stack([np.ones_like(t), np.cos(t), np.sin(t), np.cos(2 * t), np.sin(2 * t)], 1)
    t = _POLY_NODES
    return t, np.stack([np.ones_like(t), t, t * t], 1)


def _rates(n: int) -> np.ndarray:
    """The ``n(n+1)/2 + 1`` rates at which L is sampled: 0, then ``s e_i`` and ``s(e_i + e_j)``
    in the order of :func:`upper_entries`."""
    eye = np.eye(n)
    return np.stack([np.zeros(n)] + [eye[i] + eye[j] if i != j else eye[i] for i, j in upper_entries(n)]) * _RATE


def _polarize(values, n: int, xp):
    """L at :func:`_rates` ``(G, n(n+1)/2 + 1)`` → M's upper triangle and V, same shape.

    No derivatives: ``T(q̇) = L(q, q̇) − L(q, 0)`` is quadratic in q̇ for a natural
    Lagrangian, so ``M_ii = 2 T(s e_i) / s²`` and ``M_ij = (T(s(e_i + e_j)) − T(s e_i) −
    T(s e_j)) / s²``. Only L is compiled, which is far cheaper than its Hessian; the rate
    ``s`` is large so that T dwarfs V and the subtraction loses nothing. (:func:`check`
    confirms that L is natural.)
    """
    upper = upper_entries(n)
    T = (values[:, 1:] - values[:, :1]) / _RATE**2
    diag = {i: T[:, e] for e, (i, j) in enumerate(upper) if i == j}
    M = [2.0 * T[:, e] if i == j else T[:, e] - diag[i] - diag[j] for e, (i, j) in enumerate(upper)]
    return xp.stack(M + [-values[:, 0]], axis=1)


def _table(L: Callable):
    """``(q (G, n), rates (R, n), params) -> L (G, R)``."""
    return jax.vmap(lambda q, rates, p: jax.vmap(lambda v: L(q, v, p))(rates), in_axes=(0, None, None))


@per_model(4)
def _compiled_table(L: Callable, n: int):
    """:func:`_table` jitted once per Lagrangian (kept per L, referring to it weakly) and fed
    fixed chunks of points (the last one padded), so that every use (periodicity test, grid,
    checks) reuses one compilation per dtype; the rates are always ``n(n+1)/2 + 1`` of them."""
    size = min(_PERIODIC**n, 1024)
    lagrangian = weak(L)
    fn = jax.jit(lambda q, rates, params: _table(lagrangian())(q, rates, params))

    def table(q: np.ndarray, rates: np.ndarray, params) -> np.ndarray:
        dtype = _dtype(params)
        out = []
        for start in range(0, len(q), size):
            chunk = q[start : start + size]
            padded = np.concatenate([chunk, np.zeros((size - len(chunk), n))])
            out.append(np.asarray(fn(jnp.asarray(padded, dtype), jnp.asarray(rates, dtype), params))[: len(chunk)])
        return np.concatenate(out)

    return table


def _sample(L: Callable, n: int, q: np.ndarray, params) -> np.ndarray:
    """M's upper triangle and V at the configurations ``q (G, n)``: ``(G, n(n+1)/2 + 1)``."""
    return _polarize(_compiled_table(L, n)(q, _rates(n), params), n, np)


def _grid(periodic):
    nodes, inverses = [], []
    for per in periodic:
        t, B = _basis_matrix(per)
        nodes.append(t)
        inverses.append(np.linalg.inv(B))
    grid = np.stack(np.meshgrid(*nodes, indexing="ij"), -1).reshape(-1, len(periodic))
    return grid, tuple(len(t) for t in nodes), inverses


def _interpolate(values, sizes, inverses, xp):
    """Tensor-grid values ``(prod(sizes), E)`` → coefficients, axis by axis (Kronecker)."""
    c = values.reshape(tuple(sizes) + (values.shape[-1],))
    for axis, inv in enumerate(inverses):
        c = xp.moveaxis(xp.tensordot(xp.asarray(inv, c.dtype), c, axes=([1], [axis])), 0, axis)
    return c.reshape(-1, c.shape[-1])


def _multi_indices(periodic):
    return list(itertools.product(*[range(_PERIODIC if per else _POLY) for per in periodic]))


def _dtype(params):
    leaves = jax.tree_util.tree_leaves(params)
    return jnp.result_type(*leaves) if leaves else jnp.result_type(float)  # a system may have no parameters


def plan(
    L: Callable,
    n: int,
    params: Any,
    *,
    seed: int = 0,
    name: str = "the system",
    cache_dir: Optional[str] = None,
    key: Optional[str] = None,
) -> TrigPlan:
    """Find and check the trigonometric-polynomial structure of ``L`` (concrete work, once).

    Coordinates whose M and V are 2π-periodic get the trigonometric basis, the others the
    polynomial one. The kept terms are those not zero at the given parameters or at
    randomly perturbed ones (parameters that are zero get a perturbation too, so that a
    product of inertia published as 0 keeps its terms, and its gradient).

    Args:
      L: the Lagrangian ``L(q (n,), qd (n,), params) -> scalar``.
      n: number of coordinates.
      params: the reference parameters (a dict of scalars).
      seed: seeds the perturbed parameters and the check states.
      name: used in error messages.
      cache_dir: a folder where the outcome (the plan, or the reason it does not apply) is
        kept across processes, under :func:`plan_key`; ``None``: not kept.
      key: :func:`plan_key` of these arguments, if the caller has it (computed here
        otherwise).

    Raises:
      InputError: when the interpolant does not reproduce M and V at random configurations,
        or ``L`` differs from ``½ q̇ᵀ M(q) q̇ − V(q)`` at random states (a continuum robot's
        Lagrangian, a velocity-dependent potential …).
    """
    if cache_dir is None:
        return _find_plan(L, n, params, seed, name)
    path = os.path.join(cache_dir, (key or plan_key(L, n, params, seed)) + ".json")
    kept = _load_plan(path, n)
    if kept is None:
        try:
            kept = _find_plan(L, n, params, seed, name)
        except InputError as err:
            kept = str(err)
        _store_plan(path, kept)
    if isinstance(kept, str):
        raise InputError(kept)
    return kept


_PLAN_FORMAT = 1  # of the cached files; part of the key


def plan_key(L: Callable, n: int, params: Any, seed: int = 0) -> str:
    """A hex digest naming what :func:`plan` finds: ``L``'s program (its jaxpr and closed-over
    constants, traced at abstract states and parameters), ``n``, the parameters' values, the
    seed, the float width, this module's bases and thresholds and the JAX and file-format
    versions. Equal keys: the same computation, so the same plan."""
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    state = jax.ShapeDtypeStruct((n,), dtype)
    abstract = {k: jax.ShapeDtypeStruct(np.shape(v), dtype) for k, v in params.items()}
    closed = jax.make_jaxpr(L)(state, state, abstract)
    h = hashlib.sha256(str(closed.jaxpr).encode())
    for c in closed.consts:
        a = np.asarray(c)
        h.update(f"{a.dtype}{a.shape}".encode() + a.tobytes())
    values = sorted((k, np.asarray(v, float).tolist()) for k, v in params.items())
    h.update(
        repr(
            (
                _PLAN_FORMAT,
                jax.__version__,
                str(np.dtype(dtype)),
                n,
                seed,
                values,
                _PERIODIC,
                _POLY,
                _POLY_NODES.tolist(),
                _KEEP,
                _CHECK_RTOL,
                _CHECK_RTOL_FLOAT32,
                _RATE,
            )
        ).encode()
    )
    return h.hexdigest()


def kept_plan(key: str, n: int, cache_dir: str) -> Optional[TrigPlan]:
    """The plan :func:`plan` kept in ``cache_dir`` under ``key`` (:func:`plan_key`;
    ``InputError`` if what was kept is the reason it does not apply), or ``None`` if none is
    kept."""
    kept = _load_plan(os.path.join(cache_dir, key + ".json"), n)
    if isinstance(kept, str):
        raise InputError(kept)
    return kept


def _load_plan(path: str, n: int):
    """The kept outcome at ``path`` (a TrigPlan, or the message of the InputError), or None
    when there is none or it is unreadable (then it is found again and rewritten)."""
    try:
        with open(path, encoding="utf-8") as f:
            kept = json.load(f)
        if "error" in kept:
            return str(kept["error"])
        periodic = tuple(bool(p) for p in kept["periodic"])
        terms = tuple((int(e), tuple(int(i) for i in m)) for e, m in kept["terms"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    n_entries = n * (n + 1) // 2 + 1
    sizes = [_PERIODIC if p else _POLY for p in periodic]
    if (
        int(kept.get("n", -1)) != n
        or len(periodic) != n
        or not all(0 <= e < n_entries and len(m) == n and all(0 <= i < k for i, k in zip(m, sizes)) for e, m in terms)
    ):
        return None
    return TrigPlan(n=n, periodic=periodic, terms=terms)


def _store_plan(path: str, kept) -> None:
    record = (
        {"error": kept}
        if isinstance(kept, str)
        else {"n": kept.n, "periodic": list(kept.periodic), "terms": [[e, list(m)] for e, m in kept.terms]}
    )
    _write_atomically(path, lambda f: f.write(json.dumps(record).encode()))


def _write_atomically(path: str, write: Callable) -> None:
    """``write(binary file)``, then renamed into place: concurrent processes read a whole
    file or none. A folder that cannot be written only costs the cache."""
    tmp = None
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except OSError:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)


def checked_coefficients(
    tp: TrigPlan,
    L: Callable,
    params: Any,
    *,
    name: str = "the system",
    cache_dir: Optional[str] = None,
    key: Optional[str] = None,
) -> Array:
    """:func:`coefficients` at concrete ``params``, checked there (:func:`check`), kept in
    ``cache_dir`` (if given) under the key of ``L`` at these parameters and the plan: a
    process that finds them there skips the grid's sampling and the check, and compiles
    neither. ``key``: :func:`plan_key` of ``(L, tp.n, params)`` if the caller has it."""
    dtype = _dtype(params)
    path = None
    if cache_dir is not None:
        key = hashlib.sha256(f"{key or plan_key(L, tp.n, params)}{tp!r}{np.dtype(dtype)}".encode()).hexdigest()
        path = os.path.join(cache_dir, key + ".npy")
        try:
            kept = np.load(path)
            if kept.shape == (tp.n_terms,) and kept.dtype == np.dtype(dtype) and np.isfinite(kept).all():
                return jnp.asarray(kept)
        except (OSError, ValueError):
            pass
    coef = coefficients(tp, L, params)
    check(tp, L, params, coef=coef, name=name)
    if path is not None:
        _write_atomically(path, lambda f: np.save(f, np.asarray(coef)))
    return coef


def _find_plan(L: Callable, n: int, params: Any, seed: int, name: str) -> TrigPlan:
    rng = np.random.default_rng(seed)
    dtype = np.float64 if jax.config.jax_enable_x64 else np.float32
    p0 = {k: np.asarray(v, dtype) for k, v in params.items()}
    nonzero = [abs(float(v)) for v in p0.values() if np.ndim(v) == 0 and float(v) != 0.0]
    typical = float(np.median(nonzero)) if nonzero else 1.0
    p1 = {
        k: np.asarray(
            v * (1.0 + 0.2 * rng.uniform(-1, 1, np.shape(v)))
            + (v == 0) * 0.1 * typical * rng.uniform(-1, 1, np.shape(v)),
            dtype,
        )
        for k, v in p0.items()
    }
    sample = functools.partial(_sample, L, n)
    q_check = rng.uniform(-np.pi, np.pi, (8, n))
    shifted = np.concatenate([q_check] + [q_check + 2 * np.pi * np.eye(n)[i] for i in range(n)])
    values = sample(shifted, p1).reshape(n + 1, len(q_check), -1)
    scale = np.abs(values[0]).max()
    periodic = tuple(bool(np.allclose(values[i + 1], values[0], rtol=1e-11, atol=1e-11 * scale)) for i in range(n))
    grid, sizes, inverses = _grid(periodic)
    n_m = n * (n + 1) // 2
    keep = None
    dense = []
    for p in (p0, p1):
        c = _interpolate(sample(grid, p), sizes, inverses, np)
        dense.append(c)
        scale_m = max(np.abs(c[:, :n_m]).max(), 1e-300)
        scale_v = max(np.abs(c[:, n_m]).max(), 1e-300)
        k = np.concatenate([np.abs(c[:, :n_m]) > _KEEP * scale_m, np.abs(c[:, n_m:]) > _KEEP * scale_v], 1)
        keep = k if keep is None else keep | k
    indices = _multi_indices(periodic)
    terms = tuple((entry, indices[g]) for entry in range(n_m + 1) for g in np.nonzero(keep[:, entry])[0])
    result = TrigPlan(n=n, periodic=periodic, terms=terms)
    rows, cols = _gather_indices(result)
    for p, c in zip((p0, p1), dense):
        check(result, L, p, coef=jnp.asarray(c[rows, cols], dtype), rng=rng, name=name)
    return result


def check(
    tp: TrigPlan, L: Callable, params: Any, *, coef: Optional[Array] = None, rng=None, name: str = "the system"
) -> None:
    """Raise ``InputError`` unless the interpolant (``coef``, default: fitted at ``params``)
    reproduces the sampled M and V at random configurations and ``L`` itself equals
    ``½ q̇ᵀ M q̇ − V`` at random states (angles in [−π, π], other coordinates and rates in
    [−1, 1]), each to 1e-10 of its largest magnitude (1e-4 in float32). Concrete parameters
    only."""
    rng = np.random.default_rng(1) if rng is None else rng
    n = tp.n
    span = np.where(np.array(tp.periodic), np.pi, 1.0)
    q = rng.uniform(-1, 1, (16, n)) * span
    rates = rng.uniform(-1, 1, (n * (n + 1) // 2 + 1, n))
    coef = coefficients(tp, L, params) if coef is None else coef
    dtype = _dtype(params)
    # every random configuration with every random rate
    q_all, qd_all = np.repeat(q, len(rates), axis=0), np.tile(rates, (len(q), 1))
    M_fit, V_fit, L_fit = (
        np.asarray(x) for x in _evaluate(tp, coef, jnp.asarray(q_all.T, dtype), jnp.asarray(qd_all.T, dtype))
    )
    table = _compiled_table(L, n)
    sampled = _polarize(table(q, _rates(n), params), n, np)
    L_ref = table(q, rates, params).reshape(-1)
    upper = upper_entries(n)
    M_got = np.stack([M_fit[i, j] for i, j in upper], 1)[:: len(rates)]
    V_fit = V_fit[:: len(rates)]
    rtol = _CHECK_RTOL if jnp.dtype(dtype) == jnp.float64 else _CHECK_RTOL_FLOAT32
    for what, ref, got in (("M", sampled[:, :-1], M_got), ("V", sampled[:, -1], V_fit), ("L", L_ref, L_fit)):
        err = np.abs(ref - got).max() / max(np.abs(ref).max(), 1e-300)
        if not np.isfinite(err) or err > rtol:
            raise InputError(
                f"form 'trigonometric' does not apply to {name}: its {what} is not that of a natural "
                f"Lagrangian whose M and V are trigonometric of degree <= 2 in each angle (polynomial in "
                f"the other coordinates): relative error {err:.1e} at random states; use form 'linearized'"
            )


@functools.partial(jax.jit, static_argnums=0)
def _evaluate(tp, coef, q, qd):
    """``(M (n, n, B), V (B,), ½ q̇ᵀMq̇ − V (B,))`` batch-last, for :func:`check`."""
    M = mass_matrix(tp, coef, q)
    V = potential(tp, coef, q)
    return M, V, 0.5 * jnp.einsum("ib,ijb,jb->b", qd, M, qd) - V


def _gather_indices(tp: TrigPlan):
    """(grid-coefficient row, entry column) of each kept term."""
    index = {m: g for g, m in enumerate(_multi_indices(tp.periodic))}
    rows = np.array([index[m] for _, m in tp.terms], dtype=np.int64)
    cols = np.array([e for e, _ in tp.terms], dtype=np.int64)
    return rows, cols


def coefficients(tp: TrigPlan, L: Callable, params: Any) -> Array:
    """The kept coefficients ``(n_terms,)`` at ``params``, from one evaluation of the autodiff
    M and V on the tensor grid. Concrete parameters reuse one compiled sampler per
    Lagrangian; traced ones (under ``jit``/``grad``) are sampled in the graph, so
    ``jax.grad`` flows through the coefficients."""
    grid, sizes, inverses = _grid(tp.periodic)
    rows, cols = _gather_indices(tp)
    dtype = _dtype(params)
    if is_concrete_tree(params):
        dense = _interpolate(_sample(L, tp.n, grid, params), sizes, inverses, np)
        return jnp.asarray(dense[rows, cols], dtype)
    return _traced_coefficients(L, tp)(params)


@per_model(4)
def _traced_coefficients(L: Callable, tp: TrigPlan):
    """``params -> coefficients``, jitted (so that under grad/jvp outside jit the grid is not
    sampled op by op), kept per L and referring to it weakly."""
    lagrangian = weak(L)

    def run(params):
        grid, sizes, inverses = _grid(tp.periodic)
        rows, cols = _gather_indices(tp)
        dtype = _dtype(params)
        table = _table(lagrangian())(jnp.asarray(grid, dtype), jnp.asarray(_rates(tp.n), dtype), params)
        return _interpolate(_polarize(table, tp.n, jnp), sizes, inverses, jnp)[rows, cols]

    return jax.jit(run)


# ---------------------------------------------------------------------------
# Evaluation: elementwise over trailing batch axes
# ---------------------------------------------------------------------------


class _Features:
    """Products of per-coordinate basis values, built on demand and shared (``None`` = 1)."""

    def __init__(self, tp: TrigPlan, q: Array):
        self.base = []
        for i, per in enumerate(tp.periodic):
            x = q[i]
            if per:
                c, s = jnp.cos(x), jnp.sin(x)
                self.base.append([None, c, s, c * c - s * s, 2.0 * s * c])
            else:
                self.base.append([None, x, x * x])
        self.memo: Dict[Tuple[int, ...], Optional[Array]] = {}

    def __call__(self, m: Tuple[int, ...]) -> Optional[Array]:
        if m in self.memo:
            return self.memo[m]
        nz = [i for i, k in enumerate(m) if k]
        if not nz:
            value = None
        else:
            last = nz[-1]
            rest = self(m[:last] + (0,) + m[last + 1 :])
            value = _mul(rest, self.base[last][m[last]])
        self.memo[m] = value
        return value


def _mul(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return a * b


def _add(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def _derivative(tp: TrigPlan, m: Tuple[int, ...], k: int):
    """``∂φ_m/∂q_k = factor · φ_m'`` as ``(m', factor)``, or None when zero."""
    table = _D_PERIODIC if tp.periodic[k] else _D_POLY
    if m[k] == 0:
        return None
    j, factor = table[m[k]]
    return m[:k] + (j,) + m[k + 1 :], factor


def _combine(terms, coef, features, like):
    """``Σ factor · coef[t] · φ_m`` over ``terms = [(t, m, factor)]``; None when empty."""
    total = None
    for t, m, factor in terms:
        phi = features(m)
        c = coef[t] if factor == 1.0 else factor * coef[t]
        total = _add(total, c * (jnp.ones_like(like) if phi is None else phi))
    return total


def _entries(tp: TrigPlan):
    """Per M entry (and V at the end): ``[(term index, multi-index)]``."""
    n_m = tp.n * (tp.n + 1) // 2
    out = [[] for _ in range(n_m + 1)]
    for t, (entry, m) in enumerate(tp.terms):
        out[entry].append((t, m))
    return out


def _zero(x, like):
    return jnp.zeros_like(like) if x is None else x


def _mass_entries(tp, coef, features, like):
    return [_combine([(t, m, 1.0) for t, m in e], coef, features, like) for e in _entries(tp)[:-1]]


def _gradient_entries(tp, entry_terms, coef, features, like):
    """Per coordinate k: ``∂/∂q_k`` of the sum given by ``entry_terms``."""
    out = []
    for k in range(tp.n):
        d = []
        for t, m in entry_terms:
            dm = _derivative(tp, m, k)
            if dm is not None:
                d.append((t, dm[0], dm[1]))
        out.append(_combine(d, coef, features, like))
    return out


def _square(tp, entries, like):
    upper = upper_entries(tp.n)
    M = [[None] * tp.n for _ in range(tp.n)]
    for (i, j), v in zip(upper, entries):
        M[i][j] = M[j][i] = v
    return M


def _tie(coef, *state):
    """``coef`` made to depend on the state, for XLA: inside a loop (an RK4 rollout's
    ``lax.scan``) the coefficients are loop-invariant, and XLA's loop-invariant code motion
    would hoist every scalar ``coef[t]`` (and ``factor · coef[t]``) out of the loop into
    its carried state (hundreds of scalars for the C-arm), which makes the rollout compile
    and run several times slower (docs/performance.md#loop-invariant-coefficients). An
    optimization barrier over the coefficients and the state together keeps them in the
    loop body."""
    return jax.lax.optimization_barrier((coef,) + state)


# ---------------------------------------------------------------------------
# Compact evaluation: the same sums as a few dense products over a feature vector
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _CompactTables:
    """Static index tables of the compact evaluation (numpy, built once per plan).

    ``features (F, n)``: the products of basis functions needed, first the ``F_t`` that carry
    a coefficient, then the others that are first derivatives of those;
    ``mass_terms (E, F_t)``/``potential_terms (F_t,)``: the term of M's upper entry e (of V)
    on each feature (``n_terms``: none, a zero coefficient);
    ``derivative (F_t, n)``, ``derivative_factor (F_t, n)``:
    ``∂φ_f/∂q_k = factor · φ_derivative`` (index F: the zero feature);
    ``square (n, n)``: the upper entry of M_ij; ``pair_weight (E,)``: 1 on the diagonal, 2 off it."""

    features: np.ndarray
    mass_terms: np.ndarray
    potential_terms: np.ndarray
    derivative: np.ndarray
    derivative_factor: np.ndarray
    square: np.ndarray
    pair_weight: np.ndarray


@functools.lru_cache(maxsize=32)
def _compact_tables(tp: TrigPlan) -> _CompactTables:
    n, upper = tp.n, upper_entries(tp.n)
    index: Dict[Tuple[int, ...], int] = {}
    for _, m in tp.terms:
        index.setdefault(m, len(index))
    n_coef = len(index)
    for m in list(index):
        for k in range(n):
            dm = _derivative(tp, m, k)
            if dm is not None:
                index.setdefault(dm[0], len(index))
    features = np.array(list(index), dtype=np.int64).reshape(len(index), n)
    mass_terms = np.full((len(upper), n_coef), tp.n_terms, dtype=np.int64)
    potential_terms = np.full((n_coef,), tp.n_terms, dtype=np.int64)
    for t, (entry, m) in enumerate(tp.terms):
        if entry < len(upper):
            mass_terms[entry, index[m]] = t
        else:
            potential_terms[index[m]] = t
    derivative = np.full((n_coef, n), len(index), dtype=np.int64)
    factor = np.zeros((n_coef, n))
    for m, f in list(index.items())[:n_coef]:
        for k in range(n):
            dm = _derivative(tp, m, k)
            if dm is not None:
                derivative[f, k], factor[f, k] = index[dm[0]], dm[1]
    square = np.zeros((n, n), dtype=np.int64)
    for e, (i, j) in enumerate(upper):
        square[i, j] = square[j, i] = e
    pair_weight = np.array([1.0 if i == j else 2.0 for i, j in upper])
    return _CompactTables(features, mass_terms, potential_terms, derivative, factor, square, pair_weight)


def _compact_features(tp: TrigPlan, tables: _CompactTables, q: Array) -> Array:
    """``φ (F + 1, *b)``: every feature at ``q (n, *b)``, then the zero feature."""
    rows = []
    for i, per in enumerate(tp.periodic):
        x = q[i]
        one = jnp.ones_like(x)
        if per:
            c, s = jnp.cos(x), jnp.sin(x)
            rows += [one, c, s, c * c - s * s, 2.0 * s * c]
        else:
            rows += [one, x, x * x, one, one]  # the last two are never picked
    raw = jnp.stack(rows)  # (5n, *b)
    # Through a product with the identity, which XLA materializes: as the fused producer of
    # the gathers below, cos and sin would be recomputed for every feature (many times
    # slower: docs/performance.md#compact-features).
    # (An optimization barrier does not survive XLA:CPU's pipeline here.)
    base = jnp.tensordot(jnp.eye(raw.shape[0], dtype=raw.dtype), raw, axes=1)
    base = base.reshape((tp.n, _PERIODIC) + raw.shape[1:])
    phi = None
    for i in range(tp.n):
        picked = jnp.take(base[i], tables.features[:, i], axis=0)
        phi = picked if phi is None else phi * picked
    return jnp.concatenate([phi, jnp.zeros_like(phi[:1])])


def _compact_dynamics(tp: TrigPlan, coef: Array, q: Array, qd: Array, bias: bool = True):
    """:func:`dynamics` in a few dozen operations whatever the number of terms: features
    ``φ (F, *b)``, then ``M = A φ``, ``Ṁ = A (Σ_k q̇_k ∂_k φ)`` and
    ``−½ q̇ᵀ ∂_k M q̇ + ∂_k V = Σ_f (a_f − ½ q̇ᵀ A_f q̇) ∂_k φ_f``, where ``∂_k φ`` is a gather
    of φ (the basis is closed under d/dq, up to a factor) and ``A (E, F)``, ``a (F,)`` hold
    M's and V's coefficients. For a large plan (the C-arm's 378 terms) it compiles several
    times faster than the term-by-term program and runs several times slower
    (docs/performance.md#compact-program)."""
    n, tables = tp.n, _compact_tables(tp)
    padded = jnp.concatenate([coef, jnp.zeros_like(coef[:1])])
    A, a = padded[tables.mass_terms], padded[tables.potential_terms]  # (E, F_t), (F_t,)
    n_coef = A.shape[1]
    phi = _compact_features(tp, tables, q)  # (F + 1, *b)
    dot = lambda m, x: jnp.tensordot(m, x, axes=1)  # noqa: E731
    M_up = dot(A, phi[:n_coef])
    M = jnp.stack([jnp.stack([M_up[tables.square[i, j]] for j in range(n)]) for i in range(n)])
    if not bias:
        return M, None
    trailing = (1,) * (q.ndim - 1)
    pairs = jnp.stack([float(w) * qd[i] * qd[j] for w, (i, j) in zip(tables.pair_weight, upper_entries(n))])
    weights = a.reshape((-1,) + trailing) - 0.5 * dot(A.T, pairs)  # (F_t, *b)
    ones = jnp.ones((n_coef,), q.dtype)
    phidot, force = None, []
    for k in range(n):
        factor = jnp.asarray(tables.derivative_factor[:, k], q.dtype).reshape((-1,) + trailing)
        d_k = factor * jnp.take(phi, tables.derivative[:, k], axis=0)  # ∂_k φ (F_t, *b)
        phidot = d_k * qd[k] if phidot is None else phidot + d_k * qd[k]
        force.append(dot(ones, weights * d_k))  # a sum over features: faster as a product
    Mdot_up = dot(A, phidot)
    out = []
    for i in range(n):
        b = force[i]
        for j in range(n):
            b = b + Mdot_up[tables.square[i, j]] * qd[j]
        out.append(b)
    return M, jnp.stack(out)


def mass_matrix(tp: TrigPlan, coef: Array, q: Array, compact: bool = False) -> Array:
    """M(q) ``(n, n, *b)`` from the coefficients; ``q (n, *b)``. ``compact``: see
    :func:`dynamics`."""
    if compact:
        return _compact_dynamics(tp, coef, q, q, bias=False)[0]
    coef, q = _tie(coef, q)
    features = _Features(tp, q)
    M = _square(tp, _mass_entries(tp, coef, features, q[0]), q[0])
    return jnp.stack([jnp.stack([_zero(v, q[0]) for v in row]) for row in M])


def potential(tp: TrigPlan, coef: Array, q: Array) -> Array:
    """V(q) ``(*b)`` (J)."""
    features = _Features(tp, q)
    return _zero(_combine([(t, m, 1.0) for t, m in _entries(tp)[-1]], coef, features, q[0]), q[0])


def dynamics(tp: TrigPlan, coef: Array, q: Array, qd: Array, compact: bool = False) -> Tuple[Array, Array]:
    """``(M (n, n, *b), bias (n, *b))`` with ``bias = Ṁq̇ − ½ q̇ᵀ(∂M/∂q)q̇ + ∂V/∂q``.

    ``q, qd (n, *b)``: one state or a batch-last stack (elementwise over trailing axes).
    ``compact=False`` writes every term out (the fastest program; its size and compile time
    grow with the number of terms); ``compact=True`` evaluates the same sums as a few dense
    products (:func:`_compact_dynamics`: a program of fixed size).
    """
    if compact:
        return _compact_dynamics(tp, coef, q, qd)
    n = tp.n
    coef, q, qd = _tie(coef, q, qd)
    like = q[0]
    features = _Features(tp, q)
    entries = _entries(tp)
    upper = upper_entries(n)
    M_up = _mass_entries(tp, coef, features, like)
    dM_up = [_gradient_entries(tp, e, coef, features, like) for e in entries[:-1]]  # [entry][k]
    G = _gradient_entries(tp, entries[-1], coef, features, like)
    # Ṁ's upper entries, then the quadratic forms q̇ᵀ ∂_k M q̇ (each off-diagonal entry twice)
    Mdot_up = [None] * len(upper)
    quad = [None] * n
    for e, (i, j) in enumerate(upper):
        pair = qd[i] * qd[j] if i == j else 2.0 * qd[i] * qd[j]
        for k in range(n):
            d = dM_up[e][k]
            if d is None:
                continue
            Mdot_up[e] = _add(Mdot_up[e], d * qd[k])
            quad[k] = _add(quad[k], d * pair)
    Mdot = _square(tp, Mdot_up, like)
    bias = []
    for i in range(n):
        b = G[i]
        for j in range(n):
            if Mdot[i][j] is not None:
                b = _add(b, Mdot[i][j] * qd[j])
        if quad[i] is not None:
            b = _add(b, -0.5 * quad[i])
        bias.append(_zero(b, like))
    M = _square(tp, M_up, like)
    M = jnp.stack([jnp.stack([_zero(v, like) for v in row]) for row in M])
    return M, jnp.stack(bias)
