"""Fixed-point design step: Q formats, quantized parameters, headroom proofs, error bounds.

From the signal ranges (derived from the robot: the no-load speed and the stall
current at the driver's saturation voltage, times a margin) this module picks a
Q format for every stored quantity, quantizes every coefficient into the
largest fraction that fits int32, lowers accumulator fractions until int64
headroom is proved for *any* int32 inputs, checks that the quantized LQR loop is
still stable, and states a worst-case output error bound of each fixed
controller against its float twin for admissible inputs (every admissible input
lies inside its format, so no admissible signal ever saturates a format).

All formats: signed, 32-bit storage (64-bit accumulators), rounding 'Nearest'
(ties toward +inf), overflow 'Saturate' (MATLAB fi terms). Nothing here runs on
the MCU; `firmware_py.params.FixedParams` is what it produces for the firmware.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from ddtrack.codegen.defaults import LUT_SUB, LUT_WORD
from ddtrack.codegen.errors import DesignError
from ddtrack.codegen.lq import augment
from ddtrack.firmware.fixed import BAM_PER_RAD, INT32_MAX, INT32_MIN, INT64_MAX, POS_LIMIT, mul_shift, rnd_const
from ddtrack.firmware.flc import FlcWheel, output_grid
from ddtrack.firmware.params import (
    FirmwareParams,
    FixedParams,
    FlcParams,
    FlcQParams,
    LqgQParams,
    LqiQParams,
    LqrQParams,
    OuterQParams,
    PidQParams,
    QFormat,
    RefGenQParams,
)

RANGE_MARGIN = 2.0  # admissible speed / current = margin x (no-load speed, stall current) at v_sat
POSITION_RANGE = 128.0  # admissible |x|, |y| of desired poses [m]
ANGLE_RANGE = 2.0 ** 20  # admissible |theta| of (unwrapped) desired headings [rad]
TRIG_ERROR = 2.0 ** -27  # target for the sine's error (sin_bam vs sin): picks the table size (64 intervals, 260 B)
TRIG_FRAC = 30  # sine table values, Q1.30
MU_FRAC_MAX = 30  # memberships, 1.0 = 2**30 at most
OUT_SCALE_MIN_BITS = 20  # the FLC output scale keeps at least this many significant bits
LUT_VERIFY = 8  # verification points per LUT cell and axis (LUT bound)
FLOAT_SLACK = 1e-12  # per step: the float reference's own (53-bit) rounding, generously [V or rad/s]
MAX_SHIFT = 62
OUTER_DTH_MAX = 0.2  # clamp of the heading increment per period in the fixed estimator [rad]
OUTER_ERROR_RANGE = 1.0  # |x_d - x|, |y_d - y| for which the outer law's bound is stated [m]
L_FRAC = 30  # fix gains l_xy, l_th: Q1.30
SLEW_FRAC = 30  # the slew factor dw_max / big: Q1.30


@dataclass(frozen=True)
class SignalRanges:
    """Admissible magnitudes of the firmware's inputs and outputs."""

    speed: float  # |w| measured or desired [rad/s]
    current: float  # |I| measured [A]
    volt: float  # |u| output [V]
    position: float  # |x|, |y| of desired poses [m]

    @staticmethod
    def from_robot(cfg) -> "SignalRanges":
        rb = cfg.robot
        back_emf = rb.kb + rb.Ra * rb.B / rb.km  # V per rad/s at steady state
        if not back_emf > 0.0:
            raise DesignError("robot.kb and robot.B are both 0: the wheel speed has no finite no-load value, "
                              "so there is no admissible speed range for the fixed-point scaling")
        v = max(rb.v_sat, cfg.control.u_max)
        volt = max(cfg.control.u_max, cfg.flc.out_max)
        return SignalRanges(speed=RANGE_MARGIN * v / back_emf, current=RANGE_MARGIN * v / rb.Ra, volt=volt,
                            position=POSITION_RANGE)


@dataclass(frozen=True)
class Bound:
    """|fixed - float| <= const + per_step * n after n steps (n >= 1), for admissible inputs."""

    const: float
    per_step: float
    unit: str
    note: str = ""

    def at(self, n: int) -> float:
        return self.const + self.per_step * n


@dataclass(frozen=True)
class Headroom:
    """An int64 accumulator: worst |value| over all int32 inputs, and its limit."""

    name: str
    worst: int
    limit: int = INT64_MAX

    @property
    def bits(self) -> float:
        return math.log2(self.worst) if self.worst > 0 else 0.0

    @property
    def holds(self) -> bool:
        return self.worst <= self.limit


@dataclass(frozen=True)
class ScalingReport:
    ranges: SignalRanges
    formats: tuple[QFormat, ...]
    headroom: tuple[Headroom, ...]
    k: np.ndarray  # float LQR gain
    k_q: np.ndarray  # the gain the fixed LQR applies (dequantized)
    rho: float  # spectral radius of Ad - Bd K
    rho_q: float  # ... of Ad - Bd K_q
    pid_gains_q: dict[str, float]
    bounds: dict[str, Bound]  # refgen, lqr, pid, flc (exact path)
    trig_error: float
    flc_d_min: float
    notes: tuple[str, ...] = field(default=())
    lqi: "LqiScaling | None" = None  # the quantized LQI gain and its loop (None: no LQI design)
    lqg: "dict | None" = None  # 'lqg', 'lqgi' -> LqgScaling (None: no LQG design)


# ---- formats and coefficients -----------------------------------------------------------------

def frac_for(range_: float) -> int:
    """The largest fraction of an int32 format that holds +-range_."""
    r = range_ if range_ > 0.0 else 1.0
    f = 31 - math.ceil(math.log2(r))
    while r > INT32_MAX * 2.0 ** -f:
        f -= 1
    while r <= INT32_MAX * 2.0 ** -(f + 1) and f < 60:
        f += 1
    return f


def frac_for64(range_: float) -> int:
    """The largest fraction at which +-range_ stays within the int64 position limit 2**61."""
    r = range_ if range_ > 0.0 else 1.0
    return 61 - math.ceil(math.log2(r))


def coef_frac(*values: float, cap: int = MAX_SHIFT) -> int:
    """The largest fraction (<= cap) at which every value rounds into int32."""
    m = max((abs(v) for v in values), default=0.0)
    f = cap if m == 0.0 else min(cap, 30 - math.floor(math.log2(m)))
    while any(abs(math.floor(v * 2.0 ** f + 0.5)) > INT32_MAX for v in values):
        f -= 1
    return f


def q(v: float, frac: int, what: str | None = None) -> int:
    """v on the grid 2**-frac ('Nearest'); refuses to saturate. `what` names v in the error."""
    n = math.floor(v * 2.0 ** frac + 0.5) if math.isfinite(v) else None
    if n is None or abs(n) > INT32_MAX:
        if what:
            f = QFormat(what, frac)
            raise DesignError(f"fixed-point scaling: {what} = {v!r} does not fit its Q format {f.q} "
                              f"(|x| <= {f.max_real:.6g})")
        raise DesignError(f"value {v!r} does not fit int32 at frac {frac}")
    return n


def product(name: str, v: float, f_in: int, f_out: int) -> tuple[int, int, int]:
    """Coefficient v for out = rnd(v_q * x >> shift): (v_q, shift, frac of v_q)."""
    f_c = coef_frac(v, cap=MAX_SHIFT - f_in + f_out)
    shift = f_c + f_in - f_out
    if shift < 0:
        raise DesignError(f"fixed-point scaling: {name} = {v:.6g} is too large for its formats "
                          f"(it would need a left shift of {-shift}: input Q.{f_in}, output Q.{f_out})")
    return q(v, f_c), shift, f_c


def _err(v: float, vq: int, frac: int) -> float:
    return abs(v - vq * 2.0 ** -frac)


def _half(frac: int) -> float:
    return 2.0 ** -(frac + 1)


# ---- reference generator -------------------------------------------------------------------------

def sine_table(bits: int) -> tuple[int, ...]:
    n = 1 << bits
    return tuple(q(math.sin(0.5 * math.pi * i / n), TRIG_FRAC) for i in range(n + 1))


@dataclass(frozen=True)
class Trig:
    """The sine of the firmware (refgen_fixed.sin_bam): nearest node of a quarter-wave table of
    2**bits intervals, third-order Taylor step from it. Constants and the error bound."""

    bits: int
    table: tuple[int, ...]
    h: int  # 2 pi / 2**32, BAM -> rad (TRIG_FRAC)
    h_shift: int
    third: int  # 1/3
    third_shift: int
    truncation: float  # h_max^4 / 24
    error: float  # |sin_bam / 2**30 - sin| for every binary angle (truncation + every rounding)
    max_abs: int  # bound on |sin_bam|, |cos_bam| as integers (headroom proofs)


