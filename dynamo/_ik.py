"""Batched numerical inverse kinematics for any robot with a forward-kinematics function.

``solve_ik(fk, targets, lower, upper)`` finds joint vectors ``q`` with ``fk(q) ≈ target``
for a batch of target poses ``(B, 4, 4)``, everything vmapped and jitted:

* residual ``r(q) = ((p(q) − p*) / ℓ, vec(R(q) − R*) / √2)`` (12,): position over a length
  scale ``ℓ`` and the rotation-matrix difference, whose norm is ``2 sin(θ/2)`` for a
  rotation error θ — smooth everywhere, minimal only at θ = 0 (no log map needed and no
  spurious stationary point at θ = π, unlike the skew-part error ``sin θ``);
* Levenberg–Marquardt steps ``δ = −(JᵀJ + λI)⁻¹ Jᵀr`` with the Jacobian of ``r`` by
  forward-mode autodiff of ``fk``, or, given ``joint_frames``, from the geometric
  Jacobian of the joint frames (one forward pass, several times cheaper), λ adapted per target and seed (÷10 on success, ×10 on failure;
  a failed step is rejected), a fixed number of iterations in ``lax.scan``;
* joint limits by projection after every step: joints whose range spans a full turn are
  wrapped into ``[lower, lower + 2π)``, the others clamped into ``[lower, upper]``;
* seeds: the ``n_seeds`` configurations with the smallest residual among ``n_candidates``
  joint vectors drawn uniformly inside the limits (one matrix product for the whole batch:
  the squared residual is a distance between 12-d pose features), plus optional user
  seeds; a short screening run picks the best seed, which is iterated further; targets
  still unconverged are re-solved from more seeds (see :func:`make_ik_solver`);
* per target the best seed is returned with its residuals and a ``success`` flag
  (position error ≤ ``position_tol`` and rotation angle ≤ ``orientation_tol``): an
  unreachable target returns its best in-limits ``q`` with ``success = False``, never an
  unflagged answer.

Units: ``fk`` returns a homogeneous transform whose translation is in some length unit
(metres for dynamo's systems); ``length_scale`` and ``position_tol`` use the same unit.
"""

from __future__ import annotations

import functools
import math
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from dynamo._core.kinematics import geometric_jacobian
from dynamo.errors import InputError

Array = jax.Array

__all__ = ["IKResult", "pose_errors", "make_ik_solver", "solve_ik"]


class IKResult(NamedTuple):
    """Per-target result of :func:`solve_ik` (leading shape ``(B,)``).

    q: (B, n) best joint vector found (always inside the limits).
    success: (B,) bool, position_error ≤ position_tol and orientation_error ≤ orientation_tol.
    position_error: (B,) ‖p(q) − p*‖ (length unit of ``fk``).
    orientation_error: (B,) rotation angle of R(q) R*ᵀ (rad, in [0, π]).
    cost: (B,) ½‖r(q)‖² of the returned q.
    seed: (B,) which seed produced q: 0..n_seeds-1 screened, n_seeds.. user ``init``, −1 a restart.
    """

    q: Array
    success: Array
    position_error: Array
    orientation_error: Array
    cost: Array
    seed: Array


def pose_errors(T: Array, T_target: Array):
    """``(position error, rotation angle)`` between two transforms ``(4, 4)``.

    The angle is ``atan2(‖skew(R_e)‖, (tr R_e − 1)/2)`` with ``R_e = R R*ᵀ`` (accurate
    for small and large angles alike).  Scalars; batch with vmap.
    """
    dp = jnp.linalg.norm(T[:3, 3] - T_target[:3, 3])
    Re = T[:3, :3] @ T_target[:3, :3].T
    s = 0.5 * jnp.sqrt((Re[2, 1] - Re[1, 2]) ** 2 + (Re[0, 2] - Re[2, 0]) ** 2 + (Re[1, 0] - Re[0, 1]) ** 2)
    c = 0.5 * (jnp.trace(Re) - 1.0)
    return dp, jnp.arctan2(s, c)


def _features(T: Array, length_scale: float) -> Array:
    """12-d pose feature (p/ℓ, vec(R)/√2): ‖f(T₁) − f(T₂)‖² = 2 × cost."""
    return jnp.concatenate([T[:3, 3] / length_scale, T[:3, :3].reshape(-1) / math.sqrt(2.0)])


