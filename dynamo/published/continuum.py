r"""Published closed-form dynamics of the planar extensible 3-section continuum robot.

Source (the only one used): E. Tatlicioglu, I. D. Walker, D. M. Dawson,
"Dynamic Modelling for Planar Extensible Continuum Robot Manipulators",
Clemson University CRB Technical Report CU/CRB/9/15/06/#1 (2006), OCTARM model;
read from an OCR'd text copy (``shared/seeds/000_c420a06b798e511f.txt``).
Equation numbers below are the report's.

Purpose
-------
An ORACLE for tests of an autodiff-Lagrangian engine.  This module is an
independent transcription of what the report prints: it imports nothing from
``dynamo`` and it does NOT integrate the kinetic energy.  The only derivative
work it does is the one the report itself prescribes: Appendix B writes every
entry of V as a combination of partial derivatives of the Appendix A entries;
those partials are taken here with ``jax.jacfwd`` of the transcribed closed
form.

The closed form is useless in float32: callers (tests, ``dynamo.verification``)
must enable ``jax_enable_x64`` themselves before calling it.  Importing this
module changes no global state (an oracle must not).  All functions are pure, take one unbatched state, return
float64 jnp arrays and are jit / vmap / grad friendly (section indices are
static Python ints).

Coordinates, eq. (24)
---------------------
``q = (d1, d2, d3, kappa1, kappa2, kappa3)``: section lengths [m] and section
curvatures [1/m], in the paper's order; ``qd`` likewise.  ``d = d1 + d2 + d3``
(eq. 1).  Property 1: the curvature is constant along each section and is
assumed NON-ZERO; every formula divides by powers of kappa_i, so kappa_i = 0
gives inf/nan (see "Numerical reliability" below).

Kinematics as printed (eqs. 3-11)
---------------------------------
The motion is planar in the x-z plane of the base frame (rotation about y).
Eq. (3): orientation of the extended Frenet frame at arc length sigma::

    Phi(sigma) = [[cos(sigma k(sigma)), 0, -sin(sigma k(sigma))],
                  [0,                  1,  0                  ],
                  [sin(sigma k(sigma)), 0,  cos(sigma k(sigma))]]

i.e. the tangent angle is ``sigma * kappa(sigma)`` -- the arc-length
coordinate times the curvature of the section containing sigma, NOT the
accumulated angle ``d1 k1 + (sigma - d1) k2`` (see SUSPECT S2).
Eq. (4)-(5): dPhi/dsigma = Phi a^x, a = (0, -kappa, 0).
Eq. (6): ``p(sigma) = int_0^sigma Phi(eta) e_x d eta`` with e_x = (1,0,0);
with Property 1 (kappa(eta) = kappa_j on section j) this integrates to
:func:`backbone_point`.
Eq. (7)-(8): relative frames ``xi Phi(sigma) = Phi(xi)^T Phi(sigma)``,
``xi p(sigma) = Phi(xi)^T p(sigma)``.
Eq. (9)-(10): internal variables theta(sigma) = (l(sigma), kappa(sigma)),
extended axis matrix A = [e_1, -e_5] (6x2): l-dot is a linear velocity along
the local tangent, kappa-dot an angular velocity about -y.
Eq. (11): adjoint of g(sigma, eta).  Eq. (12): Mochiyama-Suzuki slice kinetic
energy, a double integral over eta, xi in [0, sigma].
Eq. (20) text: on section i, ``l-dot(s) = d_i-dot`` and ``kappa(s) = kappa_i``.

Mass model (Properties 2-3, eqs. 2, 13-15)
------------------------------------------
Centre of mass of every slice on the backbone (Delta p = 0).  Uniform density:
line mass density ``m(sigma,t) = m / d(t)`` (eq. 2), with ``m`` the TOTAL mass
of the manipulator (constant; the density therefore changes when the robot
extends).  Slice inertia tensor (eq. 14) ``I = m r^2/(2d) diag(1, 0, 0)``,
``r`` the radius of the circular cross-section; eq. (15)
``M(sigma) = diag(m/d, m/d, m/d, m r^2/(2d), 0, 0)`` (the OCR shows only five
diagonal entries, one ``m/d`` is lost).  Because the angular velocity of a
slice is about y and I has only an x-x entry, ``r`` does not enter the kinetic
energy: eq. (17) carries only the factor m/(2d).  No gravity (Property 4),
so L = K (eq. 26).

Integrand (eq. 17) and the position it implies
----------------------------------------------
Eq. (17), with the term restored by R0, is exactly (m/(2d)) |v(sigma)|^2 with
``v(sigma) = int_0^sigma [ l-dot(xi) t(xi) + kappa-dot(xi) J (P(sigma) - P(xi)) ] d xi``,
``t(s) = (cos(s k(s)), sin(s k(s)))``, ``J(x,z) = (-z, x)`` and
``P(s) = (sin(s k(s))/k(s), (1 - cos(s k(s)))/k(s))`` -- i.e. eq. (6) evaluated
as if the curvature were kappa(s) over all of [0, s].  This P is returned by
:func:`slice_position_eq17`; it is NOT the piecewise integral of eq. (6) for
sigma on sections 2 and 3 (SUSPECT S3).  The Appendix A closed form equals
the Gauss-Legendre quadrature of this |v|^2 model to ~1e-15 relative (checked
in a scratch test, see "Checks" below), provided the one term that the OCR of
eq. (17) lacks is included (reconstruction R0).

Total kinetic energy: eq. (18)/(19) K = int_0^d K(sigma) d sigma split over
the three sections, eqs. (21)-(23), and eq. (25)
``K = sum_{i<=j} K_{qi qj} qi-dot qj-dot``; eq. (29): ``M_ii = 2 K_{qi qi}``,
``M_ij = K_{qi qj}`` (i != j), so ``K = 1/2 qd^T M qd``.

Units as printed (SUSPECT S1)
-----------------------------
Because eq. (20) sets l-dot(s) = d_i-dot (a speed, m/s) where eq. (12) needs
an extension rate per unit length, the printed entries are not all energies
per velocity^2: M_{d d} is in kg m^2, M_{d kappa} in kg m^3 and M_{kappa kappa}
in kg m^4, so ``1/2 qd^T M qd`` is in joule only for the curvature block.
This module reproduces the printed scaling; an engine compared against it has
to use the same velocity model (l-dot = d_i-dot on section i).

Parameters
----------
``params`` is a Mapping[str, float] in SI keyed by the paper's own symbols:

* ``"m"`` [kg] -- total mass of the manipulator (Property 3, eq. 2). REQUIRED.
* ``"r"`` [m]  -- radius of the circular cross-section (eq. 14). Optional,
  accepted and ignored: it provably drops out of the planar kinetic energy.

The paper defines no per-section masses (only the total mass m with uniform
density m/d) and no other physical constant in this model.  Section 5
(numerical results) publishes NO value of m, r, the section lengths, the
initial curvatures or the integration settings ("commonly used properties").
It publishes only: a step input tau_3 of amplitude 1e-4 (unit printed as
[Nm], although tau_3 is the generalized force of the length d_3) for 5 s with
the other inputs zero (first simulation), and that in the second simulation
kappa_1, kappa_2 stay near radii of curvature of about 10 m
(kappa ~ 0.1 1/m).  Hence ``PAPER_PARAMS`` is EMPTY; ``PAPER_SECTION5_VALUES``
holds the few published numbers, and ``EXAMPLE_PARAMS`` is a made-up value
(NOT from the paper) for convenience.

OCR reconstructions (equation: OCR text -> used; why)
-----------------------------------------------------
Where the OCR'd glyphs were ambiguous or dimensionally impossible, the
reading was checked against a scratch Gauss-Legendre quadrature of the
paper's own eq. (12)/(17) (never used inside this module): R1, R4, R5 were
chosen from the text (dimensions, eq. 136, sibling entries) and then
confirmed; R3 and R6 were SELECTED by that check among OCR-plausible
candidates.  All other entries are as OCR'd and agree with the quadrature
to ~1e-14.
R0. Eq. (17), kappa-dot kappa-dot bracket: the OCR'd bracket has no term in
    1/(k(xi) k(eta)).  The Appendix A entries contain the term
    ``+ (1/(k(xi) k(eta))) (1 + cos(xi k(xi) - eta k(eta)))`` (it is what
    (P(sigma)-P(xi)).(P(sigma)-P(eta)) produces, and with it the quadrature
    of eq. (17) reproduces Appendix A to 1e-15, without it the kappa-kappa
    block is off by O(1)).  Dropped by the OCR of a one-line monster formula
    or missing in the paper itself -- cannot be told apart from the text.
    Affects only the docstring/derivation, not the transcribed M.
R1. Eq. (35) K_{d1 k1}: OCR ``- d1/kappa1^3 r25``  -> ``- d1/(kappa3 d3) r25``.
    The OCR term has dimension m^7 where every other term is m^4; the
    d3-weighted r23, r25 appear as ``d_i/(kappa_j d3) r_{23,25}`` everywhere
    else (same entry: ``d1/(kappa2 d3) r23``; eq. 36: ``d2/(kappa3 d3) r25``);
    "kappa_3 d_3" -> "kappa_1^3" is a plausible glyph misread.
R2. Eq. (40) K_{d2 k1}: the OCR repeats the last line of this entry six
    times with variations (an OCR loop); the FIRST copy is used:
    ``... + d1/kappa2^3 r6 + d1/kappa2 (d1/kappa1 + d2/kappa2) sin(d1 kappa2)
    - d1 (d1+d2)/(kappa2 kappa1) sin((d1+d2) kappa2)``; later copies show
    ``... sin(d1 kappa2)`` in the last term and ``d1/kappa1 r6``.
R3. Eq. (40): OCR ``+ d1/kappa2^3 r6`` -> ``+ d1/kappa3^2 r6``.  The OCR
    term is m^5 (others m^4); the other r6 terms read ``d2/kappa3^2 r6``
    (eq. 41) and ``d3/kappa3 r6`` inside m/(d kappa3) (eq. 42).  Of the
    dimensionally valid candidates (d1/kappa3^2, d1/(kappa2 kappa3),
    d1/(kappa1 kappa3)) only d1/kappa3^2 agrees with the quadrature of
    eq. (12)/(17) (the others leave relative errors of 1.5-3 in this entry).
R4. Eq. (46) K_{d3 k3}: OCR prefactor ``m/(d kappa2^3)`` -> ``m/(d kappa3^3)``.
    Eq. (136) (time derivative of M36) lists partials of K_{d3 k3} with
    respect to d1, d2, d3, kappa3 only, so the entry cannot depend on kappa2;
    analogous entries read -r1/k1^3 - 2 r20/k1^3 (eq. 35) and
    -r2/k2^3 - 2 r21/k2^3 (eq. 41).
R5. Eq. (47) K_{k1 k1}: OCR ``+ d1/(kappa1 kappa2) (d2 + d3) r24`` ->
    ``+ d1/(kappa1 kappa2 (d2 + d3)) r24`` (OCR lost the fraction bar; the OCR
    term is m^7, others m^5; eq. 35 has ``d1/(kappa2 (d2+d3)) r24``).
R6. Eq. (47) K_{k1 k1}, last bracket.  OCR:
    ``d1^2 [ d2/k2^2 - d2/(k1 k2) - d3/(k1 k3) + (d3+d2)/k3^2 + d1/(6 k1^2)
    + d1/(6 k1^2) ]`` -- the duplicated last term is an OCR artefact.  Used:
    ``d1^2 [ d2/k2^2 - d2/(k1 k2) - d3/(k1 k3) + d3/k3^2 + (d3+d2)/(2 k1^2)
    + d1/(6 k1^2) ]``.  This is the LEAST certain reconstruction: the
    printed text is visibly corrupted here, so the replacement was chosen
    with the derivation: the residual of the literal reading against the
    quadrature of eq. (12)/(17), least-squares fitted over the 12 monomials
    d1^2 d_j/(k_a k_b), is exactly -d1^3/(6 k1^2) + d1^2 (d2+d3)/(2 k1^2)
    - d1^2 d2/k3^2 (fit residual 4e-16), which is the reading used.  It uses
    the OCR'd glyphs (d3, d2, k3^2, k1^2, 6) and mirrors eqs. (50) and (52)
    (``d2^2 (d2 + 3 d3)/(6 k2^2)`` <-> ``d1^2 (d1 + 3(d2+d3))/(6 k1^2)``,
    ``d3 d2^2/k3^2`` <-> ``d1^2 d3/k3^2``, ``d3^3/6`` <-> ``d1^3/6``).
R7. Eq. (63) r11: OCR ``- sin(d1 + d2)(kappa2 - kappa3)`` read as
    ``- sin((d1 + d2)(kappa2 - kappa3))``; likewise eq. (78) r26
    ``cos(d1 + d2)(kappa2 - kappa3)`` -> ``cos((d1 + d2)(kappa2 - kappa3))``.
R8. Eqs. (107) V55 and (121): OCR ``K_{k2 k2}`` / ``K_{d3}`` read as
    K_{kappa2 kappa2} / K_{d3 d3} (dots lost).
R9. Eq. (15): one of the three ``m/d`` entries is missing in the OCR.

ILLEGIBLE
---------
None left unresolved.  Eq. (40) (OCR loop) and the bracket of eq. (47) are
the only places where the printed glyphs could not be read off directly; see
R2, R3, R6 for what was used.  r12 (eq. 64) is defined but used by no printed
entry (it is returned by :func:`r_functions` anyway).

SUSPECT (in the paper itself, not the OCR)
-------------------------------------------
S1. Units: l-dot(s) = d_i-dot (eq. 20 text) is a speed used as a strain
    rate, so M_dd, M_dk are not in energy units (see "Units" above).  A
    uniform-strain model would use d_i-dot/d_i.
S2. Eq. (3): the tangent angle at sigma is sigma*kappa_i on section i, so the
    backbone tangent jumps at the section boundaries (from d1 k1 to d1 k2 at
    sigma = d1), unlike a constant-curvature chain (Jones-Walker) whose angle
    accumulates; eqs. (4)-(5) (frame rate kappa) hold inside each section
    but not across these jumps.
S3. The slice velocity behind eq. (17) uses P(s) = arc of curvature kappa(s)
    from the base (:func:`slice_position_eq17`), which is not the eq. (6)
    integral with piecewise kappa (:func:`backbone_point`) on sections 2, 3;
    P is even discontinuous at section boundaries.  The printed M follows
    eq. (17), i.e. P, not eq. (6).
S4. Eq. (19) integrates K_2 over [d1, d2] and K_3 over [d2, d3]; the
    r-functions use [d1, d1+d2] and [d1+d2, d] (limits are typos).  Eq. (22)
    repeats the I_212 integral and lacks I_222; eq. (23) lost some lower
    limits (OCR or print).
S5. Not a defect, but worth knowing: the printed V (Appendix B) is not the
    Christoffel-symbol factorisation; it is another one with
    V + V^T = M-dot.  It nevertheless reproduces the Lagrangian Coriolis
    vector, V qd = M-dot qd - dK/dq (checked, see "Checks").
S6. Section 5 quotes the tau_3 input in [Nm] though tau_3 acts on a length.

Numerical reliability in float64
--------------------------------
The closed form divides by high powers of kappa and relies on cancellation
as kappa -> 0; e.g. eq. (52) is (r3 + r22)/kappa3^4 + d3^3/(6 kappa3^2) with
r3 + r22 = -d3^3 kappa3^2/6 + O(kappa^4): two nested cancellations.
Measured against a 50-digit mpmath evaluation of the SAME transcription
(600 random states, d_i ~ U(0.1, 0.4) m, |kappa_i| log-uniform in
[3e-3, 10] 1/m, random signs), with the error of entry (i, j) normalised by
sqrt(|M_ii M_jj|), the worst error is governed by x = min_i |kappa_i| d_i:

    x = min|k_i| d_i :  0.56-1   0.18-0.32  0.10-0.18  0.056-0.1  0.032-0.056  0.018-0.032  0.01-0.018  0.001-0.0018
    worst error      :  7e-15    3e-12      7e-11      8e-10      1e-8         1e-7         6e-7        6e-3

(median error ~ 1e-15 * x^-3.8; worst entries M66, M55, M44, i.e. the
kappa-kappa diagonal).  The ~1e-9 threshold is crossed at x ~ 0.05 (largest x
with an error > 1e-9 seen: 0.041).  For d_i in 0.1-0.4 m this means
|kappa_i| >= 0.5 1/m is safe for every d_i (x >= 0.05), and |kappa_i| in
[1, 10] 1/m gives <= 7e-11.  With |kappa_i| = kappa * U(0.5, 2):
kappa = 10: 2e-13, 3: 8e-13, 1: 2e-10, 0.5: 4e-9, 0.3: 1e-8, 0.1: 2e-6,
0.01: 2e-3, 1e-3: O(100) (garbage).  The partial derivatives used by V lose
about one more digit (jacfwd vs 60-digit finite differences, normalised per
entry): kappa ~ 3: 8e-14, 1: 1e-11, 0.5: 5e-10, 0.3: 1e-8, 0.1: 5e-6; so for
V ask for x >~ 0.1.  Note that Section 5 of the paper simulates near
kappa ~ 0.1 1/m, where float64 keeps only ~6-8 digits of this closed form.
kappa_i = 0 exactly gives nan/inf.  See :data:`RELIABILITY`.

Checks (scratch tests, not in the repo; results at the time of writing)
-----------------------------------------------------------------------
At 64 random states (d_i ~ U(0.1, 0.4) m, |kappa_i| ~ U(1, 10) 1/m, random
signs, qd ~ N(0, 1)), jit + vmap, float64:

* M symmetric exactly; det M > 0 at all states (min eigenvalue 7e-7 with
  m = 1.7 kg).
* (M-dot - 2V) + (M-dot - 2V)^T, with M-dot = jax.jvp of mass_matrix along
  qd: worst entry 1.8e-14 of max|M-dot| (entry (1,1)); every entry < 2e-14.
* V qd - (M-dot qd - dK/dq): worst 3e-15 relative.
* 1/2 qd^T M qd vs Gauss-Legendre (40 points per section and level)
  quadrature of the eq. (12)/(17) |v|^2 model with slice_position_eq17:
  3e-15 relative; all 36 entries of M agree to <= 9e-14 (normalised by
  sqrt(M_ii M_jj)).  With the literal OCR readings the entries (35), (40),
  (46), (47) disagree (relative errors up to 0.45, 12, 200, 9) -- hence
  R1, R3, R4, R5+R6; each reconstruction alone removes its entry's error
  to ~1e-14.  The same
  quadrature with the eq. (6) positions (backbone_point) instead disagrees by
  O(1) in every entry that involves a kappa-dot (SUSPECT S3); with eq. (17)
  exactly as OCR'd (without the R0 term) the kappa-kappa block is off by O(1).
* The 36 V entries in _V_TABLE were compared mechanically (parsed) with the
  OCR text of eqs. (79)-(114): identical.
"""