def design_trig(bits: int) -> Trig:
    """Error of sin_bam, with e = 2**-31 (half an LSB of Q1.30) and h_max = pi / (4 2**bits):
    table entries +-e each; h = rnd(r H) with |h - true h| <= e + half * |H_q - H|, half = 2**(29 - bits);
    h/2 is h's halving inside the middle product's shift (its error d_h / 2, no rounding of its own);
    h3 = rnd(h third) (+e + h_max |third_q - 1/3|); the three Horner roundings e each, the innermost
    scaled by h_max^2 / 2, the middle by h_max. Each input error moves the result by at most its size
    times the partial derivative's bound (1 for s0, c0 and h, h_max for h/2, h_max^2 for h3, all
    <= 1 + h_max); plus the series' truncation h_max^4 / 24.
    Every intermediate of the step fits int32 (checked below; the C relies on it)."""
    if not 2 <= bits <= 16:
        raise DesignError(f"fixed-point scaling: trig_bits = {bits} must lie in 2..16")
    sh = 30 - bits
    omega = 2.0 * math.pi / 2.0 ** 32
    h, h_shift, f_h = product("2 pi / 2^32", omega, 0, TRIG_FRAC)
    third, third_shift, f_3 = product("1/3", 1.0 / 3.0, TRIG_FRAC, TRIG_FRAC)
    e = 2.0 ** -(TRIG_FRAC + 1)
    hm = math.pi / (4.0 * (1 << bits)) * (1.0 + 2.0 ** -20)
    half = 2.0 ** (sh - 1)
    d_h = e + half * _err(omega, h, f_h)
    d_h2 = d_h / 2.0
    d_h3 = d_h / 3.0 + e + hm * _err(1.0 / 3.0, third, f_3)
    k = 1.0 + hm
    trunc = hm ** 4 / 24.0
    err = (2.0 * e * k + d_h * k + d_h2 * hm * k + d_h3 * hm * hm * k
           + e * hm * hm / 2.0 + e * hm + e + trunc)
    max_abs = (1 << TRIG_FRAC) + math.ceil(err * 2.0 ** TRIG_FRAC)
    # No int32 overflow in the Taylor step, so the C holds h, h3 and t in int32 (ddt_refgen.c: each
    # product one 32 x 32 -> 64 multiply): table entries <= 2^30, |h| <= h_max 2^30 + 1, each Horner
    # stage |t| <= 2^30 + |h_k| |t_prev| 2^-30 + 1 (one rounding), the last one bounded by max_abs.
    one = float(1 << TRIG_FRAC)
    h_q = hm * one + 1.0
    t1 = one + (h_q / 3.0 + 1.0) + 1.0
    t2 = one + (h_q / 2.0 + 1.0) * t1 / one + 1.0
    t_last = one + h_q * t2 / one + 1.0
    # On 32-bit cores each product rnd(a b >> f) is computed as rnd((a 2^(32 - f)) b >> 32), a one of
    # r (f = h_shift, |r| <= 2^(29 - bits)), h (f = TRIG_FRAC, TRIG_FRAC + 1), h/3 (f = TRIG_FRAC): the
    # scaled a must fit int32 too (the largest scale is 2^(32 - TRIG_FRAC)).
    scaled = max(2.0 ** (29 - bits) * 2.0 ** (32 - h_shift), h_q * 2.0 ** (32 - TRIG_FRAC))
    if h_shift > 32 or max(h_q, t1, t2, t_last, max_abs, scaled) >= 2.0 ** 31:
        raise DesignError(f"fixed-point scaling: trig_bits = {bits}: the Taylor step would overflow int32")
    return Trig(bits=bits, table=sine_table(bits), h=h, h_shift=h_shift, third=third, third_shift=third_shift,
                truncation=trunc, error=err, max_abs=max_abs)


def trig_bits_for(target: float) -> int:
    """The smallest table whose sin_bam error is <= target."""
    for b in range(2, 17):
        if design_trig(b).error <= target:
            return b
    return 16


def design_refgen(fw: FirmwareParams, rg: SignalRanges, f_speed: int, trig_bits: int | None = None):
    p = fw.refgen
    f_pos = frac_for64(rg.position)
    step = rg.speed * p.r * p.ts  # longest admissible pose step: a wheel at full admissible speed
    f_s = frac_for(step)
    d_shift = f_pos - f_s
    if not 0 <= d_shift <= MAX_SHIFT:
        raise DesignError(f"fixed-point scaling: position-difference shift {d_shift} out of range")
    bits = trig_bits_for(TRIG_ERROR) if trig_bits is None else trig_bits
    tr = design_trig(bits)
    a_lin = 1.0 / (p.r * p.ts)
    a_rot = p.d / (2.0 * p.r * p.ts) / BAM_PER_RAD
    a_lin_q, a_lin_shift, f_alin = product("1/(r Ts)", a_lin, f_s, f_speed)
    a_rot_q, a_rot_shift, f_arot = product("d/(2 r Ts)", a_rot, 0, f_speed)
    params = RefGenQParams(pos_frac=f_pos, speed_frac=f_speed, trig_frac=TRIG_FRAC, trig_bits=bits,
                           sin_table=tr.table, trig_h=tr.h, trig_h_shift=tr.h_shift, trig_third=tr.third,
                           trig_third_shift=tr.third_shift, s_frac=f_s, d_shift=d_shift, a_lin=a_lin_q,
                           a_lin_shift=a_lin_shift, a_rot=a_rot_q, a_rot_shift=a_rot_shift)
    # Error bound, admissible poses: |x|,|y| <= position, step length <= `step`, |theta| <= ANGLE_RANGE.
    bam_err = 0.5 + ANGLE_RANGE * BAM_PER_RAD * 2.0 ** -52  # per angle conversion [BAM units]
    trig_err = tr.error + bam_err / BAM_PER_RAD
    d_pos = 2.0 * _half(f_pos) + _half(f_s)  # dx from two quantized positions, rounded to s format
    d_s = math.sqrt(2.0) * (1.0 + trig_err) * d_pos + trig_err * math.sqrt(2.0) * step + _half(f_s)
    d_lin = abs(a_lin_q) * 2.0 ** -f_alin * d_s + _err(a_lin, a_lin_q, f_alin) * step + _half(f_speed)
    dth_max = rg.speed * 2.0 * p.r * p.ts / p.d * BAM_PER_RAD  # [BAM]
    d_rot = abs(a_rot_q) * 2.0 ** -f_arot * 2.0 * bam_err + _err(a_rot, a_rot_q, f_arot) * dth_max + _half(f_speed)
    bound = Bound(d_lin + d_rot + FLOAT_SLACK, 0.0, "rad/s",
                  "per output; poses within +-position, steps no longer than a wheel at full admissible speed")
    headroom = [Headroom("refgen cos dx + sin dy", 2 * tr.max_abs * (1 << 31) + (1 << (TRIG_FRAC - 1))),
                Headroom("refgen position difference (+ rounding)",
                         2 * POS_LIMIT + ((1 << (d_shift - 1)) if d_shift > 0 else 0))]
    formats = [QFormat("position", f_pos, 64), QFormat("displacement", f_s), QFormat("sine", TRIG_FRAC)]
    return params, bound, headroom, formats, trig_err


# ---- LQR ---------------------------------------------------------------------------------------

def current_demand_max(ipw_q: int, ipw_shift: int) -> int:
    """max |I_d| = |mul_shift(i_per_w, w, shift)| over int32 w (monotone in w: the two ends)."""
    return max(abs(mul_shift(ipw_q, w, ipw_shift)) for w in (INT32_MIN, INT32_MAX))


def feedback_worst(c_ff: int, row: list[int], i_d_max: int, shift: int) -> int:
    """The largest |accumulator| of one LQR/LQI row (c_ff w_d + K [e_w,r, e_w,l, e_i,r, e_i,l, s...]) and its
    rounding constant, any int32 inputs and states: |w_d|, |e_w|, |s| <= 2^31; the current errors are exact,
    |e_i| = |I_d - I| <= 2^31 + max|I_d|. The sum of |terms| bounds every partial sum, whatever order the C
    adds them in (it adds K I_d and -K I separately)."""
    cols = [1 << 31, 1 << 31, (1 << 31) + i_d_max, (1 << 31) + i_d_max] + [1 << 31] * (len(row) - 4)
    return (abs(c_ff) << 31) + sum(abs(k) * c for k, c in zip(row, cols)) + rnd_const(shift)


def design_lqr(fw: FirmwareParams, rg: SignalRanges, f_w: int, f_i: int, f_v: int, ad, bd):
    p = fw.lqr
    k = np.array(p.k, dtype=float).reshape(2, 4)
    ipw_q, ipw_shift, f_ipw = product("B/km", p.i_per_w, f_w, f_i)
    i_d_max = current_demand_max(ipw_q, ipw_shift)
    f_acc = min(coef_frac(p.u_per_w, *k[:, :2].ravel()) + f_w, coef_frac(*k[:, 2:].ravel()) + f_i)
    while True:
        f_cw, f_ci = f_acc - f_w, f_acc - f_i
        c_ff = q(p.u_per_w, f_cw)
        kq = [q(k[r, c], f_cw if c < 2 else f_ci) for r in range(2) for c in range(4)]
        shift = f_acc - f_v
        worst = max(feedback_worst(c_ff, kq[4 * r: 4 * r + 4], i_d_max, shift) for r in range(2))
        if worst <= INT64_MAX:
            break
        f_acc -= 1
    if shift < 0:
        raise DesignError(f"fixed-point scaling: the LQR gain (max |K| = {np.abs(k).max():.6g}) and feedforward "
                          f"({p.u_per_w:.6g} V s/rad) need an accumulator fraction {f_acc} below the volt "
                          f"format's {f_v}: too large for the fixed-point formats")
    k_q = np.array([kq[i] * 2.0 ** -(f_cw if i % 4 < 2 else f_ci) for i in range(8)]).reshape(2, 4)
    rho = float(max(abs(np.linalg.eigvals(ad - bd @ k))))
    rho_q = float(max(abs(np.linalg.eigvals(ad - bd @ k_q))))
    if not rho_q < 1.0:
        raise DesignError(f"quantized LQR gain gives an unstable loop (spectral radius {rho_q:.6f})")
    params = LqrQParams(speed_frac=f_w, current_frac=f_i, volt_frac=f_v, i_per_w=ipw_q, i_per_w_shift=ipw_shift,
                        c_ff=c_ff, k=tuple(kq), acc_frac=f_acc, acc_shift=shift, u_max=q(p.u_max, f_v, "control.u_max"))
    # Bound: admissible |w| <= speed, |I| <= current; one step (the law is memoryless).
    dw, di_, dv = _half(f_w), _half(f_i), _half(f_v)
    e_w, e_i = 2.0 * rg.speed, p.i_per_w * rg.speed + rg.current
    d_id = abs(ipw_q) * 2.0 ** -f_ipw * dw + _err(p.i_per_w, ipw_q, f_ipw) * rg.speed + di_
    d_ei = d_id + di_
    worst_row = 0.0
    for r in range(2):
        d = abs(c_ff) * 2.0 ** -f_cw * dw + _err(p.u_per_w, c_ff, f_cw) * rg.speed + dv
        for c in range(4):
            kqr = abs(k_q[r, c])
            if c < 2:
                d += kqr * 2.0 * dw + abs(k[r, c] - k_q[r, c]) * e_w
            else:
                d += kqr * d_ei + abs(k[r, c] - k_q[r, c]) * e_i
        worst_row = max(worst_row, d)
    bound = Bound(worst_row + FLOAT_SLACK, 0.0, "V", "per output and step; memoryless")
    return params, bound, [Headroom("lqr accumulator", worst)], k, k_q, rho, rho_q


