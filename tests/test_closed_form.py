"""dynamo.closed_form / dynamo closed-form: the exact M, C, G and bias as SymPy, C99 and LaTeX.

Oracles: the engine (autodiff of the Lagrangian, :mod:`dynamo._core.engine`) at random
states; an independent derivation with ``sympy.physics.mechanics`` (a two-link planar arm);
the PHANToM's corrected printed entries (docs/errata.md PH-1, PH-3), written here from the
paper's symbols; SymPy's own differentiation of the generated M; the C compiler and
pdflatex (where installed) on the generated files.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp
from sympy.parsing.latex import parse_latex

import dynamo
from dynamo import cli, errors, systems
from dynamo._core import engine

RTOL = 1e-12

RPR_URDF = """<robot name="rpr_arm">
  <link name="base"/>
  <link name="link1"><inertial><origin xyz="0.2 0.0 0.01" rpy="0 0 0"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0.001" ixz="0.002" iyy="0.03" iyz="0.0005" izz="0.025"/></inertial></link>
  <link name="link2"><inertial><origin xyz="0.1 0.02 0.0" rpy="0.1 0.2 0.3"/><mass value="0.8"/>
    <inertia ixx="0.004" ixy="0.0" ixz="0.0" iyy="0.006" iyz="0.0" izz="0.005"/></inertial></link>
  <link name="link3"><inertial><origin xyz="0.05 0.01 0.02" rpy="0 0 0"/><mass value="0.4"/>
    <inertia ixx="0.001" ixy="0.0001" ixz="0.0" iyy="0.002" iyz="0.0" izz="0.0015"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" velocity="5"/></joint>
  <joint name="slide" type="prismatic"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.2" upper="0.2" effort="50" velocity="1"/></joint>
  <joint name="wrist" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.2 0 0" rpy="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/>
    <dynamics damping="0.1" friction="0.05"/></joint>
</robot>
"""

# A two-link planar arm in a vertical plane (y up): masses and centroidal inertias are the
# identification parameters, the geometry is fixed.
ARM_GEOMETRY = {"l1": 0.5, "c1": 0.25, "c2": 0.3, "g": 9.81}
ARM = dict(ARM_GEOMETRY, m1=1.3, m2=0.7, I1=0.05, I2=0.02)


def _arm_lagrangian(q, qd, p):
    t1, t12 = q[0], q[0] + q[1]
    w1, w12 = qd[0], qd[0] + qd[1]
    x1 = p["c1"] * jnp.stack([jnp.cos(t1), jnp.sin(t1)])
    v1 = p["c1"] * w1 * jnp.stack([-jnp.sin(t1), jnp.cos(t1)])
    x2 = p["l1"] * jnp.stack([jnp.cos(t1), jnp.sin(t1)]) + p["c2"] * jnp.stack([jnp.cos(t12), jnp.sin(t12)])
    v2 = p["l1"] * w1 * jnp.stack([-jnp.sin(t1), jnp.cos(t1)]) + p["c2"] * w12 * jnp.stack(
        [-jnp.sin(t12), jnp.cos(t12)]
    )
    T = 0.5 * p["m1"] * v1 @ v1 + 0.5 * p["I1"] * w1**2 + 0.5 * p["m2"] * v2 @ v2 + 0.5 * p["I2"] * w12**2
    return T - p["g"] * (p["m1"] * x1[1] + p["m2"] * x2[1])


@pytest.fixture(scope="module")
def arm():
    return dynamo.System(
        _arm_lagrangian,
        q_names=("theta1", "theta2"),
        params=ARM,
        name="planar2",
        identification=systems.IdentificationSpec.from_names(("m1", "m2", "I1", "I2")),
    )


@pytest.fixture(scope="module")
def phantom():
    return systems.load("phantom")


@pytest.fixture(scope="module")
def rpr():
    return systems.from_urdf(RPR_URDF)


@pytest.fixture(scope="module")
def forms_of(phantom, rpr, arm):
    """Closed forms, built once: (system key, mode) -> ClosedForm."""
    out = {}
    for key, s in (("phantom", phantom), ("rpr", rpr), ("arm", arm)):
        for mode in (False, "params", "base"):
            if key == "rpr" and mode == "params":
                continue
            out[key, mode] = dynamo.closed_form(s, symbolic=mode)
    return out


def _states(system, count, seed):
    rng = np.random.default_rng(seed)
    n = system.n_dof
    q = rng.uniform(-np.pi, np.pi, (count, n))
    if system.chain is not None:  # a prismatic coordinate: within its range
        prismatic = [i for i, nm in enumerate(system.q_names) if nm == "slide"]
        q[:, prismatic] = rng.uniform(-0.2, 0.2, (count, len(prismatic)))
    return q, rng.uniform(-2, 2, (count, n))


def _engine(system, q, qd, christoffel=True):
    """The engine's M, C (or None), G and bias at the states, in one compiled program."""
    L, p = system.lagrangian, dict(system.params)

    def one(a, b):
        C = engine.coriolis_matrix(L, a, b, p) if christoffel else jnp.zeros((a.shape[0],) * 2)
        return engine.mass_matrix(L, a, b, p), C, engine.gravity(L, a, p), engine.bias(L, a, b, p)

    M, C, G, b = (np.asarray(x) for x in jax.jit(jax.vmap(one))(jnp.asarray(q), jnp.asarray(qd)))
    return M, (C if christoffel else None), G, b


