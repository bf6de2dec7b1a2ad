"""Branch-free atan, sin, cos (sincos) and exp in float64 for the compiled kernels (issue 11).

Why: libm's functions are opaque calls (13-15 ns each; ~230 per member-step of the bus) that LLVM
cannot vectorise or inline. These are numba ``forceinline=True`` functions made of IEEE operations,
selects and explicit fused multiply-adds only: no data-dependent branch and no call, so a loop over
batch members that uses them can vectorise, and every lane of a vector rounds exactly as the scalar code
(the FMA is an explicit ``llvm.fma`` intrinsic, correctly rounded in hardware or in software, never left
to the compiler's contraction). No ``fastmath``: re-association would destroy the argument reductions.

Method (each one a classic textbook scheme; the polynomials of sin, cos and exp are Taylor series whose
coefficients are exact rationals rounded once to float64, truncated where the remainder is below 0.05 ulp of
the result; atan's is a minimax-like fit, half the terms of its Taylor series):

* ``atan``: three-way reduction of |x| to |t| <= tan(pi/8) (t = |x|, (|x| - 1)/(|x| + 1) or -1/|x|,
  chosen by selects; one division: the quotient as numerator times the reciprocal of the denominator, its
  rounding error carried in t_lo) and atan(t) = t + t z P(z), z = t^2, P of degree 10 (11 terms): the
  near-minimax (Chebyshev) fit of (atan(sqrt z) - sqrt z) / z^1.5 on [0, 0.1716] (tan(pi/8)^2 = 0.17157),
  :func:`atan_coefficients`, whose error |P - fit| < 3.2e-17 moves atan(t) by < 5.5e-18 relative (< 0.05
  ulp); pi/4 and pi/2 added in two parts (high + low), the sign copied from x (atan(-0) = -0,
  atan(+-inf) = +-pi/2, NaN stays NaN).
* ``sincos``: Cody-Waite reduction x = k pi/2 + r, |r| <= pi/4, with pi/2 in three float64 parts and
  FMAs, k rounded to nearest by the 1.5 * 2^52 trick; sin r and cos r by their Taylor polynomials
  (to r^17 and r^18), the quadrant applied by selects and sign flips. Defined for |x| <= 2^28 (about
  2.7e8 rad, far beyond any angle of an episode, which is at most two hours long); beyond, and for
  +-inf and NaN, the result is NaN (so a runaway angle becomes a flagged numerical failure, never a
  wrong number).
* ``exp``: x = n ln2 + r, |r| <= ln2/2 (n by the same rounding trick, ln2 in two parts), exp r by its
  Taylor polynomial to r^13, scaled by 2^n as two exact powers of two built from the exponent bits (so
  results down into the subnormal range round once); x > 709.78 gives inf, x < -745.2 gives 0, NaN stays
  NaN.

Side by side: ``atan4``, ``sincos4``, ``exp4`` (a 4-tuple) and ``atan16``, ``sincos16`` (four 4-tuples) run
the same operations as the scalar functions for each value, their polynomial steps interleaved so that the
processor overlaps the independent dependency chains (the kernels' corners and curves); bit for bit the
scalar results (tests/test_vehicle_elementary.py).

Measured accuracy against numpy's float64 libm (tests/test_vehicle_elementary.py counts ulps over
random samples and edge cases; the largest error seen): atan <= 1 ulp over all finite reals; sin and
cos <= 2 ulp for |x| <= 1e5 (<= 1 ulp for |x| <= pi/4); exp <= 1 ulp for |x| <= 700. In the bus model
the angles are small (roll, pitch, slip angles, steer) and the exp argument is p_Kx3 dFz (|dFz| < 3).
"""
from __future__ import annotations

import math
import struct
from fractions import Fraction
from math import factorial, pi

import numpy as np
from llvmlite import ir
from numba import config, njit, types
from numba.extending import intrinsic


