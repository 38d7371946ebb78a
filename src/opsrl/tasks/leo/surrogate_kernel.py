"""The LEO surrogate's decision step as one compiled CPU kernel (numba), for speed.

:func:`opsrl.tasks.leo.surrogate.step` is the reference: a pure ``xp`` program (numpy, or jitted
JAX) that documents the model. XLA splits its attitude loop into ~30 kernels per sub-step that
pass their intermediates through memory. This module computes the same numbers, sample by
sample, as loops over the spacecraft whose bodies are straight-line float64 code (selects
instead of branches, polynomial trigonometry, no calls, one flat work array at constant row
offsets), so LLVM keeps every intermediate in registers and vectorises across spacecraft
(AVX2: 4 per instruction); the batch is processed in chunks of :data:`CHUNK`. The slew steps
once per FSW period until each spacecraft settles; the still-active spacecraft of a chunk are
kept in its first columns (compaction), so a step costs only the active ones (~36 ns each at
N = 4096). On one core, CPU time (bench/surrogate_speed.py --clock cpu, 2026-12-15, load
2-3, shared machine): ~0.33M decisions/s at N = 4096 with random modes (~65 slew steps per
spacecraft and decision, ~2.7 us of the ~3.1 us), ~1.0M with policy-like runs of one mode
(most spacecraft start the decision settled); everything but the slew's steps ~0.5 us. Those
figures are with fused multiply-adds; without them (:data:`FASTMATH`, issue 20) the same
benchmark, the two versions run in turn 3 times each (2026-12-21, load 7-11, medians):
random modes 188k against 242k, policy-like runs 568k against 784k decisions/s (-22 %, -28 %).

Compilation (:func:`_vectorising_compile`): the first call compiles under numba's opt=max
pipeline; under the default one the stages' loops came out ~3x slower in a freshly compiled
process (a kernel loaded from the disk cache had been fast, hence "fresh compile 115k
decisions/s against 290k from cache").

Stages. :func:`kernel`'s chunk loop calls :func:`_load`, then one compiled function per stage
of the reference, with the same names and in the same order (:func:`sun_orbit`,
:func:`dump_request`, :func:`slew`, :func:`settled_tail`, :func:`outcome`), then
:func:`_store`. Each stage reads and writes named rows of the work array (``R_*``: the
reference's :class:`~opsrl.tasks.leo.surrogate.Carry` and stage outputs, plus the orbit's
per-spacecraft constants); results leave through the named output slots ``O_*`` and
``I_*`` (:data:`OUT_FIELDS`, :data:`INFO_KEYS`). tests/tasks/leo/test_surrogate_stages.py
checks each stage against the reference's on the same inputs.

What blocks LLVM's vectoriser here (each measured): a runtime index into a tuple (compiles to
a switch), an inner loop that is not fully unrolled, a row offset unknown at compile time,
library calls (math.exp, math.atan: kept in scalar loops), and calls into numba functions
that are themselves inlined functions calling inline helpers (so the loop bodies are written
out in full below). The stages are plain compiled functions called from the chunk loop:
compiled with ``inline="always"`` instead, the kernel ran 3.5x slower at N = 4096 (measured
on one core, CPU time: 0.23-0.31M against 1.07M decisions/s; under the default pipeline,
probably the once-optimised code of :func:`_vectorising_compile`). In the slew's step loop, a
short-circuit ``and``, a float count of the active spacecraft and a load under a condition
(``w[...] if first else ...``) each kept it scalar (3x slower, issue 10's first version).

Same equations, same sample times, same Taylor polynomials and the same Hermite interpolation of
Kepler's equation as the reference; the results agree to rounding (tests: per stage 1e-13 to
1e-15, over a full episode 1e-7 of the fastest-growing quantities). The differences are in
how the initial angles' cos/sin are computed (here a Cody-Waite range reduction and the
polynomial, there libm), at the 1e-16 level. Neither uses fused multiply-adds, so the
kernel's results are the same bits on every x86-64 target and for every batch
(tests/tasks/leo/test_surrogate_kernel_bits.py); the numpy reference's are not quite: numpy
dispatches its float64 exp and trigonometry per CPU (its AVX-512 exp(-80) is one ulp below
glibc's).

Import this module only where the kernel is used (``SurrogateBackend(array="numba")``): it
imports numba. The compiled machine code is cached on disk (numba's ``cache=True``, in
``__pycache__`` or NUMBA_CACHE_DIR), so a new process loads it instead of compiling again.
"""

from __future__ import annotations

import contextlib
import functools
import math
from collections.abc import Callable, Iterator
from datetime import datetime
from typing import Any, NamedTuple, TypeVar, cast

import numba
import numpy as np
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import cpu_target

from opsrl.tasks.leo import ephemeris as eph
from opsrl.tasks.leo import surrogate as ref
from opsrl.tasks.leo.kernel_cache import announce_compile
from opsrl.tasks.leo.params import THRUSTER_MAX_N, LEOParams

# No fast-math flags, not even "contract" (fused multiply-adds): every operation is one IEEE
# float64 operation rounded once, the same in a vector lane, in the scalar remainder of a loop
# and on a CPU without FMA, so a spacecraft's results do not depend on the batch size, its
# position in the batch or the CPU's vector width (tests: test_kernel_bits_*). With "contract",
# LLVM fused a*b+c in the AVX-512 loop body and not in its remainder, and not at all for
# numba's generic x86-64 target (issue 20).
FASTMATH: set[str] = set()
# Spacecraft per chunk: the work rows (~120 x 512 B) stay in L1/L2. Of 32-256 after the opt=max
# compile, 64 was fastest (one core, CPU time, load 5-6: random modes 306-308k against
# 254-296k decisions/s at 128; policy-like runs a tie at ~1.0M).
CHUNK = 64
C = CHUNK  # short name for the row stride of the flat work array w[row * C + i]
# Per-spacecraft work rows (see the stages): orbit constants, Sun, dump, carried sample, carried
# attitude and accumulators. Indices into the (N_ROWS, chunk) work array.
(
    R_A, R_E, R_RAANR, R_ARGPR, R_MR, R_OMC, R_OMS, R_WC, R_WS, R_MC, R_MS,
    R_SQ1ME, R_SQ1PE, R_CI2, R_SI2, R_SQMUP, R_SX, R_SY, R_SZ, R_PMAX,
    R_DTOT,
    R_H0, R_H1, R_H2, R_H3, R_ORX, R_ORY, R_ORZ, R_DIST,
    R_Q0, R_Q1, R_Q2, R_Q3, R_WX, R_WY, R_WZ, R_HX, R_HY, R_HZ,
    R_CHG, R_CHGMIN, R_WMAX, R_PEAK2, R_PSUM, R_COSP, R_LIT,
    R_AX, R_AY, R_AZ, R_THETA, R_DECAY, R_RS0, R_RS1, R_RS2, R_RS3,
    R_K0, R_K1, R_K2, R_K3, R_K4, R_K5, R_K6, R_K7,
    R_C0, R_C1, R_C2, R_C3, R_C4, R_C5, R_C6, R_C7, R_C8,
    R_T0, R_EL0, R_EL1, R_EL2, R_EL3, R_EL4, R_EL5, R_WH0, R_WH1, R_WH2, R_SCI, R_DES,
    R_WT0, R_WT1, R_WT2, R_X0, R_X1, R_X2, R_X3, R_X4, R_X5, R_X6, R_X7,
    R_OMK0, R_OMK1, R_WK0, R_WK1, R_MK0, R_MK1, R_OMD0, R_OMD1, R_WD0, R_WD1, R_MD0, R_MD1,
    R_ON0, R_ON1, R_ON2, R_ON3,
    R_ACT, R_TSET, R_UL0, R_UL1, R_UL2, R_SO0, R_SO1, R_SO2, R_ROLL,
    N_ROWS,
) = range(121)  # fmt: skip
# Results of :func:`outcome` (scratch rows of the tail before it).
R_SIG_END0, R_SIG_END1, R_SIG_END2, R_REWARD, R_FAILURE = R_X0, R_X1, R_X2, R_X3, R_X4
MAX_KNOTS = 8
NK_D = MAX_KNOTS // 2  # row offset of the knots' d' after their d
# Compile-time constants of the inner loops (constant trip counts let LLVM unroll them and
# vectorise the loop over spacecraft): knots of Kepler's equation, angle doublings of the mean
# anomaly and J2-drift offsets (exact to rounding for |offset / 2| <= 4 and 0.5 rad, i.e.
# decisions up to ~6,000 s; checked in _constants).
NK = 3
MDBL = 3
JDBL = 0
MAX_DECISION_S = 6000.0

# Scalars passed in one float64 vector (index names).
(
    P_DT, P_EPOCH, P_CAP, P_UMAX, P_K, P_P, P_LOAD, P_HSMIN, P_DEFF, P_DECAYS,
    P_MU, P_RAD, P_J2, P_PANEL, P_WLIM, P_NDEC, P_JS, P_ROLL, P_TSIG, P_TRATE, N_P,
) = range(21)  # fmt: skip


# Named output slots: :func:`kernel` writes the new state, reward and failure into the tuple
# ``out`` and the info entries into ``info`` at these positions (see :func:`step`).
OUT_FIELDS = ("time_s", "quat_bn", "omega_bn_rad_s", "h_total_n_nms", "stored_charge_wh",
              "sigma_br_nadir", "wheel_speed_rpm", "eclipse", "reward", "failure",
              "u_last")  # fmt: skip
(
    O_TIME, O_QUAT, O_OMEGA, O_H, O_CHARGE, O_SIGMA, O_WHEEL, O_ECLIPSE, O_REWARD, O_FAILURE,
    O_ULAST, N_OUT,
) = range(12)  # fmt: skip
INFO_KEYS = ("power_generated_w", "sunlit_fraction", "max_wheel_speed_rpm",
             "min_stored_charge_wh", "dumped_nms", "peak_rate_rad_s")  # fmt: skip
(I_POWER, I_SUNLIT, I_WHEEL_MAX, I_CHARGE_MIN, I_DUMPED, I_PEAK_RATE, N_INFO) = range(7)


