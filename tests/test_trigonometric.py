"""dynamo.fast forms "trigonometric" and "trigonometric_compact" (dynamo._core.trigpoly)
against the engine path, float64.

The form interpolates M and V of the Lagrangian exactly on a small tensor grid; M, bias, q̈,
rollouts and parameter gradients must equal the straightforward engine path (autodiff
Hessian and JVP, LAPACK) to 1e-12 relative, at states off the interpolation grid (and, for
a prismatic coordinate, outside the nodes' span). The PHANToM's term count is checked
against the printed closed form, and systems the form cannot represent must be refused.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import errors, fast, forms, systems
from dynamo._core import trigpoly
from dynamo.fast import trig_plan
from dynamo.published import phantom as pub_phantom
from dynamo.systems import System

REL = 1e-12
B = 8

TRIG_FORMS = ("trigonometric", "trigonometric_compact")


def _rel(a, ref):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(ref))) / np.max(np.abs(np.asarray(ref))))


@pytest.fixture(scope="module", params=["phantom", "carm"])
def case(request):
    s = systems.load(request.param)
    rng = np.random.default_rng(3)
    n = s.n_dof
    q, qd, u = (jnp.asarray(rng.uniform(-2.5, 2.5, (B, n))) for _ in range(3))
    M, b = fast.dynamics(s, q, qd, form="engine")
    qdd = fast.forward_dynamics(s, q, qd, u, form="engine")
    return s, q, qd, u, M, b, qdd


@pytest.mark.parametrize("form", TRIG_FORMS)
def test_dynamics_and_qdd_match_engine_both_layouts(case, form):
    """Both evaluations of the plan (every term written out; compact dense products)."""
    s, q, qd, u, M, b, qdd = case
    M1, b1 = fast.dynamics(s, q, qd, form=form)
    assert _rel(M1, M) <= REL and _rel(b1, b) <= REL
    assert _rel(fast.forward_dynamics(s, q, qd, u, form=form), qdd) <= REL
    M2, b2 = fast.dynamics(s, q.T, qd.T, form=form, layout="batch_last")
    assert M2.shape == (s.n_dof, s.n_dof, B)
    assert _rel(jnp.moveaxis(M2, -1, 0), M) <= REL and _rel(b2.T, b) <= REL
    qdd2 = fast.forward_dynamics(s, q.T, qd.T, u.T, form=form, layout="batch_last")
    assert _rel(qdd2.T, qdd) <= REL
    # one state
    M3, b3 = fast.dynamics(s, q[0], qd[0], form=form)
    assert _rel(M3, M[0]) <= REL and _rel(b3, b[0]) <= REL


def _directions(p, seed):
    """A random direction in parameter space and, for the C-arm, the unit one of I6xz."""
    rng = np.random.default_rng(seed)
    out = [{k: jnp.asarray(rng.normal() * (abs(float(v)) + 1e-3)) for k, v in p.items()}]
    if "I6xz" in p:
        out.append({k: jnp.asarray(1.0 if k == "I6xz" else 0.0) for k in p})
    return out


def test_derivatives_through_coefficients(case):
    """Derivatives with respect to the parameters: the coefficients are sampled in the graph.
    The PHANToM: reverse mode (jax.grad) of the trigonometric bias against forward-mode
    derivatives of the engine's along random directions. The C-arm: forward mode on both
    sides (its reverse mode through 15625 grid samples compiles for over a minute), along a
    random direction and along I6xz, a product of inertia published as 0 whose terms the
    plan must keep."""
    s, q, qd, *_ = case
    p = {k: jnp.asarray(v) for k, v in s.params.items()}
    loss = lambda form: lambda pp: jnp.sum(jnp.sin(fast.dynamics(s, q[:3], qd[:3], params=pp, form=form)[1]))  # noqa: E731
    g = jax.grad(loss("trigonometric"))(p) if s.name == "phantom" else None
    for dp in _directions(p, 8):
        ref = jax.jvp(loss("engine"), (p,), (dp,))[1]
        got = sum(g[k] * dp[k] for k in p) if g is not None else jax.jvp(loss("trigonometric"), (p,), (dp,))[1]
        assert abs(float(got - ref)) <= REL * abs(float(ref)) and abs(float(ref)) > 0


def test_phantom_rollout_and_its_derivative_match_engine():
    s = systems.load("phantom")
    rng = np.random.default_rng(4)
    q0, qd0 = (jnp.asarray(rng.uniform(-1, 1, (4, 3))) for _ in range(2))
    ref = fast.rollout(s, q0, qd0, dt=1e-3, steps=20, form="engine", save=True)
    for form in TRIG_FORMS:  # batch_first: the compact program runs transposed, batch-last
        out = fast.rollout(s, q0, qd0, dt=1e-3, steps=20, form=form, save=True)
        for a, r in zip(out, ref):
            assert _rel(a, r) <= REL, form
    p = {k: jnp.asarray(v) for k, v in s.params.items()}

    def loss(form):
        return lambda pp: jnp.sum(fast.rollout(s, q0, qd0, dt=1e-3, steps=5, params=pp, form=form)[1] ** 2)

    g = jax.grad(loss("trigonometric"))(p)
    for dp in _directions(p, 9):
        ref = jax.jvp(loss("engine"), (p,), (dp,))[1]
        assert abs(float(sum(g[k] * dp[k] for k in p) - ref)) <= REL * abs(float(ref))


def test_phantom_plan_matches_the_printed_structure():
    """Eqs 81–85 print M11 with 4 terms (constant, cos 2θ2, cos 2θ3, cos θ2 sin θ3), M22 and
    M33 constant, M23 ∝ sin(θ2 − θ3) (2 products of first-order terms), M12 = M13 = 0: 8
    terms. The trigonometric M also equals the printed M (the independent oracle)."""
    s = systems.load("phantom")
    tp = trig_plan(s)
    n_m = 6
    assert tp.periodic == (True, True, True)
    per_entry = [sum(1 for e, _ in tp.terms if e == k) for k in range(n_m)]
    assert per_entry == [4, 0, 0, 1, 2, 1]
    q = jnp.asarray(np.random.default_rng(5).uniform(-3, 3, (B, 3)))
    M = fast.mass_matrix(s, q, form="trigonometric")
    printed = jax.vmap(lambda a: pub_phantom.mass_matrix(a, dict(s.params)))(q)
    assert _rel(M, printed) <= REL


def _cart_pole(q, qd, p):
    x, th = q
    xd, thd = qd
    T = (
        0.5 * (p["mc"] + p["mp"]) * xd**2
        + p["mp"] * p["l"] * xd * thd * jnp.cos(th)
        + 0.5 * p["mp"] * p["l"] ** 2 * thd**2
    )
    V = p["mp"] * p["g"] * p["l"] * jnp.cos(th) + 0.5 * p["k"] * x**2
    return T - V


def test_prismatic_coordinate_gets_the_polynomial_basis():
    s = System("cart_pole_spring", ("x", "theta"), _cart_pole, {"mc": 1.0, "mp": 0.3, "l": 0.7, "g": 9.81, "k": 2.0})
    assert trig_plan(s).periodic == (False, True)
    rng = np.random.default_rng(6)
    q = jnp.asarray(rng.uniform(-3, 3, (B, 2)))  # x well outside the nodes (±0.5 m)
    qd = jnp.asarray(rng.uniform(-2, 2, (B, 2)))
    Me, be = fast.dynamics(s, q, qd, form="engine")
    for form in TRIG_FORMS:  # the compact form's derivatives of x and x² too
        M, b = fast.dynamics(s, q, qd, form=form)
        assert _rel(M, Me) <= REL and _rel(b, be) <= REL, form


def test_plan_kept_across_processes(tmp_path, monkeypatch):
    """trigpoly.plan(cache_dir=...): the first call finds the plan and writes one file, a
    later one (as in another process) loads an equal plan without sampling L; a refusal is
    kept too and raised again with its message; an unreadable or inconsistent file is found
    again and rewritten. The key names the computation: the same for a re-traced L, another
    for changed parameters or a changed constant inside L."""
    params = {"mc": 1.0, "mp": 0.3, "l": 0.7, "g": 9.81, "k": 2.0}
    found = trigpoly.plan(_cart_pole, 2, params)
    kept = trigpoly.plan(_cart_pole, 2, params, cache_dir=str(tmp_path))
    assert kept == found and len(list(tmp_path.glob("*.json"))) == 1
    key = trigpoly.plan_key(_cart_pole, 2, params)
    assert key == trigpoly.plan_key(lambda q, qd, p: _cart_pole(q, qd, p), 2, params)
    assert key != trigpoly.plan_key(_cart_pole, 2, {**params, "k": 0.0})
    stiffer = lambda q, qd, p: _cart_pole(q, qd, p) - 0.5 * np.float64(3.0) * q[0] ** 2  # noqa: E731
    assert key != trigpoly.plan_key(stiffer, 2, params)

    def no_sampling(*args):
        raise AssertionError("sampled L although the plan was kept")

    real_find = trigpoly._find_plan
    monkeypatch.setattr(trigpoly, "_find_plan", no_sampling)
    assert trigpoly.plan(_cart_pole, 2, params, cache_dir=str(tmp_path)) == found
    gyro = lambda q, qd, p: 0.5 * qd @ qd + p["c"] * qd[0] * q[1]  # noqa: E731
    monkeypatch.setattr(trigpoly, "_find_plan", real_find)
    for _ in range(2):  # found, then kept
        with pytest.raises(errors.InputError, match="natural Lagrangian"):
            trigpoly.plan(gyro, 2, {"c": 0.5}, name="'gyroscopic'", cache_dir=str(tmp_path))
        monkeypatch.setattr(trigpoly, "_find_plan", no_sampling)
    path = tmp_path / (key + ".json")
    for bad in ("{not json", '{"n": 2, "periodic": [false, true], "terms": [[99, [0, 0]]]}'):
        path.write_text(bad)
        monkeypatch.setattr(trigpoly, "_find_plan", real_find)
        assert trigpoly.plan(_cart_pole, 2, params, cache_dir=str(tmp_path)) == found
        monkeypatch.setattr(trigpoly, "_find_plan", no_sampling)
        assert trigpoly.plan(_cart_pole, 2, params, cache_dir=str(tmp_path)) == found  # rewritten
    assert not list(tmp_path.glob("*.tmp"))
    # the coefficients (at given parameters) likewise
    monkeypatch.setattr(trigpoly, "coefficients", trigpoly.coefficients)
    coef = trigpoly.checked_coefficients(found, _cart_pole, params, cache_dir=str(tmp_path))
    assert len(list(tmp_path.glob("*.npy"))) == 1
    assert np.array_equal(coef, trigpoly.coefficients(found, _cart_pole, params))
    monkeypatch.setattr(trigpoly, "coefficients", no_sampling)
    assert np.array_equal(trigpoly.checked_coefficients(found, _cart_pole, params, cache_dir=str(tmp_path)), coef)


@pytest.mark.parametrize("form", TRIG_FORMS)
def test_float32_inputs(form):
    s = systems.load("phantom")
    q, qd = (np.random.default_rng(7).uniform(-2, 2, (B, 3)) for _ in range(2))
    M, b = fast.dynamics(s, q.astype(np.float32), qd.astype(np.float32), form=form)
    Me, be = fast.dynamics(s, q, qd, form="engine")
    assert M.dtype == jnp.float32 and b.dtype == jnp.float32
    assert _rel(M, Me) <= 1e-5 and _rel(b, be) <= 1e-5


def test_refused_where_it_does_not_apply():
    # a continuum robot: M is not a trigonometric polynomial of its curvature coordinates
    with pytest.raises(errors.InputError, match="does not apply to 'continuum'.*linearized"):
        fast.dynamics(
            systems.load("continuum"),
            np.zeros(systems.load("continuum").n_dof),
            np.zeros(systems.load("continuum").n_dof),
            form="trigonometric",
        )
    # a gyroscopic (velocity-linear) term: L is not ½ q̇ᵀMq̇ − V
    gyro = System("gyroscopic", ("a", "b"), lambda q, qd, p: 0.5 * qd @ qd + p["c"] * qd[0] * q[1], {"c": 0.5})
    with pytest.raises(errors.InputError, match="natural Lagrangian"):
        trigpoly.plan(gyro.lagrangian, 2, dict(gyro.params), name="'gyroscopic'")


def test_auto_picks_trigonometric_where_it_applies():
    """``auto`` for a Lagrangian system: the trigonometric form where its plan applies (its
    compact program for a plan as large as the C-arm's), else linearized (a refused plan, or
    more coordinates than the plan may sample); with traced parameters, linearized for a
    plan as large as the C-arm's. auto's q̈ is the engine's."""
    phantom, carm, continuum, flexpar = (systems.load(n) for n in ("phantom", "carm", "continuum", "flexpar"))
    auto = dynamo.forms.auto
    assert auto(phantom, forward_dynamics_only=True) == forms.Trigonometric()
    assert trig_plan(carm).n_terms > forms.AUTO_TRIG_COMPACT_ABOVE_TERMS >= trig_plan(phantom).n_terms
    assert auto(carm) == forms.Trigonometric(compact=True)
    form, why = auto(continuum, explain=True)
    assert form == forms.Linearized() and "does not apply" in why  # its plan is refused
    form, why = auto(flexpar, explain=True)
    assert form == forms.Linearized() and "not tried" in why  # 8 coordinates: 5⁸ · 37 samples
    assert auto(carm, traced=True) == forms.Linearized()
    assert auto(phantom, traced=True) == forms.Trigonometric()
    assert str(auto(phantom)) == "trigonometric" and auto(phantom) == forms.get("trigonometric")
    rng = np.random.default_rng(9)
    q, qd, u = (jnp.asarray(rng.uniform(-2, 2, (B, 3))) for _ in range(3))
    assert (
        _rel(fast.forward_dynamics(phantom, q, qd, u), fast.forward_dynamics(phantom, q, qd, u, form="engine")) <= REL
    )


