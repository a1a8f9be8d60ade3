"""Frozen firmware parameters: exactly the numbers the C header carries.

Offline design (`codegen.design`) builds these; the firmware only reads them.
Plain floats and tuples, no numpy: this is what an MCU would hold in flash.
"""
from __future__ import annotations

from dataclasses import dataclass

# Term order of every fuzzy universe: NB NM NS Z PS PM PB -> 0..6.
FUZZY_TERMS = ("NB", "NM", "NS", "Z", "PS", "PM", "PB")


@dataclass(frozen=True, slots=True)
class RefGenParams:
    """Least-squares wheel-speed reference (paper eq. 7, SPEC section 2)."""

    ts: float  # control period [s]
    r: float  # wheel radius [m]
    d: float  # wheel separation [m]


@dataclass(frozen=True, slots=True)
class LqrParams:
    """U = U_d + K (X_d - X), X = [w_r, w_l, I_r, I_l] (SPEC eq. 16-18, sign fixed)."""

    k: tuple[float, ...]  # 2x4 gain, row-major
    i_per_w: float  # steady-state current per wheel speed, B / km [A s/rad]
    u_per_w: float  # feedforward voltage per wheel speed, kb + Ra B / km [V s/rad]
    u_max: float  # output limit [V], symmetric


@dataclass(frozen=True, slots=True)
class PidParams:
    """Simulink discrete PID, parallel form, forward-Euler integrator and filter."""

    kp: float
    ki: float
    kd: float
    n: float  # derivative filter coefficient [1/s]
    ts: float
    u_min: float
    u_max: float


@dataclass(frozen=True, slots=True)
class FlcParams:
    """Mamdani FLC, Table I rules, evenly spaced triangular MFs with shoulders."""

    e_max: float  # half-width of the E universe [rad/s]
    de_max: float  # half-width of the dE universe [rad/s per step]
    out_max: float  # half-width of the output universe [V] (or [V per step] if incremental)
    rules: tuple[tuple[int, ...], ...]  # rules[iE][idE] -> output term, all in NB..PB order
    resolution: int  # centroid samples at the midpoints of `resolution` equal cells
    incremental: bool  # True: V(k) = sat(V(k-1) + out) (fuzzy-PI); False: V(k) = sat(out)
    u_max: float  # output voltage limit [V], symmetric


@dataclass(frozen=True, slots=True)
class LqiParams:
    """LQR with an integral state per wheel (the project's own, SPEC section 4).

    s(k+1) = sat(s(k) + Ts (w_d - w_meas), s_max) per wheel (held while that output is
    saturated and the step would push it further); U = U_d + K [X_d - X; s].
    """

    k: tuple[float, ...]  # 2x6 gain, row-major, on [e_wr, e_wl, e_ir, e_il, s_r, s_l]
    i_per_w: float  # B / km [A s/rad]
    u_per_w: float  # kb + Ra B / km [V s/rad]
    ts: float  # control period [s]
    u_max: float  # output limit [V], symmetric
    s_max: float  # integral-state limit [rad], symmetric: the integral alone can ask for at most u_max


@dataclass(frozen=True, slots=True)
class WheelEstimatorParams:
    """Steady-state Kalman filter of one wheel's motor, x = [w, I, tauL] (both wheels share it).

    x(k) = F x(k-1) + g u(k-1) + M y(k), y = [w_meas, I_meas], u = the voltage applied last period
    (after saturation): the predict-correct filter x_p = A x + b u, x = x_p + M (y - C x_p) written
    as one affine map, F = (I - M C) A, g = (I - M C) b.
    """

    f: tuple[float, ...]  # 3x3, row-major
    g: tuple[float, ...]  # 3
    m: tuple[float, ...]  # 3x2, row-major


@dataclass(frozen=True, slots=True)
class LqgParams:
    """LQR (integral=False) or LQI (integral=True) on the wheel estimates (the project's own).

    U = U_d + K [w_d - w^, I_d - I^ (, s)], I_d = (B w_d + tau^) / km, U_d = kb w_d + Ra I_d;
    with the integral, s(k+1) = sat(s(k) + Ts (w_d - w^), s_max) and the LQI's anti-windup.
    """

    est: WheelEstimatorParams
    k: tuple[float, ...]  # 2x4 (LQR) or 2x6 (LQI), row-major, on [e_wr, e_wl, e_ir, e_il(, s_r, s_l)]
    i_per_w: float  # B / km [A s/rad]
    u_per_w: float  # kb + Ra B / km [V s/rad]
    i_per_tau: float  # 1 / km [A / N m]: the estimated load torque's steady-state current
    u_per_tau: float  # Ra / km [V / N m]
    integral: bool
    ts: float  # control period [s]
    u_max: float  # output limit [V], symmetric
    s_max: float  # integral-state limit [rad] (integral only; 0 otherwise)


