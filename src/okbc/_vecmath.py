"""``exp`` and ``cos(pi x)`` for numba loops that LLVM vectorises.

The C library's ``exp`` and ``cos`` are calls numba cannot vectorise (about 6 ns and 14-28 ns
each here), and the bases call them once per feature per step. These are range reduction plus a
polynomial, with explicit fused multiply-adds and no branches, so a loop over an array of
arguments runs several at once (about 2 ns and 1.5 ns). They are deterministic: the same bits
whether inlined, vectorised or called alone, on both of okbc's paths.

:func:`exp` reduces x = n ln 2 + r with |r| <= ln 2 / 2 (Cody and Waite's two-part ln 2, each
product fused) and evaluates e^r by its Taylor series to degree 13 (truncation below 1e-17
relative), then scales by 2^n in two halves, so that results in the subnormal range are rounded
once. Within 1 ulp of the exact value, as libm's is (``tests/test_vecmath.py`` measures both
against mpmath); 0 below about -745.13, inf above about 709.78, NaN for NaN.

:func:`cospi` is cos(pi t) with an exact reduction: t minus the nearest even integer is exact,
and so is the quarter-period reduction to |y| <= 1/4, where cos(pi y) and sin(pi y) are Taylor
polynomials in y^2 (coefficients pi^2k / (2k)!, correctly rounded) and the quadrant picks one
with its sign. Within 2 ulp of the exact cos(pi t) for |t| < 2^51; ``math.cos(math.pi * t)``
is off by up to 4e4 ulp there (pi * t rounds before the cosine sees it).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic

from okbc._jit import njit


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with one rounding (LLVM's fma: the hardware instruction where there is one)."""

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def from_bits(typingctx, bits):
    """The float64 whose IEEE-754 bits are the int64 ``bits``."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


LOG2_E = 1.4426950408889634
LN2_HIGH = float.fromhex("0x1.62e42fee00000p-1")  # ln 2's leading 32 bits: n * LN2_HIGH is exact
LN2_LOW = float.fromhex("0x1.a39ef35793c76p-33")  # the rest of ln 2
# |x| beyond this gives 0 or inf whatever n is; clamping first keeps 2^n's halves normal.
EXP_CLAMP = 1400.0
E1, E2, E3, E4, E5, E6, E7, E8, E9, E10, E11, E12, E13 = (
    1.0 / math.factorial(k) for k in range(1, 14)
)
# cos(pi y) = sum C_k y^2k and sin(pi y) = y sum S_k y^2k, |y| <= 1/4: the terms left out are
# below 1e-18 relative.
C0, C1, C2, C3, C4, C5, C6, C7, C8 = (
    float.fromhex(h)
    for h in (
        "0x1.0000000000000p+0",
        "-0x1.3bd3cc9be45dep+2",
        "0x1.03c1f081b5ac4p+2",
        "-0x1.55d3c7e3cbffap+0",
        "0x1.e1f506891babbp-3",
        "-0x1.a6d1f2a204a8cp-6",
        "0x1.f9d38a3763cc3p-10",
        "-0x1.b6e24f44b128fp-14",
        "0x1.20c62c2f2d7f5p-18",
    )
)
S0, S1, S2, S3, S4, S5, S6, S7, S8 = (
    float.fromhex(h)
    for h in (
        "0x1.921fb54442d18p+1",
        "-0x1.4abbce625be53p+2",
        "0x1.466bc6775aae2p+1",
        "-0x1.32d2cce62bd86p-1",
        "0x1.50783487ee782p-4",
        "-0x1.e3074fde8871fp-8",
        "0x1.e8f434d018d63p-12",
        "-0x1.6fadb9f155744p-16",
        "0x1.aaec32af93359p-21",
    )
)


@njit(cache=True, inline="always")
def exp(x):
    """e^x, within 1 ulp (module docstring)."""
    y = min(max(x, -EXP_CLAMP), EXP_CLAMP)
    n = np.rint(y * LOG2_E)
    r = fma(-n, LN2_LOW, fma(-n, LN2_HIGH, y))
    p = fma(E13, r, E12)
    p = fma(p, r, E11)
    p = fma(p, r, E10)
    p = fma(p, r, E9)
    p = fma(p, r, E8)
    p = fma(p, r, E7)
    p = fma(p, r, E6)
    p = fma(p, r, E5)
    p = fma(p, r, E4)
    p = fma(p, r, E3)
    p = fma(p, r, E2)
    p = fma(p, r, E1)
    p = fma(p, r, 1.0)
    k = np.int64(n)
    half = k >> 1  # 2^n = 2^half 2^(n - half), each a normal float
    value = p * from_bits((half + 1023) << 52) * from_bits((k - half + 1023) << 52)
    return value if x == x else x


@njit(cache=True, inline="always")
def cospi(t):
    """cos(pi t), within 2 ulp for |t| < 2^51 (module docstring)."""
    r = t - 2.0 * np.rint(0.5 * t)  # in [-1, 1], exact
    m = np.rint(2.0 * r)
    y = fma(-0.5, m, r)  # in [-1/4, 1/4], exact
    z = y * y
    c = fma(C8, z, C7)
    c = fma(c, z, C6)
    c = fma(c, z, C5)
    c = fma(c, z, C4)
    c = fma(c, z, C3)
    c = fma(c, z, C2)
    c = fma(c, z, C1)
    c = fma(c, z, C0)
    s = fma(S8, z, S7)
    s = fma(s, z, S6)
    s = fma(s, z, S5)
    s = fma(s, z, S4)
    s = fma(s, z, S3)
    s = fma(s, z, S2)
    s = fma(s, z, S1)
    s = fma(s, z, S0) * y
    quarter = np.int64(m)  # cos(pi (y + m/2)): c, -s, -c, s for m = 0, 1, 2, 3 mod 4
    value = s if quarter & 1 else c
    return -value if (quarter + 1) & 2 else value
