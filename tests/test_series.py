"""dynamo._core.series: sinc and cosc and their first three derivatives against mpmath."""

import jax
import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest

from dynamo._core.series import SERIES_RADIUS, cosc, sinc

POINTS = [
    0.0,
    1e-12,
    -1e-12,
    1e-6,
    -1e-3,
    0.1,
    -0.5,
    1.05,
    -2.05,
    2.9999999,
    SERIES_RADIUS,
    -3.0000001,
    3.7,
    -6.0,
    30.0,
]


def _mp_sinc(t):
    return mp.mpf(1) if t == 0 else mp.sin(t) / t


def _mp_cosc(t):
    return mp.mpf(1) / 2 if t == 0 else (1 - mp.cos(t)) / t**2


def _derivs(f):
    """f and its first three derivatives, each vmapped over a 1-D array, jitted."""
    fs = [f]
    for _ in range(3):
        fs.append(jax.grad(lambda x, g=fs[-1]: g(x)))
    return [jax.jit(jax.vmap(g)) for g in fs]


@pytest.mark.parametrize("name, f, ref", [("sinc", sinc, _mp_sinc), ("cosc", cosc, _mp_cosc)])
def test_value_and_three_derivatives_match_mpmath(name, f, ref):
    x = jnp.asarray(POINTS)
    # 80 digits and an explicit step keep the finite-difference reference exact to ~1e-20
    # even where the quotient cancels (1 − cos h at h ~ 1e-10).
    with mp.workdps(80):
        for order, g in enumerate(_derivs(f)):
            got = np.asarray(g(x))
            want = np.array([float(mp.diff(ref, mp.mpf(p), order, h=mp.mpf("1e-10"))) for p in POINTS])
            assert np.all(np.isfinite(got)), (name, order)
            # sinc, cosc and their derivatives are bounded by 1: absolute error
            err = np.abs(got - want)
            assert err.max() <= 5e-16, (name, order, POINTS[int(err.argmax())], err.max())


def test_exact_values_at_zero_and_no_nan_gradients():
    x = jnp.zeros(4)
    assert np.all(np.asarray(sinc(x)) == 1.0) and np.all(np.asarray(cosc(x)) == 0.5)
    hess = jax.jit(jax.vmap(jax.hessian(lambda t: sinc(t) * cosc(2 * t))))(x)
    assert np.all(np.isfinite(np.asarray(hess)))
    # sinc(t) cosc(2t) = (1 − t²/6)(½ − t²/6) + O(t⁴) = ½ − t²/4 + O(t⁴): second derivative −½
    np.testing.assert_allclose(np.asarray(hess), -0.5, rtol=1e-15)


def test_dtype_and_shape_preserved():
    x32 = jnp.linspace(-2, 2, 7, dtype=jnp.float32).reshape(7, 1)
    assert sinc(x32).dtype == jnp.float32 and sinc(x32).shape == (7, 1)
    assert cosc(jnp.asarray(3)).dtype == jnp.result_type(float)