import jax
import jax.numpy as jnp
import numpy as np

# The closed form relies on heavy cancellation; float32 is useless for it, but
# enabling float64 is the caller's job (no global side effect at import).

__all__ = [
    "PAPER_PARAMS",
    "PAPER_SECTION5_VALUES",
    "EXAMPLE_PARAMS",
    "RELIABILITY",
    "K_ENTRY_NAMES",
    "r_functions",
    "k_entries",
    "mass_matrix",
    "v_matrix",
    "kinetic_energy_closed_form",
    "backbone_point",
    "slice_position_eq17",
    "backbone_curve",
]

#: Numeric parameter values published by the paper (SI).  The paper publishes
#: none: neither the total mass ``m`` nor the cross-section radius ``r``.
PAPER_PARAMS = {}

#: The only numbers Section 5 publishes (not model parameters).
PAPER_SECTION5_VALUES = {
    # first simulation: tau_3 step amplitude, printed as "10^-4 [Nm]"
    "tau3_step_amplitude": 1.0e-4,
    # ... applied "for a duration of 5 seconds"
    "tau3_step_duration_s": 5.0,
    # second simulation: "radii of curvature are approximately 10 [m]"
    # for kappa_1 and kappa_2, i.e. kappa ~ 1/10 1/m
    "approx_radius_of_curvature_k1_k2_m": 10.0,
}