# ---- LQI ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LqiScaling:
    """The quantized LQI gain and the augmented loop it gives."""

    k: np.ndarray  # float gain, 2x6
    k_q: np.ndarray  # the gain the fixed LQI applies (dequantized)
    ts_q: float  # the integration step the fixed LQI applies
    rho: float  # spectral radius of Aa - Ba K (augmented model, Ts)
    rho_q: float  # ... of Aa_q - Ba K_q (augmented with ts_q)
    s_max: float  # integral limit [rad], float design value
    s_lsb: float  # LSB of the integral format [rad]
    speed_lsb_step: float  # Ts x one speed LSB [rad]: the smallest nonzero float increment on quantized inputs


def design_lqi(fw: FirmwareParams, rg: SignalRanges, f_w: int, f_i: int, f_v: int, ad, bd):
    """LQI: the LQR row plus K_s s in one int64 accumulator; the integral states in their own format.

    The integral format is the finest int32 format holding s_max. Its increment rnd(ts e) and the
    sum s + ds stay int64 (headroom proved for any int32 error and state), then clamp to s_max."""

    p = fw.lqi
    k = np.array(p.k, dtype=float).reshape(2, 6)
    if not (math.isfinite(p.s_max) and p.s_max > 0.0):
        raise DesignError(f"fixed-point scaling: LQI integral limit s_max = {p.s_max!r} must be finite and > 0")
    f_s = frac_for(p.s_max)
    ipw_q, ipw_shift, f_ipw = product("B/km", p.i_per_w, f_w, f_i)
    i_d_max = current_demand_max(ipw_q, ipw_shift)
    ts_q, ts_shift, f_ts = product("control.Ts (LQI integral)", p.ts, f_w, f_s)
    col_frac = (f_w, f_w, f_i, f_i, f_s, f_s)
    f_acc = min(coef_frac(p.u_per_w, *k[:, :2].ravel()) + f_w, coef_frac(*k[:, 2:4].ravel()) + f_i,
                coef_frac(*k[:, 4:].ravel()) + f_s)
    while True:
        c_ff = q(p.u_per_w, f_acc - f_w)
        kq = [q(k[r, c], f_acc - col_frac[c]) for r in range(2) for c in range(6)]
        shift = f_acc - f_v
        worst = max(feedback_worst(c_ff, kq[6 * r: 6 * r + 6], i_d_max, shift) for r in range(2))
        if worst <= INT64_MAX:
            break
        f_acc -= 1
    if shift < 0:
        raise DesignError(f"fixed-point scaling: the LQI gain (max |K| = {np.abs(k).max():.6g}) and feedforward "
                          f"({p.u_per_w:.6g} V s/rad) need an accumulator fraction {f_acc} below the volt "
                          f"format's {f_v}: too large for the fixed-point formats")
    k_q = np.array([kq[i] * 2.0 ** -(f_acc - col_frac[i % 6]) for i in range(12)]).reshape(2, 6)
    ts_r = ts_q * 2.0 ** -f_ts
    aa, ba = augment(ad, bd, p.ts)
    aa_q, _ = augment(ad, bd, ts_r)
    rho = float(max(abs(np.linalg.eigvals(aa - ba @ k))))
    rho_q = float(max(abs(np.linalg.eigvals(aa_q - ba @ k_q))))
    if not rho_q < 1.0:
        raise DesignError(f"quantized LQI gain gives an unstable loop (spectral radius {rho_q:.6f})")
    s_max_q = q(p.s_max, f_s, "LQI s_max")
    params = LqiQParams(speed_frac=f_w, current_frac=f_i, volt_frac=f_v, integ_frac=f_s, i_per_w=ipw_q,
                        i_per_w_shift=ipw_shift, c_ff=c_ff, k=tuple(kq), acc_frac=f_acc, acc_shift=shift,
                        u_max=q(p.u_max, f_v, "control.u_max"), ts=ts_q, ts_shift=ts_shift, s_max=s_max_q)
    # Bound: admissible |w| <= speed, |I| <= current. The output of step n reads the integral
    # states after n - 1 updates; each update adds at most d_s to their error (the clamp is
    # 1-Lipschitz, plus the two limits' difference), unless float and fixed take different
    # anti-windup decisions because an output lies within the bound of u_max (excluded, as for the PID).
    dw, di_, dv = _half(f_w), _half(f_i), _half(f_v)
    e_w, e_i = 2.0 * rg.speed, p.i_per_w * rg.speed + rg.current
    d_id = abs(ipw_q) * 2.0 ** -f_ipw * dw + _err(p.i_per_w, ipw_q, f_ipw) * rg.speed + di_
    d_ei = d_id + di_
    d_s = abs(ts_r) * 2.0 * dw + abs(p.ts - ts_r) * e_w + _half(f_s) + _err(p.s_max, s_max_q, f_s)
    f_cw = f_acc - f_w
    rows, per_rows = [], []
    for r in range(2):
        d = abs(c_ff) * 2.0 ** -f_cw * dw + _err(p.u_per_w, c_ff, f_cw) * rg.speed + dv
        d += _err(p.u_max, params.u_max, f_v)
        for c in range(6):
            kqr, dk = abs(k_q[r, c]), abs(k[r, c] - k_q[r, c])
            if c < 2:
                d += kqr * 2.0 * dw + dk * e_w
            elif c < 4:
                d += kqr * d_ei + dk * e_i
            else:
                d += dk * p.s_max
        rows.append(d)
        per_rows.append((abs(k_q[r, 4]) + abs(k_q[r, 5])) * d_s)
    per_step = max(per_rows) + FLOAT_SLACK
    bound = Bound(max(rows) + FLOAT_SLACK - max(per_rows), per_step, "V",
                  "per output; the integral states' rounding grows linearly. Excludes steps whose float output "
                  "lies within the bound of a limit: there the anti-windup decision may differ")
    ts_e = abs(ts_q) * (1 << 31) + ((1 << (ts_shift - 1)) if ts_shift > 0 else 0)
    headroom = [Headroom("lqi accumulator", worst), Headroom("lqi Ts e (+ rounding)", ts_e),
                Headroom("lqi integral update s + ds", (1 << 31) + (ts_e >> ts_shift))]
    formats = [QFormat("lqi integral", f_s), QFormat("lqi accumulator", f_acc, 64)]
    facts = LqiScaling(k=k, k_q=k_q, ts_q=ts_r, rho=rho, rho_q=rho_q, s_max=p.s_max, s_lsb=2.0 ** -f_s,
                       speed_lsb_step=p.ts * 2.0 ** -f_w)
    return params, bound, headroom, formats, facts


# ---- PID ---------------------------------------------------------------------------------------