# Pose estimator options of the outer loop.
ESTIMATOR_ODOMETRY = 0  # dead reckoning from the measured wheel speeds
ESTIMATOR_EXTERNAL = 1  # odometry corrected by an external pose fix each period


@dataclass(frozen=True, slots=True)
class OuterParams:
    """Pose-tracking outer loop: Kanayama-type law on robot-frame errors plus its pose estimate.

    v = v_d cos e_th + kx e_x,  omega = omega_d + v_d ky e_y + kth sin e_th,
    with the corrections kx e_x and v_d ky e_y + kth sin e_th each clamped, and each
    wheel-speed reference slew-limited.
    """

    ts: float  # control period [s]
    r: float  # wheel radius [m]
    d: float  # wheel separation [m]
    kx: float  # [1/s]
    ky: float  # [1/m^2]
    kth: float  # [1/s]
    dv_max: float  # limit of the speed correction [m/s]
    domega_max: float  # limit of the turn-rate correction [rad/s]
    dw_max: float  # slew limit of each wheel-speed reference per period [rad/s]
    estimator: int  # ESTIMATOR_ODOMETRY or ESTIMATOR_EXTERNAL
    l_xy: float  # external fix: correction gain on x, y per period (0..1]
    l_th: float  # external fix: correction gain on theta per period (0..1]


@dataclass(frozen=True, slots=True)
class FirmwareParams:
    """Everything the firmware uses, one object."""

    refgen: RefGenParams
    lqr: LqrParams
    pid: PidParams
    flc: FlcParams
    fixed: "FixedParams | None" = None  # from codegen.scaling; None: float firmware only
    lqi: LqiParams | None = None  # the project's own controllers (SPEC section 4)
    outer: OuterParams | None = None
    lqg: LqgParams | None = None  # LQR on the wheel estimates (lqg)
    lqgi: LqgParams | None = None  # LQI on the wheel estimates (lqgi)


# ---- fixed point -------------------------------------------------------------------------------
# Produced by `codegen.scaling` from signal ranges; the integers below are exactly what the C
# header carries. Every shift is a rounding right shift ('Nearest') unless named `lshift`.

ROUNDING = "Nearest"  # MATLAB fi RoundingMethod: to nearest, ties toward +inf
OVERFLOW = "Saturate"  # MATLAB fi OverflowAction


@dataclass(frozen=True, slots=True)
class QFormat:
    """Signed fixed point: the integer q stands for q * 2**-frac, stored in `word` bits."""

    name: str
    frac: int
    word: int = 32
    rounding: str = ROUNDING
    overflow: str = OVERFLOW

    @property
    def lsb(self) -> float:
        return 2.0 ** -self.frac

    @property
    def max_int(self) -> int:
        return (1 << (self.word - 1)) - 1

    @property
    def max_real(self) -> float:
        return self.max_int * self.lsb

    @property
    def q(self) -> str:
        """Q notation Qm.n, m integer bits excluding the sign (negative m: value < 2**m)."""
        return f"Q{self.word - 1 - self.frac}.{self.frac}"

    @property
    def numerictype(self) -> str:
        return f"numerictype(1, {self.word}, {self.frac})"


@dataclass(frozen=True, slots=True)
class RefGenQParams:
    """Fixed reference generator: positions, binary angles, a quarter-wave sine table."""

    pos_frac: int  # x, y: int64
    speed_frac: int  # output wheel speeds
    trig_frac: int  # sine table values (Q1.30)
    trig_bits: int  # the table has 2**trig_bits intervals over [0, pi/2]
    sin_table: tuple[int, ...]  # 2**trig_bits + 1 entries
    trig_h: int  # 2 pi / 2**32: binary-angle offset from the nearest node -> rad (trig_frac)
    trig_h_shift: int
    trig_third: int  # 1/3 (trig_frac -> trig_frac)
    trig_third_shift: int
    s_frac: int  # dx, dy and the displacement along the heading
    d_shift: int  # position difference (int64, pos_frac) -> dx (s_frac)
    a_lin: int  # 1/(r Ts)
    a_lin_shift: int  # s * a_lin -> speed
    a_rot: int  # d/(2 r Ts) per binary-angle unit
    a_rot_shift: int  # dtheta (BAM) * a_rot -> speed


