"""Continuum robot (issue 4): the quadrature Lagrangians of "continuum" (paper's model) and
"continuum_cc" (PCC) against the printed closed forms, 80+-digit mpmath, straight-section
formulas and invariants; zero curvature; quadrature convergence; rollouts; experiments.
"""

import json
import os
import subprocess
import sys

# (XLA:CPU batched-LAPACK deadlock on the 1000-state batch: conftest applies dynamo._runtime.)
import jax
import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest

import dynamo
from dynamo import systems
from dynamo._core import engine
from dynamo._simulate import energy_drift, simulate
from dynamo.errors import ConfigError, InputError, ParameterError
from dynamo.experiments import run_config
from dynamo.published import continuum as published
from dynamo.systems import continuum as paper_model
from dynamo.systems import continuum_cc as pcc_model
from dynamo.verification import continuum as continuum_checks

P = {"m": 1.0}
MODELS = {"continuum": paper_model, "continuum_cc": pcc_model}


# ---------------------------------------------------------------- verification rows
@pytest.fixture(scope="module")
def rows():
    return {(r.system, r.check): r for r in continuum_checks.checks(n_states=1000, seed=0)}


def test_every_verification_row_passes_on_1000_states(rows):
    assert len(rows) == len(continuum_checks.TOLERANCES) + 1 + len(continuum_checks.TOLERANCES_CC)
    for (system, check), row in rows.items():
        assert row.errors.size == 1000, (system, check)
        assert row.passed, f"{system}: {check}: {row.max_error:.3e} vs {row.tolerance:.0e}"


def test_tolerances_are_the_issue_s(rows):
    """Guard against loosening: 1e-9 for M entries and V q̇, 1e-12 for the engine invariants."""
    t = continuum_checks.TOLERANCES
    assert t["M entries vs eqs 32-78 (per-entry relative)"] == 1e-9
    assert t["V qd (eqs 79-114) vs dynamo bias"] == 1e-9
    assert t["Mdot - 2C skew-symmetric"] == 1e-12
    assert continuum_checks.KAPPA_RANGE == (1.0, 10.0) and continuum_checks.D_RANGE == (0.1, 0.4)


def test_published_oracle_does_not_enable_x64():
    code = "import jax, dynamo.published.continuum; print(jax.config.jax_enable_x64)"
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "False"


# ---------------------------------------------------------------- mpmath oracles
def _mp_mass_published(qv, dps):
    """Printed closed form M (Appendix A) evaluated in mpmath at ``dps`` digits."""
    with mp.workdps(dps):
        args = [mp.mpf(float(x)) if not isinstance(x, mp.mpf) else x for x in qv]
        K = published._k_impl(*args, mp.mpf(P["m"]), mp.cos, mp.sin)
        M = mp.matrix(6, 6)
        for name, val in zip(published.K_ENTRY_NAMES, K):
            i, j = published._VARS.index(name[:2]), published._VARS.index(name[2:])
            M[i, j] = M[j, i] = 2 * val if i == j else val
        return M


_GL_U, _GL_W = np.polynomial.legendre.leggauss(pcc_model.N_NODES_CC)


def _mp_pcc_points(qv):
    """PCC positions at the Gauss–Legendre fractions of every section (mpmath)."""
    d, k = qv[:3], qv[3:]
    pts, base, angle = [], [mp.mpf(0), mp.mpf(0)], mp.mpf(0)
    for i in range(3):
        for u in _GL_U:
            s = (mp.mpf(float(u)) + 1) / 2 * d[i]
            ax, az = mp.sin(s * k[i]) / k[i], (1 - mp.cos(s * k[i])) / k[i]
            pts.append(
                (base[0] + mp.cos(angle) * ax - mp.sin(angle) * az, base[1] + mp.sin(angle) * ax + mp.cos(angle) * az)
            )
        ex, ez = mp.sin(d[i] * k[i]) / k[i], (1 - mp.cos(d[i] * k[i])) / k[i]
        base = [base[0] + mp.cos(angle) * ex - mp.sin(angle) * ez, base[1] + mp.sin(angle) * ex + mp.cos(angle) * ez]
        angle += k[i] * d[i]
    return pts