class KernelInputs(NamedTuple):
    """The kernel's constants for one (params, constants) pair (see :func:`_constants`).

    Attributes:
        pr: scalar parameters, indexed by the P_* names.
        ii: hub inertia, row-major (9,) [kg m^2].
        p_b: unit panel normal (body); perp: the sun error's axis at 180 deg.
        tq: disturbance torque (body) [N m].
        times: sample times (K + 1,) [s]; alpha, beta: their Hermite weights (K + 1, NK).
        knots: Kepler knots (NK,) [s].
        cpl: thruster couples: torques per newton (4 x 3) then min-norm forces (4 x 3).
        fired: seconds each couple has fired by each sample (K + 1,) [s].
        n_ode: attitude steps in the slew window.

    The arrays are typed ``Any``: the compiled stages index them as scalars.
    """

    pr: Any
    ii: Any
    p_b: Any
    perp: Any
    tq: Any
    times: Any
    alpha: Any
    beta: Any
    knots: Any
    cpl: Any
    fired: Any
    n_ode: int


F = TypeVar("F", bound=Callable[..., Any])


def _inline(fn: F) -> F:
    """Compile ``fn`` for inlining into the kernels (numba IR-level inlining)."""
    return cast(
        F, numba.njit(inline="always", error_model="numpy", cache=True, fastmath=FASTMATH)(fn)
    )


def _compiled(fn: F) -> F:
    """Compile ``fn`` (cached on disk), always under :func:`_vectorising_compile`.

    error_model="numpy": no division checks, which would stop vectorisation. The dispatcher's
    ``compile`` is wrapped, so a stage compiled on its own (a test calling it directly, before
    any :func:`step`) gets the same pipeline as one compiled inside :func:`kernel`: compiled
    under numba's default pipeline, the stage went to the disk cache unvectorised and every
    later kernel linked that copy (measured: 60k against 238k decisions/s at N = 4096).
    """
    disp: Any = numba.njit(error_model="numpy", cache=True, fastmath=FASTMATH)(fn)
    plain = disp.compile

    def compile_vectorising(sig: Any) -> Any:
        with _vectorising_compile():
            return plain(sig)

    disp.compile = compile_vectorising
    return cast(F, disp)


cos_c = tuple(float(c) for c in ref._COS_C)
sinc_c = tuple(float(c) for c in ref._SINC_C)
two_pi_hi = 6.28318530717958623200e00  # 2 pi = hi + lo (Cody-Waite)
two_pi_lo = 2.44929359829470635445e-16
inv_two_pi = 1.0 / (2.0 * math.pi)


@_inline
def cos_sinc(x2: float, doublings: int) -> tuple[float, float]:
    """(cos x, sin x / x) from x^2 (ref._cos_sinc: exact to rounding for |x| <= 0.5 * 2^d)."""
    y2 = x2
    for _ in range(doublings):
        y2 = y2 * 0.25
    # Horner, written out: a runtime index into a tuple would compile to a switch, which stops
    # LLVM from vectorising the enclosing loop.
    c = ((((((cos_c[7] * y2 + cos_c[6]) * y2 + cos_c[5]) * y2 + cos_c[4]) * y2 + cos_c[3])
          * y2 + cos_c[2]) * y2 + cos_c[1]) * y2 + cos_c[0]  # fmt: skip
    s = ((((((sinc_c[7] * y2 + sinc_c[6]) * y2 + sinc_c[5]) * y2 + sinc_c[4]) * y2
           + sinc_c[3]) * y2 + sinc_c[2]) * y2 + sinc_c[1]) * y2 + sinc_c[0]  # fmt: skip
    for _ in range(doublings):
        s = s * c
        c = 2.0 * c * c - 1.0
    return c, s


@_inline
def cos_sin(x: float, doublings: int) -> tuple[float, float]:
    """(cos x, sin x) [x in rad], for |x| <= 0.5 * 2**doublings."""
    c, s = cos_sinc(x * x, doublings)
    return c, s * x


@_inline
def cos_sin_any(x: float) -> tuple[float, float]:
    """(cos x, sin x) for any angle x [rad]: Cody-Waite reduction to |r| <= pi, then cos_sin."""
    k = np.floor(x * inv_two_pi + 0.5)  # a float: int64 conversions would not vectorise
    r = (x - k * two_pi_hi) - k * two_pi_lo  # |r| <= pi
    return cos_sin(r, 3)


rotate = _inline(ref._rotate)  # (cos, sin) of a sum of two angles given as (cos, sin)
qdcm = _inline(ref._qdcm)  # Euler parameters (tuple) -> row-major DCM 9-tuple


qmul = _inline(ref._qcompose)  # Euler parameters of [outer][inner]


@_inline
def q_to_mrp(b: Any) -> tuple[float, float, float]:
    """MRP (|sigma| <= 1, the short rotation) of Euler parameters b (scalar first)."""
    f = (-1.0 if b[0] < 0 else 1.0) / (1.0 + abs(b[0]))
    return b[1] * f, b[2] * f, b[3] * f


@_inline
def sun_error(p: Any, perp: Any, s0: float, s1: float, s2: float) -> Any:
    """The error MRP of locationPointing: the minimal rotation of the panel normal p to the Sun s.

    At 180 deg (no unique axis) about ``perp`` (ref._sun_error_soa).
    """
    c = p[0] * s0 + p[1] * s1 + p[2] * s2
    k0 = p[1] * s2 - p[2] * s1
    k1 = p[2] * s0 - p[0] * s2
    k2 = p[0] * s1 - p[1] * s0
    ch = math.sqrt(max(0.5 * (1.0 + c), 0.0))
    sh = math.sqrt(max(0.5 * (1.0 - c), 0.0))
    kn = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
    near = ch > 0.5
    deg = kn <= 1e-12
    fac_near = 1.0 / (2.0 * (ch if near else 1.0) * (1.0 + ch))
    fac_far = sh / ((1.0 + ch) * (1.0 if deg else kn))
    fac = fac_near if near else fac_far
    fd = deg and not near
    return (
        -perp[0] if fd else -fac * k0,
        -perp[1] if fd else -fac * k1,
        -perp[2] if fd else -fac * k2,
    )


@_inline
def sun_error_rate(p: Any, s: Any, sd: Any) -> tuple[float, float, float]:
    """d/dt of sun_error for s moving at sd (ref._sun_error_rate_soa)."""
    c = p[0] * s[0] + p[1] * s[1] + p[2] * s[2]
    ch = max(math.sqrt(max(0.5 * (1.0 + c), 0.0)), ref.SUN_RATE_CH_MIN)
    f = 1.0 / (2.0 * ch * (1.0 + ch))
    df = -f * f * (1.0 + 2.0 * ch) / (2.0 * ch)
    c_dot = p[0] * sd[0] + p[1] * sd[1] + p[2] * sd[2]
    g = df * c_dot
    return (
        -(f * (p[1] * sd[2] - p[2] * sd[1]) + g * (p[1] * s[2] - p[2] * s[1])),
        -(f * (p[2] * sd[0] - p[0] * sd[2]) + g * (p[2] * s[0] - p[0] * s[2])),
        -(f * (p[0] * sd[1] - p[1] * sd[0]) + g * (p[0] * s[1] - p[1] * s[0])),
    )


@_inline
def binv_mrp(s: Any, v: Any) -> tuple[float, float, float]:
    """B(s)^-1 v (ref._binv_mrp)."""
    s2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    sv = s[0] * v[0] + s[1] * v[1] + s[2] * v[2]
    f = 1.0 / ((1.0 + s2) * (1.0 + s2))
    return (
        ((1.0 - s2) * v[0] - 2.0 * (s[1] * v[2] - s[2] * v[1]) + 2.0 * s[0] * sv) * f,
        ((1.0 - s2) * v[1] - 2.0 * (s[2] * v[0] - s[0] * v[2]) + 2.0 * s[1] * sv) * f,
        ((1.0 - s2) * v[2] - 2.0 * (s[0] * v[1] - s[1] * v[0]) + 2.0 * s[2] * sv) * f,
    )


@_inline
def orbit_sample(w: Any, i: int, t: float, wa: Any, wb: Any, rad: float) -> Any:
    """Hill quaternion, shadow distance [m] and f' h_hat [rad/s] at decision time t [s].

    The reference's ``_orbit_soa`` sample; wa, wb: the Hermite weights of the NK knots at t.
    """
    om = rotate((w[R_OMC * C + i], w[R_OMS * C + i]), cos_sin(0.5 * w[R_RAANR * C + i] * t, JDBL))
    wp = rotate((w[R_WC * C + i], w[R_WS * C + i]), cos_sin(0.5 * w[R_ARGPR * C + i] * t, JDBL))
    mm = rotate((w[R_MC * C + i], w[R_MS * C + i]), cos_sin(0.5 * w[R_MR * C + i] * t, MDBL))
    return orbit_at(w, i, om, wp, mm, wa, wb, rad)


@_inline
def orbit_at(w: Any, i: int, om: Any, wp: Any, mm: Any, wa: Any, wb: Any, rad: float) -> Any:
    """orbit_sample from (cos, sin) of RAAN / 2, argp / 2 and M / 2 at the sample time."""
    d = 0.0
    d += wa[0] * w[R_K0 * C + i] + wb[0] * w[(R_K0 + NK_D) * C + i]
    d += wa[1] * w[(R_K0 + 1) * C + i] + wb[1] * w[(R_K0 + NK_D + 1) * C + i]
    d += wa[2] * w[(R_K0 + 2) * C + i] + wb[2] * w[(R_K0 + NK_D + 2) * C + i]
    e2 = rotate(mm, cos_sin(0.5 * d, 1))
    cos_e = (e2[0] - e2[1]) * (e2[0] + e2[1])
    r = w[R_A * C + i] * (1.0 - w[R_E * C + i] * cos_e)
    fa = w[R_SQ1ME * C + i] * e2[0]
    fb = w[R_SQ1PE * C + i] * e2[1]
    inv = 1.0 / math.sqrt(fa * fa + fb * fb)
    u2 = rotate(wp, (fa * inv, fb * inv))
    cp = om[0] * u2[0] - om[1] * u2[1]
    sp = om[1] * u2[0] + om[0] * u2[1]
    cm = om[0] * u2[0] + om[1] * u2[1]
    sm = om[1] * u2[0] - om[0] * u2[1]
    ci2, si2 = w[R_CI2 * C + i], w[R_SI2 * C + i]
    b = (ci2 * cp, si2 * cm, si2 * sm, ci2 * sp)
    c = qdcm((b[0], b[1], b[2], b[3]))
    f_dot = w[R_SQMUP * C + i] / (r * r)
    along = c[0] * w[R_SX * C + i] + c[1] * w[R_SY * C + i] + c[2] * w[R_SZ * C + i]
    perp = r * math.sqrt(max(1.0 - along * along, 0.0))
    dist = (r if along >= 0 else perp) - rad
    return b, dist, (f_dot * c[6], f_dot * c[7], f_dot * c[8])