@pytest.fixture(scope="module")
def refs(phantom, rpr, arm):
    """Per system: random states and the engine's values there (the PHANToM's C, a third
    derivative of its Lagrangian, is checked through SymPy's derivative of M instead: it
    costs the most to compile)."""
    out = {}
    for key, system in (("phantom", phantom), ("rpr", rpr), ("arm", arm)):
        q, qd = _states(system, 8, seed=1)
        out[key] = (system, q, qd) + _engine(system, q, qd, christoffel=key != "phantom")
    return out


def _rel(got, ref):
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    return np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-300)


def _lambdified(cf, exprs):
    args = list(cf.q) + list(cf.qd) + list(cf.values)
    fns = [sp.lambdify(args, e, "numpy") for e in exprs]
    vals = list(cf.values.values())
    return lambda q, qd: [np.asarray(f(*q, *qd, *vals), float) for f in fns]


@pytest.mark.parametrize(
    "key,mode",
    [
        ("phantom", False),
        ("phantom", "params"),
        ("phantom", "base"),
        ("rpr", False),
        ("rpr", "base"),
        ("arm", "params"),
    ],
)
def test_sympy_expressions_equal_the_engine(forms_of, refs, key, mode):
    system, q, qd, M, C, G, b = refs[key]
    cf = forms_of[key, mode]
    fn = _lambdified(cf, [cf.mass_matrix, cf.coriolis_matrix, cf.gravity, cf.bias])
    for s in range(len(q)):
        gM, gC, gG, gb = fn(q[s], qd[s])
        assert _rel(gM, M[s]) < RTOL and _rel(gG.ravel(), G[s]) < RTOL and _rel(gb.ravel(), b[s]) < RTOL
        if C is not None:
            assert _rel(gC, C[s]) < RTOL


def test_structure_and_term_counts(forms_of):
    ph = forms_of["phantom", False]
    assert ph.n_plan_terms == 10 and ph.periodic == (True, True, True)
    assert ph.n_terms == {"mass_matrix": 8, "coriolis_matrix": 20, "gravity": 2, "potential": 2}
    rpr = forms_of["rpr", False]
    assert rpr.periodic == (True, False, True)  # the slide is a polynomial coordinate
    slide = rpr.q[1]
    assert sp.degree(sp.expand(rpr.mass_matrix[0, 0]), slide) == 2 and rpr.mass_matrix[1, 1].free_symbols == set()
    # symbolic modes: exactly the parameters that enter (damping and friction do not)
    assert set(forms_of["phantom", "params"].parameter_names) == set(systems.load("phantom").identification.names)
    base = forms_of["rpr", "base"]
    assert not any("damping" in v or "friction" in v for v in base.base_parameters.values())
    assert len(base.base_expressions) == len(base.parameter_names)


def test_christoffel_is_sympys_derivative_of_m_and_g_of_v(forms_of):
    """C and G as SymPy's own differentiation of the generated M and V gives them."""
    cf = forms_of["phantom", "params"]
    M, q, qd, n = cf.mass_matrix, cf.q, cf.qd, cf.n
    C = sp.Matrix(
        n,
        n,
        lambda i, j: sum(
            sp.Rational(1, 2) * (sp.diff(M[i, j], q[k]) + sp.diff(M[i, k], q[j]) - sp.diff(M[j, k], q[i])) * qd[k]
            for k in range(n)
        ),
    )
    G = sp.Matrix([sp.diff(cf.potential, x) for x in q])
    fn = _lambdified(cf, [C, G, cf.coriolis_matrix, cf.gravity])
    q0, qd0 = _states(systems.load("phantom"), 3, seed=2)
    for a, b in zip(q0, qd0):
        C1, G1, C2, G2 = fn(a, b)
        assert _rel(C2, C1) < 1e-13 and _rel(G2, G1) < 1e-13
        Mdot = sum(
            np.asarray(sp.lambdify(list(cf.q) + list(cf.values), sp.diff(M, x))(*a, *cf.values.values()), float) * bk
            for x, bk in zip(q, b)
        )
        N = Mdot - 2 * C2
        assert np.abs(N + N.T).max() < 1e-15 * max(np.abs(Mdot).max(), 1e-300) * 10  # Ṁ − 2C skew