#: NOT from the paper: a convenient total mass of 1 kg.
EXAMPLE_PARAMS = {"m": 1.0}

#: Float64 reliability of the closed form (see module docstring).
RELIABILITY = {
    # worst-case normalised float64 error of M reaches ~1e-9 when
    # x = min_i |kappa_i| d_i falls to about this value (measured, mpmath ref.)
    "min_kappa_times_d_for_1e-9": 0.05,
    # same for the partial derivatives of the K entries (used by v_matrix)
    "min_kappa_times_d_for_1e-9_derivatives": 0.1,
    # for d_i in [0.1, 0.4] m: |kappa_i| at or above this is safe (M)
    "min_abs_kappa_1_per_m_for_d_0.1_to_0.4": 0.5,
    # worst-case error exponent: err ~ 1e-15 * x**-3.8 (median fit)
    "error_exponent": -3.8,
}

#: Order of the 21 distinct entries K_{qi qj} (i <= j) of eq. (25).
K_ENTRY_NAMES = (
    "d1d1",
    "d1d2",
    "d1d3",
    "d1k1",
    "d1k2",
    "d1k3",
    "d2d2",
    "d2d3",
    "d2k1",
    "d2k2",
    "d2k3",
    "d3d3",
    "d3k1",
    "d3k2",
    "d3k3",
    "k1k1",
    "k1k2",
    "k1k3",
    "k2k2",
    "k2k3",
    "k3k3",
)
_VARS = ("d1", "d2", "d3", "k1", "k2", "k3")