@_inline
def newton(d: float, e: float, cos_m: float, sin_m: float) -> float:
    """One Newton step on Kepler's equation for d = E - M [rad], given cos M and sin M."""
    cd, sd = cos_sin(d, 1)  # |d| <= e < 1
    sin_e = sin_m * cd + cos_m * sd
    cos_e = cos_m * cd - sin_m * sd
    return d - (d - e * sin_e) / (1.0 - e * cos_e)


@_inline
def kepler_d(e: float, m_rate: float, mm: Any) -> tuple[float, float]:
    """Kepler's equation from (cos, sin) of M / 2, by three Newton steps (ref._orbit_soa).

    Returns d = E - M [rad] and d' = M' e cos E / (1 - e cos E) [rad/s].
    """
    cos_m = (mm[0] - mm[1]) * (mm[0] + mm[1])
    sin_m = 2.0 * mm[0] * mm[1]
    d = e * sin_m / (1.0 - e * cos_m)
    d = newton(newton(newton(d, e, cos_m, sin_m), e, cos_m, sin_m), e, cos_m, sin_m)
    cd, sd = cos_sin(d, 1)
    ecos = e * (cos_m * cd - sin_m * sd)
    return d, m_rate * ecos / (1.0 - ecos)


@_inline
def power_step(w: Any, i: int, c: Any, sn: Any, pb: Any, lit_k: float, dt_k: float,
               load: float, cap: float, act: bool) -> None:  # fmt: skip
    """Panel power into the battery over one interval, only where ``act``.

    The trapezoid of the panel-Sun cosine over the interval, times its sunlit fraction,
    clipped to [0, capacity] (ref._power_battery); selects, so the loop stays vectorised.
    """
    cos_now = max(
        pb[0] * (c[0] * sn[0] + c[1] * sn[1] + c[2] * sn[2])
        + pb[1] * (c[3] * sn[0] + c[4] * sn[1] + c[5] * sn[2])
        + pb[2] * (c[6] * sn[0] + c[7] * sn[1] + c[8] * sn[2]),
        0.0,
    )
    power = w[R_PMAX * C + i] * 0.5 * (w[R_COSP * C + i] + cos_now) * lit_k
    psum = w[R_PSUM * C + i] + power * dt_k
    q = min(max(w[R_CHG * C + i] + (power - load) * (dt_k / 3600.0), 0.0), cap)
    qmin = min(w[R_CHGMIN * C + i], q)
    lit = w[R_LIT * C + i] + lit_k * dt_k
    w[R_PSUM * C + i] = psum if act else w[R_PSUM * C + i]
    w[R_CHG * C + i] = q if act else w[R_CHG * C + i]
    w[R_CHGMIN * C + i] = qmin if act else w[R_CHGMIN * C + i]
    w[R_COSP * C + i] = cos_now if act else w[R_COSP * C + i]
    w[R_LIT * C + i] = lit if act else w[R_LIT * C + i]


@_inline
def wheel_rates(c: Any, h_n: Any, iq: Any, v: Any, inv_js: float) -> tuple[float, float, float]:
    """Wheel speeds [rad/s] from momentum conservation: (C_BN H_N - I omega) / J_s - omega."""
    hb0 = c[0] * h_n[0] + c[1] * h_n[1] + c[2] * h_n[2]
    hb1 = c[3] * h_n[0] + c[4] * h_n[1] + c[5] * h_n[2]
    hb2 = c[6] * h_n[0] + c[7] * h_n[1] + c[8] * h_n[2]
    return (
        (hb0 - (iq[0] * v[0] + iq[1] * v[1] + iq[2] * v[2])) * inv_js - v[0],
        (hb1 - (iq[3] * v[0] + iq[4] * v[1] + iq[5] * v[2])) * inv_js - v[1],
        (hb2 - (iq[6] * v[0] + iq[7] * v[1] + iq[8] * v[2])) * inv_js - v[2],
    )


@_inline
def couple_torques(cpl: Any) -> Any:
    """Torque of each thruster couple at full thrust, (4 x 3) row-major 12-tuple [N m]."""
    f = THRUSTER_MAX_N
    return (
        cpl[0] * f, cpl[1] * f, cpl[2] * f, cpl[3] * f, cpl[4] * f, cpl[5] * f,
        cpl[6] * f, cpl[7] * f, cpl[8] * f, cpl[9] * f, cpl[10] * f, cpl[11] * f,
    )  # fmt: skip


@_inline
def dump_impulse(w: Any, i: int, ac: Any, fa: float, fb: float) -> tuple[float, float, float]:
    """Body dump impulse [N m s] between two samples (ref.dump_impulses).

    By the two samples each couple's pulses have fired fa and fb seconds.
    """
    o0, o1 = w[R_ON0 * C + i], w[R_ON1 * C + i]
    o2, o3 = w[R_ON2 * C + i], w[R_ON3 * C + i]
    d0 = min(o0, fb) - min(o0, fa)
    d1 = min(o1, fb) - min(o1, fa)
    d2 = min(o2, fb) - min(o2, fa)
    d3 = min(o3, fb) - min(o3, fa)
    return (
        ac[0] * d0 + ac[3] * d1 + ac[6] * d2 + ac[9] * d3,
        ac[1] * d0 + ac[4] * d1 + ac[7] * d2 + ac[10] * d3,
        ac[2] * d0 + ac[5] * d1 + ac[8] * d2 + ac[11] * d3,
    )


LN2_HI = 6.93147180369123816490e-01  # ln 2 = hi + lo (Cody-Waite)
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.0 / math.log(2.0)
P2M = (2.0**-64, 2.0**-32, 2.0**-16, 2.0**-8, 2.0**-4)  # module constants: no pow calls
EXP_C = tuple(1.0 / math.factorial(k) for k in range(14))  # exp r, r^0..r^13
ATAN_C = tuple((-1.0) ** k / (2 * k + 1) for k in range(9))  # atan h / h, h^0..h^16


@_inline
def exp_neg(x: float) -> float:
    """exp(x) for x <= 0 without a library call (which keeps a loop scalar).

    x is clamped at -80 (exp(-80) = 1.8e-35); exp(r) 2^k with |r| <= ln 2 / 2 (Taylor to
    r^13, ~1e-16 relative) and 2^k a product of exact powers of two selected by the bits of
    -k (k >= -116).
    """
    x = max(x, -80.0)
    k = np.floor(x * INV_LN2 + 0.5)
    r = (x - k * LN2_HI) - k * LN2_LO
    c = EXP_C
    e = ((((((((((((c[13] * r + c[12]) * r + c[11]) * r + c[10]) * r + c[9]) * r + c[8]) * r
                 + c[7]) * r + c[6]) * r + c[5]) * r + c[4]) * r + c[3]) * r + c[2]) * r
         + c[1]) * r + c[0]  # fmt: skip
    kk = -k
    bit = kk >= 64.0
    e, kk = (e * P2M[0] if bit else e), (kk - 64.0 if bit else kk)
    bit = kk >= 32.0
    e, kk = (e * P2M[1] if bit else e), (kk - 32.0 if bit else kk)
    bit = kk >= 16.0
    e, kk = (e * P2M[2] if bit else e), (kk - 16.0 if bit else kk)
    bit = kk >= 8.0
    e, kk = (e * P2M[3] if bit else e), (kk - 8.0 if bit else kk)
    bit = kk >= 4.0
    e, kk = (e * P2M[4] if bit else e), (kk - 4.0 if bit else kk)
    bit = kk >= 2.0
    e, kk = (e * 0.25 if bit else e), (kk - 2.0 if bit else kk)
    return e * 0.5 if kk >= 1.0 else e


@_inline
def atan_pos(x: float) -> float:
    """atan(x) for x >= 0 without a library call.

    Four argument halvings, atan x = 2 atan(x / (1 + sqrt(1 + x^2))), to h <= tan(pi / 32), then
    Taylor to h^17.
    """
    h = x / (1.0 + math.sqrt(1.0 + x * x))
    h = h / (1.0 + math.sqrt(1.0 + h * h))
    h = h / (1.0 + math.sqrt(1.0 + h * h))
    h = h / (1.0 + math.sqrt(1.0 + h * h))
    h2 = h * h
    c = ATAN_C
    p = (((((((c[8] * h2 + c[7]) * h2 + c[6]) * h2 + c[5]) * h2 + c[4]) * h2 + c[3]) * h2
          + c[2]) * h2 + c[1]) * h2 + c[0]  # fmt: skip
    return 16.0 * h * p


@_inline
def lit_fraction(d0: float, d1: float) -> float:
    """Sunlit fraction of an interval from the signed shadow distances [m] at its ends."""
    cross = abs(d0) / max(abs(d0 - d1), 1e-9)
    both_lit = d0 > 0 and d1 > 0
    both_dark = d0 <= 0 and d1 <= 0
    v = 1.0 if both_lit else (0.0 if both_dark else (cross if d0 > 0 else 1.0 - cross))
    return min(max(v, 0.0), 1.0)


@_compiled
def _load(st: Any, w: Any, lo: int, m: int) -> None:
    """Copy spacecraft [lo, lo + m) into the work rows.

    The compute loops then touch one array at constant row offsets, so LLVM can prove them
    independent and vectorise.
    """
    t_el, el, quat, omega, h_tot, charge, wheel, modes, u_last = st
    for i in range(m):
        g = lo + i
        w[R_T0 * C + i] = t_el[g]
        w[R_EL0 * C + i], w[R_EL1 * C + i], w[R_EL2 * C + i] = el[g, 0], el[g, 1], el[g, 2]
        w[R_EL3 * C + i], w[R_EL4 * C + i], w[R_EL5 * C + i] = el[g, 3], el[g, 4], el[g, 5]
        w[R_Q0 * C + i], w[R_Q1 * C + i] = quat[g, 0], quat[g, 1]
        w[R_Q2 * C + i], w[R_Q3 * C + i] = quat[g, 2], quat[g, 3]
        w[R_WX * C + i], w[R_WY * C + i], w[R_WZ * C + i] = omega[g, 0], omega[g, 1], omega[g, 2]
        w[R_HX * C + i], w[R_HY * C + i], w[R_HZ * C + i] = h_tot[g, 0], h_tot[g, 1], h_tot[g, 2]
        w[R_CHG * C + i] = charge[g]
        w[R_WH0 * C + i], w[R_WH1 * C + i], w[R_WH2 * C + i] = wheel[g, 0], wheel[g, 1], wheel[g, 2]
        w[R_SCI * C + i] = 1.0 if modes[g] == ref.SCIENCE else 0.0
        w[R_DES * C + i] = 1.0 if modes[g] == ref.DESATURATION else 0.0
        w[R_UL0 * C + i], w[R_UL1 * C + i] = u_last[g, 0], u_last[g, 1]
        w[R_UL2 * C + i] = u_last[g, 2]