def _mp_mass_pcc(qv, dps):
    """PCC inertia from the mpmath positions: M = Σ (m/d) w_σ Jᵀ J, J = ∂p/∂q (central diff.)."""
    with mp.workdps(dps):
        qv = [mp.mpf(float(x)) if not isinstance(x, mp.mpf) else x for x in qv]
        h = mp.mpf(10) ** (-(dps // 3))
        cols = []
        for c in range(6):
            up, dn = list(qv), list(qv)
            up[c] += h
            dn[c] -= h
            pu, pd = _mp_pcc_points(up), _mp_pcc_points(dn)
            cols.append([((a[0] - b[0]) / (2 * h), (a[1] - b[1]) / (2 * h)) for a, b in zip(pu, pd)])
        n = len(_GL_U)
        total = sum(qv[:3])
        M = mp.matrix(6, 6)
        for idx in range(3 * n):
            i, a = divmod(idx, n)
            w = mp.mpf(float(_GL_W[a])) / 2 * qv[i] * P["m"] / total
            for r in range(6):
                for c in range(6):
                    M[r, c] += w * (cols[r][idx][0] * cols[c][idx][0] + cols[r][idx][1] * cols[c][idx][1])
        return M


def _mp_mass_and_jacobian(mass_fn, q, dps):
    """M and ∂M/∂q_k ``(6, 6, 6)`` (last axis k) by central differences at ``dps`` digits."""
    with mp.workdps(dps):
        qv = [mp.mpf(float(x)) for x in q]
        h = mp.mpf(10) ** (-(dps // 4))
        M = mass_fn(qv, dps)
        J = np.zeros((6, 6, 6))
        for k in range(6):
            up, dn = list(qv), list(qv)
            up[k] += h
            dn[k] -= h
            Mu, Md = mass_fn(up, dps), mass_fn(dn, dps)
            for i in range(6):
                for j in range(6):
                    J[i, j, k] = float((Mu[i, j] - Md[i, j]) / (2 * h))
        return np.array([[float(M[i, j]) for j in range(6)] for i in range(6)]), J


# ---------------------------------------------------------------- zero curvature
D_NEAR = [0.25, 0.35, 0.2]
KAPPAS_NEAR = {
    "zero": [0.0, 0.0, 0.0],
    "1e-12": [1e-12, 1e-12, 1e-12],
    "1e-6": [1e-6, 1e-6, 1e-6],
    "1e-3": [1e-3, 1e-3, 1e-3],
    "mixed": [-1e-12, 1e-6, -1e-3],
    "mixed with finite": [0.0, -1e-6, 2.5],
}
QD_NEAR = jnp.array([0.3, -0.2, 0.5, 0.7, -1.1, 0.4])


def _quantities(L):
    """M, ∂M/∂q (3rd order in L), ∂M/∂m, C and the bias at a batch of states: one jit.

    (The gradients of q̈ and of C w.r.t. q — 4th order in L — compile for ~30 s each on
    this CPU; they are built from the same L and are left to the FD check of ∂M/∂q.)
    """

    def f(q, qd, m):
        p = {"m": m}
        M = engine.mass_matrix(L, q, qd, p)
        dM = jax.jacfwd(lambda x: engine.mass_matrix(L, x, qd, p))(q)
        dM_dm = jax.jacfwd(lambda mm: engine.mass_matrix(L, q, qd, {"m": mm}))(m)
        C = engine.coriolis_matrix(L, q, qd, p)
        b = engine.bias(L, q, qd, p)
        return {"M": M, "dM": dM, "dM_dm": dM_dm, "C": C, "b": b}

    return jax.jit(jax.vmap(f, in_axes=(0, None, None)))


@pytest.fixture(scope="module", params=list(MODELS))
def near_zero(request):
    name = request.param
    q = jnp.array([D_NEAR + k for k in KAPPAS_NEAR.values()])
    return name, q, _quantities(MODELS[name].lagrangian)(q, QD_NEAR, 1.0)


def test_near_zero_curvature_everything_finite(near_zero):
    name, q, out = near_zero
    for key, val in out.items():
        assert np.all(np.isfinite(np.asarray(val))), (name, key)


def _normalised(A, ref_M):
    dg = np.sqrt(np.abs(np.diag(ref_M)))
    return np.abs(A) / np.outer(dg, dg)


def test_near_zero_curvature_matches_mpmath(near_zero):
    """M, ∂M/∂q and the bias at |κ| ≤ 1e-3 (and one κ = 2.5) against 120-digit mpmath of an
    independent formula (the printed closed form for "continuum", mpmath PCC positions with
    finite-difference velocities for "continuum_cc"). κ = 0 exactly: against |κ| = 1e-12."""
    name, q, out = near_zero
    mass_fn = _mp_mass_published if name == "continuum" else _mp_mass_pcc
    qd = np.asarray(QD_NEAR)
    for idx, (label, kap) in enumerate(KAPPAS_NEAR.items()):
        q_ref = np.array(D_NEAR + [k if k != 0.0 else 1e-13 for k in kap])
        M_ref, dM_ref = _mp_mass_and_jacobian(mass_fn, q_ref, 120)
        M, dM, b = (np.asarray(out[k][idx]) for k in ("M", "dM", "b"))
        assert _normalised(M - M_ref, M_ref).max() < 1e-13, (name, label)
        scale = np.abs(dM_ref).max()
        assert np.abs(dM - dM_ref).max() / scale < 1e-11, (name, label)
        # bias = Ṁ q̇ − ∂K/∂q with Ṁ = ∂M/∂q · q̇ and ∂K/∂q_k = ½ q̇ᵀ ∂M/∂q_k q̇
        Mdot = dM_ref @ qd
        b_ref = Mdot @ qd - 0.5 * np.einsum("i,ijk,j->k", qd, dM_ref, qd)
        assert np.abs(b - b_ref).max() / np.abs(b_ref).max() < 1e-11, (name, label)


def _straight_mass(d, pcc):
    """M at κ = 0 from the straight-section formulas (exact GL of piecewise polynomials).

    Straight robot along x: a length rate moves the slice at σ along x by
    ``ℓ_j(σ)`` (paper: ḋ_j acts as a strain rate over the part ℓ_j(σ) of section j below σ)
    or ``ℓ_j(σ)/d_j`` (PCC: uniform stretch); a curvature rate moves it along z by
    ``∫_0^σ ℓ_j(ξ) dξ`` in both models. M = (m/d) ∫ g_a g_b dσ, block diagonal.
    """
    d = np.asarray(d, float)
    starts = np.concatenate([[0.0], np.cumsum(d)[:2]])
    x, w = np.polynomial.legendre.leggauss(8)

    def ell(j, s):
        return np.clip(s - starts[j], 0.0, d[j])

    def int_ell(j, s):  # ∫_0^s ℓ_j
        inside = np.clip(s - starts[j], 0.0, d[j])
        return 0.5 * inside**2 + d[j] * np.maximum(s - starts[j] - d[j], 0.0)

    M = np.zeros((6, 6))
    for i in range(3):
        sig = starts[i] + 0.5 * (x + 1) * d[i]
        wt = 0.5 * w * d[i] * P["m"] / d.sum()
        gx = [ell(j, sig) / (d[j] if pcc else 1.0) for j in range(3)]
        gz = [int_ell(j, sig) for j in range(3)]
        for a in range(3):
            for b in range(3):
                M[a, b] += np.sum(wt * gx[a] * gx[b])
                M[3 + a, 3 + b] += np.sum(wt * gz[a] * gz[b])
    return M


def test_zero_curvature_mass_matrix_is_the_straight_section_formula(near_zero):
    name, q, out = near_zero
    M_ref = _straight_mass(D_NEAR, pcc=(name == "continuum_cc"))
    M = np.asarray(out["M"][0])
    assert _normalised(M - M_ref, M_ref).max() < 1e-14, name


def test_zero_curvature_gradients_match_finite_differences(near_zero):
    """∂M/∂q (3rd derivative of L) at κ = 0 exactly against a Richardson-extrapolated central
    difference of M (steps 1e-3 and 5e-4, i.e. κ = ±1e-3: values verified against mpmath
    above), and ∂M/∂m = M/m."""
    name, q, out = near_zero
    L = MODELS[name].lagrangian
    Mf = jax.jit(jax.vmap(lambda x: engine.mass_matrix(L, x, QD_NEAR, {"m": 1.0})))
    q0 = q[0]

    def central(h):
        E = jnp.eye(6) * h
        return np.moveaxis(np.asarray((Mf(q0 + E) - Mf(q0 - E)) / (2 * h)), 0, -1)  # (6, 6, k)

    num = (4 * central(5e-4) - central(1e-3)) / 3
    got = np.asarray(out["dM"][0])
    assert np.abs(got - num).max() / np.abs(num).max() < 1e-9, name
    np.testing.assert_allclose(np.asarray(out["dM_dm"][0]), np.asarray(out["M"][0]), rtol=1e-14)


def test_pcc_and_paper_share_the_kappa_block_at_zero_curvature():
    """At κ = 0 both models are the same straight rod for curvature rates; their d-d blocks
    differ exactly by the paper's unit convention S1: M_paper = D M_pcc D, D = diag(d)."""
    q0 = jnp.array(D_NEAR + [0.0, 0.0, 0.0])
    M_pcc = np.asarray(jax.jit(lambda x: engine.mass_matrix(MODELS["continuum_cc"].lagrangian, x, QD_NEAR, P))(q0))
    M_paper = np.asarray(jax.jit(lambda x: engine.mass_matrix(paper_model.lagrangian, x, QD_NEAR, P))(q0))
    D = np.diag(D_NEAR + [1.0, 1.0, 1.0])
    np.testing.assert_allclose(M_paper, D @ M_pcc @ D, rtol=1e-13, atol=1e-18)


# ---------------------------------------------------------------- quadrature
@pytest.fixture(scope="module")
def sampled():
    q = paper_model.sample_q(jax.random.PRNGKey(11), (1000,))
    qd = jax.random.normal(jax.random.PRNGKey(12), (1000, 6))
    return q, qd


@pytest.mark.parametrize("name", list(MODELS))
def test_quadrature_node_count_gives_1e_12(name, sampled):
    mod = MODELS[name]
    n_default = mod.N_NODES if name == "continuum" else mod.N_NODES_CC
    q, qd = sampled
    K = jax.jit(jax.vmap(lambda a, b: mod.kinetic_energy(a, b, P)))(q, qd)
    K_ref = jax.jit(jax.vmap(lambda a, b: mod.kinetic_energy(a, b, P, 40)))(q, qd)
    K_low = jax.jit(jax.vmap(lambda a, b: mod.kinetic_energy(a, b, P, n_default - 4)))(q, qd)
    err = np.asarray(jnp.abs(K - K_ref) / K_ref)
    assert n_default == 10 and err.max() <= 1e-12, err.max()
    # and the count is not wasteful by much: 6 nodes are visibly not enough
    assert np.asarray(jnp.abs(K_low - K_ref) / K_ref).max() > 1e-10


def test_quadrature_against_closed_form_in_its_reliable_range():
    """K by quadrature vs ½ q̇ᵀ M_printed q̇ where the closed form is accurate (|κ|d ≥ 0.5)."""
    key = jax.random.PRNGKey(5)
    q, qd = continuum_checks.random_states(key, 1000)
    q = q.at[:, 3:].set(jnp.sign(q[:, 3:]) * (5.0 + jnp.abs(q[:, 3:]) / 2))  # |κ| in [5.5, 10]
    K = jax.jit(jax.vmap(lambda a, b: paper_model.kinetic_energy(a, b, P)))(q, qd)
    K_cf = jax.jit(jax.vmap(lambda a, b: published.kinetic_energy_closed_form(a, b, P)))(q, qd)
    assert float(jnp.max(jnp.abs(K - K_cf) / K_cf)) <= 1e-12


def test_closed_form_disagreement_below_the_range_is_its_own_float64_error():
    """At min|κ_i|d_i ≈ 0.006–0.015 (|κ| ≈ 0.03–0.05 1/m, the paper's Section 5 regime) the
    float64 closed form is off by ≫1e-9 while the quadrature agrees with the 80-digit
    evaluation of the same closed form to 1e-13."""
    q = np.array([0.2, 0.3, 0.25, 0.03, -0.05, 0.04])
    M_mp = _mp_mass_published(q, 80)
    M_mp = np.array([[float(M_mp[i, j]) for j in range(6)] for i in range(6)])
    M_ours = np.asarray(jax.jit(lambda x: engine.mass_matrix(paper_model.lagrangian, x, jnp.zeros(6), P))(q))
    M_f64 = np.asarray(published.mass_matrix(jnp.asarray(q), P))
    assert _normalised(M_ours - M_mp, M_mp).max() < 1e-13
    assert _normalised(M_f64 - M_mp, M_mp).max() > 1e-9


def test_pcc_velocity_is_the_time_derivative_of_the_pcc_backbone(sampled):
    """The Mochiyama–Suzuki integral with ε̇ = ḋ/d and ω = κ̇ + κ ε̇ equals d/dt of the PCC
    material points (a JVP of the closed-form positions): an independent consistency check."""
    q, qd = sampled
    u = (jnp.asarray(_GL_U) + 1) / 2

    def err(a, b):
        v, _ = pcc_model.slice_velocities(a, b)
        _, v_ref = jax.jvp(lambda x: pcc_model.point(x, u), (a,), (b,))
        return jnp.max(jnp.abs(v - v_ref)) / jnp.max(jnp.abs(v_ref))

    assert float(jax.jit(jax.vmap(err))(q, qd).max()) < 1e-13


def test_backbones():
    q = jnp.array([0.3, 0.2, 0.4, 2.0, -1.0, 0.5])  # the printed eq 6 divides by κ: κ ≠ 0 here
    straight = jnp.array([0.3, 0.2, 0.4, 0.0, 0.0, 0.0])
    for draw in (paper_model.backbone, pcc_model.backbone):
        np.testing.assert_allclose(np.asarray(draw(straight, 4))[:, 1], 0.0, atol=0)
    paper_pts = np.asarray(paper_model.backbone(q, 16))
    pcc_pts = np.asarray(pcc_model.backbone(q, 16))
    # arc length of each drawn section = d_i (PCC: tangent continuous; paper: eq 6 curve)
    for pts in (paper_pts, pcc_pts):
        for i in range(3):
            seg = pts[16 * i : 16 * (i + 1)]
            length = np.sum(np.linalg.norm(np.diff(seg, axis=0), axis=1))
            assert abs(length - float(q[i])) < 2e-3 * float(q[i])
    # eq 6 as printed: the published oracle's backbone_point
    np.testing.assert_allclose(paper_pts, np.asarray(published.backbone_curve(q, 16)), atol=1e-15)
    # section 1 is the same arc in both models
    np.testing.assert_allclose(paper_pts[:16], pcc_pts[:16], atol=1e-15)


# ---------------------------------------------------------------- rollouts, API
@pytest.mark.parametrize("name", list(MODELS))
def test_energy_conserved_when_unforced(name):
    system = systems.load(name)
    q0 = system.sample_q(jax.random.PRNGKey(3), (3,))
    q0 = jnp.concatenate([q0, jnp.array([[0.3, 0.3, 0.3, 0.0, 0.0, 0.0]])])  # and a straight robot
    # |ḋ| ≤ 0.05 m/s, |κ̇| ≤ 0.5 1/(m s): faster length rates can shrink a section to d = 0
    # within the second (nothing in a kinetic-only model stops it), which ends the domain.
    qd0 = jax.random.uniform(jax.random.PRNGKey(4), (4, 6), minval=-0.5, maxval=0.5)
    qd0 = qd0 * jnp.array([0.1, 0.1, 0.1, 1.0, 1.0, 1.0])
    traj = simulate(system, q0, qd0, dt=1e-3, steps=1000, save_every=50)
    drift = np.asarray(energy_drift(system, traj))
    # measured: 7e-12 (paper model), 5e-15 (PCC); the paper model's RK4 error falls as dt⁴
    # (checked by hand: 7.4e-12 → 4.8e-13 at dt = 0.5 ms), so it is the integrator's.
    assert drift.max() < 1e-10, drift.max()


def test_registry_sampler_and_bad_input():
    assert {"continuum", "continuum_cc"} <= set(systems.names())
    for name in MODELS:
        s = systems.load(name)
        q = np.asarray(s.sample_q(jax.random.PRNGKey(0), (500,)))
        assert q.shape == (500, 6) and s.q_names == paper_model.Q_NAMES and dict(s.params) == {"m": 1.0}
        assert np.all((q[:, :3] >= 0.1) & (q[:, :3] <= 0.4)) and np.all(np.abs(q[:, 3:]) <= 10.0)
        with pytest.raises(InputError):
            s.mass_matrix(jnp.zeros(5))
        with pytest.raises(ParameterError):
            s.mass_matrix(q[0], params={})
        with pytest.raises(ParameterError):
            s.mass_matrix(q[0], params={"m": -1.0})
    assert isinstance(dynamo.systems.load("continuum"), dynamo.System)


def _write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


CONFIG = """
experiment = "continuum"
systems = ["continuum", "continuum_cc"]
[initial]
q = [0.3, 0.3, 0.3, 0.1, 0.1, 0.1]
[input]
step = [0.0, 0.0, 1e-4, 0.0, 0.0, 0.0]
sine_amplitude = [0.0, 0.0, 0.0, 0.0, 0.0, 5e-6]
[rollout]
duration = 0.2
dt = 1e-3
save_every = 1
[output]
snapshots = 3
[sweep]
"params.m" = [1.0, 2.0]
"""


def test_comparison_experiment_writes_results(tmp_path):
    out = run_config(_write(tmp_path, CONFIG), str(tmp_path / "run"), progress=False)
    files = set(os.listdir(out))
    assert {
        "metrics.json",
        "comparison.md",
        "q.png",
        "tau.png",
        "shapes_continuum.png",
        "shapes_continuum_cc.png",
        "config.json",
    } <= files
    metrics = json.load(open(os.path.join(out, "metrics.json")))
    for name in MODELS:
        rows = metrics["systems"][name]
        assert len(rows) == 2
        # E(t) − E(0) = ∫ q̇·τ dt; the work is a trapezoid on the saved samples, whose error
        # is O((Δt/T)²) = O((1e-3 / 0.2)²) = O(2.5e-5) relative here (the RK4 error is far smaller)
        assert all(r["energy_balance_residual"] < 1e-4 for r in rows)
        assert rows[0]["q_change_final"][2] > 0  # the third section extends under τ3 > 0
    # the paper model, lighter per unit force on d3 (S1), extends more than the PCC model
    assert (
        metrics["systems"]["continuum"][0]["q_change_final"][2]
        > metrics["systems"]["continuum_cc"][0]["q_change_final"][2]
    )


@pytest.mark.parametrize(
    "bad, msg",
    [
        ('systems = ["phantom"]', "systems"),
        ('systems = ["continuum"]\n[initial]\nq = [0.3, -0.1, 0.3, 0, 0, 0]', "section lengths"),
        ('systems = ["continuum"]\n[params]\nmass = 1.0', "params.mass"),
        ('systems = ["continuum"]\n[input]\nstep = [1.0]', "input.step"),
    ],
)
def test_experiment_config_errors(tmp_path, bad, msg):
    text = 'experiment = "continuum"\n' + bad + "\n[rollout]\nduration = 1.0\ndt = 1e-3\n"
    with pytest.raises(ConfigError, match=msg):
        run_config(_write(tmp_path, text), str(tmp_path / "never"), progress=False)
    assert not os.path.exists(tmp_path / "never")


@pytest.mark.parametrize("cfg", ["continuum_sim1.toml", "continuum_sim2.toml", "continuum_compare.toml"])
def test_shipped_configs_validate(cfg):
    from dynamo.experiments import prepare_config

    root = os.path.join(os.path.dirname(__file__), "..", "configs")
    _, prepared = prepare_config(os.path.join(root, cfg))
    assert prepared["steps"] * prepared["config"]["rollout"]["dt"] == pytest.approx(
        prepared["config"]["rollout"]["duration"]
    )