def design_pid(fw: FirmwareParams, rg: SignalRanges, f_w: int, f_v: int):
    p = fw.pid
    nts, kits = p.n * p.ts, p.ki * p.ts
    if not 0.0 < nts < 2.0:
        raise DesignError(f"pid.N * control.Ts = {nts:.6g}: the forward-Euler derivative filter is unstable "
                          "unless 0 < N Ts < 2, and has no fixed-point scaling")
    e = 2.0 * rg.speed
    x_max = abs(p.kd) * e
    g = 1.0 if nts <= 1.0 else nts / (2.0 - nts)  # |F| <= g max|kd e|
    r_dx = x_max * (1.0 + g)
    f_f = frac_for(r_dx)
    u_lim = max(p.u_max, -p.u_min)
    r_i = (u_lim + abs(p.kp) * e + abs(p.n) * r_dx + abs(kits) * e) * (1.0 + 2.0 ** -10)
    f_i = frac_for(r_i)
    kd_q, kd_shift, f_kd = product("pid.kd", p.kd, f_w, f_f)
    nts_q, nts_shift, f_nts = product("pid.N * control.Ts", nts, f_f, f_f)
    kits_q, kits_shift, f_kits = product("pid.ki * control.Ts", kits, f_w, f_i)
    f_acc = min(coef_frac(p.kp) + f_w, coef_frac(p.n) + f_f, f_i + 31)
    while True:
        kp_q, n_q = q(p.kp, f_acc - f_w), q(p.n, f_acc - f_f)
        shift = f_acc - f_v
        worst = (abs(kp_q) + abs(n_q)) * (1 << 31) + (1 << (31 + f_acc - f_i)) + ((1 << (shift - 1)) if shift > 0 else 0)
        if worst <= INT64_MAX:
            break
        f_acc -= 1
    if shift < 0:
        raise DesignError(f"fixed-point scaling: pid.kp = {p.kp!r}, pid.kd = {p.kd!r} and pid.N = {p.n!r} need an accumulator "
                          f"fraction {f_acc} below the volt format's {f_v}: too large for the fixed-point formats")
    params = PidQParams(speed_frac=f_w, volt_frac=f_v, filt_frac=f_f, integ_frac=f_i, kd=kd_q, kd_shift=kd_shift,
                        n_ts=nts_q, n_ts_shift=nts_shift, ki_ts=kits_q, ki_ts_shift=kits_shift, kp=kp_q, n=n_q,
                        integ_lshift=f_acc - f_i, acc_frac=f_acc, acc_shift=shift, u_min=q(p.u_min, f_v, "-control.u_max"),
                        u_max=q(p.u_max, f_v, "control.u_max"), integ_max=q(r_i, f_i))
    # Bound, admissible |w| <= speed, step n >= 1 (see docs/fixed_point.md for the derivation).
    kpq, nq = kp_q * 2.0 ** -(f_acc - f_w), n_q * 2.0 ** -(f_acc - f_f)
    ntsq = nts_q * 2.0 ** -f_nts
    d_e = 2.0 * _half(f_w)
    d_x = abs(kd_q) * 2.0 ** -f_kd * d_e + _err(p.kd, kd_q, f_kd) * e + _half(f_f)
    rho_f = abs(1.0 - ntsq)
    if not rho_f < 1.0:
        raise DesignError(f"quantized N Ts = {ntsq!r} leaves the derivative filter unstable")
    d_filt = (abs(ntsq) * d_x + _err(nts, nts_q, f_nts) * r_dx + _half(f_f)) / (1.0 - rho_f)
    d_p = abs(kpq) * d_e + abs(p.kp - kpq) * e
    d_d = abs(nq) * (d_x + d_filt) + abs(p.n - nq) * r_dx
    d_di = abs(kits_q) * 2.0 ** -f_kits * d_e + _err(kits, kits_q, f_kits) * e + _half(f_i)
    const = d_p + d_d + _half(f_v) - d_di
    bound = Bound(const, d_di + FLOAT_SLACK, "V",
                  "per output; the integrator's rounding grows linearly. Excludes steps whose float u_raw lies "
                  "within the bound of a limit: there the anti-windup decision may differ")
    gains = {"kp": kpq, "ki": kits_q * 2.0 ** -f_kits / p.ts, "kd": kd_q * 2.0 ** -f_kd, "N": nq}
    formats = [QFormat("pid filter state", f_f), QFormat("pid integrator", f_i)]
    return params, bound, [Headroom("pid accumulator", worst)], formats, gains


# ---- FLC ---------------------------------------------------------------------------------------

def _axis(name: str, half_width: float, cells: int, f_w: int, f_mu: int):
    """pos = rnd((x + half_width) * cells / half_width) on the mu grid."""
    scale = cells / half_width
    sq, shift, f_sc = product(name, scale, f_w, f_mu)
    return sq, shift, f_sc, scale


def _pos_error(half_width: float, d_in: float, off_err: float, sq: int, f_sc: int, scale: float, f_mu: int) -> float:
    """Error of the position on the term (or LUT) axis, in axis units, where it is not clamped."""
    reach = 2.0 * half_width * (1.0 + 2.0 ** -20) + d_in + off_err
    sqr = sq * 2.0 ** -f_sc
    return abs(sqr) * (d_in + off_err) + abs(scale - sqr) * reach + _half(f_mu)


def _output_scale(p: FlcParams, f_v: int):
    m = p.resolution
    k_abs = sum(abs(2 * i + 1 - m) for i in range(m))
    g = p.out_max / m
    for f_mu in range(MU_FRAC_MAX, 7, -1):
        one = 1 << f_mu
        for fg in range(31, -1, -1):
            gq = math.floor(g * 2.0 ** (f_v + fg) + 0.5)
            if gq < (1 << OUT_SCALE_MIN_BITS):
                break
            num_max = one * k_abs * gq
            den_max = (one * m) << fg
            if gq <= INT32_MAX and den_max <= INT64_MAX and num_max + (den_max >> 1) <= INT64_MAX:
                return f_mu, fg, gq, num_max + (den_max >> 1)
    raise DesignError(f"fixed-point scaling: flc.resolution = {m} leaves no int64 headroom for the centroid")


def flc_surface(p: FlcParams, e: np.ndarray, de: np.ndarray) -> np.ndarray:
    """The float FLC's crisp output at (E, dE), vectorised (design side; equals FlcWheel.infer)."""
    def fuzz(x, hw):
        pos = np.clip((x + hw) * (3.0 / hw), 0.0, 6.0)
        i = np.minimum(np.floor(pos), 5).astype(int)
        return i, pos - i
    xs, js, los = (np.array(a) for a in output_grid(p))
    rules = np.array(p.rules)
    ie, fe = fuzz(np.asarray(e, float).ravel(), p.e_max)
    idd, fd = fuzz(np.asarray(de, float).ravel(), p.de_max)
    n = ie.size
    rows = np.arange(n)
    s = np.zeros((n, 7))
    for a, mu_a in ((ie, 1.0 - fe), (ie + 1, fe)):
        for b, mu_b in ((idd, 1.0 - fd), (idd + 1, fd)):
            t = rules[a, b]
            s[rows, t] = np.maximum(s[rows, t], np.minimum(mu_a, mu_b))
    mu = np.maximum(np.minimum(s[:, js], los), np.minimum(s[:, js + 1], 1.0 - los))
    den = mu.sum(axis=1)
    out = np.where(den > 0.0, (mu @ xs) / np.where(den > 0.0, den, 1.0), 0.0)
    return out.reshape(np.shape(e))


def _d_min(p: FlcParams) -> float:
    """Lower bound on the centroid's denominator: some rule always fires with strength >= 1/2."""
    _, js, los = output_grid(p)
    best = math.inf
    for t in range(7):
        tot = 0.0
        for j, lo in zip(js, los):
            mu = lo if j == t else (1.0 - lo if j + 1 == t else 0.0)
            tot += min(0.5, mu)
        best = min(best, tot)
    return best


@lru_cache(maxsize=16)
def _lut_nodes(p: FlcParams, es: tuple[float, ...], ds: tuple[float, ...]) -> tuple[float, ...]:
    """The float FLC at the LUT nodes (E and dE coordinates), row-major [iE][idE]."""
    wheel = FlcWheel(p)
    return tuple(wheel.infer(e, d) for e in es for d in ds)


LUT_POS_FRAC = 16  # most fraction bits of a LUT position (the interpolation weights)


def lut_axis(n: int, off: int, f_w: int, frac_max: int = LUT_POS_FRAC):
    """A LUT axis of n nodes over x = e + off in [0, 2 off]: pos = (x * scale) >> 32 with `frac` fraction bits.

    Returns (scale, frac, top, node coordinates [input units]); top is the last x before the last node,
    so the cell index stays <= n - 2 without a clamp."""
    for frac in range(frac_max, 0, -1):
        scale = round((n - 1) * 2 ** (frac + 32) / (2 * off))
        if scale < 1 << 32:
            break
    else:
        raise DesignError(f"fixed-point scaling: a LUT axis of {n} nodes over {2 * off} input steps has no position format")
    top = ((((n - 1) << frac) << 32) - 1) // scale
    if not off <= top <= INT32_MAX:
        raise DesignError("fixed-point scaling: the LUT axis clamp does not fit int32")
    nodes = tuple(((k << (frac + 32)) / scale - off) * 2.0 ** -f_w for k in range(n))
    return scale, frac, top, nodes


def lut_headroom(lut, n_de: int, f: int, ls: int, u_max: int) -> list[Headroom]:
    """The LUT path's int32 intermediates (docs/fixed_point.md): their bounds from the table itself."""
    u = max(abs(v) for v in lut)
    d_r = max((abs(lut[k + n_de] - lut[k]) for k in range(len(lut) - n_de)), default=0)
    d_c = max((abs(lut[k + 1] - lut[k]) for k in range(len(lut) - 1) if (k + 1) % n_de), default=0)
    g = 32 + ls - f
    return [Headroom("flc LUT a0, a1 + 2^(31-G) (int32)", u * (1 << f) + (1 << (31 - g)), INT32_MAX),
            Headroom("flc LUT (u10 - u00) t (int32)", d_r * ((1 << f) - 1), INT32_MAX),
            Headroom("flc LUT a1 - a0 (int32)", d_c * (1 << f), INT32_MAX),
            Headroom("flc LUT V(k-1) + out (int32)", u_max + (u << ls) + 1, INT32_MAX)]


def lut_interp_format(lut, n_e: int, n_de: int, ls: int, frac_e: int, frac_d: int) -> tuple[int, int]:
    """(F, G'): fraction bits of the E weight and of the dE position, proven int32-safe for this table.

    a0 = u00 2^F + (u10 - u00) t (a convex combination: |a0| <= max|u| 2^F) and a1 - a0 (<= the largest
    dE step 2^F) must fit int32, and so must a0 + 2^(31-G) with G = 32 + ls - F, the dE weight's bits in
    the final int64 product, whose high word is the result."""
    u = max(abs(v) for v in lut)
    d_r = max((abs(lut[k + n_de] - lut[k]) for k in range(len(lut) - n_de)), default=0)
    d_c = max((abs(lut[k + 1] - lut[k]) for k in range(len(lut) - 1) if (k + 1) % n_de), default=0)
    for f in range(frac_e, 0, -1):
        g = 32 + ls - f
        if not 1 <= g <= 31:
            continue
        if u * (1 << f) + (1 << (31 - g)) <= INT32_MAX and d_r * ((1 << f) - 1) <= INT32_MAX \
                and d_c * (1 << f) <= INT32_MAX:
            return f, min(frac_d, g)
    raise DesignError("fixed-point scaling: no int32 interpolation format holds this LUT")