@_compiled
def _store(out: Any, info: Any, w: Any, lo: int, m: int, t_end: float) -> None:
    """Write the chunk's results (new state, reward, failure, info) from the work rows."""
    for i in range(m):
        g = lo + i
        out[O_TIME][g] = w[R_T0 * C + i] + t_end
        q, om, h = out[O_QUAT], out[O_OMEGA], out[O_H]
        q[g, 0], q[g, 1], q[g, 2], q[g, 3] = (w[R_Q0 * C + i], w[R_Q1 * C + i], w[R_Q2 * C + i],
                                              w[R_Q3 * C + i])  # fmt: skip
        om[g, 0], om[g, 1], om[g, 2] = w[R_WX * C + i], w[R_WY * C + i], w[R_WZ * C + i]
        h[g, 0], h[g, 1], h[g, 2] = w[R_HX * C + i], w[R_HY * C + i], w[R_HZ * C + i]
        out[O_CHARGE][g] = w[R_CHG * C + i]
        sg, wh = out[O_SIGMA], out[O_WHEEL]
        sg[g, 0], sg[g, 1], sg[g, 2] = (w[R_SIG_END0 * C + i], w[R_SIG_END1 * C + i],
                                        w[R_SIG_END2 * C + i])  # fmt: skip
        wh[g, 0], wh[g, 1], wh[g, 2] = w[R_WT0 * C + i], w[R_WT1 * C + i], w[R_WT2 * C + i]
        out[O_ECLIPSE][g] = 1.0 if w[R_DIST * C + i] < 0 else 0.0
        out[O_REWARD][g] = w[R_REWARD * C + i]
        out[O_FAILURE][g] = int(w[R_FAILURE * C + i])
        ul = out[O_ULAST]
        ul[g, 0], ul[g, 1], ul[g, 2] = w[R_UL0 * C + i], w[R_UL1 * C + i], w[R_UL2 * C + i]
        info[I_POWER][g] = w[R_PSUM * C + i] / t_end
        info[I_SUNLIT][g] = w[R_LIT * C + i] / t_end
        info[I_WHEEL_MAX][g] = w[R_WMAX * C + i]
        info[I_CHARGE_MIN][g] = w[R_CHGMIN * C + i]
        info[I_DUMPED][g] = w[R_DTOT * C + i]
        info[I_PEAK_RATE][g] = math.sqrt(w[R_PEAK2 * C + i])


@_compiled
def sun_orbit(w: Any, m: int, kin: KernelInputs) -> None:
    """Stage 1 (ref.sun_orbit).

    The Sun at the decision start (:mod:`ephemeris`'s formula and coefficients), the orbit's
    per-spacecraft constants, Kepler's equation at the knots, and the orbit at sample 0 (Hill
    quaternion, shadow distance, Hill-frame rate).
    """
    pr, times, alpha, beta, knots = kin.pr, kin.times, kin.alpha, kin.beta, kin.knots
    mu, rad, j2c, dt = pr[P_MU], pr[P_RAD], pr[P_J2], pr[P_DT]
    epoch, panel = pr[P_EPOCH], pr[P_PANEL]
    k0, k1, k2 = knots[0], knots[1], knots[2]
    for i in range(m):
        t0 = w[R_T0 * C + i]
        # Sun at the decision start: ephemeris.sun_position_m's formula and coefficients, with
        # the polynomial trigonometry (sin 2g, cos 2g by doubling), as a unit vector and r_au.
        nd = epoch + t0 / 86400.0 - eph.J2000_JD
        x_l = eph.L0_DEG + eph.L1_DEG * nd
        x_g = eph.G0_DEG + eph.G1_DEG * nd
        mean_lon = math.radians(x_l - 360.0 * np.floor(x_l / 360.0))
        gg = math.radians(x_g - 360.0 * np.floor(x_g / 360.0))
        cg, sg = cos_sin_any(gg)
        s2g, c2g = 2.0 * sg * cg, 2.0 * cg * cg - 1.0
        lam = mean_lon + math.radians(eph.LAM1_DEG) * sg + math.radians(eph.LAM2_DEG) * s2g
        cl, sl = cos_sin_any(lam)
        ce, se = cos_sin_any(math.radians(eph.EPS0_DEG + eph.EPS1_DEG * nd))
        r_au = eph.R0_AU + eph.R1_AU * cg + eph.R2_AU * c2g
        w[R_SX * C + i], w[R_SY * C + i], w[R_SZ * C + i] = cl, ce * sl, se * sl  # unit
        w[R_PMAX * C + i] = panel / (r_au * r_au)
        # Orbit constants (ref._orbit_soa).
        a, e, inc = w[R_EL0 * C + i], w[R_EL1 * C + i], w[R_EL2 * C + i]
        n = math.sqrt(mu / (a * a * a))
        p_m = a * (1 - e * e)
        ci = cos_sin_any(inc)[0]
        rp = rad / p_m
        j2 = j2c * rp * rp * n
        raan_rate = -1.5 * j2 * ci
        argp_rate = 0.75 * j2 * (5 * ci * ci - 1)
        m_rate = n + 0.75 * j2 * math.sqrt(1 - e * e) * (3 * ci * ci - 1)
        w[R_A * C + i], w[R_E * C + i] = a, e
        w[R_RAANR * C + i], w[R_ARGPR * C + i], w[R_MR * C + i] = raan_rate, argp_rate, m_rate
        w[R_OMC * C + i], w[R_OMS * C + i] = cos_sin_any(0.5 * (w[R_EL3 * C + i] + raan_rate * t0))
        w[R_WC * C + i], w[R_WS * C + i] = cos_sin_any(0.5 * (w[R_EL4 * C + i] + argp_rate * t0))
        mc, ms = cos_sin_any(0.5 * (w[R_EL5 * C + i] + m_rate * t0))
        w[R_MC * C + i], w[R_MS * C + i] = mc, ms
        # Half-angle increments per attitude step: the slew window's samples are dt apart, so
        # their angles follow by rotation (the reference evaluates each offset's polynomial).
        w[R_OMD0 * C + i], w[R_OMD1 * C + i] = cos_sin(0.5 * raan_rate * dt, JDBL)
        w[R_WD0 * C + i], w[R_WD1 * C + i] = cos_sin(0.5 * argp_rate * dt, JDBL)
        w[R_MD0 * C + i], w[R_MD1 * C + i] = cos_sin(0.5 * m_rate * dt, MDBL)
        w[R_SQ1ME * C + i], w[R_SQ1PE * C + i] = math.sqrt(1.0 - e), math.sqrt(1.0 + e)
        w[R_CI2 * C + i], w[R_SI2 * C + i] = cos_sin_any(0.5 * inc)
        w[R_SQMUP * C + i] = math.sqrt(mu * p_m)
        # Kepler at the knots: d = E - M and d' (written out per knot: loops this long are
        # not unrolled by LLVM, and an inner loop stops it vectorising this one).
        mm = rotate((mc, ms), cos_sin(0.5 * m_rate * k0, MDBL))
        w[R_K0 * C + i], w[(R_K0 + NK_D) * C + i] = kepler_d(e, m_rate, mm)
        mm = rotate((mc, ms), cos_sin(0.5 * m_rate * k1, MDBL))
        w[(R_K0 + 1) * C + i], w[(R_K0 + NK_D + 1) * C + i] = kepler_d(e, m_rate, mm)
        mm = rotate((mc, ms), cos_sin(0.5 * m_rate * k2, MDBL))
        w[(R_K0 + 2) * C + i], w[(R_K0 + NK_D + 2) * C + i] = kepler_d(e, m_rate, mm)
    wa = (alpha[0, 0], alpha[0, 1], alpha[0, 2])
    wb = (beta[0, 0], beta[0, 1], beta[0, 2])
    t_s = times[0]
    for i in range(m):
        w[R_OMK0 * C + i], w[R_OMK1 * C + i] = w[R_OMC * C + i], w[R_OMS * C + i]
        w[R_WK0 * C + i], w[R_WK1 * C + i] = w[R_WC * C + i], w[R_WS * C + i]
        w[R_MK0 * C + i], w[R_MK1 * C + i] = w[R_MC * C + i], w[R_MS * C + i]
        b, dist, om = orbit_sample(w, i, t_s, wa, wb, rad)
        w[R_H0 * C + i], w[R_H1 * C + i], w[R_H2 * C + i], w[R_H3 * C + i] = b
        w[R_ORX * C + i], w[R_ORY * C + i], w[R_ORZ * C + i] = om
        w[R_DIST * C + i] = dist


