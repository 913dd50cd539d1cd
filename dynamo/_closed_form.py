"""Exact closed forms of M, C and G (public as :func:`dynamo.closed_form`): the appendix of
a paper, generated from the trigonometric plan, as SymPy expressions, LaTeX and C99.

The trigonometric plan (:mod:`dynamo._core.trigpoly`, :func:`dynamo.forms.trig_plan`) is the
exact structure of a natural Lagrangian's M(q) and V(q): each entry is a sum of products of
``1, cos q_i, sin q_i, cos 2q_i, sin 2q_i`` over the angles (``1, x, x²`` over the other
coordinates), with coefficients that are a function of the parameters. This module

1. rewrites each product as a sum of ``cos(k·q)`` and ``sin(k·q)`` (k ∈ {−2, …, 2}ⁿ, first
   nonzero entry positive: the Fourier form, in which the printed appendices' shorthand
   ``C34 = cos(θ3 + θ4)``, ``S2 = sin θ2``, ``C66 = cos 2θ6`` is natural), exactly — the
   weights are ±2⁻ᵏ;
2. gives each coefficient either numerically, at the given parameters, or as the affine
   function of the identification parameters π (``c = c0 + K π``; :data:`SYMBOLIC_MODES`) or
   of the base parameters β that it is;
3. differentiates those sums exactly (``d cos(k·q)/dq_i = −k_i sin(k·q)``,
   ``d xᵐ/dx = m xᵐ⁻¹``): the Christoffel ``C_ij = Σ_k ½(∂M_ij/∂q_k + ∂M_ik/∂q_j −
   ∂M_jk/∂q_i) q̇_k``, ``G = ∂V/∂q`` and ``bias = C q̇ + G``;
4. writes the result as SymPy matrices, LaTeX (entry by entry, grouped by velocity and
   ordered by the angles involved), a SymPy script and a self-contained C99 file.

Where the plan does not apply (a continuum robot, the flexible-joint closed chain) it
raises one :class:`~dynamo.errors.InputError` line naming the reason. SymPy is imported
only when an expression is built (``pip install 'dynamo[closed-form]'``).

Terms whose coefficient is below ``1e-13`` of the largest coefficient of M (of V) in the
same column (the constant part, or one parameter's) are the interpolation's rounding of
structural zeros and are dropped; the C, SymPy and LaTeX forms agree with the engine to
~1e-14 (tests/test_closed_form.py).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import os
import re
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import jax
import numpy as np

from dynamo._core import trigpoly
from dynamo._core.validation import param_items
from dynamo._forms import PLAN_CACHE_ENV, system_of, trig_plan
from dynamo._identify import base_parameters, coefficient_map
from dynamo.errors import InputError
from dynamo.systems import System

__all__ = ["closed_form", "ClosedForm", "SYMBOLIC_MODES", "write_text"]

#: ``symbolic=`` values: False (numeric coefficients at the parameters), ``"params"`` (or
#: True: affine in the identification parameters π, named as the System's own parameters;
#: a name ``"m3*COM3x"`` is the product of the two), ``"base"`` (affine in the base
#: parameters β of identification, ``beta1 … betar``, defined in
#: :attr:`ClosedForm.base_parameters`).
SYMBOLIC_MODES = (False, True, "params", "base")

_DROP = 1e-13  # relative to the column's largest coefficient of M (of V)

# Per-angle basis of the plan (1, cos q, sin q, cos 2q, sin 2q: trigpoly._basis_matrix's order) as e^{ikq} weights.
_EXP = {0: {0: 1.0}, 1: {1: 0.5, -1: 0.5}, 2: {1: -0.5j, -1: 0.5j}, 3: {2: 0.5, -2: 0.5}, 4: {2: -0.5j, -2: 0.5j}}

# A term: (kind "c" | "s", frequencies k (n,), powers (n,)); "c" with k = 0 is a monomial.
Key = Tuple[str, Tuple[int, ...], Tuple[int, ...]]
Poly = Dict[Key, np.ndarray]  # key -> coefficient vector over the columns (1, symbols...)


def _sympy():
    try:
        import sympy
    except ImportError:
        raise InputError("closed forms need SymPy: pip install 'dynamo[closed-form]' (or pip install sympy)") from None
    return sympy


# ---------------------------------------------------------------------------
# The plan's products → the Fourier form
# ---------------------------------------------------------------------------


def _fourier(periodic: Tuple[bool, ...], m: Tuple[int, ...]) -> Dict[Key, float]:
    """The product of basis functions ``m`` as ``{(kind, k, powers): weight}``."""
    n = len(m)
    powers = tuple(0 if per else int(i) for per, i in zip(periodic, m))
    factors = [(_EXP[i] if per else {0: 1.0}) for per, i in zip(periodic, m)]
    exps: Dict[Tuple[int, ...], complex] = {}
    for combo in itertools.product(*[list(f.items()) for f in factors]):
        k = tuple(c[0] for c in combo)
        w = complex(np.prod([c[1] for c in combo]))
        exps[k] = exps.get(k, 0) + w
    out: Dict[Key, float] = {}
    for k, a in exps.items():
        first = next((x for x in k if x), 0)
        if first < 0:
            continue  # counted with its +k partner
        neg = tuple(-x for x in k)
        b = exps.get(neg, 0) if first > 0 else 0
        if first == 0:
            cos_w, sin_w = a.real, 0.0
        else:
            cos_w, sin_w = (a + b).real, b.imag - a.imag
        if cos_w:
            out[("c", k, powers)] = out.get(("c", k, powers), 0.0) + cos_w
        if sin_w:
            out[("s", k, powers)] = out.get(("s", k, powers), 0.0) + sin_w
    assert all(len(key[1]) == n for key in out)
    return out


def _add(poly: Poly, key, value) -> None:
    if key in poly:
        poly[key] = poly[key] + value
    else:
        poly[key] = np.array(value, dtype=float)


def _expand(tp: trigpoly.TrigPlan, coef: np.ndarray) -> List[Poly]:
    """Per upper entry of M (row by row), then V: the Fourier form, ``coef (T, P)``."""
    n_m = tp.n * (tp.n + 1) // 2
    out: List[Poly] = [{} for _ in range(n_m + 1)]
    for t, (entry, m) in enumerate(tp.terms):
        for key, w in _fourier(tp.periodic, m).items():
            _add(out[entry], key, w * coef[t])
    return out


def _clean(poly: Poly, tol: np.ndarray) -> Poly:
    """Drops the components at or below ``tol`` (rounding of structural zeros) and snaps the
    others to their shortest decimal (:func:`_snap`)."""
    out = {}
    for key, v in poly.items():
        v = _snap(np.where(np.abs(v) <= tol, 0.0, v))
        if np.any(v):
            out[key] = v
    return out


def _diff(poly: Poly, i: int, periodic: Tuple[bool, ...]) -> Poly:
    """``∂/∂q_i`` of a Fourier-form sum, exactly."""
    out: Poly = {}
    for (kind, k, p), v in poly.items():
        if periodic[i]:
            if k[i] == 0:
                continue
            _add(out, ("s", k, p) if kind == "c" else ("c", k, p), (-k[i] if kind == "c" else k[i]) * v)
        else:
            if p[i] == 0:
                continue
            _add(out, (kind, k, p[:i] + (p[i] - 1,) + p[i + 1 :]), p[i] * v)
    return out


def _combine(*weighted: Tuple[float, Poly]) -> Poly:
    out: Poly = {}
    for w, poly in weighted:
        for key, v in poly.items():
            _add(out, key, w * v)
    return out


def _order(key: Key):
    kind, k, p = key
    used = [i for i in range(len(k)) if k[i] or p[i]]
    return (sum(p), len(used), sum(abs(x) for x in k), used, [-abs(x) for x in k], [x < 0 for x in k], kind != "c", p)


# ---------------------------------------------------------------------------
# Coefficients: numeric, or affine in π or β
# ---------------------------------------------------------------------------


def _snap(x: np.ndarray, rtol: float = 1e-13) -> np.ndarray:
    """Each value replaced by its shortest decimal within ``rtol`` (relative): the rounding of
    the interpolation and of the differences, ``0.999999999999999 → 1``."""
    out = np.array(x, dtype=float)
    flat = out.reshape(-1)
    for i, v in enumerate(flat):
        if v == 0.0 or not np.isfinite(v):
            continue
        for d in range(1, 16):
            r = float(f"{v:.{d}g}")
            if abs(r - v) <= rtol * abs(v):
                flat[i] = r
                break
    return out


def _name_expr(name: str, params: Mapping[str, Any]):
    """A parameter name as a SymPy expression: ``"m3*COM3x"`` (each factor a parameter) the
    product of two symbols, anything else one symbol of that name."""
    sp = _sympy()
    parts = name.split("*")
    if len(parts) > 1 and all(x in params for x in parts):
        return sp.Mul(*[sp.Symbol(x) for x in parts])
    return sp.Symbol(name)


# ---------------------------------------------------------------------------
# Names: LaTeX and identifiers
# ---------------------------------------------------------------------------

_GREEK = (
    "alpha",
    "beta",
    "gamma",
    "delta",
    "epsilon",
    "zeta",
    "eta",
    "theta",
    "iota",
    "kappa",
    "lambda",
    "mu",
    "nu",
    "xi",
    "pi",
    "rho",
    "sigma",
    "tau",
    "upsilon",
    "phi",
    "chi",
    "psi",
    "omega",
)


def _latex_name(name: str) -> str:
    """``theta2`` → ``\\theta_{2}``, ``d1`` → ``d_{1}``, ``Iayy`` → ``I_{ayy}``, ``COM3x`` →
    ``\\mathrm{COM}_{3x}``, ``m3*COM3x`` → ``m_{3} \\mathrm{COM}_{3x}``; other names upright."""
    if "*" in name:
        return " ".join(_latex_name(x) for x in name.split("*"))
    m = re.fullmatch(r"([A-Za-z]+?)_?(\d+)([A-Za-z]*)", name)
    if m and m.group(1).lower() in _GREEK:
        return f"\\{m.group(1)}_{{{m.group(2)}{m.group(3)}}}"
    if name.lower() in _GREEK:
        return "\\" + name
    m = re.fullmatch(r"([A-Z]{2,}|[A-Za-z])([A-Za-z0-9]*)", name)
    # a symbol with a subscript: Iayy, COM3x, m3, ma, mbe, gx; a word (shoulder) upright
    if m and (m.group(1).isupper() or len(m.group(2)) <= 3 or any(c.isdigit() for c in m.group(2))):
        head = m.group(1) if len(m.group(1)) == 1 else f"\\mathrm{{{m.group(1)}}}"
        return head + (f"_{{{m.group(2)}}}" if m.group(2) else "")
    if name.lower() in _GREEK:
        return "\\" + name
    return "\\mathrm{" + re.sub(r"([_#%&$])", r"\\\1", name) + "}"


def _identifier(name: str, taken: set) -> str:
    base = re.sub(r"\W", "_", name)
    if not base or base[0].isdigit():
        base = "p_" + base
    import keyword

    if keyword.iskeyword(base) or base in ("cos", "sin", "Matrix", "Symbol", "sympy"):
        base += "_"
    out, i = base, 1
    while out in taken:
        out, i = f"{base}_{i}", i + 1
    taken.add(out)
    return out


# ---------------------------------------------------------------------------
# The closed form
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class ClosedForm:
    """The exact closed form of a system's M, Christoffel C, G and bias (``C q̇ + G``).

    Attributes:
      name: the system's name.
      q_names: the system's coordinate names (the order of q everywhere).
      periodic: per coordinate, True for an angle (trigonometric), False for a polynomial
        coordinate (prismatic).
      symbolic: the mode (:data:`SYMBOLIC_MODES`; ``False``: numeric coefficients).
      parameter_names: the column names of the coefficients (π names, or ``beta1 …``).
      parameter_values: their values at the given parameters.
      base_parameters: ``{"beta1": "Iayy - 1 Iazz …"}`` in mode ``"base"`` (readable
        combinations; :attr:`base_expressions` as SymPy).
      fixed_parameters: the parameters held at their values (all of them when numeric).
      n_plan_terms: terms of the trigonometric plan (products of per-angle harmonics).
    """

    name: str
    q_names: Tuple[str, ...]
    periodic: Tuple[bool, ...]
    symbolic: Union[bool, str]
    parameter_names: Tuple[str, ...]
    parameter_values: Tuple[float, ...]
    fixed_parameters: Mapping[str, float]
    base_parameters: Mapping[str, str]
    n_plan_terms: int
    _mass: Tuple[Poly, ...]  # upper entries, row by row
    _potential: Poly
    _christoffel: Tuple[Tuple[Dict[int, Poly], ...], ...]  # [i][j] -> {k: poly}
    _gravity: Tuple[Poly, ...]
    _bias: Tuple[Dict[Tuple[int, int], Poly], ...]  # [i] -> {(j, k): poly}, G at (-1, -1)
    _params: Mapping[str, float]
    _base_rows: Optional[Tuple[Tuple[Tuple[str, float], ...], ...]] = None

    # -- sizes ----------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.q_names)

    @property
    def n_terms(self) -> Dict[str, int]:
        """Fourier terms of M (upper triangle), of the Christoffel C (per velocity), of G and
        of V."""
        return {
            "mass_matrix": sum(len(p) for p in self._mass),
            "coriolis_matrix": sum(len(p) for row in self._christoffel for e in row for p in e.values()),
            "gravity": sum(len(p) for p in self._gravity),
            "potential": len(self._potential),
        }

    # -- SymPy ----------------------------------------------------------------------
    @functools.cached_property
    def q(self):
        """The coordinates as SymPy symbols (named as ``q_names``)."""
        sp = _sympy()
        return tuple(sp.Symbol(x) for x in self.q_names)

    @functools.cached_property
    def qd(self):
        """The velocities as SymPy symbols (``<name>_dot``)."""
        sp = _sympy()
        return tuple(sp.Symbol(x + "_dot") for x in self.q_names)

    @functools.cached_property
    def parameters(self):
        """The coefficients' parameters as SymPy expressions (a product for ``"m3*COM3x"``)."""
        if self.symbolic == "base":
            sp = _sympy()
            return tuple(sp.Symbol(x) for x in self.parameter_names)
        return tuple(_name_expr(x, self._params) for x in self.parameter_names)

    @functools.cached_property
    def base_expressions(self):
        """``{β symbol: expression in π}`` in mode ``"base"`` (else empty)."""
        if self._base_rows is None:
            return {}
        sp = _sympy()
        return {
            sp.Symbol(b): sp.Add(*[sp.Float(w) * _name_expr(nm, self._params) for nm, w in row])
            for b, row in zip(self.parameter_names, self._base_rows)
        }

    @property
    def values(self) -> Dict[Any, float]:
        """Values of the free parameter symbols at the given parameters (for ``subs`` or
        ``lambdify``): the π factors (``m3``, ``COM3x`` …) or the β."""
        if self.symbolic == "base":
            return dict(zip(self.parameters, self.parameter_values))
        out = {}
        for expr in self.parameters:
            for s in expr.free_symbols:
                out[s] = float(self._params[s.name])
        return out

    def _sym_coef(self, v: np.ndarray):
        sp = _sympy()
        terms = [sp.Float(float(v[0]))] if v[0] else []
        terms += [sp.Float(float(a)) * p for a, p in zip(v[1:], self.parameters) if a]
        return sp.Add(*terms)

    def _sym_trig(self, key: Key):
        sp = _sympy()
        kind, k, p = key
        out = sp.Mul(*[x**e for x, e in zip(self.q, p) if e])
        if any(k):
            arg = sp.Add(*[ki * x for ki, x in zip(k, self.q) if ki])
            out = out * (sp.cos(arg) if kind == "c" else sp.sin(arg))
        return out

    def _sym_poly(self, poly: Poly):
        sp = _sympy()
        return sp.Add(*[self._sym_coef(poly[key]) * self._sym_trig(key) for key in sorted(poly, key=_order)])

    @functools.cached_property
    def mass_matrix(self):
        """M(q) as a SymPy ``Matrix`` (n, n)."""
        sp = _sympy()
        M = sp.zeros(self.n, self.n)
        for (i, j), poly in zip(trigpoly.upper_entries(self.n), self._mass):
            M[i, j] = M[j, i] = self._sym_poly(poly)
        return M

    @functools.cached_property
    def potential(self):
        """V(q) as a SymPy expression (in mode ``"base"`` up to a constant)."""
        return self._sym_poly(self._potential)

    @functools.cached_property
    def coriolis_matrix(self):
        """The Christoffel C(q, q̇) (``Ṁ − 2C`` skew-symmetric) as a SymPy ``Matrix``."""
        sp = _sympy()
        C = sp.zeros(self.n, self.n)
        for i, j in itertools.product(range(self.n), repeat=2):
            C[i, j] = sp.Add(
                *[self._sym_poly(poly) * self.qd[k] for k, poly in sorted(self._christoffel[i][j].items())]
            )
        return C

    @functools.cached_property
    def gravity(self):
        """G(q) = ∂V/∂q as a SymPy ``Matrix`` (n, 1)."""
        sp = _sympy()
        return sp.Matrix([self._sym_poly(p) for p in self._gravity])

    @functools.cached_property
    def bias(self):
        """``C q̇ + G`` as a SymPy ``Matrix`` (n, 1), grouped by velocity pair."""
        sp = _sympy()
        rows = []
        for b in self._bias:
            rows.append(
                sp.Add(
                    *[
                        self._sym_poly(poly) * (1 if j < 0 else self.qd[j] * self.qd[k])
                        for (j, k), poly in sorted(b.items())
                    ]
                )
            )
        return sp.Matrix(rows)

    # -- numbers ----------------------------------------------------------------------
    def _numeric(self, v: np.ndarray) -> float:
        return float(v[0] + np.dot(v[1:], self.parameter_values)) if len(v) > 1 else float(v[0])

    # -- C99 ------------------------------------------------------------------------
    def c_code(self) -> str:
        """A self-contained C99 file: ``mass_matrix(q, M)`` (row-major n×n), ``bias(q, qd, b)``
        (C q̇ + G) and ``gravity(q, g)``, numeric coefficients at the parameters, q in the
        order of :attr:`q_names`."""
        n = self.n
        lines = [
            f"/* Closed form of {self.name}: M(q), bias = C(q, qd) qd + G(q) and G(q), generated by dynamo",
            "   (dynamo closed-form) from its trigonometric plan; numeric coefficients at the parameters below.",
            "   q, qd in the order: " + ", ".join(self.q_names) + ".  Compile: cc -std=c99 -O2 -c FILE.c",
            "   Parameters: " + _wrap(", ".join(f"{k} = {v:.15g}" for k, v in sorted(self._params.items())), "   "),
            "*/",
            "#include <math.h>",
            "",
        ]

        def trig_defs(polys):
            keys = sorted(
                {key[:2] for poly in polys for key in poly if any(key[1])}, key=lambda x: _order((x[0], x[1], (0,) * n))
            )
            out = []
            for kind, k in keys:
                arg = _c_sum(k)
                out.append(f"    const double {_c_trig_name(kind, k)} = {'cos' if kind == 'c' else 'sin'}({arg});")
            return out

        def c_poly(poly):
            parts = []
            for key in sorted(poly, key=_order):
                value = self._numeric(poly[key])
                factors = _c_factors(key)
                parts.append(f"{value!r}" + "".join(f"*{f}" for f in factors))
            return " + ".join(parts).replace("+ -", "- ") if parts else "0.0"

        lines += ["void mass_matrix(const double *q, double *M)", "{"]
        lines += trig_defs(self._mass)
        lines.append("    (void)q;")
        for (i, j), poly in zip(trigpoly.upper_entries(n), self._mass):
            lines.append(f"    M[{i * n + j}] = {c_poly(poly)};")
            if i != j:
                lines.append(f"    M[{j * n + i}] = M[{i * n + j}];")
        lines += ["}", "", "void bias(const double *q, const double *qd, double *b)", "{"]
        bias_polys = [p for b in self._bias for p in b.values()]
        lines += trig_defs(bias_polys)
        lines.append("    (void)q; (void)qd;")
        for i, b in enumerate(self._bias):
            parts = []
            for (j, k), poly in sorted(b.items()):
                vel = "" if j < 0 else f"qd[{j}]*qd[{k}]*"
                parts.append(f"{vel}({c_poly(poly)})")
            lines.append(f"    b[{i}] = {' + '.join(parts) if parts else '0.0'};")
        lines += ["}", "", "void gravity(const double *q, double *g)", "{"]
        lines += trig_defs(self._gravity)
        lines.append("    (void)q;")
        for i, poly in enumerate(self._gravity):
            lines.append(f"    g[{i}] = {c_poly(poly)};")
        lines += ["}", ""]
        return "\n".join(lines)

    # -- SymPy script ---------------------------------------------------------------
    def sympy_code(self) -> str:
        """A Python script that builds ``q``, ``qd``, ``M``, ``C``, ``G``, ``bias`` (and the
        parameter symbols, and in mode ``"base"`` ``base_parameters``) with SymPy."""
        taken: set = set()
        qv = [_identifier(x, taken) for x in self.q_names]
        qdv = [_identifier(x + "_dot", taken) for x in self.q_names]
        head = [
            f'"""Closed form of {self.name}, generated by dynamo (dynamo closed-form --sympy) from its',
            f'trigonometric plan; coefficients {self._mode_words()}."""',
            "",
            "from sympy import IMPORTS",
            "",
        ]
        head += [f"{v} = Symbol({x!r})" for v, x in zip(qv, self.q_names)]
        head += [f"{v} = Symbol({x + '_dot'!r})" for v, x in zip(qdv, self.q_names)]
        head += [f"q = ({', '.join(qv)},)", f"qd = ({', '.join(qdv)},)"]
        names: Dict[str, str] = {}
        atoms = sorted({s.name for p in self.parameters for s in p.free_symbols}) if self.symbolic else []
        for a in atoms:
            names[a] = _identifier(a, taken)
            head.append(f"{names[a]} = Symbol({a!r})")
        if self.symbolic == "base":
            for a in sorted({nm for row in self._base_rows for nm, _ in row}):
                for f in a.split("*") if all(x in self._params for x in a.split("*")) else [a]:
                    if f not in names:
                        names[f] = _identifier(f, taken)
                        head.append(f"{names[f]} = Symbol({f!r})")
            head.append("base_parameters = {")
            for b, row in zip(self.parameter_names, self._base_rows):
                head.append(
                    f"    {names[b]}: " + " + ".join(f"{w!r}*{self._py_name(nm, names)}" for nm, w in row) + ","
                )
            head.append("}")
        cols = [self._py_name(x, names) for x in self.parameter_names]

        def py_coef(v):
            parts = ([repr(float(v[0]))] if v[0] else []) + [f"{float(a)!r}*{c}" for a, c in zip(v[1:], cols) if a]
            return "(" + " + ".join(parts) + ")"

        def py_trig(key):
            kind, k, p = key
            f = [f"{qv[i]}**{e}" if e > 1 else qv[i] for i, e in enumerate(p) if e]
            if any(k):
                arg = " + ".join(f"{ki}*{qv[i]}" if ki != 1 else qv[i] for i, ki in enumerate(k) if ki).replace(
                    "+ -", "- "
                )
                f.append(f"{'cos' if kind == 'c' else 'sin'}({arg})")
            return f

        def py_poly(poly):
            if not poly:
                return "0"
            return " + ".join("*".join([py_coef(poly[key])] + py_trig(key)) for key in sorted(poly, key=_order))

        body = ["", f"M = zeros({self.n}, {self.n})"]
        for (i, j), poly in zip(trigpoly.upper_entries(self.n), self._mass):
            body.append(f"M[{i}, {j}] = M[{j}, {i}] = {py_poly(poly)}")
        body.append(f"C = zeros({self.n}, {self.n})")
        for i, j in itertools.product(range(self.n), repeat=2):
            e = self._christoffel[i][j]
            if e:
                body.append(f"C[{i}, {j}] = " + " + ".join(f"({py_poly(p)})*{qdv[k]}" for k, p in sorted(e.items())))
        body.append("G = Matrix([" + ", ".join(py_poly(p) for p in self._gravity) + "])")
        body.append("V = " + py_poly(self._potential))
        body.append("bias = C*Matrix(qd) + G")
        text = "\n".join(head + body) + "\n"
        used = [f for f in ("Matrix", "Symbol", "cos", "sin", "zeros") if re.search(rf"\b{f}\(", text)]
        return text.replace("from sympy import IMPORTS", "from sympy import " + ", ".join(used))

    def _py_name(self, name: str, names: Dict[str, str]) -> str:
        if name in names:
            return names[name]
        parts = name.split("*")
        if len(parts) > 1 and all(x in self._params for x in parts):
            return "*".join(names[x] for x in parts)
        return names[name]

    def _mode_words(self) -> str:
        if not self.symbolic:
            return "numeric, at the parameters given"
        if self.symbolic == "base":
            return "affine in the base parameters beta of identification (definitions: base_parameters)"
        return "affine in the identification parameters (the other parameters at their values)"

    # -- LaTeX ----------------------------------------------------------------------
    def latex_symbols(self) -> Dict[str, Any]:
        """``{LaTeX: SymPy symbol}`` of the coordinates, velocities and parameter symbols used
        in :meth:`latex` (for reading it back)."""
        sp = _sympy()
        out = {}
        for x, s, v in zip(self.q_names, self.q, self.qd):
            out[_latex_name(x)] = s
            out[_dot(_latex_name(x))] = v
        if self.symbolic == "base":
            for x in self.parameter_names:
                out[_latex_name(x)] = sp.Symbol(x)
        elif self.symbolic:
            for e in self.parameters:
                for s in e.free_symbols:
                    out[_latex_name(s.name)] = s
        return out

    def latex_entries(self, *, shorthand: bool = True, digits: int = 15) -> List[Tuple[str, str]]:
        """``[(left side, right side)]`` of every entry: M's upper triangle, C's nonzero
        entries, G; one line each (no breaks)."""
        return [(lhs, _join(atoms)) for lhs, atoms in self._latex_atoms(shorthand, digits)]

    def _latex_atoms(self, shorthand: bool, digits: int):
        qn = [_latex_name(x) for x in self.q_names]
        vel = [_dot(x) for x in qn]
        pn = [_latex_name(x) for x in self.parameter_names]
        flat = lambda terms: [a for t in terms for a in t]  # noqa: E731
        out = []
        for (i, j), poly in zip(trigpoly.upper_entries(self.n), self._mass):
            out.append((f"M_{{{_idx(i, j, self.n)}}}", flat(self._latex_terms(poly, qn, pn, shorthand, digits))))
        for i, j in itertools.product(range(self.n), repeat=2):
            e = self._christoffel[i][j]
            if not e:
                continue
            atoms = []
            for k, poly in sorted(e.items()):
                terms = self._latex_terms(poly, qn, pn, shorthand, digits)
                if self.symbolic:  # flat: (coefficients) trig q̇_k, term by term
                    for t in terms:
                        if len(t) > 1 and not t[0].startswith("+ ("):  # a sum without a trig factor
                            atoms += _group(t, " " + vel[k])
                        else:
                            atoms += t[:-1] + [t[-1] + " " + vel[k]]
                else:  # grouped by velocity: (a S_{22} + b C_{23}) q̇_k
                    atoms += _group(flat(terms), " " + vel[k])
            out.append((f"C_{{{_idx(i, j, self.n)}}}", atoms))
        for i, poly in enumerate(self._gravity):
            out.append((f"G_{{{i + 1}}}", flat(self._latex_terms(poly, qn, pn, shorthand, digits))))
        return out

    def _latex_terms(self, poly: Poly, qn, pn, shorthand, digits) -> List[List[str]]:
        """Per term, its signed atoms: ``["+ a \\cos(…)"]``, or a coefficient group
        ``["+ (a m_{a}", "- b I_{ayy}) S_{2}"]``."""
        terms = []
        for key in sorted(poly, key=_order):
            v = poly[key]
            trig = _latex_trig(key, qn, shorthand)
            inner = []
            for a, s in zip(v, ["1"] + pn):
                if not a:
                    continue
                mag = _latex_number(abs(a), digits)
                factors = [s] if (abs(a) == 1 and s != "1") else ([mag] if s == "1" else [mag, s])
                inner.append(("- " if a < 0 else "+ ") + " ".join(factors))
            if len(inner) == 1:
                a, s = next((a, s) for a, s in zip(v, ["1"] + pn) if a)
                if s == "1" and abs(a) == 1 and trig:
                    inner = [("- " if a < 0 else "+ ") + trig]
                elif trig:
                    inner = [inner[0] + " " + trig]
                terms.append(inner)
            elif trig:
                terms.append(_group(inner, " " + trig))
            else:
                terms.append(inner)
        return terms

    def latex(self, standalone: bool = False, *, shorthand: bool = True, digits: int = 15) -> str:
        """The appendix: M (upper triangle), the nonzero entries of the Christoffel C and G,
        as ``align*`` blocks (with the shorthand legend and the parameters). ``standalone``:
        a complete document (``pdflatex`` compiles it); ``shorthand``: ``C_{34}`` for
        ``cos(θ3 + θ4)``, ``S_{2\\bar3}`` for ``sin(θ2 − θ3)``, ``C_{33}`` for ``cos 2θ3``;
        ``digits``: significant digits of the numbers (15: the engine's values to ~1e-15)."""
        qn = [_latex_name(x) for x in self.q_names]
        blocks = [
            f"\\subsection*{{Closed form of \\texttt{{{_tex_escape(self.name)}}}}}",
            f"Coordinates $q = ({', '.join(qn)})$. Coefficients {_tex_escape(self._mode_words())}; "
            "SI units. $M$ is symmetric ($M_{ji} = M_{ij}$); entries of $C$ not listed are zero. "
            "$C$ is the Christoffel matrix ($\\dot M - 2C$ skew-symmetric), "
            "$\\tau = M\\ddot q + C\\dot q + G$.",
        ]
        if shorthand:
            used = sorted(
                {(key[0], key[1]) for key in self._all_keys() if any(key[1])},
                key=lambda x: _order((x[0], x[1], (0,) * self.n)),
            )
            if used:
                legend = [
                    f"{_short(kind, k, self.n)} = \\{'cos' if kind == 'c' else 'sin'}({_angle(k, qn)})"
                    for kind, k in used
                ]
                blocks.append("Shorthand:")
                blocks.append(_align(legend, per_line=3))
        if self.symbolic:
            syms = ", ".join(f"${_latex_name(x)}$" for x in self.parameter_names)
            blocks.append(f"Parameters: {syms}.")
            if self.symbolic == "base":
                rows = [
                    f"{_latex_name(b)} &= "
                    + _join(
                        [
                            ("- " if w < 0 else "+ ")
                            + (_latex_name(nm) if abs(w) == 1 else f"{_latex_number(abs(w), digits)} {_latex_name(nm)}")
                            for nm, w in row
                        ]
                    )
                    for b, row in zip(self.parameter_names, self._base_rows)
                ]
                blocks.append("\\begin{align*}\n" + " \\\\\n".join(rows) + "\n\\end{align*}")
        fixed = ", ".join(
            f"${_latex_name(k)} = {_latex_number(v, digits)}$"
            if v >= 0
            else f"${_latex_name(k)} = -{_latex_number(-v, digits)}$"
            for k, v in sorted(self.fixed_parameters.items())
        )
        if fixed:
            blocks.append(f"At {fixed}.")
        entries = self._latex_atoms(shorthand, digits)
        for title, prefix in (("Mass matrix", "M"), ("Christoffel matrix", "C"), ("Gravity", "G")):
            rows = [(lhs, atoms) for lhs, atoms in entries if lhs.startswith(prefix + "_")]
            blocks.append(f"\\paragraph{{{title}.}}")
            blocks.append(
                "\\begin{align*}\n" + " \\\\\n".join(_broken(lhs, atoms) for lhs, atoms in rows) + "\n\\end{align*}"
            )
        body = "\n\n".join(blocks) + "\n"
        if not standalone:
            return body
        return (
            "\\documentclass[10pt]{article}\n\\usepackage{amsmath}\n\\allowdisplaybreaks\n"
            "\\setlength{\\textwidth}{16cm}\\setlength{\\oddsidemargin}{0cm}\n"
            "\\begin{document}\n" + body + "\\end{document}\n"
        )

    def _all_keys(self):
        for p in self._mass:
            yield from p
        for row in self._christoffel:
            for e in row:
                for p in e.values():
                    yield from p
        for p in self._gravity:
            yield from p


