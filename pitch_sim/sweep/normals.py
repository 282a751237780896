"""``core.noise``'s seeded normals compiled (numba): e(seed, stream, n) for one member
(``normal``, libm's ln, cos and sin) or the pair e(2m), e(2m + 1) for every member of a chunk at
once (``fill_pair``: the same integer arithmetic, then Box–Muller with fdlibm's ln, cos and sin
polynomials in branch-free loops the compiler vectorises across members; each value within
4e-15 of numpy's, ``test_flight.py``; bench/sweep_flight.py prints what a normal costs).
"""

import math

import numpy as np
from numba import njit

GAMMA = np.uint64(0x9E3779B97F4A7C15)
MIX_1, MIX_2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
S30, S27, S31, S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
ONE, TWO = np.uint64(1), np.uint64(2)


@njit(nogil=True, cache=True, error_model="numpy")
def _mix(z):
    z = (z ^ (z >> S30)) * MIX_1
    z = (z ^ (z >> S27)) * MIX_2
    return z ^ (z >> S31)


@njit(nogil=True, cache=True, error_model="numpy")
def normal(key, n):
    """e(seed, stream, n) of the stream with ``key`` (``core.noise`` module doc)."""
    c = np.uint64(n >> 1)
    h1 = _mix(key + (TWO * c + ONE) * GAMMA)
    h2 = _mix(key + (TWO * c + TWO) * GAMMA)
    u1 = (np.float64(h1 >> S11) + 1.0) * 2.0 ** -53
    u2 = np.float64(h2 >> S11) * 2.0 ** -53
    angle = 2.0 * math.pi * u2
    return np.sqrt(-2.0 * np.log(u1)) * (np.cos(angle) if n % 2 == 0 else np.sin(angle))


# fdlibm's kernels: ln(1 + f) on [√½ − 1, √2 − 1] (e_log.c), sin and cos on [0, π/4] (k_sin.c, k_cos.c).
LG1, LG2, LG3, LG4 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01, 2.222219843214978396e-01
LG5, LG6, LG7 = 1.818357216161805012e-01, 1.531383769920937332e-01, 1.479819860511658591e-01
LN2_HI, LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
MANTISSA, EXPONENT_ONE, EXPONENT_HALF = (np.uint64(0x000FFFFFFFFFFFFF), np.uint64(0x3FF0000000000000),
                                         np.uint64(0x3FE0000000000000))
SQRT2_MANTISSA, S52 = np.uint64(0x6A09E667F3BCD), np.uint64(52)
TWO_PI = 2.0 * math.pi


@njit(nogil=True, cache=True, error_model="numpy")
def fill_pair(key, m, even, odd, fa, ia, fb, ib, fc):
    """even[r], odd[r] = e(key[r], 2m), e(key[r], 2m + 1) for every member r (``normal``,
    vectorised); ``fa``/``ia`` and ``fb``/``ib`` are float64 and uint64 views of two scratch
    arrays of key's size, ``fc`` a third (even and odd may be longer)."""
    c = np.uint64(m)
    o1 = (TWO * c + ONE) * GAMMA
    o2 = (TWO * c + TWO) * GAMMA
    _uniform_bits(key, o1, ia, ib)
    for r in range(key.size):
        fc[r] = (_exact(fa[r], fb[r]) + 1.0) * 2.0 ** -53            # u₁ ∈ (0, 1]
    _uniform_bits(key, o2, ia, ib)
    for r in range(key.size):
        even[r] = _exact(fa[r], fb[r]) * 2.0 ** -53                   # u₂ ∈ [0, 1)
        fa[r] = fc[r]
    box_muller(even, odd, fa, ia, fb, ib, fc)


# (AVX2 has no int64 → double conversion, so the compiler converts one number at a time: the
# 53-bit integers go to doubles exactly as 2³²·hi + lo, each half through the bits of 2⁵² + half.)
MAGIC, LOW32, S32, TWO52 = np.uint64(0x4330000000000000), np.uint64(0xFFFFFFFF), np.uint64(32), 2.0 ** 52


@njit(nogil=True, cache=True, error_model="numpy")
def _uniform_bits(key, offset, hi, lo):
    """hi[r], lo[r]: the bits of 2⁵² + the high and low 32 bits of mix(key[r] + offset) >> 11."""
    for r in range(key.size):
        h = _mix(key[r] + offset) >> S11
        hi[r] = (h >> S32) | MAGIC
        lo[r] = (h & LOW32) | MAGIC


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _exact(hi, lo):
    """The integer 2³²·(hi − 2⁵²) + (lo − 2⁵²) (< 2⁵³, exact) from ``_uniform_bits``' halves."""
    return (hi - TWO52) * 4294967296.0 + (lo - TWO52)


# (fastmath "contract" only: a multiply and the add after it may be one fused multiply-add, which
# Zen 1 runs as one operation; the polynomials' values move by rounding only, still within
# test_flight.py's 4e-15 of numpy; bench/sweep_parts.py gives a pair's cost, 4.6 -> 3.6 ns when
# this came in (0b4fb21). No other fast-math assumption: NaN, inf and order are kept.)
@njit(nogil=True, cache=True, error_model="numpy", fastmath={"contract"})
def box_muller(even, odd, fa, ia, fb, ib, fc):
    """even[r], odd[r] = √(−2 ln u₁)·(cos, sin) 2πu₂ for u₁ = fa[r] ∈ (0, 1] and u₂ = even[r] ∈
    [0, 1): u₁ = 2ᵏ·x with x ∈ [√½, √2) from its bits, ln u₁ = k·ln 2 + ln x; 2πu₂ folded exactly
    in u to [0, ⅛] (cos and sin there, swapped for the rest of [0, ¼]). ``fb`` and ``fc`` are
    overwritten (each loop writes memory it does not read, so that it vectorises)."""
    for r in range(fa.size):
        bits = ia[r]
        mantissa = bits & MANTISSA
        big = mantissa > SQRT2_MANTISSA
        ib[r] = mantissa | (EXPONENT_HALF if big else EXPONENT_ONE)
        fc[r] = np.float64(np.int64(bits >> S52) - (1022 if big else 1023))
    for r in range(fa.size):
        k = fc[r]
        f = fb[r] - 1.0
        s = f / (2.0 + f)
        z = s * s
        w = z * z
        big_r = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7))) + w * (LG2 + w * (LG4 + w * LG6))
        hfsq = 0.5 * f * f
        log_u1 = k * LN2_HI - ((hfsq - (s * (hfsq + big_r) + k * LN2_LO)) - f)
        u = even[r]
        sin_negative = u > 0.5  # sin(2π(1 − v)) = −sin 2πv, cos unchanged
        v = 1.0 - u if sin_negative else u
        cos_negative = v > 0.25  # cos(π − 2πv) = −cos 2πv, sin unchanged
        v = 0.5 - v if cos_negative else v
        swap = v > 0.125  # cos and sin of π/2 − x
        x = TWO_PI * (0.25 - v if swap else v)
        x2 = x * x
        sin = x + x * x2 * (S1 + x2 * (S2 + x2 * (S3 + x2 * (S4 + x2 * (S5 + x2 * S6)))))
        cos = 1.0 - 0.5 * x2 + x2 * x2 * (C1 + x2 * (C2 + x2 * (C3 + x2 * (C4 + x2 * (C5 + x2 * C6)))))
        cos_value = sin if swap else cos
        sin_value = cos if swap else sin
        radius = np.sqrt(-2.0 * log_u1)
        even[r] = radius * (-cos_value if cos_negative else cos_value)
        odd[r] = radius * (-sin_value if sin_negative else sin_value)