@_compiled
def dump_request(w: Any, m: int, kin: KernelInputs) -> None:
    """Stage 2 (ref.dump_request).

    ThrMomentumManagement's request at the decision start and thrForceMapping's on-time per
    thruster couple.
    """
    pr, cpl = kin.pr, kin.cpl
    js, hs_min, d_eff = pr[P_JS], pr[P_HSMIN], pr[P_DEFF]
    cp = (cpl[0], cpl[1], cpl[2], cpl[3], cpl[4], cpl[5], cpl[6], cpl[7], cpl[8], cpl[9],
          cpl[10], cpl[11], cpl[12], cpl[13], cpl[14], cpl[15], cpl[16], cpl[17], cpl[18],
          cpl[19], cpl[20], cpl[21], cpl[22], cpl[23])  # fmt: skip
    inv_thr = 1.0 / THRUSTER_MAX_N
    for i in range(m):
        f = js * ref.RPM_TO_RAD_S
        h0, h1, h2 = w[R_WH0 * C + i] * f, w[R_WH1 * C + i] * f, w[R_WH2 * C + i] * f
        hm = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
        ex = hm - hs_min if (w[R_DES * C + i] > 0.5 and hm > hs_min) else 0.0
        w[R_DTOT * C + i] = d_eff * ex
        inv_hs = -1.0 / (hm if hm > 0 else 1.0)
        # On-time per thruster couple (ref.dump_on_times_s).
        s_r = d_eff * ex * inv_hs
        r0, r1, r2 = h0 * s_r, h1 * s_r, h2 * s_r
        f0 = cp[12] * r0 + cp[13] * r1 + cp[14] * r2
        f1 = cp[15] * r0 + cp[16] * r1 + cp[17] * r2
        f2 = cp[18] * r0 + cp[19] * r1 + cp[20] * r2
        f3 = cp[21] * r0 + cp[22] * r1 + cp[23] * r2
        f_min = min(min(f0, f1), min(f2, f3))
        w[R_ON0 * C + i], w[R_ON1 * C + i] = (f0 - f_min) * inv_thr, (f1 - f_min) * inv_thr
        w[R_ON2 * C + i], w[R_ON3 * C + i] = (f2 - f_min) * inv_thr, (f3 - f_min) * inv_thr


# Rows the slew's compaction moves with their spacecraft: all but those no stage reads from
# the slew on (the elements, the initial wheel speeds) or writes before reading (the tail's
# settling rows, DCM and wheel rows, scratch and outcome rows); fewer rows, cheaper swaps.
_UNMOVED = {R_EL0, R_EL1, R_EL2, R_EL3, R_EL4, R_EL5, R_WH0, R_WH1, R_WH2,
            *range(R_AX, R_RS3 + 1), *range(R_C0, R_C8 + 1), *range(R_WT0, R_X7 + 1)}  # fmt: skip
MOVED_ROWS = np.array([r for r in range(N_ROWS) if r not in _UNMOVED], dtype=np.int64)


@_compiled
def _swap_columns(w: Any, perm: Any, i: int, j: int) -> None:
    """Exchange work columns i and j (the MOVED_ROWS) and their entries of ``perm``."""
    for r in MOVED_ROWS:
        a = w[r * C + i]
        w[r * C + i] = w[r * C + j]
        w[r * C + j] = a
    p = perm[i]
    perm[i] = perm[j]
    perm[j] = p


@_compiled
def _compact(w: Any, perm: Any, m_act: int) -> int:
    """Partition columns [0, m_act) so the active ones (row R_ACT) come first.

    Returns their number. Each swap moves a settled spacecraft behind the active ones.
    """
    lo, hi = 0, m_act - 1
    while True:
        while lo <= hi and w[R_ACT * C + lo] > 0.5:
            lo += 1
        while hi > lo and w[R_ACT * C + hi] <= 0.5:
            hi -= 1
        if lo >= hi:
            return lo
        _swap_columns(w, perm, lo, hi)
        lo += 1
        hi -= 1


@_compiled
def _restore(w: Any, perm: Any, m: int) -> None:
    """Undo the compaction.

    Spacecraft perm[i] back into column perm[i], row by row through a buffer (contiguous rows:
    ~7x faster than restoring by swaps of strided columns).
    """
    moved = False
    for i in range(m):
        moved = moved or perm[i] != i
    if not moved:
        return
    tmp = np.empty(C)
    for r in MOVED_ROWS:
        base = r * C
        for i in range(m):
            tmp[perm[i]] = w[base + i]
        for i in range(m):
            w[base + i] = tmp[i]
    for i in range(m):
        perm[i] = i