# ---------------------------------------------------------------------------
# Backend-agnostic transcription (only +, -, *, /, ** and the passed cos/sin),
# so that the same text can be evaluated in jnp (public API) or in
# high precision (mpmath) for the reliability study.
# ---------------------------------------------------------------------------
def _r_impl(d1, d2, d3, k1, k2, k3, cos, sin):
    """r_1 .. r_26, eqs. (53)-(78); returns a tuple, index 0 is r_1."""
    d = d1 + d2 + d3
    s12 = d1 + d2
    r1 = d1 * cos(d1 * k1) - sin(d1 * k1) / k1  # (53)
    r2 = d2 * cos(d2 * k2) - sin(d2 * k2) / k2  # (54)
    r3 = d3 * cos(d3 * k3) - sin(d3 * k3) / k3  # (55)
    r4 = (cos(d * k3) - cos(d1 * k1 - d * k3)) / (k1 * k3**2)  # (56)
    r5 = 1 - cos(d2 * k2)  # (57)
    r6 = (cos(s12 * k2 - d * k3) - cos(d1 * k2 - d * k3)) / k2  # (58)
    r7 = 1 - cos(d3 * k3)  # (59)
    r8 = (sin(d1 * k2) - sin(s12 * k2)) / (k1 * k2**2)  # (60)
    r9 = (sin(d1 * (k1 - k2)) - sin(d1 * k1 - s12 * k2)) / (k1 * k2**2)  # (61)
    r10 = (sin(d1 * k1 - s12 * k3) - sin(d1 * k1 - d * k3)) / (k1 * k3**2)  # (62)
    r11 = (
        sin(d1 * k2 - s12 * k3)
        - sin(d1 * k2 - d * k3)  # (63), R7
        + sin(s12 * k2 - d * k3)
        - sin(s12 * (k2 - k3))
    ) / (k2 * k3**2)
    r12 = (sin(s12 * k3) - sin(d * k3)) / k3**2  # (64)
    r13 = (cos(d1 * k2) - cos(s12 * k2)) / k2**2  # (65)
    r14 = (cos(s12 * k3) - cos(d * k3)) / k3**2  # (66)
    r15 = (cos(d1 * k1 - s12 * k3) + cos(d1 * k1 - d * k3)) / (k1**2 * k3**2)  # (67)
    r16 = (sin(s12 * k3) - sin(d * k3)) / (k1 * k3**2)  # (68)
    r17 = (cos(s12 * k2 - d1 * k1) - cos(d1 * (k2 - k1))) / (k1**2 * k2**2)  # (69)
    r18 = (cos(d * k3) + cos(s12 * k3)) / (k1**2 * k3**2)  # (70)
    r19 = (sin(d * k3) + sin(s12 * k3)) / k3**2  # (71)
    r20 = -(d2 + d3) * cos(d1 * k1) + d1 + d2 + d3 - sin(d1 * k1) / k1  # (72)
    r21 = -d3 * cos(d2 * k2) + d2 + d3 - sin(d2 * k2) / k2  # (73)
    r22 = d3 - sin(d3 * k3) / k3  # (74)
    r23 = d3 / (k1 * k2) * (cos(s12 * k2) - cos(d1 * k1 - s12 * k2))  # (75)
    r24 = (d2 + d3) / (k1 * k2) * (cos(d1 * (k1 - k2)) - cos(d1 * k2))  # (76)
    r25 = d3 / (k1 * k3) * (cos(d1 * k1 - s12 * k3) - cos(s12 * k3))  # (77)
    r26 = d3 / (k2 * k3) * (cos(d1 * k2 - s12 * k3) - cos(s12 * (k2 - k3)))  # (78), R7
    return (
        r1,
        r2,
        r3,
        r4,
        r5,
        r6,
        r7,
        r8,
        r9,
        r10,
        r11,
        r12,
        r13,
        r14,
        r15,
        r16,
        r17,
        r18,
        r19,
        r20,
        r21,
        r22,
        r23,
        r24,
        r25,
        r26,
    )