def lut_format(nodes, f_v: int, word: int) -> int:
    """Fraction bits of the LUT entries: the volt format's, lowered until every node fits `word` bits."""
    if word not in (16, 32):
        raise DesignError(f"fixed-point scaling: lut_word = {word} must be 16 or 32")
    top = (1 << (word - 1)) - 1
    f = f_v
    while f > 0 and max((abs(math.floor(u * 2.0 ** f + 0.5)) for u in nodes), default=0) > top:
        f -= 1
    return f


def design_flc(fw: FirmwareParams, f_w: int, f_v: int, sub: int = LUT_SUB, word: int = LUT_WORD):
    p = fw.flc
    f_mu, fg, gq, worst = _output_scale(p, f_v)
    one = 1 << f_mu
    _, js, los = output_grid(p)
    grid_lo = tuple(min(one, max(0, math.floor(lo * one + 0.5))) for lo in los)
    e_sq, e_shift, e_fsc, e_scale = _axis("3/flc.e_max", p.e_max, 3, f_w, f_mu)
    d_sq, d_shift, d_fsc, d_scale = _axis("3/flc.de_max", p.de_max, 3, f_w, f_mu)
    if not 1 <= sub <= 64:
        raise DesignError(f"fixed-point scaling: lut_sub = {sub} must lie in 1..64")
    n_nodes = 6 * sub + 1
    e_off, de_off = q(p.e_max, f_w, "flc.e_max"), q(p.de_max, f_w, "flc.de_max")
    fe_max = fd_max = LUT_POS_FRAC
    while True:  # the position formats the interpolation can take (a narrower one moves the nodes: again)
        le_sq, le_frac, le_top, es = lut_axis(n_nodes, e_off, f_w, fe_max)
        ld_sq, ld_frac, ld_top, ds = lut_axis(n_nodes, de_off, f_w, fd_max)
        nodes = _lut_nodes(p, es, ds)
        f_l = lut_format(nodes, f_v, word)
        lut = tuple(q(u, f_l) for u in nodes)
        fe_max, fd_max = lut_interp_format(lut, n_nodes, n_nodes, f_v - f_l, le_frac, ld_frac)
        if (fe_max, fd_max) == (le_frac, ld_frac):
            break
    f_t = le_frac
    u_max = q(p.u_max, f_v, "control.u_max")
    if u_max + (max(abs(v) for v in lut) << (f_v - f_l)) + 1 > INT32_MAX:
        raise DesignError("fixed-point scaling: u_max + the largest LUT output does not fit int32")
    params = FlcQParams(speed_frac=f_w, volt_frac=f_v, mu_frac=f_mu, e_off=e_off, e_scale=e_sq, e_shift=e_shift,
                        de_off=de_off, de_scale=d_sq, de_shift=d_shift, rules=p.rules, grid_j=tuple(js),
                        grid_lo=grid_lo, out_scale=gq, out_scale_frac=fg, incremental=p.incremental,
                        u_max=u_max, lut_n_e=n_nodes, lut_n_de=n_nodes, lut_e_scale=le_sq,
                        lut_e_shift=f_t, lut_de_scale=ld_sq, lut_de_shift=ld_frac, lut_e_top=le_top,
                        lut_de_top=ld_top, lut=lut, lut_word=word, lut_lshift=f_v - f_l)
    # Exact path bound: membership error eta, then the centroid's sensitivity to it.
    d_e, d_de = 2.0 * _half(f_w), 4.0 * _half(f_w)
    off_e, off_de = _err(p.e_max, e_off, f_w), _err(p.de_max, de_off, f_w)
    eta_in = max(_pos_error(p.e_max, d_e, off_e, e_sq, e_fsc, e_scale, f_mu),
                 _pos_error(p.de_max, d_de, off_de, d_sq, d_fsc, d_scale, f_mu))
    d_lo = max(abs(lo - glo / one) for lo, glo in zip(los, grid_lo))
    eta = max(eta_in, d_lo)
    m = p.resolution
    a = p.out_max
    d_min = _d_min(p)
    if not d_min > m * eta:
        raise DesignError(f"fixed-point scaling: flc.resolution = {m} gives a centroid denominator too small to bound")
    spread = sum(abs(x) for x in output_grid(p)[0]) + m * a  # >= sum |x_m - c|
    d_c = eta * spread / (d_min - m * eta)
    g = a / m
    d_g = abs(gq * 2.0 ** -(f_v + fg) - g) / g * a
    per = d_c + d_g + _half(f_v) + FLOAT_SLACK
    kind = "incremental: V(k) = sat(V(k-1) + out), errors add up" if p.incremental else "absolute: memoryless"
    bound = Bound(0.0 if p.incremental else per, per if p.incremental else 0.0, "V", kind)
    pos_err = {"e": lut_pos_error(p.e_max, d_e + off_e, n_nodes, f_t),
               "de": lut_pos_error(p.de_max, d_de + off_de, n_nodes, ld_frac)}
    headroom = [Headroom("flc centroid numerator (+ den/2)", worst),
                *lut_headroom(lut, n_nodes, f_t, f_v - f_l, u_max)]
    formats = [QFormat("membership", f_mu)]
    return params, bound, headroom, formats, d_min, pos_err


@dataclass(frozen=True)
class LutBound:
    """|LUT FLC - float exact FLC| per step, for admissible inputs, and its parts."""

    interp: float  # bilinear interpolation of the exact node values vs the surface (verified + remainder)
    measured: float  # the largest deviation seen on the verification grid
    remainder: float  # Lipschitz allowance between verification points
    arith: float  # node quantization, roundings, position error
    per_step: float
    sub: int
    verify: int


@lru_cache(maxsize=16)
def _lut_interp(p: FlcParams, es: tuple[float, ...], ds: tuple[float, ...], verify: int):
    """Max |bilinear(nodes) - surface| on a grid `verify` times finer than the LUT, plus a remainder.

    The remainder uses, per verification cell, the bilinear's exact slope and the surface's
    slope measured on the cell's edges, doubled: a sampled bound, not a proof
    (docs/fixed_point.md)."""
    n = len(es)
    nodes = np.array(_lut_nodes(p, es, ds)).reshape(n, n)
    nv = (n - 1) * verify + 1
    te = np.linspace(0.0, n - 1, nv)  # node-index coordinates (the nodes are evenly spaced)
    ev = es[0] + te * ((es[-1] - es[0]) / (n - 1))
    dv = ds[0] + te * ((ds[-1] - ds[0]) / (n - 1))
    f = np.empty((nv, nv))
    for i0 in range(0, nv, 64):
        ee, dd = np.meshgrid(ev[i0:i0 + 64], dv, indexing="ij")
        f[i0:i0 + 64] = flc_surface(p, ee, dd)
    i = np.minimum(np.floor(te).astype(int), n - 2)
    t = te - i
    ti, tj = np.meshgrid(t, t, indexing="ij")
    ii, jj = np.meshgrid(i, i, indexing="ij")
    bil = ((1 - ti) * (1 - tj) * nodes[ii, jj] + ti * (1 - tj) * nodes[ii + 1, jj]
           + (1 - ti) * tj * nodes[ii, jj + 1] + ti * tj * nodes[ii + 1, jj + 1])
    err = np.abs(bil - f)
    measured = float(err.max())
    # Per verification cell: the largest corner error, plus the slopes along its edges (the
    # bilinear's exactly, it is linear along each axis inside a LUT cell; the surface's measured,
    # doubled) times half a verification step on each axis.
    corner = np.maximum(np.maximum(err[:-1, :-1], err[1:, :-1]), np.maximum(err[:-1, 1:], err[1:, 1:]))
    df_e, df_d = np.abs(np.diff(f, axis=0)), np.abs(np.diff(f, axis=1))
    db_e, db_d = np.abs(np.diff(bil, axis=0)), np.abs(np.diff(bil, axis=1))
    slope_e = 2.0 * np.maximum(df_e[:, :-1], df_e[:, 1:]) + np.maximum(db_e[:, :-1], db_e[:, 1:])
    slope_d = 2.0 * np.maximum(df_d[:-1, :], df_d[1:, :]) + np.maximum(db_d[:-1, :], db_d[1:, :])
    total = float(np.max(corner + 0.5 * slope_e + 0.5 * slope_d))
    remainder = total - measured
    node_step_e = float(np.max(np.abs(np.diff(nodes, axis=0))))
    node_step_d = float(np.max(np.abs(np.diff(nodes, axis=1))))
    return measured, remainder, node_step_e, node_step_d, total


def lut_pos_error(half_width: float, d_in: float, n: int, frac: int) -> float:
    """Error of a LUT position [cells] where it is not clamped: the input's error x cells per unit, the
    multiply-high's floor (< 1 LSB) and the clamp before the last node (1 LSB). The node coordinates
    are the grid's own (computed from the quantized scale), so the scale's rounding moves no node."""
    return d_in * (n - 1) / (2.0 * half_width) + 2.0 * 2.0 ** -frac