@_compiled
def slew(w: Any, m: int, kin: KernelInputs) -> None:
    """Stage 3 (ref.slew).

    The carry's accumulators reset, then one attitude step per FSW period (ref._slew_substep),
    each spacecraft held by selects once settled. After each step the settled ones are swapped
    behind the active ones (:func:`_compact`), the next step runs over the active ones only, the
    loop ends when none is left and the columns' order is restored (:func:`_restore`): same
    numbers per spacecraft, the work of the active ones.
    """
    pr, ii, p_b, perp, tq = kin.pr, kin.ii, kin.p_b, kin.perp, kin.tq
    cpl, fired = kin.cpl, kin.fired
    times, alpha, beta, n_ode = kin.times, kin.alpha, kin.beta, kin.n_ode
    rad, dt, load, cap = pr[P_RAD], pr[P_DT], pr[P_LOAD], pr[P_CAP]
    ac = couple_torques(cpl)
    inv_js = 1.0 / pr[P_JS]
    umax, kg, pg = pr[P_UMAX], pr[P_K], pr[P_P]
    tsig2, trate2 = pr[P_TSIG] * pr[P_TSIG], pr[P_TRATE] * pr[P_TRATE]
    iq = (ii[0], ii[1], ii[2], ii[3], ii[4], ii[5], ii[6], ii[7], ii[8])
    pb = (p_b[0], p_b[1], p_b[2])
    pp = (perp[0], perp[1], perp[2])
    tb = (tq[0], tq[1], tq[2])
    t_end = times[n_ode]
    for i in range(m):
        w[R_CHGMIN * C + i] = w[R_CHG * C + i]
        w[R_WMAX * C + i] = 0.0
        w[R_PEAK2 * C + i] = 0.0
        w[R_PSUM * C + i] = 0.0
        w[R_LIT * C + i] = 0.0
        w[R_ACT * C + i] = 1.0
        w[R_TSET * C + i] = t_end
        w[R_SO0 * C + i], w[R_SO1 * C + i], w[R_SO2 * C + i] = 0.0, 0.0, 0.0
        c = qdcm((w[R_Q0 * C + i], w[R_Q1 * C + i], w[R_Q2 * C + i], w[R_Q3 * C + i]))
        sx, sy, sz = w[R_SX * C + i], w[R_SY * C + i], w[R_SZ * C + i]
        sb0 = c[0] * sx + c[1] * sy + c[2] * sz
        sb1 = c[3] * sx + c[4] * sy + c[5] * sz
        sb2 = c[6] * sx + c[7] * sy + c[8] * sz
        w[R_COSP * C + i] = max(pb[0] * sb0 + pb[1] * sb1 + pb[2] * sb2, 0.0)
        # the last couple's on-time bounds the dump (scratch row R_ROLL until the tail)
        o0, o1 = w[R_ON0 * C + i], w[R_ON1 * C + i]
        o2, o3 = w[R_ON2 * C + i], w[R_ON3 * C + i]
        w[R_ROLL * C + i] = max(max(o0, o1), max(o2, o3))
    # Compaction: the still-active spacecraft are kept in the chunk's first m_act columns
    # (whole work columns swapped, perm[i] = the column spacecraft i came from), so each step
    # runs over a dense range of active ones only; the order is restored after the loop.
    perm = np.arange(C)
    m_act = m
    for k in range(n_ode):
        t_a, t_b = times[k], times[k + 1]
        fa, fb = fired[k], fired[k + 1]
        first = k == 0
        wa = (alpha[k + 1, 0], alpha[k + 1, 1], alpha[k + 1, 2])
        wb = (beta[k + 1, 0], beta[k + 1, 1], beta[k + 1, 2])
        for i in range(m_act):
            sci = w[R_SCI * C + i] > 0.5
            was = w[R_ACT * C + i] > 0.5
            quat_k = (w[R_Q0 * C + i], w[R_Q1 * C + i], w[R_Q2 * C + i], w[R_Q3 * C + i])
            hill = (w[R_H0 * C + i], w[R_H1 * C + i], w[R_H2 * C + i], w[R_H3 * C + i])
            wv = (w[R_WX * C + i], w[R_WY * C + i], w[R_WZ * C + i])
            hn = (w[R_HX * C + i], w[R_HY * C + i], w[R_HZ * C + i])
            sn = (w[R_SX * C + i], w[R_SY * C + i], w[R_SZ * C + i])
            om_k = rotate(
                (w[R_OMK0 * C + i], w[R_OMK1 * C + i]), (w[R_OMD0 * C + i], w[R_OMD1 * C + i])
            )
            wp_k = rotate(
                (w[R_WK0 * C + i], w[R_WK1 * C + i]), (w[R_WD0 * C + i], w[R_WD1 * C + i])
            )
            mm_k = rotate(
                (w[R_MK0 * C + i], w[R_MK1 * C + i]), (w[R_MD0 * C + i], w[R_MD1 * C + i])
            )
            w[R_OMK0 * C + i], w[R_OMK1 * C + i] = om_k
            w[R_WK0 * C + i], w[R_WK1 * C + i] = wp_k
            w[R_MK0 * C + i], w[R_MK1 * C + i] = mm_k
            b1, dist1, om1 = orbit_at(w, i, om_k, wp_k, mm_k, wa, wb, rad)
            lit_k = lit_fraction(w[R_DIST * C + i], dist1)
            ip = dump_impulse(w, i, ac, fa, fb)
            c = qdcm((quat_k[0], quat_k[1], quat_k[2], quat_k[3]))
            sg_n = q_to_mrp(qmul(quat_k, (hill[0], -hill[1], -hill[2], -hill[3])))
            sb = (
                c[0] * sn[0] + c[1] * sn[1] + c[2] * sn[2],
                c[3] * sn[0] + c[4] * sn[1] + c[5] * sn[2],
                c[6] * sn[0] + c[7] * sn[1] + c[8] * sn[2],
            )
            sg_s = sun_error(pb, pp, sb[0], sb[1], sb[2])
            orx, ory, orz = w[R_ORX * C + i], w[R_ORY * C + i], w[R_ORZ * C + i]
            wr0 = c[0] * orx + c[1] * ory + c[2] * orz
            wr1 = c[3] * orx + c[4] * ory + c[5] * orz
            wr2 = c[6] * orx + c[7] * ory + c[8] * orz
            e0 = sg_n[0] if sci else sg_s[0]
            e1 = sg_n[1] if sci else sg_s[1]
            e2 = sg_n[2] if sci else sg_s[2]
            # Settled: error, rate error and dump (ref._slew_substep).
            q0 = wv[0] - (wr0 if sci else 0.0)
            q1 = wv[1] - (wr1 if sci else 0.0)
            q2 = wv[2] - (wr2 if sci else 0.0)
            # non-short-circuit & (an `and` is a branch that stops vectorisation)
            settled = (
                (e0 * e0 + e1 * e1 + e2 * e2 < tsig2)
                & (q0 * q0 + q1 * q1 + q2 * q2 < trate2)
                & (fa >= w[R_ROLL * C + i])
            )
            act = was & (not settled)
            hb0 = c[0] * hn[0] + c[1] * hn[1] + c[2] * hn[2]
            hb1 = c[3] * hn[0] + c[4] * hn[1] + c[5] * hn[2]
            hb2 = c[6] * hn[0] + c[7] * hn[1] + c[8] * hn[2]
            x0 = wv[1] * hb2 - wv[2] * hb1
            x1 = wv[2] * hb0 - wv[0] * hb2
            x2 = wv[0] * hb1 - wv[1] * hb0
            # Guidance rates: locationPointing's differenced error plus the boresight rate,
            # or the Hill frame's rate.
            bs = binv_mrp(sg_s, (4.0 * (sg_s[0] - w[R_SO0 * C + i]) / dt,
                                 4.0 * (sg_s[1] - w[R_SO1 * C + i]) / dt,
                                 4.0 * (sg_s[2] - w[R_SO2 * C + i]) / dt))  # fmt: skip
            bore = wv[0] * sb[0] + wv[1] * sb[1] + wv[2] * sb[2]
            br0 = wv[0] - wr0 if sci else bs[0] + bore * sb[0]
            br1 = wv[1] - wr1 if sci else bs[1] + bore * sb[1]
            br2 = wv[2] - wr2 if sci else bs[2] + bore * sb[2]
            rn0, rn1, rn2 = wv[0] - br0, wv[1] - br1, wv[2] - br2
            # mrpFeedback: u = -K sigma - P omega_BR + omega_RN x H - I (omega x omega_RN),
            # held over the period (the previous command in the first one).
            y0 = rn1 * hb2 - rn2 * hb1
            y1 = rn2 * hb0 - rn0 * hb2
            y2 = rn0 * hb1 - rn1 * hb0
            z0 = wv[1] * rn2 - wv[2] * rn1
            z1 = wv[2] * rn0 - wv[0] * rn2
            z2 = wv[0] * rn1 - wv[1] * rn0
            u0 = -kg * e0 - pg * br0 + y0 - (iq[0] * z0 + iq[1] * z1 + iq[2] * z2)
            u1 = -kg * e1 - pg * br1 + y1 - (iq[3] * z0 + iq[4] * z1 + iq[5] * z2)
            u2 = -kg * e2 - pg * br2 + y2 - (iq[6] * z0 + iq[7] * z1 + iq[8] * z2)
            # every row loaded unconditionally: a load under a condition is control flow that
            # LLVM cannot turn into a select, which stops vectorisation of the loop
            ul0, ul1, ul2 = w[R_UL0 * C + i], w[R_UL1 * C + i], w[R_UL2 * C + i]
            u0 = ul0 if first else min(max(u0, -umax), umax)
            u1 = ul1 if first else min(max(u1, -umax), umax)
            u2 = ul2 if first else min(max(u2, -umax), umax)
            db0 = tb[0] * dt + ip[0]
            db1 = tb[1] * dt + ip[1]
            db2 = tb[2] * dt + ip[2]
            iw0 = iq[0] * wv[0] + iq[1] * wv[1] + iq[2] * wv[2]
            iw1 = iq[3] * wv[0] + iq[4] * wv[1] + iq[5] * wv[2]
            iw2 = iq[6] * wv[0] + iq[7] * wv[1] + iq[8] * wv[2]
            rh0 = iw0 - 0.5 * dt * x0 + u0 * dt + db0
            rh1 = iw1 - 0.5 * dt * x1 + u1 * dt + db1
            rh2 = iw2 - 0.5 * dt * x2 + u2 * dt + db2
            gh = 0.5 * dt
            m0, m1, m2 = iq[0], iq[1] + gh * hb2, iq[2] - gh * hb1
            m3, m4, m5 = iq[3] - gh * hb2, iq[4], iq[5] + gh * hb0
            m6, m7, m8 = iq[6] + gh * hb1, iq[7] - gh * hb0, iq[8]
            # Adjugate columns a0 = r1 x r2, a1 = r2 x r0, a2 = r0 x r1.
            a00, a01, a02 = m4 * m8 - m5 * m7, m5 * m6 - m3 * m8, m3 * m7 - m4 * m6
            a10, a11, a12 = m7 * m2 - m8 * m1, m8 * m0 - m6 * m2, m6 * m1 - m7 * m0
            a20, a21, a22 = m1 * m5 - m2 * m4, m2 * m3 - m0 * m5, m0 * m4 - m1 * m3
            inv_det = 1.0 / (m0 * a00 + m1 * a01 + m2 * a02)
            v0 = (a00 * rh0 + a10 * rh1 + a20 * rh2) * inv_det
            v1 = (a01 * rh0 + a11 * rh1 + a21 * rh2) * inv_det
            v2 = (a02 * rh0 + a12 * rh1 + a22 * rh2) * inv_det
            hx = hn[0] + c[0] * db0 + c[3] * db1 + c[6] * db2
            hy = hn[1] + c[1] * db0 + c[4] * db1 + c[7] * db2
            hz = hn[2] + c[2] * db0 + c[5] * db1 + c[8] * db2
            wn2 = v0 * v0 + v1 * v1 + v2 * v2
            ch, sc = cos_sinc(wn2 * (0.25 * dt * dt), 2)
            sc = sc * (0.5 * dt)
            bq0, bq1, bq2, bq3 = quat_k
            n0 = ch * bq0 + sc * (-bq1 * v0 - bq2 * v1 - bq3 * v2)
            n1 = ch * bq1 + sc * (bq0 * v0 - bq3 * v1 + bq2 * v2)
            n2 = ch * bq2 + sc * (bq3 * v0 + bq0 * v1 - bq1 * v2)
            n3 = ch * bq3 + sc * (-bq2 * v0 + bq1 * v1 + bq0 * v2)
            inv_n = 1.0 / math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
            n0, n1, n2, n3 = n0 * inv_n, n1 * inv_n, n2 * inv_n, n3 * inv_n
            c = qdcm((n0, n1, n2, n3))
            om_w = wheel_rates(c, (hx, hy, hz), iq, (v0, v1, v2), inv_js)
            sp0, sp1, sp2 = abs(om_w[0]), abs(om_w[1]), abs(om_w[2])
            wmax = max(w[R_WMAX * C + i], max(sp0, max(sp1, sp2)))
            w[R_WMAX * C + i] = wmax if act else w[R_WMAX * C + i]
            pk = max(w[R_PEAK2 * C + i], wn2)
            w[R_PEAK2 * C + i] = pk if act else w[R_PEAK2 * C + i]
            power_step(w, i, c, sn, pb, lit_k, t_b - t_a, load, cap, act)
            t_set = w[R_TSET * C + i]
            w[R_TSET * C + i] = t_a if (was & settled) else t_set
            w[R_ACT * C + i] = 1.0 if act else 0.0
            w[R_Q0 * C + i] = n0 if act else bq0
            w[R_Q1 * C + i] = n1 if act else bq1
            w[R_Q2 * C + i] = n2 if act else bq2
            w[R_Q3 * C + i] = n3 if act else bq3
            w[R_WX * C + i] = v0 if act else wv[0]
            w[R_WY * C + i] = v1 if act else wv[1]
            w[R_WZ * C + i] = v2 if act else wv[2]
            w[R_HX * C + i] = hx if act else hn[0]
            w[R_HY * C + i] = hy if act else hn[1]
            w[R_HZ * C + i] = hz if act else hn[2]
            w[R_H0 * C + i] = b1[0] if act else hill[0]
            w[R_H1 * C + i] = b1[1] if act else hill[1]
            w[R_H2 * C + i] = b1[2] if act else hill[2]
            w[R_H3 * C + i] = b1[3] if act else hill[3]
            w[R_ORX * C + i] = om1[0] if act else orx
            w[R_ORY * C + i] = om1[1] if act else ory
            w[R_ORZ * C + i] = om1[2] if act else orz
            w[R_DIST * C + i] = dist1 if act else w[R_DIST * C + i]
            w[R_UL0 * C + i] = u0 if act else ul0
            w[R_UL1 * C + i] = u1 if act else ul1
            w[R_UL2 * C + i] = u2 if act else ul2
            w[R_SO0 * C + i] = sg_s[0] if act else w[R_SO0 * C + i]
            w[R_SO1 * C + i] = sg_s[1] if act else w[R_SO1 * C + i]
            w[R_SO2 * C + i] = sg_s[2] if act else w[R_SO2 * C + i]
        # in a function of its own: a count in the step loop is a reduction with a branch,
        # which stopped LLVM vectorising the loop
        m_act = _compact(w, perm, m_act)
        if m_act == 0:
            break
    _restore(w, perm, m)


