"""Fixed-point FLC: exact Mamdani evaluation, and the control-surface LUT fast path.

Exact path, per wheel, the float algorithm of `flc.py` in integers
(memberships and strengths in mu format, 1.0 = ONE = 1 << mu_frac):

    pos  = clamp(rnd(sat32(x + x_max) * (3 / x_max)), 0, 6 ONE)   position on the term axis
    i    = min(pos >> mu_frac, 5); f = pos - (i << mu_frac)       terms i, i+1 with 1 - f, f
    s[t] = MAX over the (at most four) firing rules of MIN(mu_E, mu_dE)
    mu_m = MAX(MIN(s[j_m], lo_m), MIN(s[j_m + 1], ONE - lo_m))   at the centroid samples
    num  = sum mu_m k_m, k_m = 2m + 1 - M (x_m = k_m out_max / M);  den = sum mu_m   (int64, exact)
           (the sums skip the samples whose two terms both have strength 0: their mu_m is 0)
    out  = div_nearest(num * out_scale, den << out_scale_frac)    the one division (volt format)

The index extraction `pos >> mu_frac` is the integer part of a non-negative
number (exact), not a rounding. `den` is 0 only if no sample is covered
(resolution < 3); then out = 0, as in the float code.

LUT path (int32 arithmetic, one rounding; the generator proves every bound below, docs/fixed_point.md):
the input clamped to the grid, its position by one unsigned multiply-high, the four nodes (int16
by default, LUT format Q.f_l), a bilinear interpolation exact in int32 along E, and one rounding:

    x   = clamp(e + off, 0, top)                      (top: the last x before the last node)
    pos = (x * scale) >> 32;  i = pos >> F;  t = pos & (2^F - 1)        (dE: j, s, G' frac bits)
    a0  = u00 2^F + (u10 - u00) t;   a1 = u01 2^F + (u11 - u01) t        (exact, |a| < 2^31)
    out = ((a0 + 2^(31-G)) 2^G + (a1 - a0) s 2^(G-G')) >> 32            (Q.f_l+F+G -> volt, nearest)

with G = 32 + ls - F (ls: LUT format -> volt format), so the last shift takes the high word.

"""
from __future__ import annotations

from .fixed import div_nearest, rshift_round, sat32
from .params import FlcQParams
from .wheels import WheelPairQ

N_TERMS = 7
FLC_PATHS = ("exact", "lut")


def term_pos(x: int, off: int, scale: int, shift: int, top: int) -> int:
    """clamp(rnd(sat32(x + off) * scale >> shift), 0, top)."""
    pos = rshift_round(sat32(x + off) * scale, shift)
    if pos < 0:
        return 0
    if pos > top:
        return top
    return pos


def lut_pos(x: int, off: int, top: int, scale: int) -> int:
    """Position on a LUT axis: (clamp(x + off, 0, top) * scale) >> 32 (unsigned multiply-high in C)."""
    v = x + off
    if v < 0:
        v = 0
    elif v > top:
        v = top
    return (v * scale) >> 32