def test_phantom_errata_entries_in_the_paper_symbols(forms_of):
    """PH-1 (C32's sign) and PH-3 (M11's prefactor 1/8) as the corrected printed entries,
    written from the paper's symbols, equal the generated ones."""
    cf = forms_of["phantom", "params"]
    t1, t2, t3 = cf.q
    _, d2, _ = cf.qd
    S = {k: sp.Symbol(k) for k in ("ma", "mc", "Iayy", "Iazz", "Idfyy", "Idfzz")}
    g = {k: sp.nsimplify(v) for k, v in cf.fixed_parameters.items()}
    P = g["l2"] * S["ma"] + g["l3"] * S["mc"]
    c32 = -sp.Rational(1, 2) * g["l1"] * P * sp.cos(t2 - t3) * d2
    assert sp.expand(sp.nsimplify(cf.coriolis_matrix[2, 1], rational=True) - c32) == 0
    m11 = sp.expand(sp.nsimplify(cf.mass_matrix[0, 0], rational=True))
    prefactor = m11.coeff(sp.cos(2 * t3))
    printed = sp.Rational(1, 8) * (
        4 * S["Iayy"]
        - 4 * S["Iazz"]
        + 4 * S["Idfyy"]
        - 4 * S["Idfzz"]
        - g["l2"] ** 2 * S["ma"]
        - 4 * g["l3"] ** 2 * S["mc"]
    )
    assert sp.expand(prefactor - printed) == 0


def test_independent_derivation_with_sympy_mechanics(forms_of):
    """A two-link planar arm by sympy.physics.mechanics (Lagrange's method): its M and its
    forcing −(C q̇ + G) equal the generated ones exactly (rationals, after simplify)."""
    from sympy.physics import mechanics as me

    cf = forms_of["arm", "params"]
    q1, q2 = me.dynamicsymbols("q1 q2")
    u1, u2 = me.dynamicsymbols("q1 q2", 1)
    m1, m2, I1, I2 = sp.symbols("m1 m2 I1 I2")
    l1, c1, c2, g = (sp.nsimplify(ARM_GEOMETRY[k]) for k in ("l1", "c1", "c2", "g"))
    N = me.ReferenceFrame("N")
    A = N.orientnew("A", "Axis", [q1, N.z])
    B = A.orientnew("B", "Axis", [q2, A.z])
    O = me.Point("O")
    O.set_vel(N, 0)
    P1 = O.locatenew("P1", c1 * A.x)
    J = O.locatenew("J", l1 * A.x)
    P2 = J.locatenew("P2", c2 * B.x)
    P1.v2pt_theory(O, N, A)
    J.v2pt_theory(O, N, A)
    P2.v2pt_theory(J, N, B)
    link1 = me.RigidBody("link1", P1, A, m1, (me.inertia(A, 0, 0, I1), P1))
    link2 = me.RigidBody("link2", P2, B, m2, (me.inertia(B, 0, 0, I2), P2))
    link1.potential_energy = m1 * g * P1.pos_from(O).dot(N.y)
    link2.potential_energy = m2 * g * P2.pos_from(O).dot(N.y)
    lm = me.LagrangesMethod(me.Lagrangian(N, link1, link2), [q1, q2])
    lm.form_lagranges_equations()
    th1, th2 = cf.q
    w1, w2 = cf.qd
    to_state = {u1: w1, u2: w2}
    M_ref = lm.mass_matrix.subs(to_state).subs({q1: th1, q2: th2})
    f_ref = lm.forcing.subs(to_state).subs({q1: th1, q2: th2})
    for got, ref in ((cf.mass_matrix, M_ref), (-cf.bias, f_ref)):
        diff = sp.nsimplify(got, rational=True) - ref
        assert sp.simplify(sp.expand_trig(diff)) == sp.zeros(*diff.shape)