def _k_impl(d1, d2, d3, k1, k2, k3, m, cos, sin):
    """The 21 entries K_{qi qj} of Appendix A, eqs. (32)-(52), in K_ENTRY_NAMES order."""
    (
        r1,
        r2,
        r3,
        r4,
        r5,
        r6,
        r7,
        r8,
        r9,
        r10,
        r11,
        r12,
        r13,
        r14,
        r15,
        r16,
        r17,
        r18,
        r19,
        r20,
        r21,
        r22,
        r23,
        r24,
        r25,
        r26,
    ) = _r_impl(d1, d2, d3, k1, k2, k3, cos, sin)
    d = d1 + d2 + d3
    s12 = d1 + d2
    md = m / d

    # (32)
    K_d1d1 = m / (d * k1**2) * r20
    # (33)
    K_d1d2 = md * (r8 + r9 - r23 - r24)
    # (34)
    K_d1d3 = md * (r16 + r10 - r25)
    # (35)  [R1: "- d1/kappa1^3 r25" read as "- d1/(kappa3 d3) r25"]
    K_d1k1 = md * (
        -r1 / k1**3
        - d1 / (k2 * d3) * r23
        - d1 / (k2 * (d2 + d3)) * r24
        - 2 / k1**3 * r20
        - d1 / (k3 * d3) * r25
        - d1 * r4
        + d1 / k1 * ((d3 + d2) / k1 - d2 / k2 - d3 / k3) * sin(d1 * k1)
    )
    # (36)
    K_d1k2 = md * (
        -2 / k2 * r8
        - 2 / k2 * r9
        - d2 / (k3 * d3) * r25
        - d2 * r4
        + r24 / k2
        + (d3 - d2) / (k2 * d3) * r23
        - d2 * d3 / k1 * (1 / k3 - 1 / k2) * sin(d1 * k1)
    )
    # (37)
    K_d1k3 = md * (-2 / k3 * r16 - 2 / k3 * r10 + r25 / k3 - d3 * r4)
    # (38)
    K_d2d2 = m / (d * k2**2) * r21
    # (39)
    K_d2d3 = md * (r26 - r11)
    # (40)  [R2: first of the repeated OCR copies; R3: "d1/kappa2^3 r6" read as "d1/kappa3^2 r6"]
    K_d2k1 = md * (
        r24 / k1
        + d1 / k2**3 * r5
        + d1 / (k3 * d3) * r26
        - d1 / k2 * r13
        + r23 / k1
        + d1 / k1 * r13
        - k1 * k2 * (d1 * (d1 + d2 + d3) / k1 + 1 / (k1**2 * k2) - d1 * d3 / k3) * r8
        - r9 / k1
        + d1 / k3**2 * r6
        + d1 / k2 * (d1 / k1 + d2 / k2) * sin(d1 * k2)
        - d1 * (d1 + d2) / (k2 * k1) * sin(s12 * k2)
    )
    # (41)
    K_d2k2 = md * (
        d2 / (k3 * d3) * r26
        + d2 / k3**2 * r6
        - r2 / k2**3
        - 2 / k2**3 * r21
        + d2 * d3 * k1 * k2 * (1 / k3 - 1 / k2) * r8
    )
    # (42)
    K_d2k3 = m / (d * k3) * (d3 / k3 * r6 - r26 + 2 * r11)
    # (43)
    K_d3d3 = m / (d * k3**2) * r22
    # (44)
    K_d3k1 = md * (
        d1 / k3**3 * r7 - r10 / k1 - r16 / k1 + r25 / k1 + d1 * (1 / k1 - 1 / k3) * (r14 - d3 / k3 * sin(s12 * k3))
    )
    # (45)
    K_d3k2 = md * (d2 / k3**3 * r7 - r26 / k2 + r11 / k2 + d2 * (1 / k2 - 1 / k3) * (r14 - d3 / k3 * sin(s12 * k3)))
    # (46)  [R4: prefactor m/(d kappa2^3) read as m/(d kappa3^3)]
    K_d3k3 = m / (d * k3**3) * (-r3 - 2 * r22)
    # (47)  [R5: r24 coefficient; R6: last bracket]
    K_k1k1 = md * (
        d1 / (k1 * k2 * d3) * r23
        + d1 / (k1 * k2 * (d2 + d3)) * r24
        + d1 / (k1 * k3 * d3) * r25
        + d1 / k1 * r4
        + d1**2 * k1 * (1 / k2 - 1 / k1) * r8
        + d1**2 * k1 * (1 / k3 - 1 / k1) * r16
        + r1 / k1**4
        + r20 / k1**4
        + d1 / k1**2 * (d2 / k2 + d3 / k3 - (d2 + d3) / k1) * sin(d1 * k1)
        + d1**2
        * (d2 / k2**2 - d2 / (k1 * k2) - d3 / (k1 * k3) + d3 / k3**2 + (d3 + d2) / (2 * k1**2) + d1 / (6 * k1**2))
    )
    # (48)
    K_k1k2 = md * (
        ((d2 + d3) / k1**2 + 2 * d1 / k2 * (1 / k2 - 1 / k1)) * r13
        + d2 / k1 * r4
        + d2 / (k1 * k3 * d3) * r25
        + 2 * d2 / (k1 * k2 * d3) * r23
        + (d2 + d3) * r17
        + d1 * d2 * k1 * (2 / k3 - 1 / k2 - 1 / k1) * r16
        + 2 / (k1 * k2) * r9
        + k1 * (-d1 * d2 / k2 + d1 * (d3 + d2) / k1 - d1 * d3 / k3 + 2 / (k1**2 * k2)) * r8
        - d1 / (k2 * k3 * d3) * r26
        - d1 / (k2 * k3**2) * r6
        + d1 / k2**4 * cos(d2 * k2)
        - 2 * d1 * d2 / k2**2 * (1 / k2 - 1 / k1) * sin(s12 * k2)
        - d2 * d3 / k1**2 * (1 / k2 - 1 / k3) * sin(d1 * k1)
        - d1 / k2**4
        + d1 * d2**2 / (2 * k2**2)
        - d1 * d2 * d3 * (1 / (k1 * k3) + 1 / (k2 * k3) - 1 / (k1 * k2) - 2 / k3**2)
    )
    # (49)
    K_k1k3 = md * (
        2 / (k1 * k3) * r10
        + d3 * r18
        - d3 * r15
        + 2 / (k1 * k3) * r16
        - d1 / k3**4 * r7
        + d1 * d3 * (1 / k1 - 1 / k3) * r19
        + 2 * d1 / k3 * (1 / k3 - 1 / k1) * r14
        + d1 * d3**2 / (2 * k3**2)
    )
    # (50)
    K_k2k2 = md * (
        -d2 / (k2 * k3 * d3) * r26
        - d2 / (k2 * k3**2) * r6
        - d2**2 * k1 * (1 / k2 - 1 / k3) * r16
        + r21 / k2**4
        + r2 / k2**4
        + d2 * d3 * k1 * (1 / k2 - 1 / k3) * r8
        + d2**2 * (d2 + 3 * d3) / (6 * k2**2)
        + d3 * d2**2 / k3 * (1 / k3 - 1 / k2)
    )
    # (51)
    K_k2k3 = md * (
        -d2 / k3**4 * r7
        - 2 * d2 / k3 * (1 / k2 - 1 / k3) * r14
        - d3 / (k2 * k3**2) * r6
        + r26 / (k2 * k3)
        - 2 / (k2 * k3) * r11
        - d2 * d3 * (1 / k3 - 1 / k2) * r19
        + d2 * d3**2 / (2 * k3**2)
    )
    # (52)
    K_k3k3 = m / (d * k3**2) * (r3 / k3**2 + d3**3 / 6 + r22 / k3**2)

    return (
        K_d1d1,
        K_d1d2,
        K_d1d3,
        K_d1k1,
        K_d1k2,
        K_d1k3,
        K_d2d2,
        K_d2d3,
        K_d2k1,
        K_d2k2,
        K_d2k3,
        K_d3d3,
        K_d3k1,
        K_d3k2,
        K_d3k3,
        K_k1k1,
        K_k1k2,
        K_k1k3,
        K_k2k2,
        K_k2k3,
        K_k3k3,
    )


