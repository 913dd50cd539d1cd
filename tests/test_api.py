"""The public API: one compiled program per call, batches of any leading shape, caches that
let go of a user's system, one-line errors, ``__all__`` = what each public module exports,
and no module reaching into another's underscore names.

Oracles: the uncompiled engine (:mod:`dynamo._core.engine`, run eagerly op by op) and JAX's
own compile events; nothing here is compared with a stored output.
"""

from __future__ import annotations

import ast
import gc
import importlib
import pathlib
import subprocess
import weakref

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dynamo
from dynamo import errors, forms, systems
from dynamo._core import engine

ROOT = pathlib.Path(__file__).resolve().parents[1]
PUBLIC_MODULES = (
    "dynamo",
    "dynamo.fast",
    "dynamo.forms",
    "dynamo.identify",
    "dynamo.tune",
    "dynamo.kinematics",
    "dynamo.sharding",
    "dynamo.errors",
    "dynamo.systems",
)


def _cart_pole(q, qd, p):
    x, th = q
    xd, thd = qd
    T = (
        0.5 * (p["mc"] + p["mp"]) * xd**2
        + p["mp"] * p["l"] * xd * thd * jnp.cos(th)
        + 0.5 * p["mp"] * p["l"] ** 2 * thd**2
    )
    return T + p["mp"] * 9.81 * p["l"] * jnp.cos(th)


CART = {"mc": 1.0, "mp": 0.3, "l": 0.7}

_LINK = (
    '<link name="{0}"><inertial><origin xyz="0.1 0 0"/><mass value="{1}"/>'
    '<inertia ixx="0.01" iyy="0.02" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial></link>'
)
_TWO_LINK_URDF = (
    '<robot name="two_link"><link name="base"/>'
    + _LINK.format("a", 1.0)
    + _LINK.format("b", 0.5)
    + '<joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>'
    '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
    '<joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.3 0 0"/>'
    '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>'
)


class _Compiles:
    """Counts XLA backend compilations while active (JAX's monitoring events)."""

    count = 0
    active = False

    def __init__(self):
        jax.monitoring.register_event_duration_secs_listener(self._listen)

    def _listen(self, event, duration, **kw):
        if self.active and event == "/jax/core/compile/backend_compile_duration":
            self.count += 1

    def __enter__(self):
        self.count, self.active = 0, True
        return self

    def __exit__(self, *exc):
        self.active = False


@pytest.fixture(scope="module")
def compiles():
    return _Compiles()


@pytest.fixture(scope="module")
def cart():
    return dynamo.System(_cart_pole, q_names=("x", "theta"), params=CART, name="cart_pole")


def _rng_states(n, shape, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, shape + (n,)) for _ in range(3)]


def test_user_system_construction_and_checks(cart):
    assert cart.name == "cart_pole" and cart.n_dof == 2 and cart.q_names == ("x", "theta")
    legacy = dynamo.System("cart_pole", ("x", "theta"), _cart_pole, CART)  # the older positional order
    assert legacy.q_names == cart.q_names and dict(legacy.params) == CART
    with pytest.raises(errors.InputError, match=r"fails on q, qd of shape \(1,\).*not enough values to unpack"):
        dynamo.System(_cart_pole, q_names=("x",), params=CART)  # one name for a 2-DOF L
    indexed = lambda q, qd, p: 0.5 * qd[0] ** 2 + 0.5 * qd[1] ** 2 - q[1] ** 2  # noqa: E731
    with pytest.raises(errors.InputError, match=r"indexes past the state on q, qd of shape \(1,\)"):
        dynamo.System(indexed, q_names=("x",))  # JAX would clamp q[1] to q[0]
    with pytest.raises(errors.InputError, match=r"fails on q, qd of shape \(3,\)"):
        dynamo.System(_cart_pole, q_names=("x", "theta", "y"), params=CART)
    with pytest.raises(errors.InputError, match="reads parameter 'l', which params lacks"):
        dynamo.System(_cart_pole, q_names=("x", "theta"), params={"mc": 1.0, "mp": 0.3})
    with pytest.raises(errors.InputError, match="must return a scalar"):
        dynamo.System(lambda q, qd, p: qd, q_names=("a", "b"))
    with pytest.raises(errors.InputError, match="q_names must be a non-empty sequence"):
        dynamo.System(_cart_pole, q_names="xy", params=CART)
    with pytest.raises(errors.InputError, match="needs q_names"):
        dynamo.System(_cart_pole, params=CART)