def test_sympy_code_rebuilds_the_same_expressions(forms_of, phantom):
    for mode in (False, "base"):
        cf = forms_of["phantom", mode]
        scope: dict = {}
        exec(compile(cf.sympy_code(), "<closed-form>", "exec"), scope)  # noqa: S102
        for name, mine in (("M", cf.mass_matrix), ("C", cf.coriolis_matrix), ("G", cf.gravity), ("bias", cf.bias)):
            assert sp.expand(scope[name] - mine) == sp.zeros(*mine.shape), name
        if mode == "base":
            assert set(scope["base_parameters"]) == set(cf.base_expressions)


def _compile_c(code: str, tmp_path, name: str):
    src = tmp_path / f"{name}.c"
    lib = tmp_path / f"lib{name}.so"
    src.write_text(code)
    cc = shutil.which("cc") or shutil.which("gcc")
    assert cc, "a C compiler (cc) is needed by these tests"
    out = subprocess.run(
        [
            cc,
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-pedantic",
            "-Werror",
            "-shared",
            "-fPIC",
            "-o",
            str(lib),
            str(src),
            "-lm",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    so = ctypes.CDLL(str(lib))
    ptr = ctypes.POINTER(ctypes.c_double)
    for fn, nargs in (("mass_matrix", 2), ("bias", 3), ("gravity", 2)):
        getattr(so, fn).argtypes = [ptr] * nargs
        getattr(so, fn).restype = None
    return so


def _call(fn, n, *inputs, size):
    arrays = [np.ascontiguousarray(x, dtype=np.float64) for x in inputs]
    out = np.zeros(size)
    ptr = ctypes.POINTER(ctypes.c_double)
    fn(*[a.ctypes.data_as(ptr) for a in arrays], out.ctypes.data_as(ptr))
    return out


@pytest.mark.parametrize("key", ["phantom", "rpr"])
def test_c_code_compiles_and_equals_the_engine(forms_of, refs, key, tmp_path):
    system, q, qd, M, _, G, b = refs[key]
    so = _compile_c(forms_of[key, False].c_code(), tmp_path, key)
    n = system.n_dof
    for s in range(len(q)):
        assert _rel(_call(so.mass_matrix, n, q[s], size=n * n).reshape(n, n), M[s]) < RTOL
        assert _rel(_call(so.bias, n, q[s], qd[s], size=n), b[s]) < RTOL
        assert _rel(_call(so.gravity, n, q[s], size=n), G[s]) < RTOL


def test_carm_c_code_compiles_and_equals_the_engine(tmp_path):
    """The C-arm (378 plan terms): its C file compiles and gives the engine's G and the
    System's M and bias (the trigonometric form, which evaluates the plan's products
    directly, not through the Fourier form or the generated code) at two states."""
    carm = systems.load("carm")
    cf = dynamo.closed_form(carm)
    assert cf.n_plan_terms == 378 and cf.periodic[1:] == (True,) * 5
    so = _compile_c(cf.c_code(), tmp_path, "carm")
    q, qd = _states(carm, 2, seed=4)
    G = np.asarray(jax.jit(jax.vmap(lambda a: engine.gravity(carm.lagrangian, a, dict(carm.params))))(q))
    M, b = np.asarray(carm.mass_matrix(q)), np.asarray(carm.bias(q, qd))
    for s in range(len(q)):
        assert _rel(_call(so.mass_matrix, 6, q[s], size=36).reshape(6, 6), M[s]) < RTOL
        assert _rel(_call(so.bias, 6, q[s], qd[s], size=6), b[s]) < RTOL
        assert _rel(_call(so.gravity, 6, q[s], size=6), G[s]) < RTOL


def _parsed_entries(cf, shorthand: bool):
    """Each LaTeX entry read back by SymPy's LaTeX parser: the shorthand expanded from the
    document's own legend, coordinates, velocities and parameters replaced by placeholders
    (the parser reads ``\\dot{\\theta}_{1}`` as a product)."""
    doc = cf.latex(shorthand=shorthand)
    legend = dict(re.findall(r"([CS]_\{[^}]*(?:\{[^}]*\}[^}]*)*\}) = (\\(?:cos|sin)\([^)]*\))", doc))
    symbols = cf.latex_symbols()
    tokens = sorted(symbols, key=len, reverse=True)
    out = {}
    for lhs, rhs in cf.latex_entries(shorthand=shorthand):
        assert f"{lhs} &= " in doc
        for short in sorted(legend, key=len, reverse=True):
            rhs = rhs.replace(short, legend[short])
        for i, tok in enumerate(tokens):
            rhs = rhs.replace(tok, f"Z_{{{i}}}")
        expr = parse_latex(rhs)
        out[lhs] = expr.subs({sp.Symbol(f"Z_{{{i}}}"): symbols[tok] for i, tok in enumerate(tokens)})
    return out


@pytest.mark.parametrize(
    "key,mode,shorthand",
    [("phantom", False, True), ("phantom", "params", False), ("rpr", False, True), ("rpr", "base", True)],
)
def test_latex_read_back_equals_the_engine(forms_of, refs, key, mode, shorthand):
    system, q, qd, Mr, Cr, Gr, _ = refs[key]
    cf = forms_of[key, mode]
    parsed = _parsed_entries(cf, shorthand)
    n = cf.n
    assert all(not (e.free_symbols - set(cf.q) - set(cf.qd) - set(cf.values)) for e in parsed.values())
    zero = sp.Integer(0)
    M = sp.Matrix(n, n, lambda i, j: parsed[f"M_{{{min(i, j) + 1}{max(i, j) + 1}}}"])
    C = sp.Matrix(n, n, lambda i, j: parsed.get(f"C_{{{i + 1}{j + 1}}}", zero))
    G = sp.Matrix([parsed[f"G_{{{i + 1}}}"] for i in range(n)])
    # C against the engine's where it is computed, else against the generated SymPy C
    fn = _lambdified(cf, [M, C, G, cf.coriolis_matrix])
    for s in range(len(q)):
        gM, gC, gG, sC = fn(q[s], qd[s])
        assert _rel(gM, Mr[s]) < RTOL and _rel(gG.ravel(), Gr[s]) < RTOL
        assert _rel(gC, Cr[s] if Cr is not None else sC) < RTOL


@pytest.mark.skipif(
    shutil.which("pdflatex") is None,
    reason="pdflatex is not installed (Debian: texlive-latex-base; .ci/run installs it where it runs as root)",
)
def test_standalone_latex_compiles(forms_of, tmp_path):
    for mode in (False, "base"):
        (tmp_path / "cf.tex").write_text(forms_of["phantom", mode].latex(standalone=True))
        out = subprocess.run(
            ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "cf.tex"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0 and (tmp_path / "cf.pdf").stat().st_size > 0, out.stdout[-2000:]


def test_not_applicable_is_one_line_with_the_reason(capsys):
    with pytest.raises(errors.InputError) as err:
        dynamo.closed_form("continuum")
    msg = str(err.value)
    assert "\n" not in msg and "no closed form for 'continuum'" in msg and "relative error" in msg
    assert cli.main(["closed-form", "continuum", "--c"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynamo closed-form: error: no closed form for 'continuum'")


def test_symbolic_needs_identification_parameters():
    plain = dynamo.System(_arm_lagrangian, q_names=("a", "b"), params=ARM, name="plain")
    with pytest.raises(errors.InputError, match="identification parameters"):
        dynamo.closed_form(plain, symbolic="params")
    with pytest.raises(errors.InputError, match="symbolic must be"):
        dynamo.closed_form(plain, symbolic="yes")


def test_cli_outputs_and_atomic_file(tmp_path, capsys, rpr, forms_of):
    urdf = tmp_path / "rpr.urdf"
    urdf.write_text(RPR_URDF)
    out = tmp_path / "rpr.c"
    assert cli.main(["closed-form", str(urdf), "--c", "-o", str(out)]) == 0
    assert out.read_text() == forms_of["rpr", False].c_code()
    assert "closed form of rpr_arm" in capsys.readouterr().err
    assert cli.main(["closed-form", "phantom", "--sympy"]) == 0
    assert capsys.readouterr().out == forms_of["phantom", False].sympy_code()
    assert cli.main(["closed-form", "phantom", "--latex", "--symbolic", "base", "--standalone"]) == 0
    assert capsys.readouterr().out == forms_of["phantom", "base"].latex(standalone=True)
    missing = tmp_path / "no" / "such" / "folder" / "x.tex"
    assert cli.main(["closed-form", "phantom", "-o", str(missing)]) == 2
    assert "does not exist" in capsys.readouterr().err and not missing.parent.exists()
    assert cli.main(["closed-form", "phantom", "--c", "--symbolic", "params"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rpr.c", "rpr.urdf"]  # no temporary left


def test_a_float32_process_without_sympy_imported_gets_the_same_c_file(forms_of):
    """``import dynamo`` imports no SymPy, and the C file needs none; a process with JAX's
    float32 default gets the float64 closed form (closed_form enables x64 for the call)."""
    code = (
        "import sys, jax, dynamo; assert 'sympy' not in sys.modules and not jax.config.jax_enable_x64; "
        "sys.stdout.write(dynamo.closed_form('phantom').c_code()); assert 'sympy' not in sys.modules"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout == forms_of["phantom", False].c_code()