@_compiled
def settled_tail(w: Any, m: int, kin: KernelInputs) -> None:
    """Stage 4 (ref.settled_tail).

    The error left at the settling time, its axis, decay rate and sun-pointing roll, then the
    tail samples (ref._tail_sample), held before t_settle.
    """
    pr, ii, p_b, perp, tq = kin.pr, kin.ii, kin.p_b, kin.perp, kin.tq
    times, alpha, beta, n_ode = kin.times, kin.alpha, kin.beta, kin.n_ode
    rad, load, cap = pr[P_RAD], pr[P_LOAD], pr[P_CAP]
    inv_js = 1.0 / pr[P_JS]
    kg, pg, decay_s, roll_rate = pr[P_K], pr[P_P], pr[P_DECAYS], pr[P_ROLL]
    iq = (ii[0], ii[1], ii[2], ii[3], ii[4], ii[5], ii[6], ii[7], ii[8])
    pb = (p_b[0], p_b[1], p_b[2])
    pp = (perp[0], perp[1], perp[2])
    tb = (tq[0], tq[1], tq[2])
    stride = n_ode // ref.TAIL_SAMPLES
    k2r = 1.0 / ref.RPM_TO_RAD_S
    # The error left at the settling time, its axis and decay rate (atan and, in the sample
    # loop, exp as polynomials: math.atan and math.exp are library calls, which kept the
    # loops scalar).
    for i in range(m):
        sci = w[R_SCI * C + i] > 0.5
        q0, q1, q2, q3 = w[R_Q0 * C + i], w[R_Q1 * C + i], w[R_Q2 * C + i], w[R_Q3 * C + i]
        quat_k = (q0, q1, q2, q3)
        hill = (w[R_H0 * C + i], w[R_H1 * C + i], w[R_H2 * C + i], w[R_H3 * C + i])
        c = qdcm((quat_k[0], quat_k[1], quat_k[2], quat_k[3]))
        sg_n = q_to_mrp(qmul(quat_k, (hill[0], -hill[1], -hill[2], -hill[3])))
        sn = (w[R_SX * C + i], w[R_SY * C + i], w[R_SZ * C + i])
        sb0 = c[0] * sn[0] + c[1] * sn[1] + c[2] * sn[2]
        sb1 = c[3] * sn[0] + c[4] * sn[1] + c[5] * sn[2]
        sb2 = c[6] * sn[0] + c[7] * sn[1] + c[8] * sn[2]
        sg_s = sun_error(pb, pp, sb0, sb1, sb2)
        s0 = sg_n[0] if sci else sg_s[0]
        s1 = sg_n[1] if sci else sg_s[1]
        s2 = sg_n[2] if sci else sg_s[2]
        # [RN] = [BR]^T [BN] for the sun-pointing reference reached.
        ss = sg_s[0] * sg_s[0] + sg_s[1] * sg_s[1] + sg_s[2] * sg_s[2]
        fq = 1.0 / (1.0 + ss)
        br = ((1.0 - ss) * fq, -2.0 * sg_s[0] * fq, -2.0 * sg_s[1] * fq, -2.0 * sg_s[2] * fq)
        rs = qmul(br, quat_k)
        w[R_RS0 * C + i], w[R_RS1 * C + i], w[R_RS2 * C + i], w[R_RS3 * C + i] = rs
        an = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        ok = an > 1e-15
        inv_ax = 1.0 / (an if ok else 1.0)
        ax0 = s0 * inv_ax if ok else pb[0]
        ax1 = s1 * inv_ax if ok else pb[1]
        ax2 = s2 * inv_ax if ok else pb[2]
        i_e = (
            ax0 * (iq[0] * ax0 + iq[1] * ax1 + iq[2] * ax2)
            + ax1 * (iq[3] * ax0 + iq[4] * ax1 + iq[5] * ax2)
            + ax2 * (iq[6] * ax0 + iq[7] * ax1 + iq[8] * ax2)
        )
        bb, kk = pg / i_e, kg / (4.0 * i_e)
        decay = decay_s * 0.5 * (bb - math.sqrt(max(bb * bb - 4 * kk, 0.0)))
        theta_w = 4.0 * atan_pos(an)
        w[R_DECAY * C + i] = decay
        w[R_ROLL * C + i] = 0.0 if sci else roll_rate
        w[R_AX * C + i], w[R_AY * C + i], w[R_AZ * C + i] = ax0, ax1, ax2
        w[R_X0 * C + i] = theta_w  # (the sample loop below decays it)
        w[R_WMAX * C + i] = w[R_WMAX * C + i] / ref.RPM_TO_RAD_S
        # Wheel speeds at the settling time; the attitude DCM of the previous sample.
        wv = (w[R_WX * C + i], w[R_WY * C + i], w[R_WZ * C + i])
        om_w = wheel_rates(c, (w[R_HX * C + i], w[R_HY * C + i], w[R_HZ * C + i]), iq, wv,
                           inv_js)  # fmt: skip
        w[R_WT0 * C + i], w[R_WT1 * C + i] = om_w[0] * k2r, om_w[1] * k2r
        w[R_WT2 * C + i] = om_w[2] * k2r
        w[R_C0 * C + i], w[R_C1 * C + i], w[R_C2 * C + i] = c[0], c[1], c[2]
        w[R_C3 * C + i], w[R_C4 * C + i], w[R_C5 * C + i] = c[3], c[4], c[5]
        w[R_C6 * C + i], w[R_C7 * C + i], w[R_C8 * C + i] = c[6], c[7], c[8]
    for j in range(ref.TAIL_SAMPLES):
        kb = (j + 1) * stride
        t_a, t_b = times[kb - stride], times[kb]
        wa = (alpha[kb, 0], alpha[kb, 1], alpha[kb, 2])
        wb = (beta[kb, 0], beta[kb, 1], beta[kb, 2])
        for i in range(m):
            sci = w[R_SCI * C + i] > 0.5
            t_s = w[R_TSET * C + i]
            act = t_b > t_s
            dt_k = max(t_b - max(t_a, t_s), 0.0)
            tau = max(t_b - t_s, 0.0)
            b1, dist1, om1 = orbit_sample(w, i, t_b, wa, wb, rad)
            lit_k = lit_fraction(w[R_DIST * C + i], dist1)
            decay = w[R_DECAY * C + i]
            theta = w[R_X0 * C + i] * exp_neg(-decay * tau)
            roll = w[R_ROLL * C + i]
            cth, sth = cos_sin(0.5 * theta, 2)
            ax = (w[R_AX * C + i], w[R_AY * C + i], w[R_AZ * C + i])
            e_t = (cth, sth * ax[0], sth * ax[1], sth * ax[2])
            cph, sph = cos_sin(0.5 * roll * tau, 2)
            bs = qmul((cph, sph * pb[0], sph * pb[1], sph * pb[2]),
                      (w[R_RS0 * C + i], w[R_RS1 * C + i], w[R_RS2 * C + i],
                       w[R_RS3 * C + i]))  # fmt: skip
            b_rn = (
                b1[0] if sci else bs[0],
                b1[1] if sci else bs[1],
                b1[2] if sci else bs[2],
                b1[3] if sci else bs[3],
            )
            qt = qmul(e_t, b_rn)
            c = qdcm((qt[0], qt[1], qt[2], qt[3]))
            wr0 = c[0] * om1[0] + c[1] * om1[1] + c[2] * om1[2]
            wr1 = c[3] * om1[0] + c[4] * om1[1] + c[5] * om1[2]
            wr2 = c[6] * om1[0] + c[7] * om1[1] + c[8] * om1[2]
            rate = -(decay * theta)
            v0 = rate * ax[0] + (wr0 if sci else roll * pb[0])
            v1 = rate * ax[1] + (wr1 if sci else roll * pb[1])
            v2 = rate * ax[2] + (wr2 if sci else roll * pb[2])
            cp = (w[R_C0 * C + i], w[R_C1 * C + i], w[R_C2 * C + i], w[R_C3 * C + i],
                  w[R_C4 * C + i], w[R_C5 * C + i], w[R_C6 * C + i], w[R_C7 * C + i],
                  w[R_C8 * C + i])  # fmt: skip
            tp0 = cp[0] * tb[0] + cp[3] * tb[1] + cp[6] * tb[2]
            tp1 = cp[1] * tb[0] + cp[4] * tb[1] + cp[7] * tb[2]
            tp2 = cp[2] * tb[0] + cp[5] * tb[1] + cp[8] * tb[2]
            tn0 = c[0] * tb[0] + c[3] * tb[1] + c[6] * tb[2]
            tn1 = c[1] * tb[0] + c[4] * tb[1] + c[7] * tb[2]
            tn2 = c[2] * tb[0] + c[5] * tb[1] + c[8] * tb[2]
            hx = w[R_HX * C + i] + 0.5 * (tn0 + tp0) * dt_k
            hy = w[R_HY * C + i] + 0.5 * (tn1 + tp1) * dt_k
            hz = w[R_HZ * C + i] + 0.5 * (tn2 + tp2) * dt_k
            om_w = wheel_rates(c, (hx, hy, hz), iq, (v0, v1, v2), inv_js)
            wt0, wt1, wt2 = om_w[0] * k2r, om_w[1] * k2r, om_w[2] * k2r
            wmax = max(w[R_WMAX * C + i], max(abs(wt0), max(abs(wt1), abs(wt2))))
            w[R_WMAX * C + i] = wmax if act else w[R_WMAX * C + i]
            sn = (w[R_SX * C + i], w[R_SY * C + i], w[R_SZ * C + i])
            power_step(w, i, c, sn, pb, lit_k, dt_k, load, cap, act)
            w[R_C0 * C + i] = c[0] if act else cp[0]
            w[R_C1 * C + i] = c[1] if act else cp[1]
            w[R_C2 * C + i] = c[2] if act else cp[2]
            w[R_C3 * C + i] = c[3] if act else cp[3]
            w[R_C4 * C + i] = c[4] if act else cp[4]
            w[R_C5 * C + i] = c[5] if act else cp[5]
            w[R_C6 * C + i] = c[6] if act else cp[6]
            w[R_C7 * C + i] = c[7] if act else cp[7]
            w[R_C8 * C + i] = c[8] if act else cp[8]
            w[R_HX * C + i] = hx if act else w[R_HX * C + i]
            w[R_HY * C + i] = hy if act else w[R_HY * C + i]
            w[R_HZ * C + i] = hz if act else w[R_HZ * C + i]
            w[R_Q0 * C + i] = qt[0] if act else w[R_Q0 * C + i]
            w[R_Q1 * C + i] = qt[1] if act else w[R_Q1 * C + i]
            w[R_Q2 * C + i] = qt[2] if act else w[R_Q2 * C + i]
            w[R_Q3 * C + i] = qt[3] if act else w[R_Q3 * C + i]
            w[R_WX * C + i] = v0 if act else w[R_WX * C + i]
            w[R_WY * C + i] = v1 if act else w[R_WY * C + i]
            w[R_WZ * C + i] = v2 if act else w[R_WZ * C + i]
            w[R_DIST * C + i] = dist1 if act else w[R_DIST * C + i]
            w[R_WT0 * C + i] = wt0 if act else w[R_WT0 * C + i]
            w[R_WT1 * C + i] = wt1 if act else w[R_WT1 * C + i]
            w[R_WT2 * C + i] = wt2 if act else w[R_WT2 * C + i]
        # the Hill frame at the decision end, for the outcome (held ones keep t_settle's)
    wa = (alpha[n_ode, 0], alpha[n_ode, 1], alpha[n_ode, 2])
    wb = (beta[n_ode, 0], beta[n_ode, 1], beta[n_ode, 2])
    for i in range(m):
        b1, dist1, om1 = orbit_sample(w, i, times[n_ode], wa, wb, rad)
        w[R_H0 * C + i], w[R_H1 * C + i], w[R_H2 * C + i], w[R_H3 * C + i] = b1
        w[R_DIST * C + i] = dist1