def _idx(i, j, n):
    return f"{i + 1}{j + 1}" if n < 10 else f"{i + 1},{j + 1}"


def _dot(latex_name: str) -> str:
    head, _, sub = latex_name.partition("_")
    return f"\\dot{{{head}}}" + (f"_{sub}" if sub else "")


def _tex_escape(s: str) -> str:
    return re.sub(r"([_#%&$])", r"\\\1", s)


def _wrap(s: str, indent: str, width: int = 100) -> str:
    out, line = [], ""
    for part in s.split(", "):
        if line and len(line) + len(part) > width:
            out.append(line + ",")
            line = part
        else:
            line = f"{line}, {part}" if line else part
    out.append(line)
    return ("\n" + indent).join(out)


def _latex_number(x: float, digits: int) -> str:
    s = f"{x:.{digits}g}"
    if "e" in s:
        mant, exp = s.split("e")
        return f"{mant} \\cdot 10^{{{int(exp)}}}"
    return s


def _angle(k, qn) -> str:
    parts = []
    for ki, x in zip(k, qn):
        if ki:
            mag = "" if abs(ki) == 1 else f"{abs(ki)} "
            parts.append(("- " if ki < 0 else "+ ") + mag + x)
    return _join(parts)


def _short(kind: str, k, n: int) -> str:
    idx = []
    for i, ki in enumerate(k):
        token = str(i + 1) if n < 10 else f"{i + 1},"
        idx += [(f"\\bar{{{token}}}" if ki < 0 else token)] * abs(ki)
    return f"{'C' if kind == 'c' else 'S'}_{{{''.join(idx).rstrip(',')}}}"