def lut_bound(fw: FirmwareParams, fx: FixedParams, verify: int = LUT_VERIFY) -> LutBound:
    p = fw.flc
    fq = fx.flc
    sub = (fq.lut_n_e - 1) // 6
    f_v, f_w = fq.volt_frac, fq.speed_frac
    _, _, _, es = lut_axis(fq.lut_n_e, fq.e_off, f_w, fq.lut_e_shift)
    _, _, _, ds = lut_axis(fq.lut_n_de, fq.de_off, f_w, fq.lut_de_shift)
    measured, remainder, step_e, step_d, interp = _lut_interp(p, es, ds, verify)
    d_e, d_de = 2.0 * _half(f_w), 4.0 * _half(f_w)
    pe = lut_pos_error(p.e_max, d_e + _err(p.e_max, fq.e_off, f_w), fq.lut_n_e, fq.lut_e_shift)
    pd = lut_pos_error(p.de_max, d_de + _err(p.de_max, fq.de_off, f_w), fq.lut_n_de, fq.lut_de_shift)
    f_l = f_v - fq.lut_lshift
    # Node quantization (half an LSB of the LUT format) + the one rounding of the interpolation
    # + position error x slope (the slope of the quantized nodes: one LUT LSB more than the surface's).
    lsb_l = 2.0 ** -f_l
    arith = _half(f_l) + _half(f_v) + (step_e + lsb_l) * pe + (step_d + lsb_l) * pd
    per = interp + arith + FLOAT_SLACK
    return LutBound(interp=interp, measured=measured, remainder=remainder, arith=arith, per_step=per, sub=sub,
                    verify=verify)


def lut_step_bound(fw: FirmwareParams, fx: FixedParams, verify: int = LUT_VERIFY) -> Bound:
    lb = lut_bound(fw, fx, verify)
    if fw.flc.incremental:
        return Bound(0.0, lb.per_step, "V", "LUT vs float exact FLC; incremental, errors add up")
    return Bound(lb.per_step, 0.0, "V", "LUT vs float exact FLC; absolute")


# ---- outer loop ----------------------------------------------------------------------------------

def product_hr(name: str, v: float, f_in: int, f_out: int, in_max: int) -> tuple[int, int, int]:
    """`product`, with the coefficient's fraction lowered until |v_q| in_max + rounding fits int64."""
    vq, shift, f_c = product(name, v, f_in, f_out)
    while abs(vq) * in_max + ((1 << (shift - 1)) if shift > 0 else 0) > INT64_MAX:
        f_c -= 1
        shift -= 1
        if shift < 0:
            raise DesignError(f"fixed-point scaling: {name} = {v:.6g} leaves no int64 headroom")
        vq = q(v, f_c)
    return vq, shift, f_c


def _shift_hr(worst: int, shift: int) -> int:
    return worst + ((1 << (shift - 1)) if shift > 0 else 0)


@dataclass(frozen=True)
class OuterBounds:
    """Bounds of the fixed outer loop against the float one (docs/fixed_point.md)."""

    est_xy: Bound  # one estimator step from the same state, x and y
    est_theta: Bound  # heading, odometry from the same start: grows linearly
    law: Bound  # one law step from the same slew state, each wheel-speed reference


def design_outer(fw: FirmwareParams, rg: SignalRanges, f_w: int, rgq: RefGenQParams, trig_err: float):
    p = fw.outer
    f_pos = rgq.pos_frac
    in4 = 4 * (1 << 31)  # |sum or difference of four int32 speeds|
    # -- estimator
    ds_any = 0.25 * p.r * p.ts * in4 * 2.0 ** -f_w  # |ds| for any int32 inputs: never saturates
    f_ds = frac_for(ds_any)
    k_ds_v = 0.25 * p.r * p.ts
    k_ds, k_ds_shift, f_kds = product_hr("r Ts / 4", k_ds_v, f_w, f_ds, in4)
    k_th_v = 0.5 * p.r * p.ts / p.d * BAM_PER_RAD
    k_th, k_th_shift, f_kth = product_hr("r Ts / (2 d) (BAM)", k_th_v, f_w, 0, in4)
    dth_max = math.floor(OUTER_DTH_MAX * BAM_PER_RAD + 0.5)
    g_shift = max(0, (dth_max * dth_max).bit_length() - 31)
    g_max = _shift_hr(dth_max * dth_max, g_shift) >> g_shift
    h_max = 0.5 * dth_max / BAM_PER_RAD
    f_h2 = frac_for(h_max * h_max * (1.0 + 2.0 ** -10))
    k_h2_v = (math.pi / 2.0 ** 32) ** 2 * 2.0 ** g_shift
    k_h2, k_h2_shift, f_kh2 = product("(pi / 2^32)^2 2^g_shift", k_h2_v, 0, f_h2)
    c20, c20_shift, f_c20 = product("1/20", 1.0 / 20.0, f_h2, TRIG_FRAC)
    c6, c6_shift, f_c6 = product("1/6", 1.0 / 6.0, f_h2, TRIG_FRAC)
    inc_shift = f_ds + TRIG_FRAC - f_pos
    if inc_shift < 0:
        raise DesignError(f"fixed-point scaling: outer-loop increment format Q.{f_ds} too coarse for positions Q.{f_pos}")
    for name, v in (("beyond l_xy", p.l_xy), ("beyond l_th", p.l_th)):
        if not 0.0 <= v <= 1.0:
            raise DesignError(f"fixed-point scaling: {name} = {v!r} must lie in [0, 1]")
    l_xy, l_th = q(p.l_xy, L_FRAC), q(p.l_th, L_FRAC)
    # -- law (wheel-speed units: u = v / r, q = d omega / 2r)
    f_e = frac_for(2.0 * rg.position)
    e_shift = f_pos - f_e
    kx, kx_shift, f_kx = product("beyond.kx / r", p.kx / p.r, f_e, f_w)
    du_max = q(p.dv_max / p.r, f_w, "beyond.dv_max / r")
    dq_max = q(p.domega_max * p.d / (2.0 * p.r), f_w, "beyond.domega_max d / 2r")
    kth_v = p.kth * p.d / (2.0 * p.r)
    kth, kth_shift, f_kth2 = product("beyond.kth d / 2r", kth_v, TRIG_FRAC, f_w)
    ky_v = p.d * p.ky / 2.0
    th_term = abs(kth_v)
    if ky_v != 0.0:
        p_range = 2.0 * (p.domega_max * p.d / (2.0 * p.r) + th_term) / abs(ky_v)
        f_p = frac_for(p_range)
    else:
        p_range, f_p = math.inf, f_w
    p_shift = f_w + f_e - f_p
    if p_shift < 0:
        raise DesignError(f"fixed-point scaling: beyond.ky = {p.ky!r} gives a product format Q.{f_p} finer than "
                          f"speed x error (Q.{f_w + f_e})")
    ky, ky_shift, f_ky = product("beyond.ky d / 2", ky_v, f_p, f_w)
    dw_max = q(p.dw_max, f_w, "beyond.wheel_accel_max Ts")
    if dw_max < 0:
        raise DesignError("fixed-point scaling: beyond.wheel_accel_max must not be negative")
    params = OuterQParams(pos_frac=f_pos, speed_frac=f_w, trig_frac=TRIG_FRAC, trig_bits=rgq.trig_bits,
                          sin_table=rgq.sin_table, trig_h=rgq.trig_h, trig_h_shift=rgq.trig_h_shift,
                          trig_third=rgq.trig_third, trig_third_shift=rgq.trig_third_shift, estimator=p.estimator, ds_frac=f_ds, k_ds=k_ds,
                          k_ds_shift=k_ds_shift, k_th=k_th, k_th_shift=k_th_shift, dth_max=dth_max, g_shift=g_shift,
                          h2_frac=f_h2, k_h2=k_h2, k_h2_shift=k_h2_shift, c20=c20, c20_shift=c20_shift, c6=c6,
                          c6_shift=c6_shift, inc_shift=inc_shift, l_frac=L_FRAC, l_xy=l_xy, l_th=l_th, e_frac=f_e,
                          e_shift=e_shift, kx=kx, kx_shift=kx_shift, du_max=du_max, p_frac=f_p, p_shift=p_shift,
                          ky=ky, ky_shift=ky_shift, kth=kth, kth_shift=kth_shift, dq_max=dq_max, dw_max=dw_max,
                          scale_frac=SLEW_FRAC)
    i31, t30 = 1 << 31, design_trig(rgq.trig_bits).max_abs  # |sin|, |cos| as integers
    headroom = [
        Headroom("outer ds = k_ds sum4", _shift_hr(abs(k_ds) * in4, k_ds_shift)),
        Headroom("outer dth = k_th diff4", _shift_hr(abs(k_th) * in4, k_th_shift)),
        Headroom("outer dth^2", _shift_hr(dth_max * dth_max, g_shift)),
        Headroom("outer h^2 = k_h2 g", _shift_hr(abs(k_h2) * g_max, k_h2_shift)),
        Headroom("outer g fits int32", g_max, INT32_MAX),
        Headroom("outer ch cos + x", (i31 * t30 >> inc_shift) + 1 + POS_LIMIT),
        Headroom("outer fix: x + l (x_f - x)", POS_LIMIT + 2 * POS_LIMIT),
        Headroom("outer fix: l hi (62-bit difference split at 2^30)", (1 << L_FRAC) * ((2 * POS_LIMIT) >> 30)),
        Headroom("outer position difference (+ rounding)", _shift_hr(2 * POS_LIMIT, e_shift)),
        Headroom("outer robot-frame rotation", _shift_hr(2 * t30 * i31, TRIG_FRAC)),
        Headroom("outer kx e_x", _shift_hr(abs(kx) * i31, kx_shift)),
        Headroom("outer u_d e_y", _shift_hr(i31 * i31, p_shift)),
        Headroom("outer ky p + kth sin", _shift_hr(abs(ky) * i31, ky_shift) + _shift_hr(abs(kth) * t30, kth_shift)),
        Headroom("outer su cos e_th", _shift_hr(2 * i31 * t30, TRIG_FRAC + 1)),
        Headroom("outer slew: dw_max << 30 + big / 2", (abs(dw_max) << SLEW_FRAC) + i31),
        Headroom("outer slew: d s", _shift_hr((2 * i31) * (1 << SLEW_FRAC), SLEW_FRAC)),
    ]
    # -- bounds (docs/fixed_point.md). Admissible: |w| <= speed, |dth| <= OUTER_DTH_MAX (the clamp
    # inactive), position errors <= OUTER_ERROR_RANGE; inputs on the grid (the float twin gets the
    # dequantized values, so the boundary's quantization is not counted).
    half = _half
    s4 = 4.0 * rg.speed
    d_ds = _err(k_ds_v, k_ds, f_kds) * s4 + half(f_ds)
    ds_max = k_ds_v * s4
    d_dth = (_err(k_th_v, k_th, f_kth) * s4 + 0.5) / BAM_PER_RAD  # [rad]
    d_h = 0.5 * d_dth
    d_g_rel = 2.0 ** (g_shift - 1) * (math.pi / 2.0 ** 32) ** 2  # g rounding, as h^2 [rad^2]
    d_h2 = 2.0 * h_max * d_h + d_g_rel + _err(k_h2_v, k_h2, f_kh2) * g_max + half(f_h2)
    d_sinc = d_h2 / 6.0 * (1.0 + 1.0 / 20.0) + (_err(1 / 20, c20, f_c20) + _err(1 / 6, c6, f_c6)) * h_max ** 2 \
        + 3.0 * half(TRIG_FRAC) + h_max ** 6 / 5040.0
    d_ch = d_ds + ds_max * d_sinc + half(f_ds)
    d_c = d_h + 0.5 / BAM_PER_RAD  # heading of the chord
    d_inc = d_ch + ds_max * (trig_err + d_c) + half(f_pos)
    est_xy = Bound(d_inc + FLOAT_SLACK, 0.0, "m", "one estimator step from the same state, per coordinate; "
                   "|mean wheel-speed difference| within the dth clamp")
    est_theta = Bound(0.0, d_dth + FLOAT_SLACK, "rad", "odometry heading from the same start: grows linearly")
    E, W = OUTER_ERROR_RANGE, rg.speed
    d_dxy = half(f_e)
    d_e = 2.0 * (trig_err * E + d_dxy) + half(f_e)
    d_du = abs(kx) * 2.0 ** -f_kx * d_e + _err(p.kx / p.r, kx, f_kx) * E + half(f_w)
    d_p = W * d_e + E * half(f_w) + half(f_p)
    d_dq = abs(ky) * 2.0 ** -f_ky * d_p + _err(ky_v, ky, f_ky) * W * E + half(f_w) \
        + abs(kth) * 2.0 ** -f_kth2 * trig_err + _err(kth_v, kth, f_kth2) + half(f_w)
    d_u = W * trig_err + half(f_w)
    d_t = d_u + d_du + half(f_w) + d_dq  # each target wheel speed
    d_law = 2.0 * d_t + 2.0 * W * 2.0 ** -(SLEW_FRAC + 1) + half(f_w) + 2.0 ** -f_w
    law = Bound(d_law + FLOAT_SLACK, 0.0, "rad/s", f"one law step from the same slew state; |w| <= speed, "
                f"|position error| <= {E:g} m")
    bounds = OuterBounds(est_xy=est_xy, est_theta=est_theta, law=law)
    formats = [QFormat("outer increment", f_ds), QFormat("outer h2", f_h2), QFormat("outer error", f_e),
               QFormat("outer u e_y", f_p)]
    return params, bounds, headroom, formats