def test_system_methods_equal_the_eager_engine_and_take_any_batch(cart):
    """Every method at one state, (B, n) and (2, 3, n) equals the eager engine to 1e-15
    (form 'engine'); the default form (here the trigonometric plan) to 1e-12."""
    L, p = cart.lagrangian, dict(cart.params)
    for shape in ((), (5,), (2, 3)):
        q, qd, u = _rng_states(2, shape)
        flat = [x.reshape(-1, 2) for x in (q, qd, u)]
        eager = {
            "mass_matrix": jax.vmap(lambda a, b: engine.mass_matrix(L, a, b, p))(*flat[:2]),
            "bias": jax.vmap(lambda a, b: engine.bias(L, a, b, p))(*flat[:2]),
            "gravity": jax.vmap(lambda a: engine.gravity(L, a, p))(flat[0]),
            "coriolis_matrix": jax.vmap(lambda a, b: engine.coriolis_matrix(L, a, b, p))(*flat[:2]),
            "forward_dynamics": jax.vmap(lambda a, b, c: engine.forward_dynamics(L, a, b, c, p))(*flat),
            "inverse_dynamics": jax.vmap(lambda a, b, c: engine.inverse_dynamics(L, a, b, c, p))(*flat),
            "energy": jax.vmap(lambda a, b: engine.energy(L, a, b, p))(*flat[:2]),
        }
        args = {
            "mass_matrix": (q,),
            "bias": (q, qd),
            "gravity": (q,),
            "coriolis_matrix": (q, qd),
            "forward_dynamics": (q, qd, u),
            "inverse_dynamics": (q, qd, u),
            "energy": (q, qd),
        }
        for name, ref in eager.items():
            ref = np.asarray(ref).reshape(shape + ref.shape[1:])
            kw = {} if name == "energy" else {"form": "engine"}
            got = np.asarray(getattr(cart, name)(*args[name], **kw))
            assert got.shape == ref.shape, (name, shape)
            np.testing.assert_allclose(got, ref, rtol=1e-15, atol=1e-15, err_msg=f"{name} {shape}")
            if kw:
                np.testing.assert_allclose(
                    np.asarray(getattr(cart, name)(*args[name])),
                    ref,
                    rtol=1e-12,
                    atol=1e-12,
                    err_msg=f"{name} {shape} auto",
                )


def test_repeat_calls_and_new_parameters_compile_nothing(cart, compiles):
    q, qd, u = _rng_states(2, (4,), seed=1)
    # Warm up at parameters no process has seen: the trigonometric coefficients at CART may
    # come from the shared plan cache (DYNAMO_PLAN_CACHE), and then this process has not yet
    # compiled the program that computes them at new parameters.
    unseen = dict(CART, mp=float(np.random.default_rng().uniform(0.6, 0.9)))
    cart.forward_dynamics(q, qd, u, params=unseen)
    cart.mass_matrix(q[0])
    dynamo.mass_matrix(_cart_pole, q[0], qd[0], CART)
    with compiles:
        for k in range(3):
            p = dict(CART, mp=0.3 + 0.1 * k)
            cart.forward_dynamics(q + k, qd, u, params=p)
            cart.mass_matrix(q[0] * k)
            dynamo.mass_matrix(_cart_pole, q[0] * k, qd[0], p)
    assert compiles.count == 0


def test_published_system_methods_compile_once():
    phantom = systems.load("phantom")
    q = np.array([0.1, 0.2, 0.3])
    phantom.bias(q, q)
    c = _Compiles()
    with c:
        for k in range(3):
            phantom.bias(q * k, q)
    assert c.count == 0