def _mass(params):
    try:
        return params["m"]
    except (KeyError, TypeError):
        raise KeyError(
            "params must contain 'm' (total mass of the manipulator in kg, "
            "Property 3 / eq. 2); the paper publishes no value for it, so "
            "PAPER_PARAMS is empty -- pass e.g. EXAMPLE_PARAMS={'m': 1.0}"
        ) from None


def _split(q):
    q = jnp.asarray(q, dtype=jnp.float64)
    return q, tuple(q[i] for i in range(6))


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------
def r_functions(q, params=None):
    """Auxiliary functions r_1 .. r_26 of eqs. (53)-(78).

    Args:
      q: (6,) generalized coordinates (d1, d2, d3 [m], kappa1, kappa2, kappa3 [1/m]).
      params: unused (the r_i are purely kinematic); accepted for a uniform API.

    Returns:
      (26,) float64 array; element ``i-1`` is r_i.  Units vary per function
      (r1-r3, r20-r22: m; r5, r7: 1; r6: m; r12-r14, r19: m^2;
      r4, r8-r11, r16, r23-r26: m^3; r15, r17, r18: m^4).
      r12 (eq. 64) is printed but not used by any Appendix A entry.
    """
    del params
    _, v = _split(q)
    return jnp.stack(_r_impl(*v, jnp.cos, jnp.sin))


def k_entries(q, params):
    """The 21 distinct kinetic-energy coefficients K_{qi qj} (i <= j), eqs. (32)-(52).

    ``K = sum_{i<=j} K_{qi qj} qi-dot qj-dot`` (eq. 25).  Order: K_ENTRY_NAMES.

    Returns:
      (21,) float64 array.
    """
    _, v = _split(q)
    return jnp.stack(_k_impl(*v, _mass(params), jnp.cos, jnp.sin))


_IU = np.array([_VARS.index(n[:2]) for n in K_ENTRY_NAMES])
_JU = np.array([_VARS.index(n[2:]) for n in K_ENTRY_NAMES])
_DIAG = (_IU == _JU).astype(np.float64)


def mass_matrix(q, params):
    """Inertia matrix M(q), eq. (29), entries from Appendix A, eqs. (32)-(78).

    ``M_ii = 2 K_{qi qi}``, ``M_ij = M_ji = K_{qi qj}``.

    Args:
      q: (6,) (d1, d2, d3 [m], kappa1, kappa2, kappa3 [1/m]); kappa_i != 0.
      params: mapping with ``"m"`` (total mass, kg); ``"r"`` ignored.

    Returns:
      (6, 6) float64, symmetric.  Units as printed (see module docstring,
      SUSPECT S1): d-d block kg m^2, d-kappa block kg m^3, kappa-kappa block
      kg m^4.
    """
    K = k_entries(q, params)
    vals = K * (1.0 + _DIAG)
    M = jnp.zeros((6, 6), dtype=K.dtype)
    M = M.at[_IU, _JU].set(vals)
    M = M.at[_JU, _IU].set(vals)
    return M