def test_first_use_inside_a_users_jit():
    """The plan and the coefficients are concrete work: built on first use even when that use
    is being traced by the caller's jit (caches emptied to make this the first use)."""
    s = systems.load("phantom")
    from dynamo import _forms

    for cache in (_forms.trig_plan, _forms._concrete_coefficients, _forms._lagrangian_choice):
        cache.cache_clear()
    s = dynamo.System(s.lagrangian, q_names=s.q_names, params=s.params, name="phantom_copy")  # no compiled programs yet
    rng = np.random.default_rng(10)
    q, qd, u = (jnp.asarray(rng.uniform(-2, 2, (B, 3))) for _ in range(3))
    got = jax.jit(lambda a, b, c: fast.forward_dynamics(s, a, b, c, form="trigonometric"))(q, qd, u)
    assert _rel(got, fast.forward_dynamics(s, q, qd, u, form="engine")) <= REL


def test_rollout_loop_state_holds_no_hoisted_coefficients():
    """XLA's loop-invariant code motion must not lift the coefficients' scalars (coef[t],
    factor · coef[t]) out of an RK4 rollout's loops into their carried state: for the C-arm
    that was ~650 scalars, a 3-4x slower compile and a 2x slower rollout (trigpoly._tie
    prevents it). Without the barrier this program's loops carry 7 scalars each."""
    import re

    s = systems.load("phantom")
    run = fast.rollout_function(s, steps=5, form="trigonometric")
    p = {k: jnp.asarray(v, jnp.float64) for k, v in s.params.items()}
    text = jax.jit(run).lower(p, jnp.zeros((4, 2 * s.n_dof)), jnp.asarray(1e-3)).compile().as_text()
    states = [line.split(" = ", 1)[1].split(" while(")[0] for line in text.splitlines() if " while(" in line]
    assert states, "no while loop in the compiled rollout"
    for state in states:
        scalars = re.findall(r"f64\[1?\]", state)  # t, dt: at most these two are scalars
        assert len(scalars) <= 2, f"{len(scalars)} scalars in a loop state: {state[:200]}"