def test_packed_data_gives_what_the_form_data_gives(cart):
    """The methods pass a form's data as one packed vector: the same numbers as the program
    taking the FormData, at the published and at given parameters, and the same gradient in
    the parameters through the packing."""
    dyn = dynamo.compiled(cart, "auto")
    q, qd, _ = (x[0] for x in _rng_states(2, (1,), seed=3))
    p = dict(CART, mp=0.45)
    for params in (None, p):
        packed = dyn.packed_program("bias")(dyn.pack(params), q, qd)
        plain = dyn.program("bias")(dyn.prepare(params), q, qd)
        np.testing.assert_array_equal(np.asarray(packed), np.asarray(plain))
        np.testing.assert_array_equal(np.asarray(cart.bias(q, qd, params)), np.asarray(plain))
    grad_packed = jax.grad(lambda pp: cart.bias(q, qd, pp).sum())(p)
    grad_plain = jax.grad(lambda pp: dyn.program("bias")(dyn.prepare(pp), q, qd).sum())(p)
    for k in CART:
        np.testing.assert_allclose(grad_packed[k], grad_plain[k], rtol=1e-15, atol=1e-15, err_msg=k)


def test_transformations_of_the_public_functions(cart):
    q, qd, u = (x[0] for x in _rng_states(2, (1,), seed=2))
    p = dict(CART)
    # jit and vmap of a System method and of an engine function
    np.testing.assert_allclose(jax.jit(cart.forward_dynamics)(q, qd, u), cart.forward_dynamics(q, qd, u), rtol=1e-14)
    Q = np.stack([q, qd, u])
    np.testing.assert_allclose(
        jax.vmap(lambda a: cart.bias(a, qd))(Q), cart.bias(Q, np.broadcast_to(qd, Q.shape)), rtol=1e-14
    )
    np.testing.assert_allclose(
        jax.vmap(lambda a: dynamo.bias(_cart_pole, a, qd, p))(Q),
        cart.bias(Q, np.broadcast_to(qd, Q.shape), form="engine"),
        rtol=1e-14,
    )
    # grad with respect to parameters and states, against central differences
    f = lambda l: jnp.sum(cart.forward_dynamics(q, qd, u, params=dict(p, l=l)) ** 2)  # noqa: E731
    h = 1e-6
    np.testing.assert_allclose(jax.grad(f)(0.7), (f(0.7 + h) - f(0.7 - h)) / (2 * h), rtol=1e-6)
    g = lambda a: dynamo.energy(_cart_pole, a, qd, p)  # noqa: E731
    e = np.eye(2)
    fd = np.array([(g(q + h * e[i]) - g(q - h * e[i])) / (2 * h) for i in range(2)])
    np.testing.assert_allclose(jax.grad(g)(jnp.asarray(q)), fd, rtol=1e-6)
    # jvp of M along a direction: dM = Σ_k ∂M/∂q_k v_k, against the engine's Ṁ
    _, dM = jax.jvp(lambda a: cart.mass_matrix(a, form="engine"), (jnp.asarray(q),), (jnp.asarray(qd),))
    np.testing.assert_allclose(
        dM, engine.mass_matrix_dot(_cart_pole, jnp.asarray(q), jnp.asarray(qd), p), rtol=1e-13, atol=1e-15
    )