class FlcWheelQ:
    __slots__ = ("q", "lut", "e_prev", "u_prev", "saturated", "strength", "_one", "_mf", "_m", "_seg", "_hi")

    def __init__(self, q: FlcQParams, lut: bool = False) -> None:
        self.q = q
        self.lut = lut
        self._mf = q.mu_frac
        self._one = 1 << q.mu_frac
        self._m = len(q.grid_j)
        # grid_j is non-decreasing: the samples whose lower term is j are seg[j] .. seg[j+1]-1.
        self._seg = tuple(sum(1 for x in q.grid_j if x < j) for j in range(N_TERMS))
        self._hi = tuple(self._one - lo for lo in q.grid_lo)
        self.strength = [0] * N_TERMS
        self.e_prev = 0
        self.u_prev = 0
        self.saturated = False

    def reset(self) -> None:
        self.e_prev = 0
        self.u_prev = 0
        self.saturated = False
        for t in range(N_TERMS):
            self.strength[t] = 0

    def infer_exact(self, e: int, de: int) -> int:
        q = self.q
        one = self._one
        mf = self._mf
        s = self.strength
        for t in range(N_TERMS):
            s[t] = 0
        pe = term_pos(e, q.e_off, q.e_scale, q.e_shift, 6 * one)
        ie = pe >> mf
        if ie > 5:
            ie = 5
        fe = pe - (ie << mf)
        pd = term_pos(de, q.de_off, q.de_scale, q.de_shift, 6 * one)
        id_ = pd >> mf
        if id_ > 5:
            id_ = 5
        fd = pd - (id_ << mf)
        rules = q.rules
        for da in range(2):
            mu_a = fe if da else one - fe
            if mu_a <= 0:
                continue
            row = rules[ie + da]
            for db in range(2):
                mu_b = fd if db else one - fd
                w = mu_a if mu_a < mu_b else mu_b
                t = row[id_ + db]
                if w > s[t]:
                    s[t] = w
        num = 0
        den = 0
        grid_lo = q.grid_lo
        grid_hi = self._hi
        seg = self._seg
        k0 = 1 - self._m
        for j in range(N_TERMS - 1):
            s_lo = s[j]
            s_hi = s[j + 1]
            if s_lo == 0 and s_hi == 0:
                continue  # every sample of this segment has mu = 0
            for m in range(seg[j], seg[j + 1]):
                lo = grid_lo[m]
                hi = grid_hi[m]
                m_lo = s_lo if s_lo < lo else lo
                m_hi = s_hi if s_hi < hi else hi
                mu = m_lo if m_lo > m_hi else m_hi
                num += mu * (k0 + 2 * m)  # x_m = (2m + 1 - M) out_max / M
                den += mu
        if den <= 0:
            return 0
        return div_nearest(num * q.out_scale, den << q.out_scale_frac)

    def infer_lut(self, e: int, de: int) -> int:
        q = self.q
        n_de = q.lut_n_de
        f = q.lut_e_shift
        g = 32 + q.lut_lshift - f
        pe = lut_pos(e, q.e_off, q.lut_e_top, q.lut_e_scale)
        pd = lut_pos(de, q.de_off, q.lut_de_top, q.lut_de_scale)
        i = pe >> f
        t = pe & ((1 << f) - 1)
        j = pd >> q.lut_de_shift
        s = (pd & ((1 << q.lut_de_shift) - 1)) << (g - q.lut_de_shift)
        lut = q.lut
        base = i * n_de + j
        u00 = lut[base]
        u01 = lut[base + 1]
        u10 = lut[base + n_de]
        u11 = lut[base + n_de + 1]
        a0 = (u00 << f) + (u10 - u00) * t
        a1 = (u01 << f) + (u11 - u01) * t
        return (((a0 + (1 << (31 - g))) << g) + (a1 - a0) * s) >> 32

    def step(self, e: int) -> int:
        """e: speed error (speed format) -> voltage (volt format)."""
        q = self.q
        de = sat32(e - self.e_prev)
        out = self.infer_lut(e, de) if self.lut else self.infer_exact(e, de)
        self.e_prev = e
        u_raw = self.u_prev + out if q.incremental else out
        u = u_raw
        if u > q.u_max:
            u = q.u_max
        elif u < -q.u_max:
            u = -q.u_max
        self.saturated = u != u_raw
        self.u_prev = u
        return u


class FlcControllerQ(WheelPairQ):
    __slots__ = ("path",)

    def __init__(self, q: FlcQParams, path: str = "exact") -> None:
        if path not in FLC_PATHS:
            raise ValueError(f"flc_path = {path!r}: must be one of {', '.join(FLC_PATHS)}")
        super().__init__(q, FlcWheelQ(q, path == "lut"), FlcWheelQ(q, path == "lut"))
        self.path = path
