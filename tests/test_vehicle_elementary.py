"""ehers_vehicle.elementary: branch-free atan, sin, cos, exp against numpy's float64 libm, in ulps."""
import numpy as np
import pytest
from numba import njit

from ehers_vehicle import elementary


@njit(cache=False)  # (numba's cache would not see a change of elementary.py)
def _apply(kind, x, out):
    for i in range(x.shape[0]):
        if kind == 0:
            out[i] = elementary.atan(x[i])
        elif kind == 1:
            out[i] = elementary.sin(x[i])
        elif kind == 2:
            out[i] = elementary.cos(x[i])
        else:
            out[i] = elementary.exp(x[i])


KINDS = {"atan": (0, np.arctan), "sin": (1, np.sin), "cos": (2, np.cos), "exp": (3, np.exp)}


def _ours(name, x):
    out = np.empty_like(x)
    _apply(KINDS[name][0], np.ascontiguousarray(x, dtype=float), out)
    return out


def _ulps(value, reference):
    """|value - reference| in units of the reference's last place (the smallest normal's for tiny ones)."""
    return np.abs(value - reference) / np.spacing(np.maximum(np.abs(reference), np.finfo(float).tiny))


def _samples(rng, scales, n=200_000):
    return [rng.uniform(-s, s, n) for s in scales] + [rng.standard_normal(n) * s for s in scales]


@pytest.mark.parametrize("name, scales, limit_ulp", [
    ("atan", (1e-6, 0.4, 1.0, 2.5, 30.0, 1e6, 1e300), 1.0),
    ("sin", (1e-3, np.pi / 4, 2 * np.pi, 100.0, 1e5), 2.0),
    ("cos", (1e-3, np.pi / 4, 2 * np.pi, 100.0, 1e5), 2.0),
    ("exp", (1e-3, 0.35, 3.0, 50.0, 700.0), 1.0),
])
def test_random_arguments_within_the_stated_ulps(name, scales, limit_ulp):
    rng = np.random.default_rng(11)
    for x in _samples(rng, scales):
        x = np.clip(x, -700.0, 700.0) if name == "exp" else x  # (the normal samples' tails)
        error = _ulps(_ours(name, x), KINDS[name][1](x))
        assert error.max() <= limit_ulp, (name, float(np.abs(x).max()), float(error.max()))


def test_atan_over_all_float64_exponents():
    """Random bit patterns cover every binade from the subnormals to 1.8e308, both signs."""
    bits = np.random.default_rng(12).integers(0, 2**63 - 2**52, 400_000, dtype=np.int64)  # finite, positive
    x = bits.view(np.float64) * np.where(np.arange(bits.size) % 2 == 0, 1.0, -1.0)
    assert _ulps(_ours("atan", x), np.arctan(x)).max() <= 1.0


def test_edge_cases():
    specials = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 2.2e-308, 1e-300, 1e308])
    with np.errstate(all="ignore"):
        for name in ("atan", "exp"):
            ours, reference = _ours(name, specials), KINDS[name][1](specials)
            np.testing.assert_array_equal(ours, reference)  # exact, NaN where numpy has NaN
            assert np.array_equal(np.signbit(ours), np.signbit(reference))
    np.testing.assert_array_equal(_ours("atan", np.array([np.inf, -np.inf])), [np.pi / 2, -np.pi / 2])
    small = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-20])
    np.testing.assert_array_equal(_ours("sin", small), small)  # sin x = x, signed zeros kept
    assert np.signbit(_ours("sin", np.array([-0.0])))[0]
    np.testing.assert_array_equal(_ours("cos", small), np.ones(small.size))
    # beyond the reduction's range (and inf, NaN): NaN, never a wrong number
    outside = np.array([np.inf, -np.inf, np.nan, 2.0**28 * 1.5, -1e300])
    assert np.isnan(_ours("sin", outside)).all() and np.isnan(_ours("cos", outside)).all()
    inside = np.array([2.0**28, -2.0**28, 123456.789])
    assert _ulps(_ours("sin", inside), np.sin(inside)).max() <= 2.0
    # exp: overflow, underflow into the subnormals, and the last finite values
    x = np.array([709.78, 709.79, 710.0, -700.0, -708.4, -720.0, -745.0, -745.2, -746.0, -1e308])
    with np.errstate(over="ignore", under="ignore"):
        ours, reference = _ours("exp", x), np.exp(x)
    normal = (reference >= np.finfo(float).tiny) & np.isfinite(reference)
    assert _ulps(ours[normal], reference[normal]).max() <= 1.0
    tiny = reference < np.finfo(float).tiny
    np.testing.assert_allclose(ours[tiny], reference[tiny], rtol=0, atol=5e-324)  # subnormals: one rounding
    assert np.isinf(ours[[1, 2]]).all() and (ours[[7, 8, 9]] == 0.0).all()


