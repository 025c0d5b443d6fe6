"""The estimator compiled with numba: ``estimate_aligned`` at 2.5-4.2 M samples/s on one core of
this project's host (AMD EPYC Zen 1, AVX2 on 128-bit units, ~1.3 GHz effective; its speed moves by
1.6x between processes; ~10 M/s was measured on an AVX-512 host), and the batch alignment
(:func:`align_batch`) at 10-14 M/s on the Zen 3 host of 2026-12-21.

Why two paths compute the same thing: the numpy functions of ``airdata``, ``flow_angles``,
``static_error``, ``wind`` and ``frames`` are the readable reference of each equation, and
calibration and diagnosis call them piece by piece. Chained over whole arrays, though, they make
~300 elementwise passes over block-sized temporaries per sample (~3-4 M samples/s). This module
computes what ``estimator.estimate_aligned`` computes with them -- the coupled
static-error/Mach/moist-air solution, the three flow-angle models with gain and offset, the
recovery factor, the wind equation with the lever arm, the validity flags and the NaN outputs --
in one compiled call. ``tests/test_twins.py`` holds the two paths equal: the same flags
and NaNs, TAS and wind to ~1e-14 relative in practice (contract 1e-9), flow angles to ~1e-16 rad
(contract 1e-12).

How it is fast: the samples go through in chunks of ``CHUNK`` held in one scratch array (rows of
``N_ROWS``) that stays in the L1/L2 cache, each step a loop over the chunk that LLVM turns into
SIMD code, and only the outputs are written to memory. No load in those loops may sit under a
condition (``x if c else S[...]``, ``a or S[...] <= 0``): LLVM makes it a masked load (vmaskmovpd),
~4x slower on AMD Zen, so the rows are read first and the value picked (:func:`_pick`), and pass
0's state is written out (:func:`_chunk_start`) rather than chosen in every pass. That needs the transcendental functions
as inlinable arithmetic: numba calls the scalar libm otherwise (exp 9 ns, pow 17 ns, tan 8 ns a
call; a fused scalar loop of this estimator measured no faster than numpy, whose ufuncs are SIMD)
and neither SVML (the pip llvmlite is built without it) nor glibc's libmvec is reachable from
numba. So :func:`_exp`, :func:`_log` and :func:`_sincos` are the textbook fdlibm-style
reductions (Cody-Waite with split ln 2 and pi/2) with Taylor polynomials: 1-2 ulp on the domain
used, special values (0, +-inf, NaN, negative) as numpy gives them, and arguments beyond 1e6 rad
(where the 3-part reduction would lose digits) recomputed with libm. The attitude's sines and
cosines come from :func:`_sincos` directly where the numpy path goes through the half-angle
tangent (frames.sincos): equal to rounding. After the first passes the pressures and kappa move
little, and :func:`_chunk_solve` advances the Mach relation's power by short series instead
of a new exp and log. FMA contraction is allowed (``fastmath={"contract"}``: a*b+c rounded once,
no other fast-math assumption, NaN and inf kept), and on AVX-512 CPUs LLVM may use 512-bit
vectors (:func:`_prefer_512_bit_vectors`).

Same stop rule: ``static_error.solve_air_data`` runs its fixed-point passes over a block of
samples and stops when, over the whole block, dps moved by < tol_pa and T_s by < tol_k (at least
``passes``, at most ``max_passes`` passes). The kernel runs each block with a guessed number of
passes (the previous block's), counting the block's moves after every pass; when the rule says
the block should have stopped earlier or later it computes the block again with the right count.
(A per-sample stop would differ from the numpy path by up to the solver's tolerance, ~1e-7
relative in TAS.) The operations that can meet special values (every division a NaN, zero or
infinity can reach) are those of the numpy code, so that a sample's move is NaN in both paths or
in neither and no hostile sample can change a block's pass count.

Physical constants and flag bits come in through the parameter arrays, not as module globals,
because numba's on-disk cache would not notice a change in another module. numba is optional:
:func:`available` says whether the kernel can be used. The first call in a process compiles it
unless numba's cache (``__pycache__`` next to this file) holds it (~0.5 s to load);
:func:`warm_up` does that at start-up for a live node, for the live node's one-scan functions at
the end of this file too (:func:`scan`, :func:`covariance_one`; ~30 s to compile all of them).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from wind_node.physics import constants, kernel_cache
from wind_node.physics.constants import DEG
from wind_node.physics.covariance import JACOBIAN_SOURCES, UA_SOURCES
from wind_node.physics.estimator import (
    ALIGNED_KEYS,
    ALIGNED_STREAMS,
    DPS_MAX,
    MACH_MAX,
    OUTPUT_KEYS,
    PS_MAX,
    Q_SLOW_PER_PA,
    R_MOIST_MAX,
)

if TYPE_CHECKING:
    from subprocess import Popen

    from wind_node.physics.installation import Installation

# Installation as plain numbers (numba cannot take the dataclass): indices into the float array F
F_POLY = 0  # static_error_poly c0..c3 (Pa)
F_DPOLY = 4  # its derivative's coefficients c1, 2 c2, 3 c3
F_BPOLY = 7  # static_error_beta_poly b0..b2
F_APOLY = 10  # static_error_alpha_poly a0..a2
F_STAG = 13  # stagnation_loss * DEG * DEG
F_REC = 14  # temperature_recovery
F_KF = 15  # k_factor k0, k1
F_AV = 17  # aventech_coefficients (9)
F_RA = 26  # radome_alpha (3)
F_RB = 29  # radome_beta (3)
F_GAIN = 32  # alpha_gain, alpha_offset_deg, beta_gain, beta_offset_deg
F_LEVER = 36  # lever_arm x, y, z (FRD, m)
F_MIN_TAS = 39
F_MAX_ANG = 40  # max_flow_angle_deg in rad
F_TOL_PA = 41
F_TOL_K = 42
F_R_DRY = 43
F_KAPPA_DRY = 44
F_MW_MD = 45
F_T0 = 46
F_BOLTON = 47  # Bolton's A (Pa), B, C (K) of airdata.saturation_vapour_pressure
N_F = 50
# ... and into the int array I
I_MODEL = 0  # 0 k_factor, 1 aventech, 2 radome
I_MOIST = 1
I_CUBIC = 2  # static_error_poly has a non-zero c2 or c3: Newton step
I_BPOLY = 3  # beta polynomial present
I_APOLY = 4  # alpha polynomial present
I_STAG = 5  # stagnation loss non-zero
I_LEVER = 6  # lever arm non-zero
I_PASSES = 7
I_MAX_PASSES = 8
I_NAN_INPUT = 9
I_OUT_OF_RANGE = 10
I_LOW_TAS = 11
I_NAN_BITS = 12
I_N_SOURCES = 13  # len(covariance.JACOBIAN_SOURCES): columns of jacobians_one's Jw, Ja
I_N_UA = 14  # its first rows that act through the body air velocity (UA_SOURCES but static_source)
N_I = 15
# numba would freeze module globals into its cache of this file, which does not notice a change of
# covariance.py: the compiled code reads these two from I (pack), not from here
N_SOURCES = len(JACOBIAN_SOURCES)
N_UA = len(UA_SOURCES) - 1  # the first rows, acting through the body air velocity (not static_source)
MODELS = {"k_factor": 0, "aventech": 1, "radome": 2}

OUT_ORDER = OUTPUT_KEYS[1:]  # the estimator's outputs but t: rows of run's outs
IN_ORDER = ALIGNED_KEYS[1 : ALIGNED_KEYS.index("v_d") + 1]  # p_si .. v_d: rows of run's ins

# error: set by disable(); warm, scan_warm, covariance_warm: compiled or loaded in this process
_state = {"error": None, "warm": False, "scan_warm": False, "covariance_warm": False}


def pack(
    inst: Installation,
    flag_bits: Sequence[int],
    passes: int = 2,
    max_passes: int = 6,
    tol_pa: float = 1e-3,
    tol_k: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray]:
    """(F, I): the Installation and solver settings as float64 and int64 arrays for the kernel.

    flag_bits: (NAN_INPUT, OUT_OF_RANGE, LOW_TAS, NAN_BITS) of the estimator.
    """
    model = inst.flow_angle_model
    if model not in MODELS:
        raise ValueError(f"unknown flow_angle_model {model!r}")
    F = np.zeros(N_F)
    poly = [float(c) for c in inst.static_error_poly]
    F[F_POLY : F_POLY + 4] = poly
    F[F_DPOLY : F_DPOLY + 3] = [i * c for i, c in enumerate(poly)][1:]  # as static_error.polyder_val
    F[F_BPOLY : F_BPOLY + 3] = inst.static_error_beta_poly
    F[F_APOLY : F_APOLY + 3] = inst.static_error_alpha_poly
    F[F_STAG] = inst.stagnation_loss * DEG * DEG
    F[F_REC] = inst.temperature_recovery
    F[F_KF : F_KF + 2] = inst.k_factor
    F[F_AV : F_AV + 9] = inst.aventech_coefficients
    F[F_RA : F_RA + 3] = inst.radome_alpha
    F[F_RB : F_RB + 3] = inst.radome_beta
    F[F_GAIN : F_GAIN + 4] = (inst.alpha_gain, inst.alpha_offset_deg, inst.beta_gain, inst.beta_offset_deg)
    F[F_LEVER : F_LEVER + 3] = [float(c) for c in inst.lever_arm]
    F[F_MIN_TAS] = inst.min_tas
    F[F_MAX_ANG] = inst.max_flow_angle_deg * DEG
    F[F_TOL_PA] = tol_pa
    F[F_TOL_K] = tol_k
    F[F_R_DRY] = constants.R_DRY
    F[F_KAPPA_DRY] = constants.KAPPA_DRY
    F[F_MW_MD] = constants.MW_OVER_MD
    F[F_T0] = constants.T0_C
    F[F_BOLTON : F_BOLTON + 3] = constants.BOLTON_A_PA, constants.BOLTON_B, constants.BOLTON_C_K
    I = np.zeros(N_I, dtype=np.int64)  # noqa: E741
    I[I_MODEL] = MODELS[model]
    I[I_MOIST] = bool(inst.moist_air)
    I[I_CUBIC] = any(c != 0.0 for c in poly[2:])
    I[I_BPOLY] = any(c != 0.0 for c in inst.static_error_beta_poly)
    I[I_APOLY] = any(c != 0.0 for c in inst.static_error_alpha_poly)
    I[I_STAG] = inst.stagnation_loss != 0.0
    I[I_LEVER] = any(float(c) != 0.0 for c in inst.lever_arm)
    I[I_PASSES] = passes
    I[I_MAX_PASSES] = max_passes
    I[I_NAN_INPUT], I[I_OUT_OF_RANGE], I[I_LOW_TAS], I[I_NAN_BITS] = flag_bits
    I[I_N_SOURCES], I[I_N_UA] = N_SOURCES, N_UA
    return F, I


def _prefer_512_bit_vectors(numba):
    """Let LLVM use the 512-bit registers of an AVX-512 CPU (~17% faster here).

    LLVM's tuning for Intel server cores asks for 256-bit vectors (against the clock drop of
    older Skylake-SP parts). numba takes the CPU features once, when it first compiles anything
    in the process, so this only acts before that and leaves an explicit NUMBA_CPU_FEATURES
    alone; it then holds for every numba function of the process (correct code either way).
    WINDCOMP_NUMBA_512=0 turns it off.
    """
    if os.environ.get("WINDCOMP_NUMBA_512", "1") == "0" or numba.config.CPU_FEATURES is not None:
        return
    try:
        from llvmlite import binding
        from numba.core import registry

        if "_toplevel_target_context" in registry.cpu_target.__dict__:  # already compiling
            return
        features = binding.get_host_cpu_features()
        if features.get("avx512f"):
            numba.config.CPU_FEATURES = features.flatten() + ",-prefer-256-bit"
    except Exception:  # a numba without these internals: keep its defaults
        return


try:  # numba is optional; without it ``available()`` is False and the numpy path is used
    import numba

    _prefer_512_bit_vectors(numba)

    FASTMATH = {"contract"}
    from llvmlite import ir as _ir
    from numba import types as _types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    _IMPORT_ERROR = None
    jit = numba.njit(cache=True, fastmath=FASTMATH, nogil=True, error_model="numpy")
    # the math functions inlined in numba's IR: LLVM's inliner gives up on them in the big loops,
    # and a loop with a call in it is not vectorised
    inline = numba.njit(cache=True, fastmath=FASTMATH, nogil=True, error_model="numpy", inline="always")
except Exception as exc:  # missing, or built for another numpy: the module still imports
    numba = None
    _IMPORT_ERROR = f"{type(exc).__name__}: {exc}"

    def jit(func):
        return func

    inline = jit

if numba is not None:

    @_intrinsic
    def _bits_to_float(typingctx, x):
        """The float64 whose IEEE bits are the int64 x (a register move, vectorisable)."""

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], _ir.DoubleType())

        return _types.float64(_types.int64), codegen

    @_intrinsic
    def _float_to_bits(typingctx, x):
        """The IEEE bits of the float64 x as an int64."""

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], _ir.IntType(64))

        return _types.int64(_types.float64), codegen

    @_intrinsic
    def _pick(typingctx, c, a, b):
        """a if c else b for float64 a, b as one LLVM select: both are evaluated, so a load
        feeding either stays a plain vector load (numba's ``x if c else y`` is a branch, which
        LLVM turns into a masked load, vmaskmovpd, ~4x slower on AMD Zen)."""

        def codegen(context, builder, signature, args):
            return builder.select(args[0], args[1], args[2])

        return _types.float64(_types.boolean, _types.float64, _types.float64), codegen

    @_intrinsic
    def _fma(typingctx, a, b, c):
        """a * b + c rounded once (LLVM's fma: one instruction where the CPU has FMA, libm's
        correctly rounded fma() where not)."""

        def codegen(context, builder, signature, args):
            d = _ir.DoubleType()
            fn = _cgutils.get_or_insert_function(
                builder.module, _ir.FunctionType(d, [d, d, d]), "llvm.fma.f64"
            )
            return builder.call(fn, args)

        return _types.float64(_types.float64, _types.float64, _types.float64), codegen
else:

    def _bits_to_float(x):
        return float(np.int64(x).view(np.float64))

    def _float_to_bits(x):
        return int(np.float64(x).view(np.int64))

    def _pick(c, a, b):
        return a if c else b

    def _fma(a, b, c):
        from fractions import Fraction

        return float(Fraction(a) * Fraction(b) + Fraction(c))


# --- vectorisable exp, log, tan ------------------------------------------------------------
LN2_HI = 6.93147180369123816490e-01  # ln 2 = LN2_HI + LN2_LO; n * LN2_HI exact for |n| < 2^20
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e00
SQRT2 = 1.4142135623730951
PIO2_1 = 1.57079632673412561417e00  # pi/2 in three parts of 33 bits (fdlibm)
PIO2_2 = 6.07710050630396597660e-11
PIO2_3 = 2.02226624871116645580e-21
TWO_OVER_PI = 6.36619772367581382433e-01
TWO52 = 4503599627370496.0  # 2^52: x + 2^52 holds the integer x (0 <= x < 2^52) in its low bits
TAN_MAX_ARG = 1e6  # beyond, the 3-part reduction loses digits: libm takes over
# Taylor coefficients 1/k!
_F = [1.0 / math.factorial(k) for k in range(20)]
E2, E3, E4, E5, E6, E7, E8, E9, E10, E11, E12, E13 = _F[2:14]
S3, S5, S7, S9, S11, S13, S15, S17 = (_F[k] for k in (3, 5, 7, 9, 11, 13, 15, 17))
C2, C4, C6, C8, C10, C12, C14, C16, C18 = (_F[k] for k in (2, 4, 6, 8, 10, 12, 14, 16, 18))
# atanh series 1/(2k+1): log m = 2 s (1 + s^2/3 + s^4/5 + ...), s = (m-1)/(m+1), |s| <= 0.1716
L3, L5, L7, L9, L11, L13, L15, L17, L19, L21, L23 = (1.0 / k for k in range(3, 24, 2))


@inline
def _exp(x):
    """e^x to 1 ulp: x = n ln2 + r, |r| <= ln2/2, Taylor to r^13, times 2^n in two factors
    (so results down to the subnormals come out); inf above 709.79, 0 below -745.2, NaN kept."""
    n = np.floor(x * INV_LN2 + 0.5)
    n = n if n == n else 0.0  # NaN would make the integer conversion undefined
    n = min(max(n, -1100.0), 1100.0)
    r = (x - n * LN2_HI) - n * LN2_LO
    p = E13 * r + E12
    p = p * r + E11
    p = p * r + E10
    p = p * r + E9
    p = p * r + E8
    p = p * r + E7
    p = p * r + E6
    p = p * r + E5
    p = p * r + E4
    p = p * r + E3
    p = p * r + E2
    p = p * r + 1.0
    p = p * r + 1.0
    # 2^h * 2^(n-h), h = floor(n/2): the exponent fields (h + 1023) << 52 made in float (the
    # low bits of h + 1023 + 2^52 are h + 1023): AVX2 has no vector float-to-int64 conversion,
    # and np.int64(n) would go through four scalar ones
    h = np.floor(n * 0.5)
    eh = _float_to_bits(h + (1023.0 + TWO52)) << 52
    ek = _float_to_bits((n - h) + (1023.0 + TWO52)) << 52
    y = p * _bits_to_float(eh) * _bits_to_float(ek)
    y = np.inf if x > 709.782712893384 else y
    y = 0.0 if x < -745.1332191019412 else y
    return y


@inline
def _log(x):
    """Natural log to 1 ulp: x = m 2^e with m in [sqrt(1/2), sqrt(2)), log m by the atanh
    series to s^23; subnormals scaled first; 0 -> -inf, inf -> inf, negative or NaN -> NaN."""
    sub = x < 2.2250738585072014e-308
    xs = x * 18014398509481984.0 if sub else x  # 2^54
    bits = _float_to_bits(xs)
    e = ((bits >> 52) & 0x7FF) - 1023
    e = e - 54 if sub else e
    m = _bits_to_float((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # [1, 2)
    big = m > SQRT2
    m = m * 0.5 if big else m
    e = e + 1 if big else e
    f = m - 1.0  # exact
    s = f / (2.0 + f)
    z = s * s
    p = L23 * z + L21
    p = p * z + L19
    p = p * z + L17
    p = p * z + L15
    p = p * z + L13
    p = p * z + L11
    p = p * z + L9
    p = p * z + L7
    p = p * z + L5
    p = p * z + L3
    fe = np.float64(e)
    y = fe * LN2_HI + ((2.0 * s) * (p * z) + fe * LN2_LO + 2.0 * s)
    y = -np.inf if x == 0.0 else y
    y = np.inf if x == np.inf else y
    y = np.nan if not x >= 0.0 else y
    return y


@inline
def _pow(b, e):
    """b^e for the Mach relation (b = 1 + q_c/p_s, e = (kappa-1)/kappa ~ 0.29) as exp(e log b);
    ~1 ulp for |e log b| < 1; b <= 0, +-inf and NaN as numpy.power gives them for 0 < e < 1."""
    return _exp(e * _log(np.inf if b == -np.inf else b))  # (-inf)^e = inf for e not an odd integer


@inline
def _sincos(x):
    """(sin x, cos x) to ~1 ulp for |x| < TAN_MAX_ARG: x = n pi/2 + r (3-part Cody-Waite), sin r
    and cos r by Taylor to r^17 and r^18, the quadrant n mod 4 picks signs and order. Other x
    give NaN: the caller recomputes them with libm."""
    ok = abs(x) < TAN_MAX_ARG
    n = np.floor(x * TWO_OVER_PI + 0.5)
    n = n if ok else 0.0
    r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3
    z = r * r
    s = S17 * z - S15
    s = s * z + S13
    s = s * z - S11
    s = s * z + S9
    s = s * z - S7
    s = s * z + S5
    s = s * z - S3
    s = r + r * (s * z)
    c = C18 * z - C16
    c = c * z + C14
    c = c * z - C12
    c = c * z + C10
    c = c * z - C8
    c = c * z + C6
    c = c * z - C4
    c = c * z + C2
    c = 1.0 - c * z
    q = n - 4.0 * np.floor(n * 0.25)  # n mod 4 (as a float: integer selects stop LLVM's SIMD)
    swap = q == 1.0 or q == 3.0
    sx = c if swap else s
    cx = s if swap else c
    sx = -sx if q >= 2.0 else sx
    cx = -cx if (q == 1.0 or q == 2.0) else cx
    sx = sx if ok else np.nan
    cx = cx if ok else np.nan
    return sx, cx


@inline
def _tan(x):
    """tan x = sin x / cos x of :func:`_sincos` (NaN for |x| >= TAN_MAX_ARG)."""
    s, c = _sincos(x)
    return s / c


# --- the estimator ----------------------------------------------------------------------------
CHUNK = 256  # samples a chunk: the scratch (N_ROWS x CHUNK float64) stays in the L1 cache
# scratch rows (offset row * CHUNK): inputs, then solver state, then results
(
    R_PSI,
    R_QCI,
    R_DPA,
    R_DPB,
    R_TT,
    R_RH,
    R_ROLL,
    R_PITCH,
    R_HEAD,
    R_P,
    R_Q,
    R_R,
    R_VN,
    R_VE,
    R_VD,
    R_RA,
    R_RB,
    R_PS,
    R_QC,
    R_DPS,
    R_TS,
    R_KAP,
    R_RG,
    R_AI,
    R_BI,
    R_MD,
    R_U,
    R_V,
    R_W,
    R_TAS,
    R_AL,
    R_BE,
    R_MACH,
    R_UAX,
    R_UAY,
    R_UAZ,
    R_TA,
    R_TB,
    R_SR,
    R_CR,
    R_SP,
    R_CP,
    R_SH,
    R_CH,
    R_BAD,
    R_NB,
    R_NL,
    R_NZ,
    R_NX,
    N_ROWS,
) = range(50)
IN_ROWS = tuple(range(R_PSI, R_VD + 1))  # the IN_ORDER columns load into the first rows


@jit
def _load(S, row, col, c0, m):
    dst = S[row * CHUNK : row * CHUNK + m]  # views: the copy is then vectorised
    src = col[c0 : c0 + m]
    for j in range(m):
        dst[j] = src[j]


SMALL = 1e-2  # |relative change of the base| and |change of e log b| for the update below


@inline
def _log1p_small(d):
    """log(1 + d) for |d| < SMALL: Taylor to d^8 (error < d^9/9 ~ 1e-19)."""
    p = d * (1.0 / 8.0) - 1.0 / 7.0
    p = p * d + 1.0 / 6.0
    p = p * d - 1.0 / 5.0
    p = p * d + 1.0 / 4.0
    p = p * d - 1.0 / 3.0
    p = p * d + 1.0 / 2.0
    return d - d * (p * d)


@inline
def _expm1_small(d):
    """e^d - 1 for |d| < SMALL: Taylor to d^8 (error < d^9/9! ~ 3e-24)."""
    p = d * E8 + E7
    p = p * d + E6
    p = p * d + E5
    p = p * d + E4
    p = p * d + E3
    p = p * d + E2
    return d + d * (p * d)


@jit
def _chunk_start(S, m, KD, RD):
    """The solver state before pass 0: indicated pressures, dry air, no correction yet, the
    pressure ratios of the flow angles. (Written out here rather than picked under a condition
    in the passes: LLVM turns a load under a condition into a masked load, vmaskmovpd, ~4x
    slower on AMD Zen.)"""
    C = CHUNK
    for j in range(m):
        qci = S[R_QCI * C + j]
        S[R_PS * C + j] = S[R_PSI * C + j]
        S[R_QC * C + j] = qci
        S[R_KAP * C + j] = KD
        S[R_RG * C + j] = RD
        S[R_DPS * C + j] = 0.0
        S[R_TS * C + j] = 0.0
        S[R_RA * C + j] = S[R_DPA * C + j] / qci
        S[R_RB * C + j] = S[R_DPB * C + j] / qci


@jit
def _chunk_power(S, m):
    """X = (1 + q_c/p_s)^((kappa-1)/kappa) - 1 of the Mach relation from scratch, into the rows
    NB (base), NL (its log), NZ (exponent times log), NX (X)."""
    C = CHUNK
    for j in range(m):
        ps = S[R_PS * C + j]
        qc = S[R_QC * C + j]
        kap = S[R_KAP * C + j]
        b = 1.0 + qc / ps
        L = _log(np.inf if b == -np.inf else b)  # as _pow: (-inf)^e = inf
        z = ((kap - 1.0) / kap) * L
        S[R_NB * C + j] = b
        S[R_NL * C + j] = L
        S[R_NZ * C + j] = z
        S[R_NX * C + j] = _exp(z) - 1.0


@jit
def _chunk_solve(S, m, k, Fp, moist, cubic, model, stag, bpoly, apoly):
    """Pass k of static_error.solve_air_data over the chunk (the state rows are updated; pass 0
    starts from _chunk_start's state, the rows NB..NX from _chunk_power). Returns the counts the
    stop rule needs: moves of dps that are not NaN, moves of dps above tol_pa, moves of T_s
    above tol_k; and the samples whose power for the next pass (rows NB..NX, updated in the same
    loop) is not to be used: then _chunk_power must compute them from scratch."""
    (
        KD,
        RD,
        MW1,
        T0,
        rec,
        tol_pa,
        tol_k,
        c0,
        c1,
        c2,
        c3,
        d1,
        d2,
        d3,
        k0,
        k1,
        av0,
        ava,
        avb,
        bv0,
        bva,
        bvb,
        ra0,
        ra1,
        ra2,
        rb0,
        rb1,
        rb2,
        b0p,
        b1p,
        b2p,
        a0p,
        a1p,
        a2p,
        s_st,
        cv0,
        cva,
        cvb,
        e_a,
        e_b,
        e_c,
    ) = Fp
    C = CHUNK
    inv_1c1 = 1.0 / (1.0 - c1)
    first = k == 0
    n_valid = 0
    n_dps = 0
    n_ts = 0
    n_far = 0
    for j in range(m):
        qci = S[R_QCI * C + j]
        ps = S[R_PS * C + j]  # pass 0: _chunk_start's state
        kap = S[R_KAP * C + j]
        R = S[R_RG * C + j]
        d_prev = S[R_DPS * C + j]
        T_prev = S[R_TS * C + j]
        r_a = S[R_RA * C + j]
        r_b = S[R_RB * C + j]
        h_in = _pick(moist, S[R_RH * C + j], 0.0)  # a plain load, not one under ``if moist``
        X = S[R_NX * C + j]  # from _chunk_power or the last pass
        ma = np.sqrt((2.0 / (kap - 1.0)) * X)
        Ts = S[R_TT * C + j] / (1.0 + rec * X)
        if moist:  # airdata.moist_gas with p_s and T_s of this pass
            h = h_in
            h = 0.0 if h < 0.0 else h  # np.maximum / np.minimum keep a NaN
            h = 1.5 if h > 1.5 else h
            esat = e_a * _exp(e_b * (Ts - T0) / (Ts - e_c))  # saturation_vapour_pressure
            x = h * esat / ps
            R = RD / (1.0 + MW1 * x)
            kap = KD * (1.0 + x * (1.0 / 7.0)) / (1.0 + x * (1.0 / 5.0))
        if model == 0:  # flow_angles.indicated_angles
            iK = 1.0 / (k0 + k1 * ma)
            ai = r_a * iK
            bi = r_b * iK
        elif model == 1:
            ai = av0 + ava * r_a + avb * r_b
            bi = bv0 + bva * r_a + bvb * r_b
        else:
            ai = ra0 + r_a * (ra1 + ra2 * ma)
            bi = rb0 + r_b * (rb1 + rb2 * ma)
        q_pitot = qci / (1.0 - s_st * (ai * ai + bi * bi)) if stag else qci
        extra = c0
        if bpoly:
            extra = extra + ((b2p * bi + b1p) * bi + b0p)
        if apoly:
            extra = extra + ((a2p * ai + a1p) * ai + a0p)
        if model == 1:  # + aventech_pressure_coefficient * q_ci
            extra = extra + (cv0 + cva * r_a + cvb * r_b) * qci
        d = d_prev if cubic and not first else (extra + c1 * q_pitot) * inv_1c1
        if cubic:  # one Newton step a pass, warm-started
            xq = q_pitot + d
            pv = ((c3 * xq + c2) * xq + c1) * xq + c0
            pd = (d3 * xq + d2) * xq + d1
            d = d - (d - pv - (extra - c0)) / (1.0 - pd)
        md = abs(d - d_prev)
        n_valid += 1 if md == md else 0
        n_dps += 1 if md - tol_pa > 0.0 else 0  # as numpy: max(|d dps| - tol_pa) > 0
        n_ts += 1 if abs(Ts - T_prev) > tol_k else 0
        qc_n = q_pitot + d
        ps_n = S[R_PSI * C + j] - d
        S[R_QC * C + j] = qc_n
        S[R_PS * C + j] = ps_n
        S[R_DPS * C + j] = d
        S[R_TS * C + j] = Ts
        S[R_KAP * C + j] = kap
        S[R_RG * C + j] = R
        S[R_AI * C + j] = ai
        S[R_BI * C + j] = bi
        S[R_RA * C + j] = r_a
        S[R_RB * C + j] = r_b
        # the power of the updated pressures and kappa from this pass's one (rows NB, NL, NZ,
        # NX): log b and e^z advanced by short series, no exp or log; a sample that moved too
        # far (or is not finite) is counted, and then _chunk_power computes the rows anew
        b0 = S[R_NB * C + j]
        b = 1.0 + qc_n / ps_n
        db = (b - b0) / b0
        L = S[R_NL * C + j] + _log1p_small(db)
        z = ((kap - 1.0) / kap) * L
        dz = z - S[R_NZ * C + j]
        n_far += 0 if abs(db) < SMALL and abs(dz) < SMALL else 1
        S[R_NB * C + j] = b
        S[R_NL * C + j] = L
        S[R_NZ * C + j] = z
        S[R_NX * C + j] = X + (1.0 + X) * _expm1_small(dz)
    return n_valid, n_dps, n_ts, n_far


@jit
def _chunk_air(S, m, rec, ag, ao, bg, bo):
    """Air data after the last pass (X of the updated pressures in row NX), corrected flow angles,
    tan alpha, tan beta and the sines and cosines of roll, pitch and heading."""
    C = CHUNK
    for j in range(m):
        kap = S[R_KAP * C + j]
        X = S[R_NX * C + j]  # the power of the pressures after the last pass
        Ts = S[R_TT * C + j] / (1.0 + rec * X)
        ikm1 = 1.0 / (kap - 1.0)
        S[R_TAS * C + j] = np.sqrt((2.0 * kap * ikm1) * S[R_RG * C + j] * Ts * X)
        S[R_TS * C + j] = Ts
        S[R_MACH * C + j] = np.sqrt((2.0 * ikm1) * X)
        al = (ag * S[R_AI * C + j] + ao) * DEG  # flow_angles.corrected_angles
        be = (bg * S[R_BI * C + j] + bo) * DEG
        S[R_AL * C + j] = al
        S[R_BE * C + j] = be
        ro = S[R_ROLL * C + j]
        pi_ = S[R_PITCH * C + j]
        he = S[R_HEAD * C + j]
        S[R_TA * C + j] = _tan(al)
        S[R_TB * C + j] = _tan(be)
        s, c = _sincos(ro)
        S[R_SR * C + j] = s
        S[R_CR * C + j] = c
        s, c = _sincos(pi_)
        S[R_SP * C + j] = s
        S[R_CP * C + j] = c
        s, c = _sincos(he)
        S[R_SH * C + j] = s
        S[R_CH * C + j] = c
        big = not (
            abs(al) < TAN_MAX_ARG
            and abs(be) < TAN_MAX_ARG
            and abs(ro) < TAN_MAX_ARG
            and abs(pi_) < TAN_MAX_ARG
            and abs(he) < TAN_MAX_ARG
        )
        S[R_BAD * C + j] = 1.0 if big else 0.0
    for j in range(m):  # the rare huge or non-finite argument: libm
        if S[R_BAD * C + j] != 0.0:
            S[R_TA * C + j] = np.tan(S[R_AL * C + j])
            S[R_TB * C + j] = np.tan(S[R_BE * C + j])
            for row, ang in ((R_SR, R_ROLL), (R_SP, R_PITCH), (R_SH, R_HEAD)):
                x = S[ang * C + j]
                S[row * C + j] = np.sin(x)
                S[(row + 1) * C + j] = np.cos(x)


@jit
def _chunk_wind(S, FL, m, lever, lx, ly, lz, min_tas, max_ang, b_nan, b_range, b_low):
    """wind.wind_met (body air velocity, lever arm, frames.body_to_ned) and the flags that do not
    depend on others; row MD marks a result that is not finite."""
    C = CHUNK
    for j in range(m):
        ta = S[R_TA * C + j]
        tb = S[R_TB * C + j]
        tas = S[R_TAS * C + j]
        ua = tas / np.sqrt(1.0 + ta * ta + tb * tb)  # wind.air_velocity_body
        va = ua * tb
        wa = ua * ta
        p = _pick(lever, S[R_P * C + j], 0.0)  # plain loads, not under ``if lever`` (see _pick)
        q = _pick(lever, S[R_Q * C + j], 0.0)
        r = _pick(lever, S[R_R * C + j], 0.0)
        if lever:  # omega x L - air velocity, body FRD
            bx = (q * lz - r * ly) - ua
            by = (r * lx - p * lz) - va
            bz = (p * ly - q * lx) - wa
        else:
            bx = -ua
            by = -va
            bz = -wa
        sp = S[R_SR * C + j]
        cp = S[R_CR * C + j]
        st = S[R_SP * C + j]
        ct = S[R_CP * C + j]
        ss = S[R_SH * C + j]
        cs = S[R_CH * C + j]
        n_ = ct * cs * bx + (sp * st * cs - cp * ss) * by + (cp * st * cs + sp * ss) * bz
        e_ = ct * ss * bx + (sp * st * ss + cp * cs) * by + (cp * st * ss - sp * cs) * bz
        d_ = -st * bx + sp * ct * by + cp * ct * bz
        u = S[R_VE * C + j] + e_
        v = S[R_VN * C + j] + n_
        w = -(S[R_VD * C + j] + d_)
        psi = S[R_PSI * C + j]
        raw_nan = not np.isfinite(psi + S[R_QCI * C + j] + S[R_DPA * C + j] + S[R_DPB * C + j])
        al = S[R_AL * C + j]
        be = S[R_BE * C + j]
        ps = S[R_PS * C + j]
        f = b_nan if raw_nan else 0
        rng = (
            (psi <= 0)
            | (ps <= 0)
            | (abs(al) > max_ang)
            | (abs(be) > max_ang)
            | (S[R_MACH * C + j] >= MACH_MAX)
            | (abs(S[R_DPS * C + j]) > DPS_MAX)
            | (S[R_RG * C + j] > R_MOIST_MAX)
            | (ps > PS_MAX)
        )  # no short cut: no masked load; estimator's computed limits
        f = f | (b_range if rng else 0)
        slow = not raw_nan and tas != tas and S[R_QCI * C + j] < Q_SLOW_PER_PA * min_tas * min_tas * psi
        f = f | (b_low if tas < min_tas or slow else 0)
        FL[j] = f
        S[R_U * C + j] = u
        S[R_V * C + j] = v
        S[R_W * C + j] = w
        S[R_UAX * C + j] = ua
        S[R_UAY * C + j] = va
        S[R_UAZ * C + j] = wa
        S[R_MD * C + j] = 0.0 if np.isfinite(u + v + w + tas) else 1.0


@jit
def _chunk_flags(S, FL, m, b_nan, b_bits, flags_in, flags, c0):
    """The flags that came in joined, and NAN_INPUT where a result is not finite and no other
    NaN bit is set (the estimator's last rule)."""
    C = CHUNK
    fin = flags_in[c0 : c0 + m]
    fout = flags[c0 : c0 + m]
    for j in range(m):
        f = FL[j] | np.int64(fin[j])
        f = f | (b_nan if S[R_MD * C + j] != 0.0 and (f & b_bits) == 0 else 0)
        FL[j] = f
        fout[j] = f


@jit
def _store_valid(S, row, col, c0, m, FL, b_bits):
    """Row to output, NaN where the sample has a NaN bit."""
    dst = col[c0 : c0 + m]
    src = S[row * CHUNK : row * CHUNK + m]
    nan = np.nan
    for j in range(m):
        x = src[j]  # read unconditionally (see _chunk_power)
        dst[j] = nan if (FL[j] & b_bits) != 0 else x


@jit
def kernel(
    F: np.ndarray,
    I: np.ndarray,
    block: int,
    p_si: np.ndarray,
    q_ci: np.ndarray,  # noqa: E741
    dp_alpha: np.ndarray,
    dp_beta: np.ndarray,
    T_total: np.ndarray,
    rh: np.ndarray,
    roll: np.ndarray,
    pitch: np.ndarray,
    heading: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    v_n: np.ndarray,
    v_e: np.ndarray,
    v_d: np.ndarray,
    flags_in: np.ndarray,
    flags: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    w: np.ndarray,
    tas: np.ndarray,
    alpha: np.ndarray,
    beta: np.ndarray,
    p_s: np.ndarray,
    q_c: np.ndarray,
    T_s: np.ndarray,
    mach: np.ndarray,
    ua_x: np.ndarray,
    ua_y: np.ndarray,
    ua_z: np.ndarray,
    alpha_i: np.ndarray,
    beta_i: np.ndarray,
    dps: np.ndarray,
) -> int:
    """estimator.estimate_aligned: inputs in IN_ORDER, outputs in OUT_ORDER, flags = flags_in |
    the estimator's bits. Returns the number of blocks computed twice (wrong pass guess)."""
    n = p_si.shape[0]
    C = CHUNK
    S = np.empty(N_ROWS * C)
    FL = np.zeros(C, dtype=np.int64)
    model = I[I_MODEL]
    moist = I[I_MOIST] != 0
    cubic = I[I_CUBIC] != 0
    stag = I[I_STAG] != 0
    bpoly = I[I_BPOLY] != 0
    apoly = I[I_APOLY] != 0
    lever = I[I_LEVER] != 0
    passes = I[I_PASSES]
    max_passes = I[I_MAX_PASSES]
    b_nan, b_range, b_low, b_bits = I[I_NAN_INPUT], I[I_OUT_OF_RANGE], I[I_LOW_TAS], I[I_NAN_BITS]
    KD = F[F_KAPPA_DRY]
    RD = F[F_R_DRY]
    Fp = (
        KD,
        RD,
        F[F_MW_MD] - 1.0,
        F[F_T0],
        F[F_REC],
        F[F_TOL_PA],
        F[F_TOL_K],
        F[F_POLY],
        F[F_POLY + 1],
        F[F_POLY + 2],
        F[F_POLY + 3],
        F[F_DPOLY],
        F[F_DPOLY + 1],
        F[F_DPOLY + 2],
        F[F_KF],
        F[F_KF + 1],
        F[F_AV],
        F[F_AV + 1],
        F[F_AV + 2],
        F[F_AV + 3],
        F[F_AV + 4],
        F[F_AV + 5],
        F[F_RA],
        F[F_RA + 1],
        F[F_RA + 2],
        F[F_RB],
        F[F_RB + 1],
        F[F_RB + 2],
        F[F_BPOLY],
        F[F_BPOLY + 1],
        F[F_BPOLY + 2],
        F[F_APOLY],
        F[F_APOLY + 1],
        F[F_APOLY + 2],
        F[F_STAG],
        F[F_AV + 6],
        F[F_AV + 7],
        F[F_AV + 8],
        F[F_BOLTON],
        F[F_BOLTON + 1],
        F[F_BOLTON + 2],
    )
    kmin = max(passes - 1, 1)  # the first pass index at which the stop rule is tried
    n_valid = np.zeros(max(max_passes, 1), dtype=np.int64)  # per pass, over the block
    n_dps = np.zeros(max(max_passes, 1), dtype=np.int64)
    n_ts = np.zeros(max(max_passes, 1), dtype=np.int64)
    cols = (p_si, q_ci, dp_alpha, dp_beta, T_total, rh, roll, pitch, heading, p, q, r, v_n, v_e, v_d)
    outs = (
        (R_U, u),
        (R_V, v),
        (R_W, w),
        (R_TAS, tas),
        (R_AL, alpha),
        (R_BE, beta),
        (R_PS, p_s),
        (R_QC, q_c),
        (R_TS, T_s),
        (R_MACH, mach),
        (R_UAX, ua_x),
        (R_UAY, ua_y),
        (R_UAZ, ua_z),
        (R_AI, alpha_i),
        (R_BI, beta_i),
        (R_DPS, dps),
    )
    guess = min(kmin + 2, max_passes)
    redone = 0
    for b0 in range(0, n, block):
        b1 = min(n, b0 + block)
        K = guess
        while True:
            n_valid[:] = 0
            n_dps[:] = 0
            n_ts[:] = 0
            for c0 in range(b0, b1, C):
                m = min(C, b1 - c0)
                for row, col in zip(IN_ROWS, cols):
                    _load(S, row, col, c0, m)
                _chunk_start(S, m, KD, RD)
                _chunk_power(S, m)
                for k in range(K):  # K passes, each followed by the power of its result
                    a_, b_, c_, far = _chunk_solve(S, m, k, Fp, moist, cubic, model, stag, bpoly, apoly)
                    n_valid[k] += a_
                    n_dps[k] += b_
                    n_ts[k] += c_
                    if far > 0:
                        _chunk_power(S, m)
                _chunk_air(S, m, F[F_REC], F[F_GAIN], F[F_GAIN + 1], F[F_GAIN + 2], F[F_GAIN + 3])
                _chunk_wind(
                    S,
                    FL,
                    m,
                    lever,
                    F[F_LEVER],
                    F[F_LEVER + 1],
                    F[F_LEVER + 2],
                    F[F_MIN_TAS],
                    F[F_MAX_ANG],
                    b_nan,
                    b_range,
                    b_low,
                )
                _chunk_flags(S, FL, m, b_nan, b_bits, flags_in, flags, c0)
                for row, col in outs:
                    _store_valid(S, row, col, c0, m, FL, b_bits)
            # the numpy path's stop rule, max(fmax.reduce(d_dps) - tol_pa, fmax.reduce(d_T) -
            # tol_k) > 0 to go on, from counts: NaN moves are skipped, all-NaN stops
            K_true = K if K >= max_passes else K + 1
            for k in range(kmin, K):
                go_on = n_valid[k] > 0 and (n_dps[k] > 0 or (moist and n_ts[k] > 0))
                if not go_on:
                    K_true = k + 1
                    break
            if K_true == K:
                break
            K = K_true
            redone += 1
        guess = K
    return redone


def _unavailable():
    """Why the kernel cannot run in this process (str), or None when it can."""
    if _state["error"] is not None:
        return _state["error"]
    if numba is None:
        return _IMPORT_ERROR
    if numba.config.DISABLE_JIT:  # the loops would run as Python, ~10^4 times slower
        return "numba JIT is disabled (NUMBA_DISABLE_JIT)"
    return None


def available() -> bool:
    """True when the compiled kernel can be used (numba importable, JIT enabled, no failure yet)."""
    return _unavailable() is None


def unavailable_reason() -> str | None:
    """Why the kernel cannot be used (str), or None."""
    return _unavailable()


def disable(reason: str) -> None:
    """Stop using the kernel in this process (after a compile or run failure)."""
    _state["error"] = str(reason)


def run(
    ins: Sequence[np.ndarray],
    outs: Sequence[np.ndarray],
    flags_in: np.ndarray,
    flags: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,
    block: int,
) -> int:  # noqa: E741
    """estimator.estimate_aligned into ``outs`` and ``flags``.

    ins: the IN_ORDER columns, outs: the OUT_ORDER columns (C-contiguous float64, one length n);
    flags_in: the flags that came in (uint32, n); flags: uint32 (n,) for flags_in | the
    estimator's bits; F, I from :func:`pack`; block: samples per solver block. Returns the number
    of blocks computed twice (their pass count differed from the previous block's). Raises
    RuntimeError when the kernel is unavailable.
    """
    why = _unavailable()
    if why is not None:
        raise RuntimeError(f"numba kernel unavailable ({why})")
    redone = kernel(F, I, int(block), *ins, flags_in, flags, *outs)
    _state["warm"] = True
    return redone


def is_warm() -> bool:
    """True once the kernel has run in this process (compiled or loaded from numba's cache)."""
    return bool(_state.get("warm"))


WARM_PARTS = ("run", "scan", "align", "covariance")


def warm_up(parts: tuple[str, ...] = WARM_PARTS) -> float | None:
    """Compile (or load from numba's cache) the loops now; returns the seconds it took, or None
    when the kernel is unavailable. For a live node at start-up, so the first sample is not late.
    ``parts``: some of ``WARM_PARTS`` only (a set-up that compiles them in two processes at once:
    numba caches each function in its own files)."""
    import time

    from wind_node.physics.installation import Installation

    if not available():
        return None
    unknown = set(parts) - set(WARM_PARTS)
    if unknown:
        raise ValueError(f"warm_up: unknown part(s) {', '.join(sorted(unknown))}")
    t0 = time.perf_counter()
    F, I = pack(Installation(), (32, 16, 8, 59))  # noqa: E741  (any flag bits: the result is discarded)
    if "run" in parts:
        ins = [np.ones(1) for _ in IN_ORDER]
        outs = [np.empty(1) for _ in OUT_ORDER]
        run(ins, outs, np.zeros(1, dtype=np.uint32), np.zeros(1, dtype=np.uint32), F, I, 1)
    H = [np.zeros((k, 1)) for k in (7, 4, 2, 2, 4)]
    if "scan" in parts:
        _warm_scan(H, F, I)
    if "align" in parts:
        cols = [
            x
            for _name, names, _gap, _unwrap in ALIGNED_STREAMS
            for x in (np.zeros(1), (np.zeros(1),) * len(names), 0)
        ]
        align_batch(
            np.zeros(2), *cols, np.zeros(6), np.empty((len(BATCH_KEYS), 2)), np.zeros(2, dtype=np.uint32)
        )
    if "covariance" in parts:
        covariance_one(np.ones(11), np.ones(10), F, I, np.arange(N_SOURCES), np.ones(N_SOURCES), np.empty(12))
        _state["covariance_warm"] = True
    return time.perf_counter() - t0


def _warm_scan(H: list, F: np.ndarray, I: np.ndarray) -> None:  # noqa: E741
    scan(
        0.0,
        (1.0, 1.0, 0.0, 0.0),
        H[0],
        0,
        H[1],
        0,
        H[2],
        0,
        H[3],
        0,
        H[4],
        0,
        np.zeros(6),
        F,
        I,
        np.empty((19, 1)),
        np.empty((17, 1)),
        np.empty(2, dtype=np.uint32),
    )
    _state["scan_warm"] = True


def warm_up_in_background() -> Popen | None:
    """For a live node at start-up: load the compiled functions now when numba's cache holds them
    (~0.5 s), else have a child process build the cache and return at once. A compile takes ~30 s
    on a fresh install; the node serves from the numpy path meanwhile and for the rest of this
    run (the next start loads the cache): loading it later, beside a running graph, would hold
    the GIL for long C++ calls and delay scans, and a compile in a thread of this process would
    slow the graph about as much as waiting for it. Returns the child process (or None)."""
    if not available() or is_warm() or kernel_cache.compile_status() is not None:
        return None
    if _cached():
        try:
            warm_up()
        except Exception as exc:  # noqa: BLE001 - a load failure: numpy serves
            disable(f"{type(exc).__name__}: {exc}".splitlines()[0])
        return None
    return kernel_cache.start_compile()


def _cached():
    """True when numba's cache holds the live node's compiled functions for this source (numba's
    own index, stale entries dropped); False when unsure (then a child process builds it)."""
    try:
        return all(f._cache._cache_file._load_index() for f in (kernel, scan, align_batch, covariance_one))
    except Exception:  # noqa: BLE001 - numba internals of another version
        return False


def serving() -> str:
    """Which estimator path a live node's scan takes, for /diagnostics: 'numba kernel',
    'numpy (kernel compiling in a child process)', 'numpy (kernel compiled: used from the next
    start)', 'numpy (kernel unavailable: REASON)' or 'numpy'."""
    why = _unavailable()
    if why is not None:
        return f"numpy (kernel unavailable: {why})"
    if _state.get("scan_warm"):
        return "numba kernel"
    return kernel_cache.compile_status() or "numpy"


def covariance_warm() -> bool:
    """True once :func:`covariance_one` is compiled or loaded in this process (:func:`warm_up`)."""
    return available() and bool(_state.get("covariance_warm"))


def scan_warm() -> bool:
    """True once :func:`scan` is compiled or loaded in this process (:func:`warm_up`)."""
    return available() and bool(_state.get("scan_warm"))


# --- one live scan: alignment + estimator in one call ----------------------------------------
# The live node computes one probe scan at a time, where Python's per-call costs (windows,
# alignment on floats, the kernel's 36-argument dispatch, ~0.3 ms a scan) outweigh the
# arithmetic. ``scan`` takes the stream histories as they are kept (2-D rows, sorted unique
# stamps) and does alignment.align_stream_one's arithmetic, estimator._aligned_one's
# post-processing and the kernel in one compiled call. The alignment must give the very numbers
# of the array path (tests/physics/test_alignment.py holds them equal bit for bit), so it is compiled
# without FMA contraction. It lives in this file because numba's cache of a caller does not
# notice a change in a callee defined in another file.
if numba is not None:
    exact_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    exact_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
else:
    exact_jit = jit
    exact_inline = jit

# the histories ``scan`` and ``align_batch`` take, in estimator.ALIGNED_STREAMS' order (each's
# rows: the stamp in s, then its columns)
SCAN_STREAMS = tuple(name for name, _cols, _gap, _unwrap in ALIGNED_STREAMS)
# status of ``scan``
SCAN_OK = 0
SCAN_UNCLEAN = 1  # a window with unsorted or non-finite stamps, or a non-finite angle: not taken
TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI
# numba compiles a jitted callee once for every distinct literal integer passed to it from
# compiled code (a second compile of the whole estimator loop for scan's one sample, ~30 s;
# one of _walk_rows per call site, ~4 s each): such constants go as plain int64 where the
# specialisation buys nothing (the batch walk keeps its literal row counts: its loops unrolled,
# the alignment ~13 % faster)
I64 = np.int64


@exact_inline
def _bracket(t, ts, n, right, max_gap):
    """alignment.interp_with_gaps for one target t of sorted unique stamps ts[:n] (n > 0), given
    right = the number of stamps <= t (searchsorted side "right"; n for a NaN t): the samples
    (lc, rc) to interpolate between, exact hit, valid (gap rule), weight w (NaN when invalid).
    The one rule of the batch (:func:`align_batch`) and the one-scan (:func:`_align_rows`) paths."""
    left = right - 1
    lc = left if left > 0 else 0
    rc = right if right < n - 1 else n - 1
    exact = left >= 0 and ts[lc] == t
    inside = left >= 0 and right < n and (ts[rc] - ts[lc]) <= max_gap
    valid = exact or inside
    if exact:
        w = 0.0
    elif valid:
        w = (t - ts[lc]) / (ts[rc] - ts[lc])
    else:
        w = np.nan
    return lc, rc, exact, valid, w


@exact_inline
def _mod_2pi_select(v):
    """v % (2 pi) as Python and numpy.mod give it, without libm's fmod (~20 ns; every sample of an
    unwrapped heading after two turns the same way): (r, ok), r the remainder where ok. r = v -
    k 2pi rounded once, k ~ floor(v/2pi): when r lands in [0, 2pi) k is the true floor (rounding
    is monotonic and 0, 2pi are doubles), and r is then numpy's value: fmod's exact remainder
    (v >= 0), or that remainder + 2pi rounded once, as numpy adds it (v < 0); +0.0 for a zero.
    not ok (a k off by one near a multiple, NaN, inf): the exact % decides. Selects only, no
    branch (vectorisable; a random angle would mispredict one)."""
    inside = (0.0 <= v) & (v < TWO_PI)
    r = _fma(-np.floor(v * INV_TWO_PI), TWO_PI, v)
    r = _pick(inside, v, r) + 0.0  # -0.0 -> +0.0
    return r, inside | ((0.0 <= r) & (r < TWO_PI))


@exact_inline
def _mod_2pi_near(x):
    """:func:`_mod_2pi` of x in [-2 pi, 4 pi) (an angle in [0, 2 pi) moved by at most 2 pi), by
    selects: there numpy's fmod is x or x - 2 pi, exact (Sterbenz), and numpy adds 2 pi (rounded
    once) to a negative remainder; +0.0 for a zero."""
    below = x + TWO_PI
    return _pick(x >= TWO_PI, x - TWO_PI, _pick(x >= 0.0, x, below)) + 0.0


@exact_inline
def _mod_2pi(v):
    """v % (2 pi) as Python and numpy.mod give it (see :func:`_mod_2pi_select`)."""
    r, ok = _mod_2pi_select(v)
    return r if ok else v % TWO_PI


@exact_inline
def _lerp(a, b, w, exact):
    """alignment.interp_with_gaps' value between samples a and b at weight w (the sample itself
    at an exact hit, whatever its neighbour; a select, not a branch)."""
    return _pick(exact, a, a + w * (b - a))


@exact_inline
def _unwrap_correction(dd, r):
    """The correction numpy.unwrap (period 2 pi, discont pi) adds for a step dd between two
    finite angles, given r = (dd + pi) mod 2 pi (selects, not branches: a step's size is as
    random as the angles)."""
    ddmod = r - math.pi
    ddmod = _pick((ddmod == -math.pi) & (dd > 0), math.pi, ddmod)
    return _pick(abs(dd) < math.pi, 0.0, ddmod - dd)


@exact_inline
def _unwrap_step_select(dd):
    """:func:`_unwrap_step` of dd as (correction, ok), by :func:`_mod_2pi_select`; where not
    ok, :func:`_unwrap_step` decides."""
    r, ok = _mod_2pi_select(dd + math.pi)
    return _unwrap_correction(dd, r), ok | (abs(dd) < math.pi)


@exact_inline
def _unwrap_step(dd):
    """The correction numpy.unwrap (period 2 pi, discont pi) adds for a step dd between two
    finite angles."""
    return _unwrap_correction(dd, _mod_2pi(dd + math.pi))


@exact_jit
def _align_rows(t, H, n, rows, unwrap, max_gap, A, a0):
    """align_stream_one of rows 1..rows of history H (n samples) at time t into A[a0:a0+rows, 0];
    unwrap[i]: row i+1 is an angle. Returns 1 valid, 0 invalid, -1 unclean window."""
    if n == 0:
        for i in range(rows):
            A[a0 + i, 0] = np.nan
        return 0
    ts = H[0]
    right = np.searchsorted(ts[:n], t, side="right")
    lc, rc, exact, valid, w = _bracket(t, ts, n, right, max_gap)
    # the window alignment.align_stream_one sees: [lc, rc] (one sample at an exact hit or an end)
    lo = lc
    hi = np.searchsorted(ts[:n], t, side="left") + 1
    if hi > n:
        hi = n
    for i in range(lo, hi):
        if not np.isfinite(ts[i]) or (i > lo and ts[i] <= ts[i - 1]):
            return -1
    for i in range(rows):
        col = H[i + 1]
        a = col[lc]
        b = col[rc]
        if unwrap[i]:
            for j in range(lo, hi):
                if not np.isfinite(col[j]):
                    return -1
            if hi - lo == 2:  # numpy.unwrap of the two-sample window
                b = b + _unwrap_step(b - a)
            A[a0 + i, 0] = _mod_2pi(_lerp(a, b, w, exact))
        else:
            A[a0 + i, 0] = _lerp(a, b, w, exact)
    return 1 if valid else 0


@exact_jit
def _scan_align(t, probe, att, n_att, vel, n_vel, tem, n_tem, hum, n_hum, fix, n_fix, G, A):
    """estimator.align for one target time t into A (ALIGNED_KEYS rows, one column); G: ins gap,
    slow gap, heading offset (rad), and the flag bits NO_INS, NO_TEMPERATURE, HUMIDITY_ASSUMED.
    Returns (status, flags)."""
    A[0, 0] = t
    for i in range(4):
        A[1 + i, 0] = probe[i]
    ins_gap, slow_gap, off = G[0], G[1], G[2]
    b_ins, b_tem, b_hum = np.int64(G[3]), np.int64(G[4]), np.int64(G[5])
    no = np.zeros(1, dtype=np.bool_)
    # attitude rows roll, pitch, heading, p, q, r: roll and heading unwrapped
    ang = np.zeros(6, dtype=np.bool_)
    ang[0] = True
    ang[2] = True
    ok_att = _align_rows(t, att, n_att, I64(6), ang, ins_gap, A, I64(7))
    ok_vel = _align_rows(t, vel, n_vel, I64(3), no.repeat(3), ins_gap, A, I64(13))
    ok_tem = _align_rows(t, tem, n_tem, I64(1), no, slow_gap, A, I64(5))
    ok_hum = _align_rows(t, hum, n_hum, I64(1), no, slow_gap, A, I64(6))
    ok_fix = _align_rows(t, fix, n_fix, I64(3), no.repeat(3), slow_gap, A, I64(16))
    if ok_att < 0 or ok_vel < 0 or ok_tem < 0 or ok_hum < 0 or ok_fix < 0:
        return SCAN_UNCLEAN, 0
    A[7, 0] = (A[7, 0] + math.pi) % TWO_PI - math.pi
    A[9, 0] = (A[9, 0] - off) % TWO_PI
    flags = 0
    if not (ok_att == 1 and ok_vel == 1):
        flags |= b_ins
    if ok_tem != 1:
        flags |= b_tem
    if ok_hum != 1 or not np.isfinite(A[6, 0]):
        A[6, 0] = 0.5
        flags |= b_hum
    return SCAN_OK, flags


# --- a batch of target times: alignment.align_stream's rules in one pass -----------------------
# estimator.align of a recording: numpy's searchsorted, clip, where and fancy indexing per stream
# cost ~1.4 us a sample; this walks the sorted stamps once per stream. The same operations as
# alignment.interp_with_gaps (numpy.unwrap of the whole angle column, the gap rule of _bracket),
# so the same numbers: tests/physics/test_alignment.py holds the two equal bit for bit.


@exact_jit
def clean_stamps(ts: np.ndarray) -> bool:
    """True when the stamps ts (s) are finite and strictly increasing (alignment.clean_source
    would keep them all, in their order)."""
    for i in range(ts.shape[0]):
        if not np.isfinite(ts[i]) or (i > 0 and not ts[i] > ts[i - 1]):
            return False
    return True


@exact_jit
def unwrap_changes(x: np.ndarray) -> bool:
    """False when :func:`unwrap_finite` of x would give x itself (every value finite, no step of
    pi or more: every correction 0; numpy's + 0.0 would turn a -0.0 into +0.0, which the angle
    re-wrapping does anyway), so the column can be used as it is (a roll that never wraps)."""
    steps = False
    for i in range(x.shape[0]):
        steps |= not np.isfinite(x[i])
    for i in range(1, x.shape[0]):
        steps |= not (abs(x[i] - x[i - 1]) < math.pi)
    return steps


@exact_jit
def unwrap_finite(x: np.ndarray, out: np.ndarray) -> None:
    """numpy.unwrap (period 2 pi) of the finite values of x into out (not x), the others
    copied as they are: alignment.align_stream's ``c[good] = np.unwrap(c[good])``, with the
    correction summed in the order of numpy's cumsum."""
    n = x.shape[0]
    finite = True
    for i in range(n):
        finite &= np.isfinite(x[i])
    if finite and n > 1:  # the usual column: every step's correction at once, then the sum
        ok = True
        for i in range(1, n):
            corr, good = _unwrap_step_select(x[i] - x[i - 1])
            out[i] = corr
            ok &= good
        if not ok:
            for i in range(1, n):
                out[i] = _unwrap_step(x[i] - x[i - 1])
        out[0] = x[0]
        acc = out[1]
        out[1] = x[1] + acc
        for i in range(2, n):
            acc = acc + out[i]
            out[i] = x[i] + acc
        return
    prev = 0.0
    acc = 0.0
    seen = 0  # finite values so far
    for i in range(x.shape[0]):
        p = x[i]
        if not np.isfinite(p):
            out[i] = p
            continue
        if seen == 0:
            out[i] = p
        else:
            corr = _unwrap_step(p - prev)
            acc = corr if seen == 1 else acc + corr
            out[i] = p + acc
        prev = p
        seen += 1


# targets a chunk of the walk brackets before it interpolates each column (scratch in L1/L2)
WALK_CHUNK = 1024


@exact_jit
def _walk_cols(t, ts, n, C, roll, heading, off, max_gap, A, a0, ok):
    """alignment.align_stream of the columns C (a tuple of arrays, the angle columns already
    unwrapped) sampled at ts[:n] (sorted unique finite stamps) at the target times t, into
    A[a0 : a0 + len(C)]. Column ``roll`` (or -1) is re-wrapped as estimator.align wraps roll
    (to [0, 2 pi), then to [-pi, pi)), column ``heading`` (or -1) as its heading (to [0, 2 pi),
    less ``off`` rad, to [0, 2 pi)). ok[j]: target j valid. One merge walk when t is sorted; a
    target earlier than the one before it is found by bisection. Per chunk of targets the
    brackets first, then column by column: each column a plain gather loop."""
    m = t.shape[0]
    k_cols = len(C)
    if n == 0:
        for i in range(k_cols):
            for j in range(m):
                A[a0 + i, j] = np.nan
        for j in range(m):
            ok[j] = False
        return
    ts = ts[:n]
    lcs = np.empty(WALK_CHUNK, dtype=np.int64)
    rcs = np.empty(WALK_CHUNK, dtype=np.int64)
    ws = np.empty(WALK_CHUNK)
    ex = np.empty(WALK_CHUNK, dtype=np.bool_)
    lo_s = np.empty(WALK_CHUNK)  # a chunk's samples when they must be gathered
    hi_s = np.empty(WALK_CHUNK)
    right = 0
    for j0 in range(0, m, WALK_CHUNK):
        j1 = min(m, j0 + WALK_CHUNK)
        for j in range(j0, j1):
            tj = t[j]
            if tj != tj:
                right = n  # searchsorted puts NaN after every stamp
            else:
                if right > 0 and not ts[right - 1] <= tj:  # went back (or after a NaN): bisect
                    right = np.searchsorted(ts, tj, side="right")
                while right < n and ts[right] <= tj:
                    right += 1
            lc, rc, exact, valid, w = _bracket(tj, ts, n, right, max_gap)
            ok[j] = valid
            k = j - j0
            lcs[k] = lc
            rcs[k] = rc
            ws[k] = w
            ex[k] = exact
        L = j1 - j0
        # the usual chunk: each target between consecutive samples, the samples in order; then
        # the columns' loads are plain unit-stride loads (vectorised) instead of gathers
        base = lcs[0]
        regular = True
        for k in range(L):
            regular &= (lcs[k] == base + k) & (rcs[k] == base + k + 1)
        for i in range(k_cols):
            c = C[i]
            row = A[a0 + i, j0:j1]
            if regular:
                lo = c[base : base + L]
                hi = c[base + 1 : base + 1 + L]
            else:
                lo = lo_s[:L]
                hi = hi_s[:L]
                for k in range(L):
                    lo[k] = c[lcs[k]]
                    hi[k] = c[rcs[k]]
            if i == roll or i == heading:
                # selects; where one is not sure, the chunk again with the exact %
                sure = True
                for k in range(L):
                    v, ok1 = _mod_2pi_select(_lerp(lo[k], hi[k], ws[k], ex[k]))
                    x = _pick(i == roll, v + math.pi, v - off)
                    r = _mod_2pi_near(x)
                    row[k] = _pick(i == roll, r - math.pi, r)
                    sure &= ok1 & (x >= -TWO_PI) & (x < 2.0 * TWO_PI)
                if not sure:
                    for k in range(L):
                        v = _mod_2pi(_lerp(lo[k], hi[k], ws[k], ex[k]))
                        row[k] = _mod_2pi(v + math.pi) - math.pi if i == roll else _mod_2pi(v - off)
            else:
                for k in range(L):
                    row[k] = _lerp(lo[k], hi[k], ws[k], ex[k])


@exact_jit
def _same_stamps(a, na, b, nb):
    """True when two streams have the same stamps a[:na], b[:nb] (their walks are the same)."""
    if na != nb:
        return False
    for i in range(na):
        if a[i] != b[i]:
            return False
    return True


@exact_jit
def align_batch(
    t: np.ndarray,
    att_t: np.ndarray,
    att: tuple,
    n_att: int,
    vel_t: np.ndarray,
    vel: tuple,
    n_vel: int,
    tem_t: np.ndarray,
    tem: tuple,
    n_tem: int,
    hum_t: np.ndarray,
    hum: tuple,
    n_hum: int,
    fix_t: np.ndarray,
    fix: tuple,
    n_fix: int,
    G: np.ndarray,
    A: np.ndarray,
    flags: np.ndarray,
) -> None:
    """estimator.align's streams at the target times t (s) into A (BATCH_KEYS rows, len(t)
    columns), and its alignment bits OR-ed into flags (uint32). Each stream: its stamps (s;
    sorted, unique and finite, n of them) and a tuple of its ALIGNED_STREAMS columns (float64,
    contiguous; the angle columns unwrapped: alignment.align_stream's ``np.unwrap``, see
    :func:`unwrap_finite`); G: see _scan_align."""
    m = t.shape[0]
    ins_gap, slow_gap, off = G[0], G[1], G[2]
    b_ins, b_tem, b_hum = np.uint32(G[3]), np.uint32(G[4]), np.uint32(G[5])
    ok_a = np.empty(m, dtype=np.bool_)
    ok_v = np.empty(m, dtype=np.bool_)
    ok_t = np.empty(m, dtype=np.bool_)
    ok_h = np.empty(m, dtype=np.bool_)
    ok_f = np.empty(m, dtype=np.bool_)
    none = I64(-1)
    # attitude (roll, pitch, heading, p, q, r) and velocity (temperature and humidity) stamped
    # alike, as an INS (a met probe) sends them: one walk for both
    if _same_stamps(att_t, n_att, vel_t, n_vel):
        _walk_cols(t, att_t, n_att, att + vel, I64(0), I64(2), off, ins_gap, A, I64(0), ok_a)
        ok_v[:] = ok_a
    else:
        _walk_cols(t, att_t, n_att, att, I64(0), I64(2), off, ins_gap, A, I64(0), ok_a)
        _walk_cols(t, vel_t, n_vel, vel, none, none, off, ins_gap, A, I64(6), ok_v)
    if _same_stamps(tem_t, n_tem, hum_t, n_hum):
        _walk_cols(t, tem_t, n_tem, tem + hum, none, none, off, slow_gap, A, I64(9), ok_t)
        ok_h[:] = ok_t
    else:
        _walk_cols(t, tem_t, n_tem, tem, none, none, off, slow_gap, A, I64(9), ok_t)
        _walk_cols(t, hum_t, n_hum, hum, none, none, off, slow_gap, A, I64(10), ok_h)
    _walk_cols(t, fix_t, n_fix, fix, none, none, off, slow_gap, A, I64(11), ok_f)
    for j in range(m):
        f = flags[j]
        if not (ok_a[j] and ok_v[j]):
            f |= b_ins
        if not ok_t[j]:
            f |= b_tem
        if not ok_h[j] or not np.isfinite(A[10, j]):
            A[10, j] = 0.5
            f |= b_hum
        flags[j] = f


# the rows of align_batch's A: estimator.align's keys after the probe's, in its order
BATCH_KEYS = tuple(c for _name, cols, _gap, _unwrap in ALIGNED_STREAMS for c in cols)


@exact_jit
def scan(
    t: float,
    probe: tuple[float, float, float, float],
    att: np.ndarray,
    n_att: int,
    vel: np.ndarray,
    n_vel: int,
    tem: np.ndarray,
    n_tem: int,
    hum: np.ndarray,
    n_hum: int,
    fix: np.ndarray,
    n_fix: int,
    G: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,
    A: np.ndarray,  # noqa: E741
    O: np.ndarray,
    FL: np.ndarray,
) -> int:  # noqa: E741
    """One probe scan: align (into A, estimator.ALIGNED_KEYS rows) and estimate (into O, rows
    estimator.OUTPUT_KEYS: t then OUT_ORDER). t: target time (s, stamp - pressure delay); probe:
    p_si, q_ci, dp_alpha, dp_beta; each history: 2-D rows (t, then its ALIGNED_STREAMS columns)
    with n samples; G: see _scan_align; F, I: :func:`pack`. FL[0] gets the aligned flags, FL[1]
    the output flags. Returns SCAN_OK, or SCAN_UNCLEAN (nothing computed: the caller takes the
    array path)."""
    status, f_in = _scan_align(t, probe, att, n_att, vel, n_vel, tem, n_tem, hum, n_hum, fix, n_fix, G, A)
    if status != SCAN_OK:
        return status
    FL[0] = f_in
    O[0, 0] = t
    kernel(
        F,
        I,
        I64(1),
        A[1],
        A[2],
        A[3],
        A[4],
        A[5],
        A[6],
        A[7],
        A[8],
        A[9],
        A[10],
        A[11],
        A[12],
        A[13],
        A[14],
        A[15],
        FL[0:1],
        FL[1:2],
        O[1],
        O[2],
        O[3],
        O[4],
        O[5],
        O[6],
        O[7],
        O[8],
        O[9],
        O[10],
        O[11],
        O[12],
        O[13],
        O[14],
        O[15],
        O[16],
    )
    return SCAN_OK


# --- one sample's first-order covariance --------------------------------------------------------
# covariance.stacked_jacobians + covariance_elements for one sample, as scalar code:
# the live node refreshes its covariance every 0.1 s from one scan, where the ~150 numpy calls of
# the array version cost ~1 ms. The same formulas in the same order (held equal to ~1e-13
# relative by tests/test_twins.py); sin and cos of the rotation come from
# the half-angle tangent as frames.sincos computes them.
COV_ALIGNED = ("q_ci", "T_total", "rh", "roll", "pitch", "heading", "p", "q", "r", "dp_alpha", "dp_beta")
COV_AIR = ("q_c", "p_s", "alpha", "beta", "alpha_i", "beta_i", "mach", "ua_x", "ua_y", "ua_z")


@exact_jit
def _indicated(da, db, q, ma, model, F):
    """flow_angles.indicated_angles (deg)."""
    r_a = da / q
    r_b = db / q
    if model == 0:
        K = F[F_KF] + F[F_KF + 1] * ma
        return r_a / K, r_b / K
    if model == 1:
        return (
            F[F_AV] + F[F_AV + 1] * r_a + F[F_AV + 2] * r_b,
            F[F_AV + 3] + F[F_AV + 4] * r_a + F[F_AV + 5] * r_b,
        )
    return (
        F[F_RA] + r_a * (F[F_RA + 1] + F[F_RA + 2] * ma),
        F[F_RB] + r_b * (F[F_RB + 1] + F[F_RB + 2] * ma),
    )


@exact_jit
def _moist_gas(rh, T, p, F):
    """airdata.moist_gas."""
    h = rh
    h = 0.0 if h < 0.0 else h  # np.maximum / np.minimum keep a NaN
    h = 1.5 if h > 1.5 else h
    x = h * (F[F_BOLTON] * np.exp(F[F_BOLTON + 1] * (T - F[F_T0]) / (T - F[F_BOLTON + 2]))) / p
    R = F[F_R_DRY] / (1.0 + (F[F_MW_MD] - 1.0) * x)
    kappa = F[F_KAPPA_DRY] * (1.0 + x / 7.0) / (1.0 + x / 5.0)
    return R, kappa


@exact_jit
def _sincos_half(a):
    """frames.sincos."""
    t = np.tan(0.5 * a)
    t2 = t * t
    inv = 1.0 / (1.0 + t2)
    return 2.0 * t * inv, (1.0 - t2) * inv


@exact_jit
def jacobians_one(
    X: np.ndarray,
    Y: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,
    Jw: np.ndarray,  # noqa: E741
    Ja: np.ndarray,
) -> None:
    """Jacobians of one sample (covariance.stacked_jacobians) into Jw, Ja (3, N_SOURCES): X the
    COV_ALIGNED values, Y the COV_AIR values."""
    q_ci, T_total, rh, roll, pitch, hdg, pr, qr, rr, da, db = (
        X[0],
        X[1],
        X[2],
        X[3],
        X[4],
        X[5],
        X[6],
        X[7],
        X[8],
        X[9],
        X[10],
    )
    q_c, p_s, alpha, beta, ai, bi, mach_air, uax, uay, uaz = (
        Y[0],
        Y[1],
        Y[2],
        Y[3],
        Y[4],
        Y[5],
        Y[6],
        Y[7],
        Y[8],
        Y[9],
    )
    KD = F[F_KAPPA_DRY]
    rec = F[F_REC]
    nua = I[I_N_UA]
    model = I[I_MODEL]
    # static-source slope: polyder_val of static_error_poly
    sl = (F[F_DPOLY + 2] * q_c + F[F_DPOLY + 1]) * q_c + F[F_DPOLY]
    dqc_dqci = 1.0 / (1.0 - sl)
    dps_dqci = sl * dqc_dqci
    # _tas_partials
    ratio0 = 1.0 + q_c / p_s
    ratio0 = ratio0 if ratio0 > 1.0 or ratio0 != ratio0 else 1.0
    ma = np.sqrt(2.0 / (KD - 1.0) * (ratio0 ** ((KD - 1.0) / KD) - 1.0))
    T_s = T_total / (1.0 + rec * 0.5 * (KD - 1.0) * ma * ma)
    moist = I[I_MOIST] != 0
    if moist:
        R, kappa = _moist_gas(rh, T_s, p_s, F)
    else:
        R, kappa = F[F_R_DRY], KD
    m = (kappa - 1.0) / kappa
    ratio = 1.0 + q_c / p_s
    Xp = ratio**m - 1.0
    c = 2.0 * kappa / (kappa - 1.0) * R
    tas = np.sqrt(c * T_total * Xp / (1.0 + rec * Xp))
    dlnt_dX = 0.5 / (Xp * (1.0 + rec * Xp))
    dX_dq = m * ratio ** (m - 1.0) / p_s
    dX_dp = -m * ratio ** (m - 1.0) * q_c / p_s**2
    t_q = tas * dlnt_dX * dX_dq
    t_p = tas * dlnt_dX * dX_dp
    t_T = 0.5 * tas / T_total
    if moist:
        h = 0.01
        R2, k2 = _moist_gas(rh + h, T_s, p_s, F)
        m2 = (k2 - 1.0) / k2
        X2 = ratio**m2 - 1.0
        tas_2 = np.sqrt(2.0 * k2 / (k2 - 1.0) * R2 * T_total * X2 / (1.0 + rec * X2))
        t_rh = (tas_2 - tas) / h
    else:
        t_rh = 0.0
    # _angle_jacobian (deg/Pa)
    a0, b0 = _indicated(da, db, q_ci, mach_air, model, F)
    a1, b1 = _indicated(da + 1.0, db, q_ci, mach_air, model, F)
    a2, b2 = _indicated(da, db + 1.0, q_ci, mach_air, model, F)
    j11, j12, j21, j22 = (a1 - a0) / 1.0, (a2 - a0) / 1.0, (b1 - b0) / 1.0, (b2 - b0) / 1.0
    ga = F[F_GAIN] * DEG
    gb = F[F_GAIN + 2] * DEG
    ai0, bi0 = _indicated(0.0, 0.0, q_ci, mach_air, model, F)
    dai_dq = -(ai - ai0) / q_ci
    dbi_dq = -(bi - bi0) / q_ci
    d_tas = np.zeros(nua)
    d_al = np.zeros(nua)
    d_be = np.zeros(nua)
    d_tas[0] = t_p
    d_tas[1] = t_q * dqc_dqci - t_p * dps_dqci
    d_al[1] = ga * dai_dq
    d_be[1] = gb * dbi_dq
    d_al[2] = ga * j11
    d_be[2] = gb * j21
    d_al[3] = ga * j12
    d_be[3] = gb * j22
    d_tas[4] = t_T
    d_tas[5] = t_rh
    d_al[6] = DEG
    d_al[7] = alpha
    d_be[8] = DEG
    d_be[9] = beta
    ta = np.tan(alpha)
    tb = np.tan(beta)
    D = np.sqrt(1.0 + ta * ta + tb * tb)
    sa2 = 1.0 + ta * ta
    sb2 = 1.0 + tb * tb
    D3 = D**3
    e = (1.0 / D, tb / D, ta / D)
    de_da = (-ta * sa2 / D3, -tb * ta * sa2 / D3, sa2 / D - ta * ta * sa2 / D3)
    de_db = (-tb * sb2 / D3, sb2 / D - tb * tb * sb2 / D3, -ta * tb * sb2 / D3)
    Jw[:, :] = 0.0
    Ja[:, :] = 0.0
    for i in range(3):
        for s in range(nua):
            Ja[i, s] = d_tas[s] * e[i] + tas * (d_al[s] * de_da[i] + d_be[s] * de_db[i])
    sp, cp = _sincos_half(roll)
    st, ct = _sincos_half(pitch)
    ss, cs = _sincos_half(hdg)
    M = (
        ct * cs,
        sp * st * cs - cp * ss,
        cp * st * cs + sp * ss,
        ct * ss,
        sp * st * ss + cp * cs,
        cp * st * ss - sp * cs,
        -st,
        sp * ct,
        cp * ct,
    )
    for s in range(nua):
        x, y, z = Ja[0, s], Ja[1, s], Ja[2, s]
        Jw[0, s] = -(M[0] * x + M[1] * y + M[2] * z)
        Jw[1, s] = -(M[3] * x + M[4] * y + M[5] * z)
        Jw[2, s] = -(M[6] * x + M[7] * y + M[8] * z)
    for i in range(3):  # static source: p_si - d, q_ci + d
        Jw[i, nua] = Jw[i, 1] - Jw[i, 0]
        Ja[i, nua] = Ja[i, 1] - Ja[i, 0]
    k = nua + 1
    lx, ly, lz = F[F_LEVER], F[F_LEVER + 1], F[F_LEVER + 2]
    bx0 = (qr * lz - rr * ly) - uax
    by0 = (rr * lx - pr * lz) - uay
    bz0 = (pr * ly - qr * lx) - uaz
    Jw[0, k] = -(M[3] * bx0 + M[4] * by0 + M[5] * bz0)  # heading: e_z x (R b)
    Jw[1, k] = M[0] * bx0 + M[1] * by0 + M[2] * bz0
    sr, cr = np.sin(roll), np.cos(roll)  # pitch: Rz (e_y x (Ry Rx b))
    bx, bz = bx0, sr * by0 + cr * bz0
    sth, cth = np.sin(pitch), np.cos(pitch)
    yx, yz = cth * bx + sth * bz, -sth * bx + cth * bz
    cx, cz = yz, -yx
    sh, ch = np.sin(hdg), np.cos(hdg)
    Jw[0, k + 1] = ch * cx
    Jw[1, k + 1] = sh * cx
    Jw[2, k + 1] = cz
    Jw[0, k + 2] = M[0] * 0.0 + M[1] * -bz0 + M[2] * by0  # roll: R (e_x x b)
    Jw[1, k + 2] = M[3] * 0.0 + M[4] * -bz0 + M[5] * by0
    Jw[2, k + 2] = M[6] * 0.0 + M[7] * -bz0 + M[8] * by0
    Jw[0, k + 3] = 1.0  # v_n, v_e, v_d
    Jw[1, k + 4] = 1.0
    Jw[2, k + 5] = 1.0


@exact_jit
def covariance_one(
    X: np.ndarray,
    Y: np.ndarray,
    F: np.ndarray,
    I: np.ndarray,
    rows: np.ndarray,  # noqa: E741
    sig: np.ndarray,
    CV: np.ndarray,
) -> None:
    """covariance.covariance_elements of one sample into CV (12): the wind ENU elements
    (0,0), (1,1), (2,2), (0,1), (0,2), (1,2), then the air velocity FLU ones. rows: the Jacobian
    rows of the sources in their summation order, sig: their sigmas."""
    Jw = np.empty((3, I[I_N_SOURCES]))
    Ja = np.empty((3, I[I_N_SOURCES]))
    jacobians_one(X, Y, F, I, Jw, Ja)
    S = rows.shape[0]
    w = np.empty((3, S))
    u = np.empty((3, S))
    for k in range(S):
        s = rows[k]
        g = sig[k]
        w[0, k] = Jw[1, s] * g  # NED -> ENU
        w[1, k] = Jw[0, s] * g
        w[2, k] = -(Jw[2, s] * g)
        u[0, k] = Ja[0, s] * g  # FRD -> FLU
        u[1, k] = -(Ja[1, s] * g)
        u[2, k] = -(Ja[2, s] * g)
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    for p in range(6):
        i, j = pairs[p]
        aw = 0.0
        au = 0.0
        for k in range(S):
            aw += w[i, k] * w[j, k]
            au += u[i, k] * u[j, k]
        CV[p] = aw
        CV[6 + p] = au