# Appendix B, eqs. (79)-(114), exactly as printed.  A term "+A/x*y" means
# "+ dK_A/dx * y-dot", with A an Appendix A entry name (K_ENTRY_NAMES).
_V_TABLE = {
    (1, 1): "+d1d1/d1*d1 +d1d1/d2*d2 +d1d1/d3*d3 +d1d1/k1*k1",  # (79)
    (1, 2): "+d1d2/d2*d2 -d2d2/d1*d2 +d1d1/d2*d1 +d1d2/d3*d3 +d1d2/k1*k1 +d1d2/k2*k2 -d2k1/d1*k1 -d2k2/d1*k2",  # (80)
    (1, 3): "+d1d3/d3*d3 -d3d3/d1*d3 +d1d1/d3*d1 +d1d3/d2*d2 -d2d3/d1*d2 +d1d3/k1*k1 "
    "+d1d3/k3*k3 -d3k1/d1*k1 -d3k2/d1*k2",  # (81)
    (1, 4): "+d1k1/k1*k1 -k1k1/d1*k1 +d1d1/k1*d1 +d1k1/d2*d2 +d1k1/d3*d3 +d1k1/k2*k2 +d1k1/k3*k3 -k1k3/d1*k3",  # (82)
    (1, 5): "+d1k2/k2*k2 -k2k2/d1*k2 +d1k2/d2*d2 +d1k2/d3*d3 +d1k2/k1*k1 +d1k2/k3*k3 -k1k2/d1*k1 -k2k3/d1*k3",  # (83)
    (1, 6): "+d1k3/k3*k3 -k3k3/d1*k3 +d1k3/d2*d2 +d1k3/d3*d3 +d1k3/k1*k1 -d2k3/d1*d2 -d3k3/d1*d3",  # (84)
    (2, 1): "+d1d2/d1*d1 -d1d1/d2*d1 +d2d2/d1*d2 +d2k1/d1*k1 +d2k2/d1*k2",  # (85)
    (2, 2): "+d2d2/d1*d1 +d2d2/d2*d2 +d2d2/d3*d3 +d2d2/k2*k2",  # (86)
    (2, 3): "+d2d3/d3*d3 -d3d3/d2*d3 +d2d2/d3*d2 +d1d2/d3*d1 +d2d3/d1*d1 -d1d3/d2*d1 "
    "+d2d3/k2*k2 +d2d3/k3*k3 -d3k1/d2*k1 -d3k2/d2*k2 -d3k3/d2*k3",  # (87)
    (2, 4): "+d2k1/k1*k1 -k1k1/d2*k1 +d2k1/d3*d3 +d2k1/k2*k2 +d2k1/k3*k3 +d1d2/k1*d1 -d1k1/d2*d1 -k1k2/d2*k2",  # (88)
    (2, 5): "+d2k2/k2*k2 -k2k2/d2*k2 +d2d2/k2*d2 +d2k2/d3*d3 +d2k2/k3*k3 +d1d2/k2*d1 -d1k2/d2*d1",  # (89)
    (2, 6): "+d2k3/k3*k3 -k3k3/d2*k3 +d2k3/d1*d1 +d2k3/d3*d3 +d2k3/k2*k2 -d1k3/d2*d1 -k1k3/d2*k1 -k2k3/d2*k2",  # (90)
    (3, 1): "+d1d3/d1*d1 -d1d1/d3*d1 +d3d3/d1*d3 +d2d3/d1*d2 +d3k1/d1*k1 +d3k2/d1*k2",  # (91)
    (3, 2): "+d2d3/d2*d2 -d2d2/d3*d2 +d3d3/d2*d3 +d1d3/d2*d1 -d1d2/d3*d1 +d3k1/d2*k1 +d3k2/d2*k2 +d3k3/d2*k3",  # (92)
    (3, 3): "+d3d3/d1*d1 +d3d3/d2*d2 +d3d3/d3*d3 +d3d3/k3*k3",  # (93)
    (3, 4): "+d3k1/k1*k1 -k1k1/d3*k1 +d3k1/k3*k3 +d1d3/k1*d1 -d1k1/d3*d1 -d2k1/d3*d2 -k1k2/d3*k2",  # (94)
    (3, 5): "+d3k2/k2*k2 -k2k2/d3*k2 +d3k2/k3*k3 -d1k2/d3*d1 +d2d3/k2*d2 -d2k2/d3*d2 -k2k3/d3*k3",  # (95)
    (3, 6): "+d3k3/k3*k3 -k3k3/d3*k3 +d3d3/k3*d3 +d3k3/d1*d1 +d1d3/k3*d1 -d1k3/d3*d1 "
    "+d2d3/k3*d2 -d2k3/d3*d2 -k1k3/d3*k1",  # (96)
    (4, 1): "+d1k1/d1*d1 -d1d1/k1*d1 +k1k1/d1*k1 +k1k3/d1*k3",  # (97)
    (4, 2): "+d2k1/d2*d2 +k1k1/d2*k1 -d1d2/k1*d1 +d1k1/d2*d1 +d2k1/d1*d1 +k1k2/d2*k2",  # (98)
    (4, 3): "+d3k1/d3*d3 +k1k1/d3*k1 -d1d3/k1*d1 +d1k1/d3*d1 +d2k1/d3*d2 +d3k1/d1*d1 +d3k1/d2*d2 +k1k2/d3*k2",  # (99)
    (4, 4): "+k1k1/d1*d1 +k1k1/d2*d2 +k1k1/d3*d3 +k1k1/k1*k1 +k1k1/k2*k2 +k1k1/k3*k3",  # (100)
    (4, 5): "+k1k2/k2*k2 +k1k1/k2*k1 +k1k2/k3*k3 +k1k2/d1*d1 +d1k1/k2*d1 -d1k2/k1*d1 +d2k1/k2*d2",  # (101)
    (4, 6): "+k1k3/k3*k3 +k1k1/k3*k1 +k1k3/d2*d2 +k1k3/d3*d3 +d1k1/k3*d1 -d1k3/k1*d1 +d2k1/k3*d2 +d3k1/k3*d3",  # (102)
    (5, 1): "+d1k2/d1*d1 +k2k2/d1*k2 +k1k2/d1*k1 +k2k3/d1*k3",  # (103)
    (5, 2): "+d2k2/d2*d2 -d2d2/k2*d2 +k2k2/d2*k2 -d1d2/k2*d1 +d1k2/d2*d1 +d2k2/d1*d1",  # (104)
    (5, 3): "+d3k2/d3*d3 +k2k2/d3*k2 +d1k2/d3*d1 -d2d3/k2*d2 +d2k2/d3*d2 +d3k2/d1*d1 +d3k2/d2*d2 +k2k3/d3*k3",  # (105)
    (5, 4): "+k1k2/k1*k1 -k1k1/k2*k1 -d1k1/k2*d1 +d1k2/k1*d1 -d2k1/k2*d2 +k1k2/d2*d2 +k1k2/d3*d3",  # (106)
    (5, 5): "+k2k2/d1*d1 +k2k2/d2*d2 +k2k2/d3*d3 +k2k2/k2*k2 +k2k2/k3*k3",  # (107), R8
    (5, 6): "+k2k3/k3*k3 +k2k2/k3*k2 +k1k2/k3*k1 +k2k3/d2*d2 +d1k2/k3*d1 +d2k2/k3*d2 -d2k3/k2*d2 +d3k2/k3*d3",  # (108)
    (6, 1): "+d1k3/d1*d1 +k3k3/d1*k3 +d2k3/d1*d2 +d3k3/d1*d3",  # (109)
    (6, 2): "+d2k3/d2*d2 +k3k3/d2*k3 +d1k3/d2*d1 +k1k3/d2*k1 +k2k3/d2*k2",  # (110)
    (6, 3): "+d3k3/d3*d3 -d3d3/k3*d3 +k3k3/d3*k3 -d1d3/k3*d1 +d1k3/d3*d1 -d2d3/k3*d2 "
    "+d2k3/d3*d2 +d3k3/d2*d2 +k1k3/d3*k1",  # (111)
    (6, 4): "+k1k3/k1*k1 -k1k1/k3*k1 -d1k1/k3*d1 +d1k3/k1*d1 -d2k1/k3*d2 -d3k1/k3*d3 +k1k3/d1*d1",  # (112)
    (6, 5): "+k2k3/k2*k2 -k2k2/k3*k2 -k1k2/k3*k1 -d1k2/k3*d1 -d2k2/k3*d2 +d2k3/k2*d2 "
    "-d3k2/k3*d3 +k2k3/d1*d1 +k2k3/d3*d3",  # (113)
    (6, 6): "+k3k3/d1*d1 +k3k3/d2*d2 +k3k3/d3*d3 +k3k3/k3*k3",  # (114)
}