def _latex_trig(key: Key, qn, shorthand: bool) -> str:
    kind, k, p = key
    factors = [f"{qn[i]}^{{{e}}}" if e > 1 else qn[i] for i, e in enumerate(p) if e]
    if any(k):
        factors.append(
            _short(kind, k, len(k)) if shorthand else f"\\{'cos' if kind == 'c' else 'sin'}({_angle(k, qn)})"
        )
    return " ".join(factors)


def _align(items: Sequence[str], per_line: int) -> str:
    rows = [" ,\\quad ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    return "\\begin{align*}\n&" + " \\\\\n&".join(rows) + "\n\\end{align*}"


def _broken(lhs: str, atoms: List[str], width: int = 95) -> str:
    """``lhs &= atoms`` broken into lines of about ``width`` characters of source, between
    parenthesized groups where they fit on a line, else inside them."""
    if not atoms:
        return f"{lhs} &= 0"
    units, unit, depth = [], [], 0
    for a in atoms:
        unit.append(a)
        depth += a.count("(") - a.count(")")
        if depth == 0:
            units.append(unit)
            unit = []
    if unit:
        units.append(unit)
    lines, line = [], ""
    for u in units:
        text = " ".join(u)
        if line and len(line) + len(text) <= width:
            line = f"{line} {text}"
            continue
        if line:
            lines.append(line)
        line = ""
        for a in [text] if len(text) <= width else u:
            if line and len(line) + len(a) > width:
                lines.append(line)
                line = a
            else:
                line = f"{line} {a}" if line else a
    lines.append(line)
    return f"{lhs} &= {_join([lines[0]])}" + "".join(f" \\\\\n&\\quad {x}" for x in lines[1:])


def _group(atoms: List[str], suffix: str) -> List[str]:
    """Signed atoms as one parenthesized group followed by ``suffix``."""
    if len(atoms) == 1:
        return [atoms[0] + suffix]
    return ["+ (" + _join(atoms[:1])] + atoms[1:-1] + [atoms[-1] + ")" + suffix]


def _join(atoms: Sequence[str]) -> str:
    """Signed atoms ``["+ a", "- b"]`` as ``"a - b"`` (``"0"`` when empty)."""
    text = " ".join(atoms)
    if text.startswith("+ "):
        return text[2:]
    if text.startswith("- "):
        return "-" + text[2:]
    return text or "0"


def _c_sum(k) -> str:
    parts = []
    for i, ki in enumerate(k):
        if ki:
            mag = "" if abs(ki) == 1 else f"{abs(ki)}.0*"
            parts.append(("- " if ki < 0 else "+ ") + f"{mag}q[{i}]")
    return _join(parts)


def _c_trig_name(kind: str, k) -> str:
    return ("C" if kind == "c" else "S") + "_".join(
        ("m" if ki < 0 else "") + str(i + 1) * abs(ki) for i, ki in enumerate(k) if ki
    )


def _c_factors(key: Key) -> List[str]:
    kind, k, p = key
    out = []
    for i, e in enumerate(p):
        out += [f"q[{i}]"] * e
    if any(k):
        out.append(_c_trig_name(kind, k))
    return out


# ---------------------------------------------------------------------------
# Building one
# ---------------------------------------------------------------------------


def write_text(path, text: str) -> str:
    """``text`` written to ``path`` atomically (a temporary file renamed into place: nothing
    half-written on failure); a missing folder is a one-line ``InputError``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"cannot write {path}: folder {folder} does not exist")
    tmp = os.path.join(folder, f".{os.path.basename(path)}.incomplete-{os.getpid()}")
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as err:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise InputError(f"cannot write {path}: {err.strerror or err}") from None
    return path


def _combination(row) -> str:
    """``[(name, weight)]`` as ``"a + 0.04*b - c"``."""
    out = ""
    for name, w in row:
        term = name if abs(w) == 1 else f"{abs(w):.15g}*{name}"
        out += (term if w > 0 else "-" + term) if not out else (f" + {term}" if w > 0 else f" - {term}")
    return out


def _not_applicable(name: str, err: Exception) -> InputError:
    reason = str(err).split("; use form")[0]
    reason = reason.replace(f"form 'trigonometric' does not apply to {name!r}: ", "")
    return InputError(f"no closed form for {name!r}: the trigonometric plan does not apply ({reason})")


def closed_form(
    system, params: Optional[Mapping[str, float]] = None, *, symbolic: Union[bool, str] = False
) -> ClosedForm:
    """The exact closed form of ``system``'s M, Christoffel C, G and bias.

    Args:
      system: a :class:`~dynamo.systems.System` (or a SerialArm), a registered name
        (``"phantom"``, ``"carm"``) or a URDF/MJCF path.
      params: the parameters (default: the system's); concrete scalars.
      symbolic: ``False``: numeric coefficients; ``"params"`` (or ``True``): affine in the
        identification parameters (the System's own names, the others at their values);
        ``"base"``: affine in the base parameters ``beta1 …`` (definitions in
        :attr:`ClosedForm.base_parameters`).

    The plan and the coefficients are computed in float64 (``jax.enable_x64`` for the call).

    Raises:
      InputError: the trigonometric plan does not apply (one line with the reason), the
        system declares no identification parameters (symbolic modes), or ``params`` are
        not concrete scalars.
    """
    if isinstance(system, (str,)) or hasattr(system, "__fspath__"):
        from dynamo._identify_data import load_robot

        system = load_robot(system)
    s = system_of(system)
    with jax.enable_x64(True):  # the exact coefficients are float64's, whatever the process's default
        return _build(system, s, params, symbolic)


def _build(system, s: System, params, symbolic) -> ClosedForm:
    if symbolic not in SYMBOLIC_MODES or isinstance(symbolic, (int, float)) and not isinstance(symbolic, bool):
        raise InputError(f"symbolic must be one of False, True, 'params', 'base', got {symbolic!r}")
    mode = "params" if symbolic is True else symbolic
    if mode and s.identification is None:
        raise InputError(
            f"symbolic coefficients need the identification parameters of {s.name!r}, which it does not "
            "declare (System(..., identification=IdentificationSpec.from_names([...]))); use symbolic=False"
        )
    checked = s.check_params(params)
    try:
        p = {k: float(v) for k, v in checked.items()}
    except (TypeError, jax.errors.ConcretizationTypeError):
        raise InputError("closed_form needs concrete scalar parameters") from None
    try:
        tp = trig_plan(system)
    except InputError as err:
        raise _not_applicable(s.name, err) from None
    n = tp.n
    n_m = n * (n + 1) // 2
    base_rows = None
    if not mode:
        # kept across processes at the published values, as the forms keep them (forms.PLAN_CACHE_ENV)
        published = p == {k: float(v) for k, v in s.params.items()}
        cache_dir = (os.environ.get(PLAN_CACHE_ENV) or None) if published else None
        with jax.ensure_compile_time_eval():
            c = trigpoly.checked_coefficients(
                tp,
                s.lagrangian,
                {k: np.asarray(v, np.float64) for k, v in p.items()},
                name=repr(s.name),
                cache_dir=cache_dir,
            )
        coef = np.asarray(c, float)[:, None]
        names: Tuple[str, ...] = ()
        values: Tuple[float, ...] = ()
        fixed = dict(p)
    else:
        try:
            c0, K, pi_star, steps = coefficient_map(s, param_items(p))
        except InputError:
            raise InputError(
                f"the closed form's coefficients of {s.name!r} are not affine in its identification "
                "parameters; use symbolic=False"
            ) from None
        spec_names = tuple(s.identification.names)
        used = [j for j in range(K.shape[1]) if np.any(K[:, j])]
        if mode == "params":
            coef = np.concatenate([c0[:, None], K[:, used]], axis=1)
            names = tuple(spec_names[j] for j in used)
            values = tuple(float(pi_star[j]) for j in used)
            col_steps = steps[used]
        else:
            is_v_const = np.array([e == n_m and not any(m) for e, m in tp.terms])
            Kb = np.where(is_v_const[:, None], 0.0, K)  # V's constant enters no torque
            bp = base_parameters(Kb, spec_names)
            KI = Kb[:, bp.independent]
            coef = np.concatenate([np.where(is_v_const, 0.0, c0)[:, None], KI], axis=1)
            names = tuple(f"beta{r + 1}" for r in range(bp.rank))
            beta = bp.project(pi_star)
            col_steps = steps[bp.independent]
            values = tuple(float(x) for x in beta)
            base_rows = []
            for r, i in enumerate(bp.independent):
                row = [(spec_names[i], 1.0)]
                row += [
                    (spec_names[d], float(bp.K[r, jj])) for jj, d in enumerate(bp.dependent) if abs(bp.K[r, jj]) > 1e-10
                ]
                base_rows.append(tuple(row))
            base_rows = tuple(base_rows)
        pi_names = set(spec_names)
        fixed = {k: v for k, v in p.items() if k not in pi_names and not any(k in x.split("*") for x in pi_names)}
    entries = _expand(tp, coef)
    is_m = np.array([e < n_m for e, _ in tp.terms])
    at = np.concatenate([[1.0], values])
    tols = []
    for rows in (is_m, ~is_m):
        if not rows.any():
            tols.append(np.zeros(coef.shape[1]))
            continue
        ref = np.abs(coef[rows] @ at).max()  # the largest coefficient at the parameters
        tol = np.abs(coef[rows]).max(axis=0)
        tol[0] = max(tol[0], ref)
        if mode:  # a column's rounding is that of the coefficients at its step (coefficient_map)
            tol[1:] = np.maximum(tol[1:], ref / col_steps)
        tols.append(_DROP * tol)
    tol_m, tol_v = tols
    mass = tuple(_clean(e, tol_m) for e in entries[:n_m])
    potential = _clean(entries[n_m], tol_v)
    square = [[None] * n for _ in range(n)]
    for (i, j), e in zip(trigpoly.upper_entries(n), mass):
        square[i][j] = square[j][i] = e
    per = tp.periodic
    dM = [[[_diff(square[i][j], k, per) for k in range(n)] for j in range(n)] for i in range(n)]
    christoffel = []
    for i in range(n):
        row = []
        for j in range(n):
            ent = {}
            for k in range(n):
                g = _clean(_combine((0.5, dM[i][j][k]), (0.5, dM[i][k][j]), (-0.5, dM[j][k][i])), 4 * tol_m)
                if g:
                    ent[k] = g
            row.append(ent)
        christoffel.append(tuple(row))
    gravity = tuple(_clean(_diff(potential, i, per), 4 * tol_v) for i in range(n))
    bias = []
    for i in range(n):
        b: Dict[Tuple[int, int], Poly] = {}
        for j in range(n):
            for k, g in christoffel[i][j].items():
                pair = (min(j, k), max(j, k))
                b[pair] = _combine((1.0, b.get(pair, {})), (1.0, g))
        b = {pair: _clean(poly, 8 * tol_m) for pair, poly in b.items()}
        b = {pair: poly for pair, poly in b.items() if poly}
        if gravity[i]:
            b[(-1, -1)] = gravity[i]
        bias.append(b)
    return ClosedForm(
        name=s.name,
        q_names=tuple(s.q_names),
        periodic=tuple(tp.periodic),
        symbolic=mode,
        parameter_names=names,
        parameter_values=values,
        fixed_parameters=fixed,
        base_parameters={b: _combination(row) for b, row in zip(names, base_rows)} if base_rows else {},
        n_plan_terms=tp.n_terms,
        _mass=mass,
        _potential=potential,
        _christoffel=tuple(christoffel),
        _gravity=gravity,
        _bias=tuple(bias),
        _params=dict(p),
        _base_rows=base_rows,
    )