# ------------------------------------------------------------------------------------------ intrinsics
@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma: the FMA instruction, or a correctly rounded software fma)."""
    signature = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, sig, args):
        function = builder.module.declare_intrinsic(
            "llvm.fma", [ir.DoubleType()], ir.FunctionType(ir.DoubleType(), [ir.DoubleType()] * 3))
        return builder.call(function, args)

    return signature, codegen


@intrinsic
def copysign(typingctx, magnitude, sign):
    """|magnitude| with the sign bit of ``sign`` (llvm.copysign: a bit operation, also for -0 and NaN)."""
    signature = types.float64(types.float64, types.float64)

    def codegen(context, builder, sig, args):
        function = builder.module.declare_intrinsic(
            "llvm.copysign", [ir.DoubleType()], ir.FunctionType(ir.DoubleType(), [ir.DoubleType()] * 2))
        return builder.call(function, args)

    return signature, codegen


@intrinsic
def float_bits(typingctx, value):
    """The IEEE 754 bit pattern of a float64 as an int64 (a bitcast, no conversion)."""
    signature = types.int64(types.float64)

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return signature, codegen


@intrinsic
def bits_float(typingctx, bits):
    """The float64 whose IEEE 754 bit pattern is the int64 ``bits``."""
    signature = types.float64(types.int64)

    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return signature, codegen


if config.DISABLE_JIT:  # plain Python (NUMBA_DISABLE_JIT=1: debugging, operation counting): the same values
    def fma(a, b, c):  # noqa: F811 (exactly rounded only for floats whose product is exact; a debugging aid)
        return a * b + c

    def copysign(magnitude, sign):  # noqa: F811
        return math.copysign(magnitude, sign)

    def float_bits(value):  # noqa: F811
        return struct.unpack("<q", struct.pack("<d", value))[0]

    def bits_float(bits):  # noqa: F811
        return struct.unpack("<d", struct.pack("<q", bits))[0]


# ---------------------------------------------------------------------------------------- coefficients
def _taylor(first: int, step: int, count: int, term) -> tuple[float, ...]:
    return tuple(float(term(first + step * i, i)) for i in range(count))


#: atan(t) = t + t z (A0 + A1 z + ... + A10 z^10), z = t^2 <= 0.1716: the float64 roundings of
#: :func:`atan_coefficients` (near -1/3, 1/5, -1/7, ... at first: the Taylor series' leading terms)
_ATAN = (-0.3333333333333333, 0.19999999999995513, -0.1428571428466518, 0.11111111015146714,
         -0.0909090457366906, 0.07692183087342026, -0.06664509989818045, 0.058581362519061465,
         -0.05085383488842831, 0.03922974453661223, -0.019174543572021332)
ATAN_Z_MAX = 0.1716  # the fit's interval [0, ATAN_Z_MAX] in z = t^2 (tan(pi/8)^2 = 0.171573 and rounding)


def atan_coefficients(terms: int = 11) -> tuple[float, ...]:
    """The Chebyshev (near-minimax) fit of P(z) = (atan(sqrt z) - sqrt z) / z^1.5 on [0, ATAN_Z_MAX] in
    60-digit arithmetic (mpmath.chebyfit), lowest power first, each rounded once to float64; its maximum
    error (mpmath's estimate: 3.2e-17 for 11 terms) is returned last. Run once to make ``_ATAN`` (the
    test checks the committed values against it); mpmath (sympy's dependency) is needed only here."""
    import mpmath

    with mpmath.workdps(60):
        def p(z):
            if z == 0:
                return mpmath.mpf(-1) / 3
            t = mpmath.sqrt(z)
            return (mpmath.atan(t) - t) / (z * t)

        poly, error = mpmath.chebyfit(p, [0, mpmath.mpf(str(ATAN_Z_MAX))], terms, error=True)
        return tuple(float(c) for c in reversed(poly)) + (float(error),)
#: sin r = r + r z (S0 + S1 z + ...): S_i = (-1)^(i+1) / (2 i + 3)!
_SIN = _taylor(3, 2, 8, lambda n, i: Fraction((-1) ** (i + 1), factorial(n)))
#: cos r = 1 - z/2 + z^2 (C0 + C1 z + ...): C_i = (-1)^i / (2 i + 4)!
_COS = _taylor(4, 2, 8, lambda n, i: Fraction((-1) ** i, factorial(n)))
#: exp r = 1 + r + r^2 (E0 + E1 r + ...): E_i = 1 / (i + 2)!
_EXP = _taylor(2, 1, 12, lambda n, i: Fraction(1, factorial(n)))

A0, A1, A2, A3, A4, A5, A6, A7, A8, A9, A10 = _ATAN
S0, S1, S2, S3, S4, S5, S6, S7 = _SIN
C0, C1, C2, C3, C4, C5, C6, C7 = _COS
E0, E1, E2, E3, E4, E5, E6, E7, E8, E9, E10, E11 = _EXP


def _split(value: Fraction, parts: int) -> tuple[float, ...]:
    """``value`` as a sum of float64 parts, each the rounding of what the previous ones left."""
    out = []
    for _ in range(parts):
        out.append(float(value))
        value -= Fraction(out[-1])
    return tuple(out)


# pi to 60 digits (more than three float64 parts need)
_PI = Fraction("3.14159265358979323846264338327950288419716939937510582097494")
_LN2 = Fraction("0.693147180559945309417232121458176568075500134360255254120680")
PIO2_1, PIO2_2, PIO2_3 = _split(_PI / 2, 3)
PIO2_HI, PIO2_LO = _split(_PI / 2, 2)
PIO4_HI, PIO4_LO = _split(_PI / 4, 2)
TWO_OVER_PI = float(2 / _PI)
LN2_HI, LN2_LO = _split(_LN2, 2)
LOG2_E = float(1 / _LN2)
TAN_PI_8 = 0.41421356237309503  # tan(pi/8) = sqrt(2) - 1 (the reduction's switch points; exact values not needed)
TAN_3PI_8 = 2.414213562373095  # tan(3 pi/8) = sqrt(2) + 1
ROUND = 6755399441055744.0  # 1.5 * 2^52: (y + ROUND) - ROUND is y rounded to the nearest integer (|y| < 2^51)
SINCOS_LIMIT = 268435456.0  # 2^28: the largest |x| sincos reduces; beyond it returns NaN
EXP_HIGH = 709.782712893384  # log(max float64): exp overflows to inf beyond
EXP_CLAMP_LOW, EXP_CLAMP_HIGH = -746.0, 710.0  # exp of anything beyond these is 0 or inf anyway
NAN = float("nan")
assert pi == PIO2_HI * 2 and _ATAN[0] == -1.0 / 3.0 and _EXP[0] == 0.5


# ----------------------------------------------------------------------------------------------- atan
@njit(cache=True, forceinline=True)
def _atan_reduce(x):
    """atan's reduction of x: (t, t_lo, base_hi, base_lo, z = t^2) with atan|x| = base + atan(t + t_lo)."""
    a = abs(x)
    big = a > TAN_3PI_8
    mid = a > TAN_PI_8
    numerator = -1.0 if big else (a - 1.0 if mid else a)
    denominator = a if big else (a + 1.0 if mid else 1.0)
    # the rounding errors of a - 1 and a + 1 (fast two-sum: |1| >= |a| or |a| >= |1| picked per case)
    middle = mid and not big
    numerator_lo = (a - (numerator + 1.0)) if middle else 0.0
    denominator_lo = ((1.0 - (denominator - a)) if a > 1.0 else (a - (denominator - 1.0))) if middle else 0.0
    reciprocal = 1.0 / denominator  # (1 for the small range, 1/|x| for the big one: t exact or rounded once)
    t = numerator * reciprocal
    # in the middle range t's own rounding error and the two above, to first order: the exact quotient is
    # t + t_lo (elsewhere t is exact, or its error is < 0.25 ulp of the result near pi/2)
    t_lo = (fma(-t, denominator, numerator) + numerator_lo - t * denominator_lo) * reciprocal
    t_lo = t_lo if middle else 0.0
    base_hi = PIO2_HI if big else (PIO4_HI if mid else 0.0)
    base_lo = PIO2_LO if big else (PIO4_LO if mid else 0.0)
    return t, t_lo, base_hi, base_lo, t * t


@njit(cache=True, forceinline=True)
def _atan_finish(x, reduced, p):
    """atan x from its reduction and P(z) (:func:`atan`)."""
    t, t_lo, base_hi, base_lo, z = reduced
    # atan(t + t_lo) = atan(t) + t_lo / (1 + z) + O(t_lo^2); 1 / (1 + z) ~ 1 - z (the correction is < 1 ulp)
    result = base_hi + (t + fma(t * z, p, base_lo + fma(-t_lo, z, t_lo)))
    return copysign(result, x)


@njit(cache=True, forceinline=True)
def atan(x):
    """Arc tangent (rad) of a float64, branch-free (module docstring: method and accuracy)."""
    reduced = _atan_reduce(x)
    z = reduced[4]
    p = fma(z, A10, A9)
    p = fma(z, p, A8)
    p = fma(z, p, A7)
    p = fma(z, p, A6)
    p = fma(z, p, A5)
    p = fma(z, p, A4)
    p = fma(z, p, A3)
    p = fma(z, p, A2)
    p = fma(z, p, A1)
    p = fma(z, p, A0)
    return _atan_finish(x, reduced, p)


@njit(cache=True, forceinline=True)
def _fma4(z, p, c):
    """fma(z_i, p_i, c) of two 4-tuples and a constant, element by element."""
    return fma(z[0], p[0], c), fma(z[1], p[1], c), fma(z[2], p[2], c), fma(z[3], p[3], c)


@njit(cache=True, forceinline=True)
def atan4(x):
    """:func:`atan` of the four values of a 4-tuple, their polynomials evaluated side by side (four
    independent dependency chains in one instruction stream: the processor overlaps them; the same
    operations as four calls of :func:`atan`, so the same numbers to the bit)."""
    r0, r1, r2, r3 = _atan_reduce(x[0]), _atan_reduce(x[1]), _atan_reduce(x[2]), _atan_reduce(x[3])
    z = (r0[4], r1[4], r2[4], r3[4])
    p = (fma(z[0], A10, A9), fma(z[1], A10, A9), fma(z[2], A10, A9), fma(z[3], A10, A9))
    p = _fma4(z, p, A8)
    p = _fma4(z, p, A7)
    p = _fma4(z, p, A6)
    p = _fma4(z, p, A5)
    p = _fma4(z, p, A4)
    p = _fma4(z, p, A3)
    p = _fma4(z, p, A2)
    p = _fma4(z, p, A1)
    p = _fma4(z, p, A0)
    return (_atan_finish(x[0], r0, p[0]), _atan_finish(x[1], r1, p[1]), _atan_finish(x[2], r2, p[2]),
            _atan_finish(x[3], r3, p[3]))


@njit(cache=True, forceinline=True)
def _atan_reduce4(x):
    return _atan_reduce(x[0]), _atan_reduce(x[1]), _atan_reduce(x[2]), _atan_reduce(x[3])


@njit(cache=True, forceinline=True)
def _atan_finish4(x, r, p):
    return (_atan_finish(x[0], r[0], p[0]), _atan_finish(x[1], r[1], p[1]), _atan_finish(x[2], r[2], p[2]),
            _atan_finish(x[3], r[3], p[3]))


@njit(cache=True, forceinline=True)
def _z4(r):
    return r[0][4], r[1][4], r[2][4], r[3][4]


@njit(cache=True, forceinline=True)
def _start4(z, c1, c0):
    return fma(z[0], c1, c0), fma(z[1], c1, c0), fma(z[2], c1, c0), fma(z[3], c1, c0)


@njit(cache=True, forceinline=True)
def atan16(a, b, c, d):
    """:func:`atan4` of four 4-tuples at once, the sixteen polynomials step by step side by side (the same
    numbers as sixteen :func:`atan` calls)."""
    ra, rb, rc, rd = _atan_reduce4(a), _atan_reduce4(b), _atan_reduce4(c), _atan_reduce4(d)
    za, zb, zc, zd = _z4(ra), _z4(rb), _z4(rc), _z4(rd)
    pa, pb, pc, pd = _start4(za, A10, A9), _start4(zb, A10, A9), _start4(zc, A10, A9), _start4(zd, A10, A9)
    pa, pb, pc, pd = _fma4(za, pa, A8), _fma4(zb, pb, A8), _fma4(zc, pc, A8), _fma4(zd, pd, A8)
    pa, pb, pc, pd = _fma4(za, pa, A7), _fma4(zb, pb, A7), _fma4(zc, pc, A7), _fma4(zd, pd, A7)
    pa, pb, pc, pd = _fma4(za, pa, A6), _fma4(zb, pb, A6), _fma4(zc, pc, A6), _fma4(zd, pd, A6)
    pa, pb, pc, pd = _fma4(za, pa, A5), _fma4(zb, pb, A5), _fma4(zc, pc, A5), _fma4(zd, pd, A5)
    pa, pb, pc, pd = _fma4(za, pa, A4), _fma4(zb, pb, A4), _fma4(zc, pc, A4), _fma4(zd, pd, A4)
    pa, pb, pc, pd = _fma4(za, pa, A3), _fma4(zb, pb, A3), _fma4(zc, pc, A3), _fma4(zd, pd, A3)
    pa, pb, pc, pd = _fma4(za, pa, A2), _fma4(zb, pb, A2), _fma4(zc, pc, A2), _fma4(zd, pd, A2)
    pa, pb, pc, pd = _fma4(za, pa, A1), _fma4(zb, pb, A1), _fma4(zc, pc, A1), _fma4(zd, pd, A1)
    pa, pb, pc, pd = _fma4(za, pa, A0), _fma4(zb, pb, A0), _fma4(zc, pc, A0), _fma4(zd, pd, A0)
    return _atan_finish4(a, ra, pa), _atan_finish4(b, rb, pb), _atan_finish4(c, rc, pc), _atan_finish4(d, rd, pd)


# -------------------------------------------------------------------------------------------- sin cos
@njit(cache=True, forceinline=True)
def _sin_poly(r, z):
    p = fma(z, S7, S6)
    p = fma(z, p, S5)
    p = fma(z, p, S4)
    p = fma(z, p, S3)
    p = fma(z, p, S2)
    p = fma(z, p, S1)
    p = fma(z, p, S0)
    return fma(r * z, p, r)


@njit(cache=True, forceinline=True)
def _cos_poly(z):
    p = fma(z, C7, C6)
    p = fma(z, p, C5)
    p = fma(z, p, C4)
    p = fma(z, p, C3)
    p = fma(z, p, C2)
    p = fma(z, p, C1)
    p = fma(z, p, C0)
    return _cos_tail(z, p)


@njit(cache=True, forceinline=True)
def _cos_tail(z, p):
    """cos r = 1 - z/2 + z^2 P(z), 1 - z/2 with its rounding error carried."""
    half = 0.5 * z
    w = 1.0 - half
    return w + (((1.0 - w) - half) + (z * z) * p)


@njit(cache=True, forceinline=True)
def _sincos_reduce(x):
    """sincos' reduction: (r, z = r^2, k) with x = k pi/2 + r, |r| <= pi/4 (x outside the limit taken as 0)."""
    xr = x if abs(x) <= SINCOS_LIMIT else 0.0  # (inf and NaN too)
    k = (xr * TWO_OVER_PI + ROUND) - ROUND
    r = fma(-k, PIO2_1, xr)
    r = fma(-k, PIO2_2, r)
    r = fma(-k, PIO2_3, r)
    return r, r * r, k


@njit(cache=True, forceinline=True)
def _sincos_finish(x, k, s, c):
    """(sin x, cos x) from sin r, cos r and the quadrant k (:func:`sincos`)."""
    valid = abs(x) <= SINCOS_LIMIT  # False for inf and NaN too
    half = np.floor(0.5 * k)
    odd = (k - 2.0 * half) != 0.0  # k mod 2
    upper = (half - 2.0 * np.floor(0.5 * half)) != 0.0  # (k div 2) mod 2
    sine = c if odd else s
    cosine = s if odd else c
    sine = -sine if upper else sine  # quadrants 2, 3: sin negative
    cosine = -cosine if upper != odd else cosine  # quadrants 1, 2: cos negative
    sine = x if x == 0.0 else sine  # sin(-0) = -0
    return (sine if valid else NAN), (cosine if valid else NAN)


@njit(cache=True, forceinline=True)
def sincos(x):
    """(sin x, cos x) of a float64, branch-free, one shared reduction (module docstring)."""
    r, z, k = _sincos_reduce(x)
    return _sincos_finish(x, k, _sin_poly(r, z), _cos_poly(z))


@njit(cache=True, forceinline=True)
def _sin_poly4(r, z):
    """:func:`_sin_poly` of four arguments side by side (the same operations)."""
    p = (fma(z[0], S7, S6), fma(z[1], S7, S6), fma(z[2], S7, S6), fma(z[3], S7, S6))
    p = _fma4(z, p, S5)
    p = _fma4(z, p, S4)
    p = _fma4(z, p, S3)
    p = _fma4(z, p, S2)
    p = _fma4(z, p, S1)
    p = _fma4(z, p, S0)
    return (fma(r[0] * z[0], p[0], r[0]), fma(r[1] * z[1], p[1], r[1]), fma(r[2] * z[2], p[2], r[2]),
            fma(r[3] * z[3], p[3], r[3]))


@njit(cache=True, forceinline=True)
def _cos_poly4(z):
    """:func:`_cos_poly` of four arguments side by side (the same operations)."""
    p = (fma(z[0], C7, C6), fma(z[1], C7, C6), fma(z[2], C7, C6), fma(z[3], C7, C6))
    p = _fma4(z, p, C5)
    p = _fma4(z, p, C4)
    p = _fma4(z, p, C3)
    p = _fma4(z, p, C2)
    p = _fma4(z, p, C1)
    p = _fma4(z, p, C0)
    return (_cos_tail(z[0], p[0]), _cos_tail(z[1], p[1]), _cos_tail(z[2], p[2]), _cos_tail(z[3], p[3]))


@njit(cache=True, forceinline=True)
def sincos4(x):
    """:func:`sincos` of the four values of a 4-tuple side by side: ((sines), (cosines)), the same numbers
    to the bit (:func:`atan4`: four chains overlapped)."""
    r0, r1, r2, r3 = _sincos_reduce(x[0]), _sincos_reduce(x[1]), _sincos_reduce(x[2]), _sincos_reduce(x[3])
    r, z = (r0[0], r1[0], r2[0], r3[0]), (r0[1], r1[1], r2[1], r3[1])
    s, c = _sin_poly4(r, z), _cos_poly4(z)
    f0 = _sincos_finish(x[0], r0[2], s[0], c[0])
    f1 = _sincos_finish(x[1], r1[2], s[1], c[1])
    f2 = _sincos_finish(x[2], r2[2], s[2], c[2])
    f3 = _sincos_finish(x[3], r3[2], s[3], c[3])
    return (f0[0], f1[0], f2[0], f3[0]), (f0[1], f1[1], f2[1], f3[1])


@njit(cache=True, forceinline=True)
def _sincos4_of(x, r, z, reduced, s, c):
    f0 = _sincos_finish(x[0], reduced[0][2], s[0], c[0])
    f1 = _sincos_finish(x[1], reduced[1][2], s[1], c[1])
    f2 = _sincos_finish(x[2], reduced[2][2], s[2], c[2])
    f3 = _sincos_finish(x[3], reduced[3][2], s[3], c[3])
    return (f0[0], f1[0], f2[0], f3[0]), (f0[1], f1[1], f2[1], f3[1])


@njit(cache=True, forceinline=True)
def _sincos_reduce4(x):
    reduced = _sincos_reduce(x[0]), _sincos_reduce(x[1]), _sincos_reduce(x[2]), _sincos_reduce(x[3])
    r = (reduced[0][0], reduced[1][0], reduced[2][0], reduced[3][0])
    z = (reduced[0][1], reduced[1][1], reduced[2][1], reduced[3][1])
    return r, z, reduced


@njit(cache=True, forceinline=True)
def sincos16(a, b, c, d):
    """:func:`sincos4` of four 4-tuples at once (the same numbers): ((sines, cosines) of a, of b, ...)."""
    ra, za, qa = _sincos_reduce4(a)
    rb, zb, qb = _sincos_reduce4(b)
    rc, zc, qc = _sincos_reduce4(c)
    rd, zd, qd = _sincos_reduce4(d)
    sa, sb, sc, sd = _start4(za, S7, S6), _start4(zb, S7, S6), _start4(zc, S7, S6), _start4(zd, S7, S6)
    ca, cb, cc, cd = _start4(za, C7, C6), _start4(zb, C7, C6), _start4(zc, C7, C6), _start4(zd, C7, C6)
    sa, sb, sc, sd = _fma4(za, sa, S5), _fma4(zb, sb, S5), _fma4(zc, sc, S5), _fma4(zd, sd, S5)
    ca, cb, cc, cd = _fma4(za, ca, C5), _fma4(zb, cb, C5), _fma4(zc, cc, C5), _fma4(zd, cd, C5)
    sa, sb, sc, sd = _fma4(za, sa, S4), _fma4(zb, sb, S4), _fma4(zc, sc, S4), _fma4(zd, sd, S4)
    ca, cb, cc, cd = _fma4(za, ca, C4), _fma4(zb, cb, C4), _fma4(zc, cc, C4), _fma4(zd, cd, C4)
    sa, sb, sc, sd = _fma4(za, sa, S3), _fma4(zb, sb, S3), _fma4(zc, sc, S3), _fma4(zd, sd, S3)
    ca, cb, cc, cd = _fma4(za, ca, C3), _fma4(zb, cb, C3), _fma4(zc, cc, C3), _fma4(zd, cd, C3)
    sa, sb, sc, sd = _fma4(za, sa, S2), _fma4(zb, sb, S2), _fma4(zc, sc, S2), _fma4(zd, sd, S2)
    ca, cb, cc, cd = _fma4(za, ca, C2), _fma4(zb, cb, C2), _fma4(zc, cc, C2), _fma4(zd, cd, C2)
    sa, sb, sc, sd = _fma4(za, sa, S1), _fma4(zb, sb, S1), _fma4(zc, sc, S1), _fma4(zd, sd, S1)
    ca, cb, cc, cd = _fma4(za, ca, C1), _fma4(zb, cb, C1), _fma4(zc, cc, C1), _fma4(zd, cd, C1)
    sa, sb, sc, sd = _fma4(za, sa, S0), _fma4(zb, sb, S0), _fma4(zc, sc, S0), _fma4(zd, sd, S0)
    ca, cb, cc, cd = _fma4(za, ca, C0), _fma4(zb, cb, C0), _fma4(zc, cc, C0), _fma4(zd, cd, C0)
    return (_sincos4_of(a, ra, za, qa, _sin_tail4(ra, za, sa), _cos_tail4(za, ca)),
            _sincos4_of(b, rb, zb, qb, _sin_tail4(rb, zb, sb), _cos_tail4(zb, cb)),
            _sincos4_of(c, rc, zc, qc, _sin_tail4(rc, zc, sc), _cos_tail4(zc, cc)),
            _sincos4_of(d, rd, zd, qd, _sin_tail4(rd, zd, sd), _cos_tail4(zd, cd)))


@njit(cache=True, forceinline=True)
def _sin_tail4(r, z, p):
    return (fma(r[0] * z[0], p[0], r[0]), fma(r[1] * z[1], p[1], r[1]), fma(r[2] * z[2], p[2], r[2]),
            fma(r[3] * z[3], p[3], r[3]))


@njit(cache=True, forceinline=True)
def _cos_tail4(z, p):
    return _cos_tail(z[0], p[0]), _cos_tail(z[1], p[1]), _cos_tail(z[2], p[2]), _cos_tail(z[3], p[3])


@njit(cache=True, forceinline=True)
def sin(x):
    """sin x (rad) of a float64 (:func:`sincos`)."""
    return sincos(x)[0]


@njit(cache=True, forceinline=True)
def cos(x):
    """cos x (rad) of a float64 (:func:`sincos`)."""
    return sincos(x)[1]


# ------------------------------------------------------------------------------------------------ exp
@njit(cache=True, forceinline=True)
def _exp_reduce(x):
    """exp's reduction: (shifted, r) with x = n ln2 + r, n in the low bits of ``shifted``."""
    xc = EXP_CLAMP_LOW if x < EXP_CLAMP_LOW else (EXP_CLAMP_HIGH if x > EXP_CLAMP_HIGH else x)
    xc = xc if x == x else 0.0  # NaN: compute anything finite, return NaN below
    shifted = xc * LOG2_E + ROUND
    n = shifted - ROUND
    r = fma(-n, LN2_HI, xc)
    r = fma(-n, LN2_LO, r)
    return shifted, r


@njit(cache=True, forceinline=True)
def _exp_finish(x, shifted, r, p):
    """e^x from the reduction and the polynomial P(r) (:func:`exp`)."""
    e = 1.0 + fma(r * r, p, r)
    # 2^n = 2^m1 2^m2 with m1 = n >> 1, m2 = n - m1, both exact normal powers of two for n in [-1077, 1025]
    integer = float_bits(shifted) - float_bits(ROUND)  # n as an int64 (the low bits of the shifted sum)
    m1 = integer >> 1
    m2 = integer - m1
    result = (e * bits_float((m1 + 1023) << 52)) * bits_float((m2 + 1023) << 52)
    return result if x == x else x


@njit(cache=True, forceinline=True)
def exp(x):
    """e^x of a float64, branch-free (module docstring)."""
    shifted, r = _exp_reduce(x)
    p = fma(r, E11, E10)
    p = fma(r, p, E9)
    p = fma(r, p, E8)
    p = fma(r, p, E7)
    p = fma(r, p, E6)
    p = fma(r, p, E5)
    p = fma(r, p, E4)
    p = fma(r, p, E3)
    p = fma(r, p, E2)
    p = fma(r, p, E1)
    p = fma(r, p, E0)
    return _exp_finish(x, shifted, r, p)


@njit(cache=True, forceinline=True)
def exp4(x):
    """:func:`exp` of the four values of a 4-tuple, the polynomials side by side (the same numbers)."""
    q0, q1, q2, q3 = _exp_reduce(x[0]), _exp_reduce(x[1]), _exp_reduce(x[2]), _exp_reduce(x[3])
    r = (q0[1], q1[1], q2[1], q3[1])
    p = _start4(r, E11, E10)
    p = _fma4(r, p, E9)
    p = _fma4(r, p, E8)
    p = _fma4(r, p, E7)
    p = _fma4(r, p, E6)
    p = _fma4(r, p, E5)
    p = _fma4(r, p, E4)
    p = _fma4(r, p, E3)
    p = _fma4(r, p, E2)
    p = _fma4(r, p, E1)
    p = _fma4(r, p, E0)
    return (_exp_finish(x[0], q0[0], r[0], p[0]), _exp_finish(x[1], q1[0], r[1], p[1]),
            _exp_finish(x[2], q2[0], r[2], p[2]), _exp_finish(x[3], q3[0], r[3], p[3]))