# ---- the whole design ----------------------------------------------------------------------------

@dataclass(frozen=True)
class FixedOptions:
    """The generator's choices for the tables (`ddtrack codegen --trig-bits/--lut-sub/--lut-word`)."""

    trig_bits: int | None = None  # sine table intervals 2**trig_bits (None: smallest with error <= TRIG_ERROR)
    lut_sub: int = LUT_SUB  # FLC LUT cells per MF interval
    lut_word: int = LUT_WORD  # FLC LUT entries: 16 or 32 bits


def scale(cfg, fw: FirmwareParams, ad: np.ndarray, bd: np.ndarray, ranges: SignalRanges | None = None,
          options: FixedOptions | None = None) -> tuple[FixedParams, ScalingReport]:
    """Q formats and integer parameters for `fw` (float parameters from `codegen.design`)."""
    rg = ranges or SignalRanges.from_robot(cfg)
    f_w = frac_for(2.0 * rg.speed)  # speeds and speed errors share one format
    f_i = frac_for(fw.lqr.i_per_w * rg.speed + rg.current)  # currents and current errors
    f_v = frac_for(rg.volt)
    opt = options or FixedOptions()
    rg_p, rg_b, rg_h, rg_f, trig_err = design_refgen(fw, rg, f_w, opt.trig_bits)
    lqr_p, lqr_b, lqr_h, k, k_q, rho, rho_q = design_lqr(fw, rg, f_w, f_i, f_v, ad, bd)
    pid_p, pid_b, pid_h, pid_f, pid_gains = design_pid(fw, rg, f_w, f_v)
    flc_p, flc_b, flc_h, flc_f, d_min, _ = design_flc(fw, f_w, f_v, opt.lut_sub, opt.lut_word)
    lqi_p = lqi_b = lqi_facts = None
    lqi_h, lqi_f = [], []
    if fw.lqi is not None:
        lqi_p, lqi_b, lqi_h, lqi_f, lqi_facts = design_lqi(fw, rg, f_w, f_i, f_v, ad, bd)
    out_p, out_b, out_h, out_f = None, None, [], []
    if fw.outer is not None:
        out_p, out_b, out_h, out_f = design_outer(fw, rg, f_w, rg_p, trig_err)
    lqg_p, lqg_b, lqg_facts = {}, {}, {}
    for which in ("lqg", "lqgi"):
        if getattr(fw, which) is not None:
            lqg_p[which], lqg_b[which], h_, f_, lqg_facts[which] = design_lqg(fw, rg, f_w, f_i, f_v, ad, bd, which)
            out_h = out_h + h_
            out_f = out_f + [f for f in f_ if f.name != "lqgi torque"]
    formats = (QFormat("speed", f_w), QFormat("current", f_i), QFormat("volt", f_v), *rg_f, *pid_f, *flc_f,
               QFormat("lqr accumulator", lqr_p.acc_frac, 64), QFormat("pid accumulator", pid_p.acc_frac, 64), *lqi_f,
               *out_f)
    headroom = tuple(rg_h + lqr_h + pid_h + flc_h + lqi_h + out_h)
    bad = [h.name for h in headroom if not h.holds]
    if bad:
        raise DesignError(f"fixed-point scaling: no int64 headroom for {', '.join(bad)}")
    fx = FixedParams(formats=formats, refgen=rg_p, lqr=lqr_p, pid=pid_p, flc=flc_p, lqi=lqi_p, outer=out_p,
                     lqg=lqg_p.get("lqg"), lqgi=lqg_p.get("lqgi"))
    bounds = {"refgen": rg_b, "lqr": lqr_b, "pid": pid_b, "flc": flc_b}
    if lqi_b is not None:
        bounds["lqi"] = lqi_b
    bounds.update(lqg_b)
    if out_b is not None:
        bounds.update({"outer_est_xy": out_b.est_xy, "outer_est_theta": out_b.est_theta, "outer_law": out_b.law})
    report = ScalingReport(ranges=rg, formats=formats, headroom=headroom, k=k, k_q=k_q, rho=rho, rho_q=rho_q,
                           pid_gains_q=pid_gains, bounds=bounds, trig_error=trig_err, flc_d_min=d_min, lqi=lqi_facts,
                           lqg=lqg_facts or None)
    return fx, report


# ---- LQG (lqg, lqgi) -------------------------------------------------------------------------------

@dataclass(frozen=True)
class LqgScaling:
    """The quantized estimator and law, and the loops they give."""

    f_q: np.ndarray  # the estimator's F, g, M as the fixed filter applies them
    g_q: np.ndarray
    m_q: np.ndarray
    rho_est: float  # spectral radius of F
    rho_est_q: float  # ... of F_q
    k: np.ndarray
    k_q: np.ndarray
    torque_range: float  # admissible |tau^| [N m]
    d_est: tuple[float, ...]  # one-step error bound of the estimate [w rad/s, I A, tau N m] from the same state
    d_s: float  # ... of an integral state [rad] (0 without the integral)


def _row_acc(name: str, vals: list[float], fracs: list[int], f_out: int) -> tuple[list[int], int, int, int]:
    """One int64 row sum(v_c x_c), x_c in Q.fracs[c], rounded into Q.f_out: (coefs, acc_frac, shift, worst)."""
    f_acc = min(coef_frac(v) + f for v, f in zip(vals, fracs))
    while True:
        cq = [q(v, f_acc - f) for v, f in zip(vals, fracs)]
        shift = f_acc - f_out
        worst = sum(abs(c) for c in cq) * (1 << 31) + ((1 << (shift - 1)) if shift > 0 else 0)
        if worst <= INT64_MAX and shift >= 0:
            return cq, f_acc, shift, worst
        if shift < 0:
            raise DesignError(f"fixed-point scaling: {name} needs an accumulator fraction {f_acc} below its "
                              f"output format's {f_out}: too large for the fixed-point formats")
        f_acc -= 1