def test_sin_cos_identity_and_quadrants():
    """sin^2 + cos^2 = 1 and the quadrant signs at multiples of pi/4 (k pi/4, k = -40..40)."""
    k = np.arange(-40, 41)
    x = k * (np.pi / 4)
    s, c = _ours("sin", x), _ours("cos", x)
    np.testing.assert_allclose(s * s + c * c, 1.0, rtol=0, atol=4e-16)
    assert _ulps(s[k % 4 != 0], np.sin(x[k % 4 != 0])).max() <= 2.0
    assert _ulps(c[k % 4 != 2], np.cos(x[k % 4 != 2])).max() <= 2.0


def test_atan_coefficients_are_the_committed_fit():
    """_ATAN is the float64 rounding of atan_coefficients' 60-digit fit, whose error keeps atan(t) within
    0.05 ulp of the polynomial's (|t z dP| < ATAN_Z_MAX * 3.2e-17 relative)."""
    pytest.importorskip("mpmath")
    fit = elementary.atan_coefficients()
    assert fit[:-1] == elementary._ATAN
    assert fit[-1] < 3.2e-17


@njit(cache=False)
def _side_by_side(x, out):
    """Row 0..4: atan4, atan16, sin and cos of sincos4 / sincos16, exp4 over x in groups of 16; rows 5..8 the
    scalar atan, sin, cos, exp."""
    for first in range(0, x.shape[0], 16):
        g = [(x[first + 4 * k], x[first + 4 * k + 1], x[first + 4 * k + 2], x[first + 4 * k + 3]) for k in range(4)]
        a16 = elementary.atan16(g[0], g[1], g[2], g[3])
        t16 = elementary.sincos16(g[0], g[1], g[2], g[3])
        for k in range(4):
            a4 = elementary.atan4(g[k])
            s4, c4 = elementary.sincos4(g[k])
            e4 = elementary.exp4(g[k])
            for m in range(4):
                i = first + 4 * k + m
                out[0, i], out[1, i], out[2, i], out[3, i] = a4[m], a16[k][m], s4[m], c4[m]
                out[4, i], out[5, i], out[6, i], out[7, i] = t16[k][0][m], t16[k][1][m], e4[m], 0.0
                out[8, i], out[9, i] = elementary.atan(x[i]), elementary.exp(x[i])
                out[10, i], out[11, i] = elementary.sin(x[i]), elementary.cos(x[i])


def test_side_by_side_variants_are_the_scalar_functions_bit_for_bit():
    """atan4/atan16, sincos4/sincos16 and exp4 (the kernels' interleaved evaluations) give exactly the scalar
    functions' bits, signed zeros, infinities and NaN included."""
    rng = np.random.default_rng(13)
    special = [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-310, -1e-310, 0.41421356237309503, 2.414213562373095,
               1.0, -1.0, 709.8, -745.3, 2.0**28, -2.0**28 - 1.0, np.pi / 4, 1e300]
    x = np.concatenate([special, rng.standard_normal(4000) * 3.0, rng.uniform(-40.0, 40.0, 4000)])
    x = np.concatenate([x, np.zeros(-x.size % 16)])
    out = np.empty((12, x.size))
    _side_by_side(x, out)
    bits = out.view(np.int64)
    for row, scalar in ((0, 8), (1, 8), (2, 10), (3, 11), (4, 10), (5, 11), (6, 9)):
        np.testing.assert_array_equal(bits[row], bits[scalar], err_msg=f"row {row}")