@dataclass(frozen=True, slots=True)
class LqrQParams:
    """u_r = c_ff w_rd + K0 e_w,r + K1 e_w,l + K2 e_i,r + K3 e_i,l in one int64 accumulator."""

    speed_frac: int
    current_frac: int
    volt_frac: int
    i_per_w: int
    i_per_w_shift: int  # w (speed) * i_per_w -> current
    c_ff: int  # u_per_w, frac acc_frac - speed_frac
    k: tuple[int, ...]  # 2x4 row-major; columns 0,1 frac acc_frac - speed_frac, 2,3 acc_frac - current_frac
    acc_frac: int
    acc_shift: int  # accumulator -> volt
    u_max: int  # volt


@dataclass(frozen=True, slots=True)
class LqiQParams:
    """LQR row plus K s on the integral states in one int64 accumulator; s(k+1) = clamp(s + rnd(Ts e), +-s_max)."""

    speed_frac: int
    current_frac: int
    volt_frac: int
    integ_frac: int  # the integral states s_r, s_l [rad]
    i_per_w: int
    i_per_w_shift: int  # w (speed) * i_per_w -> current
    c_ff: int  # u_per_w, frac acc_frac - speed_frac
    k: tuple[int, ...]  # 2x6 row-major; columns 0,1 frac acc_frac - speed_frac, 2,3 acc_frac - current_frac,
    #                     4,5 acc_frac - integ_frac
    acc_frac: int
    acc_shift: int  # accumulator -> volt
    u_max: int  # volt
    ts: int  # control period Ts
    ts_shift: int  # e (speed) * ts -> integ
    s_max: int  # integral-state limit (integ format)


@dataclass(frozen=True, slots=True)
class LqgQParams:
    """Fixed LQG (lqg or lqgi, firmware_py/lqg_fixed.py): per wheel the estimator rows
    x_j = sat32(rnd(est[j] . [w, I, tau, u, y_w, y_i] >> est_shift[j])) in int64, then the law
    (LQR row or LQI row) on the estimate, the estimated torque in the feedforward."""

    speed_frac: int
    current_frac: int
    volt_frac: int
    torque_frac: int  # the load-torque estimate [N m]
    est: tuple[int, ...]  # 3x6 row-major: rows w, I, tau; columns w, I, tau (F), u (g), y_w, y_i (M)
    est_acc_frac: tuple[int, ...]  # per row: the accumulator fraction
    est_shift: tuple[int, ...]  # per row: accumulator -> the state's format
    i_per_w: int  # I_d = sat32(rnd((i_per_w w_d + i_per_tau tau) >> id_shift))
    i_per_tau: int
    id_shift: int
    id_acc_frac: int
    c_ff: int  # u_per_w, frac acc_frac - speed_frac
    c_tau: int  # u_per_tau, frac acc_frac - torque_frac
    k: tuple[int, ...]  # 2x4 or 2x6 row-major, columns as the LQR's (LQI's)
    acc_frac: int
    acc_shift: int  # accumulator -> volt
    u_max: int  # volt
    integral: bool
    integ_frac: int  # the integral states (integral only)
    ts: int  # Ts, e (speed) * ts -> integ (integral only)
    ts_shift: int
    s_max: int  # integral-state limit (integ format; integral only)


@dataclass(frozen=True, slots=True)
class PidQParams:
    """PID with explicit integrator (integ format) and derivative-filter state (filt format)."""

    speed_frac: int
    volt_frac: int
    filt_frac: int  # kd e and the filter state F
    integ_frac: int  # integrator I [V]
    kd: int
    kd_shift: int  # e * kd -> filt
    n_ts: int  # N Ts
    n_ts_shift: int  # (kd e - F) * N Ts -> filt
    ki_ts: int  # ki Ts
    ki_ts_shift: int  # e * ki Ts -> integ
    kp: int  # frac acc_frac - speed_frac
    n: int  # frac acc_frac - filt_frac
    integ_lshift: int  # integ << integ_lshift has frac acc_frac
    acc_frac: int
    acc_shift: int  # accumulator -> volt
    u_min: int
    u_max: int
    integ_max: int  # design bound on |I| (documentation; the state saturates at int32)