@_compiled
def outcome(w: Any, m: int, kin: KernelInputs) -> None:
    """Stage 5 (ref.outcome).

    Nadir error at the decision end, reward (Eq. 18) and failure code (battery first, as in
    Basilisk), into rows R_SIG_END0..2, R_REWARD, R_FAILURE.
    """
    pr = kin.pr
    w_lim, n_dec = pr[P_WLIM], pr[P_NDEC]
    for i in range(m):
        sci = w[R_SCI * C + i] > 0.5
        qe = (w[R_Q0 * C + i], w[R_Q1 * C + i], w[R_Q2 * C + i], w[R_Q3 * C + i])
        hill = (w[R_H0 * C + i], w[R_H1 * C + i], w[R_H2 * C + i], w[R_H3 * C + i])
        se = q_to_mrp(qmul(qe, (hill[0], -hill[1], -hill[2], -hill[3])))
        over = w[R_WMAX * C + i] > w_lim
        fail = 1.0 if w[R_CHGMIN * C + i] <= 0.0 else (2.0 if over else 0.0)
        r_sci = 1.0 / (1.0 + se[0] * se[0] + se[1] * se[1] + se[2] * se[2]) / n_dec
        w[R_SIG_END0 * C + i], w[R_SIG_END1 * C + i], w[R_SIG_END2 * C + i] = se
        w[R_REWARD * C + i] = -1.0 if fail > 0 else (r_sci if sci else 0.0)
        w[R_FAILURE * C + i] = fail


@_compiled
def kernel(
    st: Any, out: Any, info: Any, w: Any, pr: Any, ii: Any, p_b: Any, perp: Any, tq: Any,
    times: Any, alpha: Any, beta: Any, knots: Any, cpl: Any, fired: Any, n_ode: int,
) -> None:  # fmt: skip
    """One decision for every spacecraft, chunk by chunk: the stages of ref.step in order.

    ``w``: the work array (:func:`_work`, zeroed here). The arguments after it are
    :class:`KernelInputs`' fields, passed flat: numba types a flat array argument in its C fast
    path, a named tuple in Python (~10 us a call, a fifth of a decision at N = 1); the tuple is
    built here, once per call.
    """
    kin = KernelInputs(pr, ii, p_b, perp, tq, times, alpha, beta, knots, cpl, fired, n_ode)
    n_all = st[0].shape[0]
    w[:] = 0.0
    t_end = times[times.shape[0] - 1]
    for lo in range(0, n_all, C):
        m = min(C, n_all - lo)
        _load(st, w, lo, m)
        sun_orbit(w, m, kin)
        dump_request(w, m, kin)
        slew(w, m, kin)
        settled_tail(w, m, kin)
        outcome(w, m, kin)
        _store(out, info, w, lo, m, t_end)


def check_supported(params: LEOParams) -> None:
    """Raise ValueError (naming the field) if ``params`` are outside the compiled limits."""
    if params.decision_dt_s > MAX_DECISION_S:
        raise ValueError(
            f"decision_dt_s={params.decision_dt_s}: the compiled surrogate kernel supports up to "
            f"{MAX_DECISION_S} s (use the 'jax' or 'numpy' surrogate)"
        )
    if ref.KEPLER_KNOTS != NK:
        raise ValueError(f"KEPLER_KNOTS={ref.KEPLER_KNOTS}: the kernel is compiled for {NK}")
    if ref.TAIL_SAMPLES > 8:
        raise ValueError(f"TAIL_SAMPLES={ref.TAIL_SAMPLES}: the kernel holds at most 8")


@functools.lru_cache(maxsize=32)
def _constants(params: LEOParams, consts: ref.SurrogateConstants) -> KernelInputs:
    """The kernel's parameter vector and small arrays for one (params, constants) pair."""
    times = ref.sample_times_s(params)
    n_ode = len(times) - 1
    ref.tail_indices(params)  # checks the tail samples fall on the grid
    check_supported(params)
    knots = np.linspace(float(times.min()), float(times.max()), ref.KEPLER_KNOTS)
    alpha, beta = ref._hermite_weights(times, knots)
    pr = np.zeros(N_P)
    pr[P_DT] = params.fsw_dt_s
    pr[P_EPOCH] = eph.julian_date(datetime.fromisoformat(params.epoch_utc))
    pr[P_CAP] = params.battery_capacity_wh
    pr[P_UMAX] = consts.torque_scale * ref.WHEEL_TORQUE_MAX_NM
    pr[P_K], pr[P_P] = params.mrp_k_nm, params.mrp_p_nms
    pr[P_LOAD] = params.load_w
    pr[P_HSMIN] = params.hs_min_nms
    pr[P_DEFF], pr[P_DECAYS] = consts.dump_efficiency, consts.decay_scale
    pr[P_MU] = params.mu_earth_m3_s2
    pr[P_RAD] = params.earth_radius_km * 1e3
    pr[P_J2] = params.earth_j2
    # Panel power at 1 AU; the kernel divides by r_au^2 (r_sun / 1 AU from the ephemeris).
    pr[P_PANEL] = params.panel_efficiency * params.panel_area_m2 * ref.SOLAR_FLUX_1AU_W_M2
    pr[P_WLIM] = params.wheel_speed_limit_rpm
    pr[P_NDEC] = params.n_decisions
    pr[P_JS] = ref.wheel_inertia_kg_m2(params)
    p_raw = np.array(params.panel_normal_b, dtype=float)
    pr[P_ROLL] = float(np.dot(params.disturbance_torque_nm, p_raw / np.linalg.norm(p_raw)))
    pr[P_ROLL] /= params.mrp_p_nms
    pr[P_TSIG], pr[P_TRATE] = ref.SETTLE_SIGMA, ref.SETTLE_RATE_RAD_S
    perp = np.cross(p_raw, [0.3, 0.5, 0.81])
    a_cpl, g_cpl = ref.dump_couples()
    return KernelInputs(
        pr=pr,
        ii=np.ascontiguousarray(np.asarray(params.inertia_kg_m2, dtype=float).ravel()),
        p_b=p_raw / np.linalg.norm(p_raw),
        perp=perp / np.linalg.norm(perp),
        tq=np.array(params.disturbance_torque_nm, dtype=float),
        times=times,
        alpha=np.ascontiguousarray(alpha),
        beta=np.ascontiguousarray(beta),
        knots=knots,
        cpl=np.concatenate([a_cpl.ravel(), g_cpl.ravel()]),
        fired=ref.dump_pulse_counts(times, params) * params.fsw_dt_s,
        n_ode=int(n_ode),
    )


_f8 = functools.partial(np.ascontiguousarray, dtype=np.float64)


def state_arrays(state: ref.SurrogateState, modes: Any) -> tuple[np.ndarray, ...]:
    """The state and modes as the contiguous float64 / int64 arrays :func:`_load` reads."""
    return (
        _f8(state.time_s),
        _f8(state.elements),
        _f8(state.quat_bn),
        _f8(state.omega_bn_rad_s),
        _f8(state.h_total_n_nms),
        _f8(state.stored_charge_wh),
        _f8(state.wheel_speed_rpm),
        np.ascontiguousarray(modes, dtype=np.int64).reshape(len(state.time_s)),
        _f8(state.u_last),
    )


def _work() -> np.ndarray:
    """The kernel's work array, (N_ROWS * C,) float64 aligned to 64 bytes (a cache line.

    Rows 8 or 16 bytes off it ran the kernel ~20 % slower).
    """
    buf = np.empty(N_ROWS * C + 8)
    a = -(buf.ctypes.data // 8) % 8
    return buf[a : a + N_ROWS * C]


@contextlib.contextmanager
def _vectorising_compile() -> Iterator[None]:
    """Compile, inside this context, with numba's ``NUMBA_OPT=max`` pipeline.

    Its first, "cheap" module pass runs at -O3 with the loop vectoriser too; for this module
    only.

    Under the default pipeline the stages' loops over spacecraft come out ~3x slower (measured
    on one core, CPU time, N = 128: slew 2.4 ms against 0.7-0.8 ms per chunk of a first
    decision): they vectorise only once the optimised IR is optimised again. A kernel loaded
    from numba's disk cache had that second pass (its copies of the stages are linked and
    optimised inside it), a kernel compiled in the running process called the stages compiled
    once: "~115k decisions/s freshly compiled, 290k from cache". The global compiler lock
    keeps other threads' compilations out of the switched settings.
    """
    with global_compiler_lock:
        cg = cpu_target.target_context.codegen()
        saved = (cg._loopvect, cg._opt_level)
        cg._loopvect, cg._opt_level = True, 3
        try:
            yield
        finally:
            cg._loopvect, cg._opt_level = saved


def _outputs(n: int) -> tuple[np.ndarray, ...]:
    """Empty output arrays, in the order of the O_* slots (:data:`OUT_FIELDS`)."""
    e = np.empty
    return (e(n), e((n, 4)), e((n, 3)), e((n, 3)), e(n), e((n, 3)), e((n, 3)), e(n), e(n),
            e(n, dtype=np.int64), e((n, 3)))  # fmt: skip


def step(
    state: ref.SurrogateState,
    modes: Any,
    params: LEOParams,
    consts: ref.SurrogateConstants,
) -> tuple[ref.SurrogateState, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """:func:`opsrl.tasks.leo.surrogate.step` computed by the compiled kernel.

    Same arguments less ``xp``, same results.
    """
    kin = _constants(params, consts)
    st = state_arrays(state, modes)
    n = len(st[0])
    out = _outputs(n)
    info = (np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n))
    args = (st, out, info, _work(), *kin)
    if cast(Any, kernel).signatures:  # compiled, or loaded from the disk cache, here
        kernel(*args)
    else:
        announce_compile(kernel, args)  # one line on stderr when it is not in the disk cache
        with _vectorising_compile():
            kernel(*args)
    new_state = ref.SurrogateState(
        time_s=out[O_TIME],
        elements=st[1],
        quat_bn=out[O_QUAT],
        omega_bn_rad_s=out[O_OMEGA],
        h_total_n_nms=out[O_H],
        stored_charge_wh=out[O_CHARGE],
        wheel_speed_rpm=out[O_WHEEL],
        sigma_br_nadir=out[O_SIGMA],
        eclipse=out[O_ECLIPSE],
        u_last=out[O_ULAST],
    )
    return (
        new_state,
        out[O_REWARD],
        out[O_FAILURE],
        dict(zip(INFO_KEYS, info, strict=True)),
    )