def test_caches_let_go_of_a_users_system():
    """The compiled programs and the forms' data are held per system in weak-keyed caches:
    a user's system and its Lagrangian are freed with the user's last reference (the
    trigonometric plan's grid sampler is a bounded LRU of 32 Lagrangians, so the auto-form
    call below frees the system, the engine-form calls the Lagrangian too)."""

    def make():
        def L(q, qd, p):
            return 0.5 * p["m"] * qd @ qd - p["k"] * 0.5 * q @ q

        return dynamo.System(L, q_names=("a", "b"), params={"m": 2.0, "k": 3.0}), L

    q = np.array([0.1, 0.2])
    s, L = make()
    s.forward_dynamics(q, q, q)  # auto: the trigonometric plan
    traj = dynamo.simulate(s, q, q, dt=1e-3, steps=4)  # the rollout programs
    dynamo.simulate(s, np.stack([q, q]), np.stack([q, q]), dt=1e-3, steps=4, form="engine")
    dynamo.energy_drift(s, traj)
    refs = [weakref.ref(s), weakref.ref(L)]
    del s, L, traj
    gc.collect()
    assert all(r() is None for r in refs)
    s, L = make()
    s.forward_dynamics(q, q, q, form="linearized")
    s.mass_matrix(q, form="engine")
    dynamo.bias(L, q, q, dict(s.params))
    refs = [weakref.ref(s), weakref.ref(L)]
    del s, L
    gc.collect()
    assert all(r() is None for r in refs)
    # a robot read from a file: the identification regressor's programs too
    robot = systems.from_urdf(_TWO_LINK_URDF)
    qs = np.array([[0.1, 0.2], [0.3, -0.4]])
    dynamo.identify.stacked_regressor(robot, qs, qs, qs)
    dynamo.simulate(robot, qs[0], qs[1], dt=1e-3, steps=4)
    ref = weakref.ref(robot)
    del robot
    gc.collect()
    assert ref() is None


def test_engine_functions_give_one_line_errors():
    q = np.array([0.1, 0.2])
    with pytest.raises(errors.InputError, match=r"L fails on q of shape \(3,\): ValueError: too many values"):
        dynamo.mass_matrix(_cart_pole, np.zeros(3), np.zeros(3), CART)
    with pytest.raises(errors.InputError, match="L reads parameter 'mp', which params lacks"):
        dynamo.bias(_cart_pole, q, q, {"mc": 1.0, "l": 0.7})
    with pytest.raises(errors.InputError, match="qd contains a non-finite value"):
        dynamo.coriolis_matrix(_cart_pole, q, [np.nan, 0.0], CART)
    with pytest.raises(errors.InputError, match=r"M\(q\) is singular"):
        dynamo.forward_dynamics(_cart_pole, q, q, q, {"mc": 0.0, "mp": 0.0, "l": 0.7})
    with pytest.raises(errors.InputError, match=r"must have shape \(n,\) for one state"):
        dynamo.gravity(_cart_pole, np.zeros((4, 2)), CART)
    with pytest.raises(errors.InputError, match="must have the same shape"):
        dynamo.energy(_cart_pole, q, np.zeros(3), CART)
    with pytest.raises(errors.InputError, match="L must be a function"):
        dynamo.mass_matrix("L", q, q, CART)


def test_system_methods_give_one_line_errors(cart):
    with pytest.raises(errors.InputError, match=r"q must have shape \(2,\) or \(\.\.\., 2\)"):
        cart.mass_matrix(np.zeros(3))
    with pytest.raises(errors.InputError, match="same batch shape"):
        cart.bias(np.zeros((4, 2)), np.zeros((3, 2)))
    with pytest.raises(errors.ParameterError, match="miss key"):
        cart.gravity(np.zeros(2), params={"mc": 1.0})
    with pytest.raises(errors.InputError, match="form must be one of"):
        cart.mass_matrix(np.zeros(2), form="hessian")
    with pytest.raises(errors.InputError, match="needs a rigid-body tree"):
        cart.forward_dynamics(np.zeros(2), np.zeros(2), np.zeros(2), form="aba")
    with pytest.raises(errors.InputError, match="simulate needs a dynamo.System"):
        dynamo.simulate(_cart_pole, np.zeros(2), np.zeros(2), dt=1e-3, steps=2)


def test_float32_input_of_float64_values_warns_once_per_call_site(cart):
    if jax.config.jax_enable_x64:
        with jax.enable_x64(False):
            with pytest.warns(UserWarning, match="computed in float32"):
                out = cart.mass_matrix(np.array([0.1, 0.2]), form="engine")
        assert out.dtype == jnp.float32