def _parse_v_table():
    rows, cols, ents, wrts, rates, signs = [], [], [], [], [], []
    for (i, j), text in _V_TABLE.items():
        for tok in text.split():
            sign = {"+": 1.0, "-": -1.0}[tok[0]]
            ent, rest = tok[1:].split("/")
            wrt, rate = rest.split("*")
            rows.append(i - 1)
            cols.append(j - 1)
            ents.append(K_ENTRY_NAMES.index(ent))
            wrts.append(_VARS.index(wrt))
            rates.append(_VARS.index(rate))
            signs.append(sign)
    return tuple(np.array(a) for a in (rows, cols, ents, wrts, rates, signs))


_V_ROWS, _V_COLS, _V_ENTS, _V_WRTS, _V_RATES, _V_SIGNS = _parse_v_table()


def v_matrix(q, qd, params):
    """Centripetal-Coriolis matrix V(q, qd), eq. (30), entries eqs. (79)-(114).

    Each V_ij is implemented exactly as the printed combination of partial
    derivatives of the Appendix A entries K_{..} times generalized velocities;
    the partials are ``jax.jacfwd`` of :func:`k_entries` (the transcribed
    closed form).  Equation of motion (28): ``M qdd + V qd = tau``.

    Args:
      q: (6,) coordinates.  qd: (6,) velocities (d_i-dot [m/s], kappa_i-dot [1/(m s)]).
      params: mapping with ``"m"``.

    Returns:
      (6, 6) float64.
    """
    q = jnp.asarray(q, dtype=jnp.float64)
    qd = jnp.asarray(qd, dtype=jnp.float64)
    J = jax.jacfwd(lambda x: k_entries(x, params))(q)  # (21, 6): dK_e/dq_w
    terms = _V_SIGNS * J[_V_ENTS, _V_WRTS] * qd[_V_RATES]
    return jnp.zeros((6, 6), dtype=J.dtype).at[_V_ROWS, _V_COLS].add(terms)


def kinetic_energy_closed_form(q, qd, params):
    """Kinetic energy ``1/2 qd^T M(q) qd`` (= eq. 25), scalar float64.

    Units as printed (SUSPECT S1): joule only for the curvature block.
    """
    qd = jnp.asarray(qd, dtype=jnp.float64)
    return 0.5 * qd @ mass_matrix(q, params) @ qd


def _section_starts(d1, d2, d3):
    return (0.0 * d1, d1, d1 + d2, d1 + d2 + d3)


def backbone_point(q, i, sigma, params=None):
    """Backbone position by eq. (6) with eq. (3) and Property 1, as printed.

    ``p(sigma) = int_0^sigma Phi(eta) e_x d eta`` with Phi from eq. (3) and
    kappa(eta) = kappa_j on section j, integrated piecewise:
    ``p = sum_{j<i} [(sin(s_j k_j) - sin(s_{j-1} k_j))/k_j,
                     (cos(s_{j-1} k_j) - cos(s_j k_j))/k_j]
          + [(sin(sigma k_i) - sin(s_{i-1} k_i))/k_i,
             (cos(s_{i-1} k_i) - cos(sigma k_i))/k_i]``
    with s_0 = 0, s_1 = d1, s_2 = d1 + d2, s_3 = d.  The curve is continuous
    but its tangent angle sigma*kappa(sigma) jumps at the section boundaries
    (SUSPECT S2).  NOTE: the printed M does not use this position but
    :func:`slice_position_eq17` (SUSPECT S3).

    Args:
      q: (6,) coordinates.
      i: section index 1, 2 or 3 (the paper's "Link i"; Python int, static).
      sigma: scalar arc length from the base, in [s_{i-1}, s_i] [m]
        (the paper's global sigma, not a section-local coordinate).
      params: unused.

    Returns:
      (2,) float64 (x, z) in the base frame [m]; the base tangent is +x and
      positive kappa bends towards +z.
    """
    del params
    if i not in (1, 2, 3):
        raise ValueError("section index i must be 1, 2 or 3")
    _, (d1, d2, d3, k1, k2, k3) = _split(q)
    sigma = jnp.asarray(sigma, dtype=jnp.float64)
    s = _section_starts(d1, d2, d3)
    k = (k1, k2, k3)
    x = 0.0 * sigma
    z = 0.0 * sigma
    for j in range(i):
        lo = s[j]
        hi = s[j + 1] if j < i - 1 else sigma
        x = x + (jnp.sin(hi * k[j]) - jnp.sin(lo * k[j])) / k[j]
        z = z + (jnp.cos(lo * k[j]) - jnp.cos(hi * k[j])) / k[j]
    return jnp.stack([x, z])


def slice_position_eq17(q, i, sigma, params=None):
    """Slice position implied by the integrand eq. (17) (and thus by Appendix A).

    ``P(sigma) = (sin(sigma k_i)/k_i, (1 - cos(sigma k_i))/k_i)`` for sigma on
    section i: eq. (6) evaluated with the curvature held at kappa(sigma) over
    all of [0, sigma].  Equals :func:`backbone_point` on section 1 only; it is
    discontinuous at the section boundaries (SUSPECT S3).

    Args / Returns: as :func:`backbone_point`.
    """
    del params
    if i not in (1, 2, 3):
        raise ValueError("section index i must be 1, 2 or 3")
    q, v = _split(q)
    ki = v[3 + i - 1]
    sigma = jnp.asarray(sigma, dtype=jnp.float64)
    return jnp.stack([jnp.sin(sigma * ki) / ki, (1.0 - jnp.cos(sigma * ki)) / ki])


def backbone_curve(q, n_per_section=32, params=None, model="eq6"):
    """Sampled backbone for drawing: (3 * n_per_section, 2) points (x, z) [m].

    ``model="eq6"`` uses :func:`backbone_point` (eq. 6 as printed),
    ``model="eq17"`` uses :func:`slice_position_eq17`.  Section i is sampled
    at n_per_section equally spaced sigma in [s_{i-1}, s_i] (end points included).
    """
    fn = {"eq6": backbone_point, "eq17": slice_position_eq17}[model]
    q = jnp.asarray(q, dtype=jnp.float64)
    s = _section_starts(q[0], q[1], q[2])
    t = jnp.linspace(0.0, 1.0, n_per_section)
    pts = []
    for i in (1, 2, 3):
        sig = s[i - 1] + t * (s[i] - s[i - 1])
        pts.append(jax.vmap(lambda sg: fn(q, i, sg, params))(sig))
    return jnp.concatenate(pts, axis=0)