@dataclass(frozen=True, slots=True)
class FlcQParams:
    """Fixed FLC: exact Mamdani evaluation and the control-surface LUT fast path."""

    speed_frac: int
    volt_frac: int
    mu_frac: int  # memberships and rule strengths, 1.0 = 1 << mu_frac
    e_off: int  # e_max (speed)
    e_scale: int  # 3 / e_max
    e_shift: int  # (e + e_max) * e_scale -> position on the term axis (mu_frac)
    de_off: int
    de_scale: int
    de_shift: int
    rules: tuple[tuple[int, ...], ...]
    grid_j: tuple[int, ...]  # per centroid sample: lower output term
    grid_lo: tuple[int, ...]  # its membership (mu_frac); the upper term's is 1 - lo
    out_scale: int  # out_max / resolution, frac volt_frac + out_scale_frac
    out_scale_frac: int
    incremental: bool
    u_max: int  # volt
    # LUT: the control surface on a (E, dE) grid through every MF peak, sub cells per MF interval
    # (flc_fixed.py: pos = (clamp(x + off, 0, top) * scale) >> 32, shift fraction bits).
    lut_n_e: int
    lut_n_de: int
    lut_e_scale: int  # unsigned 32-bit multiplier: (n_e - 1) 2^(shift + 32) / (2 e_off)
    lut_e_shift: int  # fraction bits of the E position (the interpolation weight t)
    lut_de_scale: int
    lut_de_shift: int
    lut_e_top: int  # clamp of x = e + e_off: the last x whose position is before the last node
    lut_de_top: int
    lut: tuple[int, ...]  # row-major [iE][idE], lut format (volt_frac - lut_lshift fraction bits)
    lut_word: int = 32  # storage word of the LUT entries: 16 or 32
    lut_lshift: int = 0  # lut format -> volt format: x * 2**lut_lshift


@dataclass(frozen=True, slots=True)
class OuterQParams:
    """Fixed outer loop (docs/fixed_point.md): int64 positions, binary angles, speeds in the speed format.

    The law works in wheel-speed units: u = v / r and q = (d / 2r) omega, so w_r,l = u +- q.
    """

    pos_frac: int  # x, y of poses and of the estimate (int64), the reference generator's
    speed_frac: int
    trig_frac: int  # sine table values (the reference generator's table)
    trig_bits: int
    sin_table: tuple[int, ...]
    trig_h: int  # the reference generator's sine constants (shared)
    trig_h_shift: int
    trig_third: int
    trig_third_shift: int
    estimator: int  # ESTIMATOR_ODOMETRY or ESTIMATOR_EXTERNAL (the designed default)
    # estimator: ds = rnd(k_ds sum4), dth = clamp(rnd(k_th diff4)), sums of the last two samples
    ds_frac: int  # path increment ds and ch = ds sinc(h)
    k_ds: int  # r Ts / 4 (sum of four speed samples -> ds)
    k_ds_shift: int
    k_th: int  # r Ts / (2 d) per binary-angle unit (difference of four samples -> dth, BAM)
    k_th_shift: int
    dth_max: int  # clamp of |dth| per period (BAM): the sinc series needs no division below it
    g_shift: int  # dth^2 >> g_shift fits int32
    h2_frac: int  # h^2, h = dth / 2 [rad^2]
    k_h2: int  # (pi / 2^32)^2 2^g_shift: g -> h^2
    k_h2_shift: int
    c20: int  # 1/20: h^2 -> Q1.30
    c20_shift: int
    c6: int  # 1/6: h^2 (1 - h^2/20) -> Q1.30
    c6_shift: int
    inc_shift: int  # ch (ds_frac) * cos (trig_frac) -> position (pos_frac)
    l_frac: int  # fix gains, 1.0 = 1 << l_frac
    l_xy: int
    l_th: int
    # law
    e_frac: int  # position errors dx, dy, e_x, e_y [m]
    e_shift: int  # position difference (pos_frac, int64) -> e_frac
    kx: int  # kx / r: e_x -> du (speed)
    kx_shift: int
    du_max: int  # dv_max / r (speed)
    p_frac: int  # u_d e_y [rad m / s], saturated beyond where the turn clamp decides alone
    p_shift: int  # u_d (speed) * e_y (e_frac) -> p_frac
    ky: int  # d ky / 2: p -> dq (speed)
    ky_shift: int
    kth: int  # kth d / (2 r): sin e_th (trig_frac) -> dq (speed)
    kth_shift: int
    dq_max: int  # domega_max d / (2 r) (speed)
    dw_max: int  # slew limit per period (speed)
    scale_frac: int  # the slew factor dw_max / big, Q1.scale_frac


@dataclass(frozen=True, slots=True)
class FixedParams:
    formats: tuple[QFormat, ...]  # every stored quantity, for the docs and the C header
    refgen: RefGenQParams
    lqr: LqrQParams
    pid: PidQParams
    flc: FlcQParams
    lqi: LqiQParams | None = None  # None: parameters without an LQI design
    outer: OuterQParams | None = None  # the pose-tracking outer loop (None: no outer-loop gains)
    lqg: LqgQParams | None = None  # LQG controllers (None: no LQG design)
    lqgi: LqgQParams | None = None

    def format(self, name: str) -> QFormat:
        for f in self.formats:
            if f.name == name:
                return f
        raise KeyError(name)