def make_ik_solver(
    fk: Callable[[Array], Array],
    lower,
    upper,
    *,
    n_seeds: int = 4,
    n_candidates: int = 2048,
    screen_iterations: int = 3,
    iterations: int = 8,
    restarts: int = 2,
    restart_seeds: int = 16,
    restart_iterations: int = 20,
    chunk: int = 256,
    restart_chunk: int = 512,
    length_scale: float = 1.0,
    position_tol: float = 1e-8,
    orientation_tol: float = 1e-8,
    damping: float = 1e-3,
    periodic=None,
    joint_frames: Optional[Callable[[Array], Array]] = None,
    prismatic=None,
):
    """Build a batched solver ``solve(targets, key=None, init=None) -> IKResult``.

    Schedule (all targets in one vmapped, jitted call per stage):

    1. screening: the ``n_seeds`` candidates (of ``n_candidates`` random in-limit joint
       vectors) nearest to each target in the residual metric;
    2. ``screen_iterations`` LM iterations from every seed, then only the best seed per
       target continues for ``iterations`` more (most targets converge here);
    3. up to ``restarts`` rounds for the targets that have not converged: the same
       schedule from ``restart_seeds`` seeds of fresh random candidates, the best seed
       continuing for ``restart_iterations`` next to the previous best ``q`` (so targets
       that were only converging slowly finish too).  Only the unconverged targets are
       re-solved, in chunks of ``restart_chunk`` (one compiled shape); the bookkeeping
       runs in NumPy so that no new program is compiled inside a call.
       ``solve.last_rounds`` lists ``(targets, chunks)`` per stage of the last call.

    Targets are processed ``chunk`` at a time inside one compiled call (cache-friendly).

    Args:
      fk: single-state forward kinematics ``q (n,) -> (4, 4)``, jax-traceable.
      lower: ``(n,)`` lower joint limits (finite).
      upper: ``(n,)`` upper joint limits (finite).
      length_scale: ℓ of the residual (length unit of ``fk``): 1 rad of rotation error
        weighs like ℓ of position error.
      position_tol: success threshold on the position error (length unit of ``fk``).
      orientation_tol: success threshold on the rotation error (rad).
      damping: initial λ.
      periodic: ``(n,)`` bools, joints to wrap instead of clamp; default: joints whose
        range is ≥ 2π (minus 1e-9).
      joint_frames: optional ``q (n,) -> (n, 4, 4)``, base-from-joint-frame transforms
        whose z axis is joint i's axis and whose origin lies on it (modified-DH frames
        {i}); with it the Jacobian is the geometric one
        (:func:`dynamo._core.kinematics.geometric_jacobian`, one forward pass, ~3-4x
        cheaper than autodiff of the 4x4 chain) instead of ``jax.jacfwd`` of ``fk``.
      prismatic: ``(n,)`` bools, which joints are prismatic (required with
        ``joint_frames``).
    Returns:
      ``solve(targets (B, 4, 4), key, init=None (B, S, n))``; user seeds ``init`` are
      projected into the limits and run in stage 2 next to the screened ones.
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.ndim != 1 or lower.shape != upper.shape:
        raise InputError(f"lower and upper must be (n,) arrays of one shape, got {lower.shape}, {upper.shape}")
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(upper > lower)):
        raise InputError("joint limits must be finite with upper > lower")
    if min(n_seeds, iterations, restart_seeds) < 1 or screen_iterations < 0 or restarts < 0:
        raise InputError("need n_seeds, iterations, restart_seeds >= 1 and screen_iterations, restarts >= 0")
    if n_candidates < max(n_seeds, restart_seeds):
        raise InputError("n_candidates must be >= n_seeds and >= restart_seeds")
    n = lower.size
    if joint_frames is not None and (prismatic is None or np.shape(prismatic) != (n,)):
        raise InputError(f"joint_frames needs prismatic, an (n,) = ({n},) bool mask of the prismatic joints")
    if periodic is None:
        periodic = (upper - lower) >= 2.0 * np.pi - 1e-9
    periodic = np.asarray(periodic, dtype=bool)
    lo, hi, per = jnp.asarray(lower), jnp.asarray(upper), jnp.asarray(periodic)
    ell = float(length_scale)

    def project(q):
        wrapped = lo + jnp.mod(q - lo, 2.0 * jnp.pi)
        return jnp.where(per, wrapped, jnp.clip(q, lo, hi))

    if joint_frames is None:

        def residual(q, target_feat):
            r = _features(fk(q), ell) - target_feat
            return r, r

        jac_res = jax.jacfwd(residual, has_aux=True)
    else:
        prism = np.asarray(prismatic, dtype=bool)

        def jac_res(q, target_feat):
            # geometric Jacobian (one forward pass) mapped onto the 12-d feature:
            # dp = J_v dq, dR = ω̂ R, i.e. column k of R moves by ω × r_k
            T = fk(q)
            Jg = geometric_jacobian(joint_frames(q), T[:3, 3], prism)  # (6, n)
            R = T[:3, :3]
            dR = jnp.cross(Jg[3:].T[:, None, :], R.T[None, :, :])  # (n, k, i) = (ω_j × r_k)_i
            J = jnp.concatenate([Jg[:3] / ell, jnp.swapaxes(dR, 1, 2).reshape(n, 9).T / math.sqrt(2.0)])
            return J, _features(T, ell) - target_feat

    def lm_init(q0, target_feat):
        J0, r0 = jac_res(q0, target_feat)
        return q0, r0, J0, jnp.asarray(damping, dtype=r0.dtype)

    def lm_run(state, target_feat, steps):
        def step(carry, _):
            q, r, J, lam = carry
            H = J.T @ J + lam * jnp.eye(n, dtype=J.dtype)
            q_new = project(q - jnp.linalg.solve(H, J.T @ r))
            J_new, r_new = jac_res(q_new, target_feat)
            better = jnp.dot(r_new, r_new) < jnp.dot(r, r)
            sel = lambda a, b: jnp.where(better, a, b)  # noqa: E731
            lam = jnp.where(better, jnp.maximum(lam * 0.1, 1e-12), jnp.minimum(lam * 10.0, 1e8))
            return (sel(q_new, q), sel(r_new, r), sel(J_new, J), lam), None

        if steps == 0:
            return state
        return jax.lax.scan(step, state, None, length=steps)[0]

    fk_batch = jax.vmap(fk)
    feat_batch = jax.vmap(lambda T: _features(T, ell))

    def screen(tf, key, k):
        """k seeds per target: the nearest candidate (in the residual metric) in each of k
        disjoint random groups of candidates (one pass over the distances; diverse seeds)."""
        m = max(n_candidates // k, 1)
        cand = lo + jax.random.uniform(key, (k, m, n), dtype=tf.dtype) * (hi - lo)
        cf = feat_batch(fk_batch(cand.reshape(k * m, n)))
        d2 = jnp.sum(cf**2, 1)[None, :] - 2.0 * tf @ cf.T  # + |tf|^2, constant per row
        i = jnp.argmin(d2.reshape(tf.shape[0], k, m), axis=2)  # (B, k)
        return cand[jnp.arange(k)[None, :], i]

    def finish(q, r, targets):
        """Pick the best seed per target; errors, success flags.  q (B, S, n), r (B, S, 12)."""
        cost = 0.5 * jnp.sum(r * r, axis=-1)
        T = jax.vmap(jax.vmap(fk))(q)
        dp, dth = jax.vmap(jax.vmap(pose_errors))(T, jnp.broadcast_to(targets[:, None], T.shape))
        ok = (dp <= position_tol) & (dth <= orientation_tol)
        best = jnp.argmin(jnp.where(ok, cost, cost + 1e30), axis=1)
        take = lambda a: jnp.take_along_axis(a, best[:, None], axis=1)[:, 0]  # noqa: E731
        q_best = jnp.take_along_axis(q, best[:, None, None], axis=1)[:, 0]
        return IKResult(q_best, take(ok), take(dp), take(dth), take(cost), best)

    def per_target(seeds, tf, init, iterations):
        """LM for one target: screening run over all seeds, then the best one continues."""
        vs = lambda f: jax.vmap(f, in_axes=(0, None))  # noqa: E731
        state = vs(lm_init)(seeds, tf)
        state = vs(functools.partial(lm_run, steps=screen_iterations))(state, tf)
        best = jnp.argmin(jnp.sum(state[1] ** 2, axis=-1))
        state = jax.tree_util.tree_map(lambda a: a[best][None], state)
        if init is not None:  # user seeds skip the screening and run the full length
            extra = vs(lm_init)(jax.vmap(project)(init), tf)
            state = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), state, extra)
        q, r, _, _ = vs(functools.partial(lm_run, steps=iterations))(state, tf)
        return q, r, best

    @functools.partial(jax.jit, static_argnames=("k", "its"))
    def one_pass(targets, key, init, k, its):
        tf = feat_batch(targets)
        seeds = screen(tf, key, k)
        # lax.map over chunks: the per-chunk working set stays in cache (~2x faster on CPU
        # than one vmap over the whole batch).
        if init is None:
            q, r, best = jax.lax.map(lambda a: per_target(a[0], a[1], None, its), (seeds, tf), batch_size=chunk)
        else:
            q, r, best = jax.lax.map(lambda a: per_target(*a, its), (seeds, tf, init), batch_size=chunk)
        res = finish(q, r, targets)
        return res._replace(seed=jnp.where(res.seed == 0, best, k + res.seed - 1))

    def solve(targets, key=None, init=None):
        targets = jnp.asarray(targets)
        if targets.ndim != 3 or targets.shape[1:] != (4, 4):
            raise InputError(f"targets must have shape (B, 4, 4), got {targets.shape}")
        if not bool(jnp.all(jnp.isfinite(targets))):
            raise InputError("targets contain NaN or inf")
        if init is not None:
            init = jnp.asarray(init)
            if init.ndim != 3 or init.shape[0] != targets.shape[0] or init.shape[2] != n:
                raise InputError(f"init must have shape (B, S, {n}), got {init.shape}")
        key = jax.random.PRNGKey(0) if key is None else key
        key, sub = jax.random.split(key)
        res = one_pass(targets, sub, init, k=n_seeds, its=iterations)
        if restarts == 0:
            return res
        # restart bookkeeping on the host in NumPy: eager jnp gathers/scatters with a new
        # size every round would each compile a new program inside the timed call
        res = IKResult(*(np.array(a) for a in res))
        targets_np = np.asarray(targets)
        size = min(restart_chunk, targets.shape[0])
        stats = [(targets.shape[0], 1)]
        for _ in range(restarts):
            todo = np.flatnonzero(~res.success)
            if todo.size == 0:
                break
            # fixed-size chunks: one compilation serves every restart round
            n_chunks = -(-todo.size // size)
            stats.append((int(todo.size), n_chunks))
            idx = np.concatenate([todo, np.full(n_chunks * size - todo.size, todo[0])])
            parts = []
            for c in range(n_chunks):
                key, sub = jax.random.split(key)
                sl = idx[c * size : (c + 1) * size]
                # the previous best q continues next to the fresh seeds: targets that were
                # merely converging slowly finish without a lucky new seed
                parts.append(one_pass(targets_np[sl], sub, res.q[sl][:, None], k=restart_seeds, its=restart_iterations))
            new = IKResult(*(np.concatenate([np.asarray(x) for x in f])[: todo.size] for f in zip(*parts)))
            # keep the better of old and new (success first, then cost)
            old_score = np.where(res.success[todo], -1.0, res.cost[todo])
            new_score = np.where(new.success, -1.0, new.cost)
            sel = np.flatnonzero(new_score < old_score)
            upd = todo[sel]
            for name, a, b in zip(IKResult._fields, res, new):
                a[upd] = -1 if name == "seed" else b[sel]
        solve.last_rounds = stats
        return IKResult(*(jnp.asarray(a) for a in res))

    def warmup(targets, key=None):
        """Compile every program ``solve(targets)`` can run (first pass and restart chunk)."""
        targets = jnp.asarray(targets)
        key = jax.random.PRNGKey(0) if key is None else key
        first = one_pass(targets, key, None, k=n_seeds, its=iterations)
        jax.block_until_ready(first.q)
        if restarts:
            size = min(restart_chunk, targets.shape[0])
            jax.block_until_ready(
                one_pass(targets[:size], key, first.q[:size, None], k=restart_seeds, its=restart_iterations).q
            )

    solve.warmup = warmup
    return solve


@functools.lru_cache(maxsize=32)
def _cached_solver(fk, lower, upper, options):
    return make_ik_solver(fk, np.array(lower), np.array(upper), **dict(options))


def solve_ik(fk, targets, lower, upper, *, key=None, init=None, **options) -> IKResult:
    """Solve IK for ``targets (B, 4, 4)``; see :func:`make_ik_solver` for ``options``.

    The compiled solver is cached per (fk, limits, options): pass the same ``fk`` object
    to reuse it.
    """
    lower_t = tuple(float(x) for x in np.ravel(lower))
    upper_t = tuple(float(x) for x in np.ravel(upper))
    opts = tuple(sorted((k, tuple(v) if isinstance(v, (list, np.ndarray)) else v) for k, v in options.items()))
    return _cached_solver(fk, lower_t, upper_t, opts)(targets, key, init)