def design_lqg(fw: FirmwareParams, rg: SignalRanges, f_w: int, f_i: int, f_v: int, ad, bd, which: str = "lqg"):
    """LQG: per wheel three estimator rows (int64 each), then the LQR or LQI row on the estimate.

    The torque format holds km x the admissible current (the largest torque the motor can make).
    The bound follows the estimator's and the law's errors through the loop they form (the
    estimate reads the controller's own previous output) componentwise: SeqBound."""
    p = getattr(fw, which)
    e = p.est
    f_m, g_m, m_m = (np.array(e.f).reshape(3, 3), np.array(e.g).reshape(3, 1), np.array(e.m).reshape(3, 2))
    t_range = rg.current / p.i_per_tau  # km x admissible current
    # The estimator rows' input ranges (the admissible box; the bound below uses them too): |w^| <= speed,
    # |I^| <= current, |tau^| <= torque range, |u| <= u_max, |y| admissible. The torque format holds one step
    # from anywhere in the box, not only the box: an estimate at -W that reads +W moves tau^ to 42 N m.
    rng = [rg.speed, rg.current, t_range, p.u_max, rg.speed, rg.current]
    coefs = np.hstack([f_m, g_m, m_m])
    f_t = frac_for(max(t_range, float(np.abs(coefs[2]) @ np.array(rng))))
    fr_in = [f_w, f_i, f_t, f_v, f_w, f_i]
    fr_out = [f_w, f_i, f_t]
    est, est_acc, est_shift, heads = [], [], [], []
    for j in range(3):
        cq, fa, sh, worst = _row_acc(f"{which} estimator row {j}", list(coefs[j]), fr_in, fr_out[j])
        est += cq
        est_acc.append(fa)
        est_shift.append(sh)
        heads.append(Headroom(f"{which} estimator row {('w', 'I', 'tau')[j]}", worst))
    coefs_q = np.array([est[6 * j + c] * 2.0 ** -(est_acc[j] - fr_in[c]) for j in range(3) for c in range(6)]
                       ).reshape(3, 6)
    f_q = coefs_q[:, :3]
    rho_e = float(max(abs(np.linalg.eigvals(f_m))))
    rho_eq = float(max(abs(np.linalg.eigvals(f_q))))
    if not rho_eq < 1.0:
        raise DesignError(f"quantized {which} estimator is not stable (spectral radius {rho_eq:.6f})")
    (ipw, ipt), f_id, id_shift, id_worst = _row_acc(f"{which} I_d", [p.i_per_w, p.i_per_tau], [f_w, f_t], f_i)
    heads.append(Headroom(f"{which} I_d = i_per_w w_d + i_per_tau tau (+ rounding)", id_worst))
    n = 6 if p.integral else 4
    k = np.array(p.k, dtype=float).reshape(2, n)
    f_s = frac_for(p.s_max) if p.integral else 0
    col_frac = [f_w, f_w, f_i, f_i] + ([f_s, f_s] if p.integral else [])
    ts_q = ts_shift = s_max_q = 0
    f_ts = 0
    if p.integral:
        if not (math.isfinite(p.s_max) and p.s_max > 0.0):
            raise DesignError(f"fixed-point scaling: {which} integral limit s_max = {p.s_max!r} must be finite and > 0")
        ts_q, ts_shift, f_ts = product(f"control.Ts ({which} integral)", p.ts, f_w, f_s)
        s_max_q = q(p.s_max, f_s, f"{which} s_max")
    rows_q, accs, worsts = [], [], []
    # both rows share one accumulator fraction (c_ff, c_tau shared)
    vals = [[p.u_per_w, p.u_per_tau] + list(k[r]) for r in range(2)]
    fr = [f_w, f_t] + col_frac
    f_acc = min(min(coef_frac(v) + f for v, f in zip(vals[r], fr)) for r in range(2))
    while True:
        rq = [[q(v, f_acc - f) for v, f in zip(vals[r], fr)] for r in range(2)]
        shift = f_acc - f_v
        worst = max(sum(abs(c) for c in rq[r]) for r in range(2)) * (1 << 31) + ((1 << (shift - 1)) if shift > 0 else 0)
        if shift < 0:
            raise DesignError(f"fixed-point scaling: the {which} gain (max |K| = {np.abs(k).max():.6g}) needs an "
                              f"accumulator fraction {f_acc} below the volt format's {f_v}")
        if worst <= INT64_MAX:
            break
        f_acc -= 1
    heads.append(Headroom(f"{which} accumulator", worst))
    c_ff, c_tau = rq[0][0], rq[0][1]
    kq = rq[0][2:] + rq[1][2:]
    k_q = np.array([kq[i] * 2.0 ** -(f_acc - col_frac[i % n]) for i in range(2 * n)]).reshape(2, n)
    if p.integral:
        ts_e = abs(ts_q) * (1 << 31) + ((1 << (ts_shift - 1)) if ts_shift > 0 else 0)
        heads += [Headroom(f"{which} Ts e (+ rounding)", ts_e),
                  Headroom(f"{which} integral update s + ds", (1 << 31) + (ts_e >> ts_shift))]
    params = LqgQParams(speed_frac=f_w, current_frac=f_i, volt_frac=f_v, torque_frac=f_t, est=tuple(est),
                        est_acc_frac=tuple(est_acc), est_shift=tuple(est_shift), i_per_w=ipw, i_per_tau=ipt,
                        id_shift=id_shift, id_acc_frac=f_id, c_ff=c_ff, c_tau=c_tau, k=tuple(kq), acc_frac=f_acc,
                        acc_shift=shift, u_max=q(p.u_max, f_v, "control.u_max"), integral=p.integral,
                        integ_frac=f_s, ts=ts_q, ts_shift=ts_shift, s_max=s_max_q)
    # ---- bound. Error state per wheel [w^, I^, tau^] (+ s with the integral), both wheels.
    d_in = [0.0, 0.0, 0.0, 0.0, _half(f_w), _half(f_i)]  # the measurement's quantization
    d_est = np.zeros(3)
    for j in range(3):
        for c in range(6):
            d_est[j] += abs(coefs[j, c] - coefs_q[j, c]) * rng[c] + abs(coefs_q[j, c]) * d_in[c]
        d_est[j] += _half(fr_out[j]) + FLOAT_SLACK
    ns = 3 + (1 if p.integral else 0)  # error states per wheel
    dim = 2 * ns
    # I_d error: |ipw_q| half(f_w) (the reference's quantization) + coefficient errors + |ipt_q| e_tau + half
    ipw_r, ipt_r = ipw * 2.0 ** -(f_id - f_w), ipt * 2.0 ** -(f_id - f_t)
    d_id = abs(ipw_r) * _half(f_w) + abs(p.i_per_w - ipw_r) * rg.speed + abs(p.i_per_tau - ipt_r) * t_range + _half(f_i)
    cff_r, ctau_r = c_ff * 2.0 ** -(f_acc - f_w), c_tau * 2.0 ** -(f_acc - f_t)
    # output row r: u error <= d_u + sum over error states of h[r] e
    h = np.zeros((2, dim))
    d_u = 0.0
    for r in range(2):
        du = abs(cff_r) * _half(f_w) + abs(p.u_per_w - cff_r) * rg.speed + abs(p.u_per_tau - ctau_r) * t_range
        du += _half(f_v) + _err(p.u_max, params.u_max, f_v) + FLOAT_SLACK
        for wheel in range(2):
            o = ns * wheel
            kw, ki = abs(k_q[r, wheel]), abs(k_q[r, 2 + wheel])
            h[r, o + 0] += kw  # e_w = w_d - w^
            h[r, o + 1] += ki  # e_i = I_d - I^
            h[r, o + 2] += ki * abs(ipt_r) + (abs(ctau_r) if wheel == r else 0.0)
            du += kw * _half(f_w) + ki * d_id
            du += abs(k[r, wheel] - k_q[r, wheel]) * 2.0 * rg.speed
            du += abs(k[r, 2 + wheel] - k_q[r, 2 + wheel]) * (p.i_per_w * rg.speed + rg.current + rg.current)
            if p.integral:
                h[r, o + 3] += abs(k_q[r, 4 + wheel])
                du += abs(k[r, 4 + wheel] - k_q[r, 4 + wheel]) * p.s_max
        d_u = max(d_u, du)
    # One step from the same state (estimate, integral states, previous output): the estimate's
    # error is d_est (coefficients x ranges, the measurement's quantization, rounding), the
    # integral's d_s, and the output's d_u plus the law's gains on those.
    d_vec = np.zeros(dim)
    for wheel in range(2):
        o = ns * wheel
        d_vec[o:o + 3] = d_est
        if p.integral:
            ts_r = ts_q * 2.0 ** -f_ts
            d_vec[o + 3] = abs(ts_r) * (_half(f_w) + d_est[0]) + abs(p.ts - ts_r) * 2.0 * rg.speed + _half(f_s) \
                + _err(p.s_max, s_max_q, f_s)
    h_now = h.copy()
    if p.integral:  # the output reads the integral states before their update
        for wheel in range(2):
            h_now[:, ns * wheel + 3] = 0.0
    bound = Bound(d_u + float(np.max(h_now @ d_vec)), 0.0, "V",
                  "per output, one step from the same state (estimate, integral states and previous output). "
                  "Excludes steps whose float output lies within the bound of a limit (anti-windup decision)")
    # The next step's integral states differ by at most d_s (their own bound, for the sequence tests).
    d_s = float(d_vec[3]) if p.integral else 0.0
    formats = [QFormat(f"{which} torque", f_t), QFormat(f"{which} accumulator", f_acc, 64)]
    if p.integral:
        formats.insert(1, QFormat(f"{which} integral", f_s))
    facts = LqgScaling(f_q=f_q, g_q=coefs_q[:, 3], m_q=coefs_q[:, 4:], rho_est=rho_e, rho_est_q=rho_eq, k=k, k_q=k_q,
                       torque_range=t_range, d_est=tuple(float(x) for x in d_est), d_s=d_s)
    return params, bound, heads, formats, facts