def test_forms_are_objects_and_auto_says_why(cart):
    form, why = forms.auto(cart, explain=True)
    assert form == forms.Trigonometric() and "trigonometric polynomials" in why
    assert forms.get("trigonometric_compact") == forms.Trigonometric(compact=True)
    assert {forms.get(n) for n in forms.FORM_NAMES if n != "auto"} == {
        forms.Engine(),
        forms.Linearized(),
        forms.Jacobian(),
        forms.ArticulatedBody(),
        forms.Trigonometric(),
        forms.Trigonometric(compact=True),
    }
    # a Form object is accepted wherever a name is, and gives the same values
    q, qd, u = (x[0] for x in _rng_states(2, (1,), seed=4))
    np.testing.assert_allclose(
        cart.forward_dynamics(q, qd, u, form=forms.Linearized()),
        cart.forward_dynamics(q, qd, u, form="engine"),
        rtol=1e-12,
    )
    dyn = dynamo.compiled(cart, forms.Linearized())
    assert dyn is dynamo.compiled(cart, "linearized") and dyn.form == forms.Linearized()
    np.testing.assert_allclose(
        dyn.forward_dynamics(q, qd, u), cart.forward_dynamics(q, qd, u, form="engine"), rtol=1e-12
    )


def _bound_names(path: pathlib.Path):
    """Public names a module binds at top level (imports, defs, classes, assignments)."""
    tree = ast.parse(path.read_text())
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            for a in node.names:
                if a.name == "*":
                    continue
                names.add((a.asname or a.name).split(".")[0])
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return {n for n in names if not n.startswith("_") and n != "annotations"}


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_all_equals_what_each_public_module_exports(name):
    module = importlib.import_module(name)
    path = pathlib.Path(module.__file__)
    declared = set(module.__all__)
    missing = sorted(n for n in declared if not hasattr(module, n))
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"
    if name in ("dynamo", "dynamo.fast", "dynamo.forms"):
        # a re-exporting module: everything it binds is public API, and only that
        bound = _bound_names(path) - {"importlib", "Dict", "Tuple", "Optional", "Any"}
        assert bound == declared, (
            f"{name}: bound but not in __all__: {sorted(bound - declared)}; "
            f"in __all__ but not bound: {sorted(declared - bound)}"
        )


def test_no_module_imports_another_modules_private_names():
    """``from x import _name`` only for private *modules* (dynamo._fast, …), never for a
    private name inside another module; attribute access ``module._name`` is ruff's SLF001."""
    bad = []
    for path in sorted((ROOT / "dynamo").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dynamo"):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        try:
                            is_module = importlib.util.find_spec(f"{node.module}.{a.name}") is not None
                        except ModuleNotFoundError:  # node.module is a module, not a package
                            is_module = False
                        if not is_module:
                            bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: from {node.module} import {a.name}")
    assert not bad, "\n".join(bad)


def test_import_dynamo_pulls_no_optional_package():
    """``import dynamo`` needs jax, numpy and optax only: MuJoCo, MJX, matplotlib, tqdm,
    Pinocchio and the benchmark harness load where they are used."""
    import sys

    code = (
        "import sys, dynamo; print(' '.join(m for m in ('mujoco', 'matplotlib', 'tqdm', 'pinocchio', "
        "'dynamo._bench', 'dynamo.experiments', 'dynamo.verification') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_one_rollout_in_either_layout(cart):
    """simulate is the one rollout: batch_last ``(n, B)`` stacks, unrolled stages and a
    policy give the batch_first result (the oracle: simulate of each state alone, vmapped);
    fast.rollout is its passive alias with the final state."""
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-0.5, 0.5, (2, 4, 2))
    policy = lambda t, x, k: -k * x[:2]  # noqa: E731
    kw = dict(dt=1e-3, steps=12, save_every=4, policy=policy, policy_params=3.0)
    ref = jax.vmap(lambda a, b: dynamo.simulate(cart, a, b, **kw))(q, qd)
    first = dynamo.simulate(cart, q, qd, **kw)
    last = dynamo.simulate(cart, q.T, qd.T, layout="batch_last", unroll_stages=True, **kw)
    assert first.q.shape == (4, 4, 2) and last.q.shape == (4, 2, 4) and last.u.shape == (4, 2, 4)
    for a, b in (
        (first.q, ref.q),
        (first.u, ref.u),
        (jnp.transpose(last.q, (2, 0, 1)), ref.q),
        (jnp.transpose(last.qd, (2, 0, 1)), ref.qd),
        (jnp.transpose(last.u, (2, 0, 1)), ref.u),
    ):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
    qT, qdT = dynamo.fast.rollout(cart, q.T, qd.T, dt=1e-3, steps=12, layout="batch_last")
    passive = dynamo.simulate(cart, q, qd, dt=1e-3, steps=12)
    np.testing.assert_allclose(qT.T, passive.q[:, -1], rtol=1e-13, atol=1e-15)
    with pytest.raises(errors.InputError, match=r"q0 must have shape \(2,\) or \(2, B\) \(batch_last\)"):
        dynamo.simulate(cart, q, qd, dt=1e-3, steps=2, layout="batch_last")
    with pytest.raises(errors.InputError, match="layout must be one of"):
        dynamo.simulate(cart, q, qd, dt=1e-3, steps=2, layout="soa")


def test_identification_says_what_it_needs():
    with pytest.raises(errors.InputError, match="identification needs a dynamo.System, got function"):
        dynamo.identify.true_pi(_cart_pole)


def test_a_system_read_from_a_chain_runs_the_rigid_body_forms():
    from dynamo.systems import serial_arm

    arm = serial_arm.generate(2, seed=0)
    s = arm.system
    assert s.chain is arm
    assert (
        forms.auto(s) == forms.ArticulatedBody()
        and forms.auto(s, forward_dynamics_only=True) == forms.ArticulatedBody()
    )
    q, qd, u = _rng_states(2, (3,), seed=6)
    np.testing.assert_allclose(
        s.forward_dynamics(q, qd, u), s.forward_dynamics(q, qd, u, form="engine"), rtol=1e-11, atol=1e-11
    )
    np.testing.assert_allclose(s.mass_matrix(q), s.mass_matrix(q, form="engine"), rtol=1e-12, atol=1e-14)


def test_a_kept_plan_and_coefficients_are_loaded_without_sampling(tmp_path, monkeypatch):
    """With DYNAMO_PLAN_CACHE set, a new process (here: a new System of the same L, the
    forms' caches emptied) loads the plan and the published coefficients from their files:
    neither the grid sampler nor the coefficient fit runs again; the values are equal."""
    from dynamo import _forms
    from dynamo._core import trigpoly

    monkeypatch.setenv("DYNAMO_PLAN_CACHE", str(tmp_path))
    q, qd, u = (x[0] for x in _rng_states(2, (1,), seed=8))
    first = dynamo.System(_cart_pole, q_names=("x", "theta"), params=CART, name="cart_a")
    ref = first.forward_dynamics(q, qd, u, form="trigonometric")
    assert len(list(tmp_path.glob("*.json"))) == 1 and len(list(tmp_path.glob("*.npy"))) == 1

    def refuse(*args, **kw):
        raise AssertionError("recomputed although kept")

    monkeypatch.setattr(trigpoly, "_find_plan", refuse)
    monkeypatch.setattr(trigpoly, "coefficients", refuse)
    for cache in (_forms.trig_plan, _forms._concrete_coefficients, _forms._lagrangian_choice):
        cache.cache_clear()
    second = dynamo.System(_cart_pole, q_names=("x", "theta"), params=CART, name="cart_b")
    assert forms.auto(second) == forms.Trigonometric()
    np.testing.assert_array_equal(second.forward_dynamics(q, qd, u, form="trigonometric"), ref)
