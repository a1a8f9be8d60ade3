"""Conformance vectors for the fixed-point firmware: the cases where implementations differ first.

Every vector is plain integers (see `bindings.replay`): the same set runs through the
Python fixed-point firmware, the C library in-process (UBSan) and the C library under
AddressSanitizer in a subprocess. The edge cases are *found* with the Python firmware
(the oracle), never typed in:

- MF breakpoints +-2 LSB: the inputs where the position on a term axis (exact path) or
  on the LUT grid crosses a node, located by bisection on the integer input;
- rounding ties: inputs whose product has exactly 1/2 LSB below the rounding shift
  (solved modulo 2^shift), for every coefficient where a tie is possible;
- saturation boundaries: inputs and states that put an output's unclamped value exactly
  at a limit and one LSB either side (solved on the accumulator's linear form);
- int32 / int64 extremes; and seeded random sequences of several styles.
"""
from __future__ import annotations

import math
import random

from ddtrack.firmware.fixed import (
    INT32_MAX,
    INT32_MIN,
    POS_LIMIT,
    mul_shift,
    rshift_round,
)
from ddtrack.firmware.flc_fixed import lut_pos, term_pos
from ddtrack.firmware.params import FirmwareParams

EXTREMES32 = (INT32_MIN, INT32_MIN + 1, -(1 << 30), -1, 0, 1, 1 << 30, INT32_MAX - 1, INT32_MAX)


def tie_inputs(c: int, s: int, near: int = 0, count: int = 3) -> list[int]:
    """int32 values x near `near` with c x = 2^(s-1) modulo 2^s: a rounding tie of rnd(c x >> s).
    Empty when no x gives one (c has s or more factors of two, or s = 0)."""
    if s <= 0 or c == 0:
        return []
    t = (c & -c).bit_length() - 1  # factors of two in c
    if t > s - 1:
        return []
    mod = 1 << (s - t)
    x0 = ((1 << (s - 1 - t)) * pow((c >> t) % mod, -1, mod)) % mod
    base = near - (near - x0) % mod
    out = []
    for k in range(-count // 2, count - count // 2):
        x = base + k * mod
        if INT32_MIN <= x <= INT32_MAX:
            assert (c * x) % (1 << s) == 1 << (s - 1)
            out.append(x)
    return out


def crossings(f, lo: int, hi: int, levels) -> list[int]:
    """For a non-decreasing integer function f on [lo, hi], the smallest x with f(x) >= level."""
    out = []
    for level in levels:
        a, b = lo, hi
        if f(b) < level:
            continue
        while a < b:
            mid = (a + b) // 2
            if f(mid) >= level:
                b = mid
            else:
                a = mid + 1
        out.append(a)
    return out


def around(points, width: int = 2) -> list[int]:
    return sorted({min(INT32_MAX, max(INT32_MIN, p + d)) for p in points for d in range(-width, width + 1)})


def _steps6(rows):
    return [[int(v) for v in r] for r in rows]


# ---- FLC ---------------------------------------------------------------------------------------------

def flc_breakpoints(fq, lut: bool, axis: str) -> list[int]:
    """The integer inputs where the position on the term axis (or LUT grid) reaches each node
    (on the LUT grid: each node but the last, then the clamp just before it)."""
    if lut:
        off, top, scale, frac, nodes = ((fq.e_off, fq.lut_e_top, fq.lut_e_scale, fq.lut_e_shift, fq.lut_n_e)
                                        if axis == "e" else
                                        (fq.de_off, fq.lut_de_top, fq.lut_de_scale, fq.lut_de_shift, fq.lut_n_de))
        levels = [k << frac for k in range(nodes - 1)] + [((nodes - 1) << frac) - 1]
        return crossings(lambda x: lut_pos(x, off, top, scale), INT32_MIN, INT32_MAX, levels)
    one = 1 << fq.mu_frac
    if axis == "e":
        off, scale, shift = fq.e_off, fq.e_scale, fq.e_shift
    else:
        off, scale, shift = fq.de_off, fq.de_scale, fq.de_shift
    top = 6 * one
    pos = lambda x: term_pos(x, off, scale, shift, top)  # noqa: E731
    return crossings(pos, INT32_MIN, INT32_MAX, [k * one for k in range(7)] + [top + 1])


def flc_vectors(params: FirmwareParams) -> list[dict]:
    fq = params.fixed.flc
    vecs = []
    speed = params.fixed.format("speed").frac
    nominal = {ax: [round(((j - 3) * half / 3.0) * 2 ** speed) for j in range(7)]
               for ax, half in (("e", params.flc.e_max), ("de", params.flc.de_max))}
    for unit, lut in (("infer_exact", False), ("infer_lut", True)):
        be = around(flc_breakpoints(fq, lut, "e") + nominal["e"])
        bd = around(flc_breakpoints(fq, lut, "de") + nominal["de"])
        if lut:  # a cross of every E point with a few dE points, and the converse
            few_e, few_d = be[::max(1, len(be) // 9)], bd[::max(1, len(bd) // 9)]
            pairs = [(e, d) for e in be for d in few_d] + [(e, d) for e in few_e for d in bd]
        else:
            pairs = [(e, d) for e in be for d in bd]
        pairs += [(e, d) for e in EXTREMES32 for d in EXTREMES32]
        vecs.append({"unit": unit, "state": None, "steps": [list(p) for p in pairs]})
    # LUT rounding ties: the final product exactly half-way, found on the E axis with dE on a node.
    vecs.append({"unit": "infer_lut", "state": None, "steps": [list(p) for p in lut_ties(fq)]})
    return vecs


def lut_ties(fq, per_cell: int = 4, limit: int = 64) -> list[tuple[int, int]]:
    """(e, de) where the LUT path's one rounding is a tie.

    With dE on a node (s = 0) the result is a0 >> (32 - G) rounded, a0 = u00 2^F + du t, so a tie
    needs du t = 2^(m-1) mod 2^m (m = 32 - G = F - ls): t = 2^(m-1-v) k, k odd, v the factors of two of du."""
    f = fq.lut_e_shift
    m = f - fq.lut_lshift
    n_de = fq.lut_n_de
    d_nodes = flc_breakpoints(fq, True, "de")
    e_at = lambda level: crossings(lambda x: lut_pos(x, fq.e_off, fq.lut_e_top, fq.lut_e_scale),  # noqa: E731
                                   INT32_MIN, INT32_MAX, [level])[0]
    out = []
    rnd = random.Random(1)
    for jj in range(0, n_de - 1, 6):
        for _ in range(per_cell):
            i = rnd.randrange(fq.lut_n_e - 1)
            du = fq.lut[(i + 1) * n_de + jj] - fq.lut[i * n_de + jj]
            if du == 0:
                continue
            v = (du & -du).bit_length() - 1
            if v > m - 1:
                continue
            step = 1 << (m - 1 - v)
            t = step * (2 * rnd.randrange(max(1, ((1 << f) // step) // 2)) + 1)
            if t >= 1 << f:
                continue
            e = e_at((i << f) + t)
            assert lut_pos(e, fq.e_off, fq.lut_e_top, fq.lut_e_scale) == (i << f) + t
            out.append((e, d_nodes[jj]))
            if len(out) >= limit:
                return out
    return out


# ---- controllers: saturation boundaries and ties -----------------------------------------------------

def _solve(target: int, s: int, base: int, coef: int) -> int | None:
    """An int32 x with rnd((base + coef x) >> s) == target, if one exists (coef != 0)."""
    lo = (target << s) - (1 << (s - 1)) if s else target  # acc in [lo, lo + 2^s) rounds to target
    hi = lo + (1 << s)
    if coef > 0:
        x = -((base - lo) // coef)  # the smallest x with base + coef x >= lo
        ok = base + coef * x < hi
    else:
        x = (base - lo) // (-coef)  # the largest x with base + coef x >= lo
        ok = base + coef * x < hi
    if ok and INT32_MIN <= x <= INT32_MAX:
        assert rshift_round(base + coef * x, s) == target
        return x
    return None


def lqr_boundaries(params: FirmwareParams, rnd: random.Random, tries: int = 4000) -> list[list[int]]:
    """Steps whose unclamped LQR output is at +-u_max + {-1, 0, 1} (right or left output)."""
    q = params.fixed.lqr
    k = q.k
    out = []
    for wheel in (0, 1):
        for target in (q.u_max - 1, q.u_max, q.u_max + 1, -q.u_max - 1, -q.u_max, -q.u_max + 1):
            # the fine variable: the current error of this wheel's own column pair (largest |K| of 2, 3)
            col = max((2, 3), key=lambda c: abs(k[4 * wheel + c]))
            for _ in range(tries):
                w = [rnd.randint(-(1 << 29), 1 << 29) for _ in range(4)]  # w_r, w_l, m.w_r, m.w_l
                i_other = rnd.randint(-(1 << 28), 1 << 28)
                e0, e1 = w[0] - w[2], w[1] - w[3]
                idr = mul_shift(q.i_per_w, w[0], q.i_per_w_shift)
                idl = mul_shift(q.i_per_w, w[1], q.i_per_w_shift)
                row = k[4 * wheel:4 * wheel + 4]
                e_other = (idl - i_other) if col == 2 else (idr - i_other)
                base = q.c_ff * w[wheel] + row[0] * e0 + row[1] * e1 + row[5 - col] * e_other
                x = _solve(target, q.acc_shift, base, row[col])
                if x is None:
                    continue
                i_r, i_l = (idr - x, i_other) if col == 2 else (i_other, idl - x)
                if not (INT32_MIN <= i_r <= INT32_MAX and INT32_MIN <= i_l <= INT32_MAX):
                    continue
                out.append([w[2], w[3], i_r, i_l, w[0], w[1]])
                break
    return out


def lqi_step_at(q, rnd: random.Random, wheel: int, target: int, s: tuple[int, int], e_own: int,
                spread: int = 1 << 29, tries: int = 4000) -> list[int] | None:
    """An LQI step (with start state s) whose unclamped output `wheel` is exactly `target` and
    whose own speed error is e_own; solved on this wheel's current error (None if not found)."""
    k = q.k
    row = k[6 * wheel:6 * wheel + 6]
    col = max((2, 3), key=lambda c: abs(row[c]))
    if row[col] == 0:
        return None
    for _ in range(tries):
        ref = [rnd.randint(-spread, spread) for _ in range(2)]
        meas = [rnd.randint(-spread, spread) for _ in range(2)]
        meas[wheel] = ref[wheel] - e_own
        if not all(INT32_MIN <= x <= INT32_MAX for x in meas):
            continue
        i_other = rnd.randint(-(1 << 28), 1 << 28)
        e0, e1 = ref[0] - meas[0], ref[1] - meas[1]
        if not (INT32_MIN <= e0 <= INT32_MAX and INT32_MIN <= e1 <= INT32_MAX):
            continue
        idr = mul_shift(q.i_per_w, ref[0], q.i_per_w_shift)
        idl = mul_shift(q.i_per_w, ref[1], q.i_per_w_shift)
        e_other = (idl - i_other) if col == 2 else (idr - i_other)
        base = q.c_ff * ref[wheel] + row[0] * e0 + row[1] * e1 + row[5 - col] * e_other + row[4] * s[0] + row[5] * s[1]
        x = _solve(target, q.acc_shift, base, row[col])
        if x is None:
            continue
        i_r, i_l = (idr - x, i_other) if col == 2 else (i_other, idl - x)
        if not (INT32_MIN <= i_r <= INT32_MAX and INT32_MIN <= i_l <= INT32_MAX):
            continue
        if not (INT32_MIN <= idr - i_r <= INT32_MAX and INT32_MIN <= idl - i_l <= INT32_MAX):
            continue
        return [meas[0], meas[1], i_r, i_l, ref[0], ref[1]]
    return None


def lqi_vectors(params: FirmwareParams, rnd: random.Random) -> list[dict]:
    """LQI edge cases, each a (start state, two steps) vector, for both wheels:

    - outputs at +-u_max + {-1, 0, 1} with the wheel's own speed error positive, negative and
      zero: the anti-windup sign test sat * K_s * ds > 0 on both sides of every boundary;
    - integral states at s_max - {0, 1, 2, 3} (and the negative side) with increments that
      reach, hit and cross the limit while the output is not clamped: the s_max clamp;
    - start states beyond s_max and at the int32 extremes (the update saturates them back);
    - rounding ties of rnd(Ts e)."""
    q = params.fixed.lqi
    lim, smax = q.u_max, q.s_max
    vecs = []
    for wheel in (0, 1):
        for target in (lim - 1, lim, lim + 1, -lim - 1, -lim, -lim + 1):
            for e_own in (-(1 << 24), -1, 0, 1, 1 << 24):
                st = tuple(rnd.randint(-smax, smax) for _ in range(2))
                step = lqi_step_at(q, rnd, wheel, target, st, e_own)
                if step is not None:
                    vecs.append({"unit": "lqi", "state": list(st), "steps": [step, step]})
    # e for which rnd(ts e >> ts_shift) = d, per small d (the smallest |e| that gives it)
    def e_for(d: int) -> int:
        return crossings(lambda e: rshift_round(q.ts * e, q.ts_shift), -(1 << 20), 1 << 20, [d])[0]

    for wheel in (0, 1):
        for sign in (1, -1):
            for gap in (0, 1, 2, 3):
                for d in (gap - 1, gap, gap + 1, 5 * gap + 7):
                    if d <= 0:
                        continue
                    e = e_for(d) if sign > 0 else -e_for(d)  # crossings gives the first e with ds >= d
                    st = [0, 0]
                    st[wheel] = sign * (smax - gap)
                    step = lqi_step_at(q, rnd, wheel, 0, tuple(st), e)  # output mid-range: not clamped
                    if step is not None:
                        vecs.append({"unit": "lqi", "state": st, "steps": [step, step]})
    for st in ([smax + 1, -smax - 1], [INT32_MAX, INT32_MIN], [INT32_MIN, INT32_MAX], [smax, -smax]):
        steps = [[rnd.choice(EXTREMES32) for _ in range(6)] for _ in range(4)] + [[0, 0, 0, 0, 0, 0]]
        vecs.append({"unit": "lqi", "state": st, "steps": steps})
    for e in tie_inputs(q.ts, q.ts_shift, 0, 6) + tie_inputs(q.ts, q.ts_shift, 1 << 27, 6):
        vecs.append({"unit": "lqi", "state": [0, 0], "steps": [[0, 0, 0, 0, e, -e]]})
    return vecs


def pid_boundaries(params: FirmwareParams, rnd: random.Random, tries: int = 4000) -> list[tuple[list[int], list[int]]]:
    """(state, step) pairs whose unclamped PID output is at a limit + {-1, 0, 1}, right wheel."""
    q = params.fixed.pid
    out = []
    for target in (q.u_max - 1, q.u_max, q.u_max + 1, q.u_min - 1, q.u_min, q.u_min + 1):
        for _ in range(tries):
            e = rnd.randint(-(1 << 26), 1 << 26)
            integ = rnd.randint(-(1 << 30), 1 << 30)
            x = mul_shift(q.kd, e, q.kd_shift)
            base = q.kp * e + integ * (1 << q.integ_lshift)
            dx = _solve(target, q.acc_shift, base, q.n)
            if dx is None:
                continue
            filt = x - dx
            if not INT32_MIN <= filt <= INT32_MAX:
                continue
            for sat in (0, 1):
                state = [integ, filt, sat, 0, 0, 0]
                m_w = rnd.randint(-(1 << 28), 1 << 28)
                out.append((state, [m_w, 0, 0, 0, m_w + e, 0]))
            break
    return out


def controller_vectors(params: FirmwareParams, seed: int = 0) -> list[dict]:
    rnd = random.Random(seed)
    q = params.fixed
    vecs = []
    # LQR: limits, ties of I_d = rnd(i_per_w w_d) and of the accumulator (all errors 0: acc = c_ff w_d).
    vecs.append({"unit": "lqr", "state": None, "steps": lqr_boundaries(params, rnd)})
    ties = []
    for w in tie_inputs(q.lqr.i_per_w, q.lqr.i_per_w_shift, 0, 6) + tie_inputs(q.lqr.i_per_w, q.lqr.i_per_w_shift, 1 << 28, 6):
        ties.append([w, -w, 0, 0, w, -w])
    for w in tie_inputs(q.lqr.c_ff, q.lqr.acc_shift, 0, 6) + tie_inputs(q.lqr.c_ff, q.lqr.acc_shift, -(1 << 27), 6):
        i_d = mul_shift(q.lqr.i_per_w, w, q.lqr.i_per_w_shift)
        ties.append([w, w, i_d, i_d, w, w])
    vecs.append({"unit": "lqr", "state": None, "steps": ties})
    # PID: limits (with and without the saturated flag), ties of kd e, ki Ts e, kp e (F = x: dx = 0).
    for state, step in pid_boundaries(params, rnd):
        vecs.append({"unit": "pid", "state": state, "steps": [step, step]})
    p = q.pid
    for c, s in ((p.kd, p.kd_shift), (p.ki_ts, p.ki_ts_shift), (p.kp, p.acc_shift)):
        for e in tie_inputs(c, s, 0, 4) + tie_inputs(c, s, 1 << 27, 4):
            x = mul_shift(p.kd, e, p.kd_shift)
            vecs.append({"unit": "pid", "state": [0, x, 0, 0, x, 0], "steps": [[0, 0, 0, 0, e, e]]})
    # FLC: V(k-1) + out at +-u_max + {-1, 0, 1}, on both paths.
    from ddtrack.firmware.flc_fixed import FlcWheelQ

    f = q.flc
    for unit, lut in (("flc_exact", False), ("flc_lut", True)):
        wheel = FlcWheelQ(f, lut)
        for e, e_prev in ((rnd.randint(-f.e_off, f.e_off), rnd.randint(-f.e_off, f.e_off)) for _ in range(4)):
            de = max(INT32_MIN, min(INT32_MAX, e - e_prev))
            o = wheel.infer_lut(e, de) if lut else wheel.infer_exact(e, de)
            for lim in (f.u_max, -f.u_max):
                for d in (-1, 0, 1):
                    u_prev = lim + d - o if f.incremental else 0
                    if INT32_MIN <= u_prev <= INT32_MAX:
                        vecs.append({"unit": unit, "state": [e_prev, u_prev, 0, e_prev, u_prev, 1],
                                     "steps": [[0, 0, 0, 0, e, e], [0, 0, 0, 0, e, -e]]})
    # Extremes for every controller.
    units = ("lqr", "pid", "flc_exact", "flc_lut") + (("lqi",) if q.lqi is not None else ())
    for unit in units:
        steps = [[rnd.choice(EXTREMES32) for _ in range(6)] for _ in range(200)]
        vecs.append({"unit": unit, "state": None, "steps": steps})
    if q.lqi is not None:
        vecs += lqi_vectors(params, rnd)
    return vecs


# ---- reference generator and sine table -----------------------------------------------------------

def refgen_vectors(params: FirmwareParams, seed: int = 0) -> list[dict]:
    rnd = random.Random(seed)
    rg = params.fixed.refgen
    n = 1 << rg.trig_bits
    sub = 30 - rg.trig_bits
    half = 1 << (sub - 1)
    angles = set()
    for k in range(4 * n):  # every node on the circle +-1, and where the nearest node changes +-1
        for d in (-1, 0, 1):
            angles.add(((k << sub) + d) & 0xFFFFFFFF)
            angles.add(((k << sub) + half + d) & 0xFFFFFFFF)
    # rounding ties of h = rnd(r H >> H_SHIFT), r the offset from the nearest node
    for r in tie_inputs(rg.trig_h, rg.trig_h_shift, 0, 6) + tie_inputs(rg.trig_h, rg.trig_h_shift, half // 2, 6):
        if -half <= r < half:
            for k in rnd.sample(range(4 * n), 4):
                angles.add(((k << sub) + r) & 0xFFFFFFFF)
    vecs = [{"unit": "sin", "state": None, "steps": [[b] for b in sorted(angles)]},
            {"unit": "cos", "state": None, "steps": [[b] for b in sorted(angles)[::3]]}]
    steps = []
    lim = POS_LIMIT
    # ties of the position difference and of the heading term
    for dxy in tie_inputs(1, rg.d_shift, 0, 4) + tie_inputs(1, rg.d_shift, 1 << 40, 4):
        x0, th = rnd.randint(-(1 << 60), 1 << 60), rnd.getrandbits(32)
        steps.append([x0, -x0, th, x0 + dxy, -x0 - dxy, th])
    for dth in tie_inputs(rg.a_rot, rg.a_rot_shift, 0, 6) + tie_inputs(rg.a_rot, rg.a_rot_shift, 1 << 24, 6):
        th = rnd.getrandbits(32)
        steps.append([0, 0, th, 1 << 30, 0, (th + dth) & 0xFFFFFFFF])
    for b in rnd.sample(sorted(angles), 64):
        steps.append([0, 0, b, 1 << 40, 1 << 40, b])
    # saturation: the largest positions and differences, full half-turn headings
    ext = (-lim, -lim + 1, -1, 0, 1, lim - 1, lim)
    for _ in range(300):
        steps.append([rnd.choice(ext), rnd.choice(ext), rnd.choice((0, 1 << 31, (1 << 31) - 1, 0xFFFFFFFF)),
                      rnd.choice(ext), rnd.choice(ext), rnd.getrandbits(32)])
    vecs.append({"unit": "refgen", "state": None, "steps": steps})
    return vecs


def helper_vectors(seed: int = 0) -> list[dict]:
    rnd = random.Random(seed)
    i64 = (-(1 << 63), -(1 << 62), -(1 << 31) - 1, -(1 << 31), -1, 0, 1, (1 << 31) - 1, 1 << 31, (1 << 62) - 1)
    vecs = [{"unit": "sat32", "state": None, "steps": [[x] for x in i64 + tuple(rnd.getrandbits(64) - (1 << 63) for _ in range(200))]}]
    rs = []
    for s in range(0, 63):
        half = (1 << (s - 1)) if s else 0
        for x in (0, 1, -1, half, -half, half - 1, -half - 1, 3 * half, -3 * half, (1 << 63) - 1 - half, -(1 << 63)):
            if -(1 << 63) <= x + half <= (1 << 63) - 1:
                rs.append([x, s])
    vecs.append({"unit": "rshift_round", "state": None, "steps": rs})
    dn = []
    for d in (1, 2, 3, 4, 7, 8, 1 << 20, (1 << 40) + 1, (1 << 62)):
        for n in (0, 1, -1, d // 2, -(d // 2), d // 2 - 1, -(d // 2) - 1, d, -d, 3 * d // 2, -3 * d // 2,
                  (1 << 62), -(1 << 62)):
            if abs(n) + d // 2 < (1 << 63):
                dn.append([n, d])
    vecs.append({"unit": "div_nearest", "state": None, "steps": dn})
    vecs.append({"unit": "wrap_bam", "state": None,
                 "steps": [[b] for b in (0, 1, (1 << 31) - 1, 1 << 31, (1 << 31) + 1, 0xFFFFFFFF)]})
    ms = [[a, b, s] for a in EXTREMES32 for b in EXTREMES32 for s in (0, 1, 30, 31, 62)]
    vecs.append({"unit": "mul_shift", "state": None, "steps": ms})
    return vecs


# ---- random sequences ----------------------------------------------------------------------------------

def random_sequences(params: FirmwareParams, seed: int = 0, n_seq: int = 6, length: int = 400) -> list[dict]:
    """Seeded sequences per controller: free int32 draws, admissible random walks, a tracked reference."""
    rnd = random.Random(seed)
    q = params.fixed
    w_lim = 1 << 30  # about the admissible speed range in the speed format
    e_scale = 4 * q.flc.e_off
    vecs = []
    for unit in ("lqr", "pid", "flc_exact", "flc_lut") + (("lqi",) if q.lqi is not None else ()):
        for k in range(n_seq):
            style = ("free", "walk", "track")[k % 3]
            steps = []
            w = [0] * 6
            for t in range(length):
                if style == "free":
                    w = [rnd.randint(INT32_MIN, INT32_MAX) for _ in range(6)]
                elif style == "walk":
                    w = [max(-w_lim, min(w_lim, x + int(rnd.gauss(0, 1 << 22)))) for x in w]
                else:
                    ref = int(w_lim / 3 * math.sin(t / 40.0))
                    err = [int(rnd.gauss(0, e_scale)) for _ in range(2)]
                    w = [ref - err[0], -ref - err[1], int(rnd.gauss(0, 1 << 24)), int(rnd.gauss(0, 1 << 24)), ref, -ref]
                steps.append(w)
            vecs.append({"unit": unit, "state": None, "steps": _steps6(steps)})
    steps = []
    for _ in range(length):
        x0, y0 = rnd.randint(-POS_LIMIT, POS_LIMIT), rnd.randint(-POS_LIMIT, POS_LIMIT)
        step = rnd.choice((1 << 20, 1 << 40, 1 << 52, 1 << 62))
        th0 = rnd.getrandbits(32)
        steps.append([x0, y0, th0, max(-POS_LIMIT, min(POS_LIMIT, x0 + rnd.randint(-step, step))),
                      max(-POS_LIMIT, min(POS_LIMIT, y0 + rnd.randint(-step, step))),
                      (th0 + rnd.randint(-(1 << 28), 1 << 28)) & 0xFFFFFFFF])
    vecs.append({"unit": "refgen", "state": None, "steps": steps})
    return vecs


def vector_set(params: FirmwareParams, seed: int = 0, with_helpers: bool = True) -> list[dict]:
    """Everything above: the conformance vector set of one parameter set."""
    vecs = flc_vectors(params) + controller_vectors(params, seed) + refgen_vectors(params, seed)
    vecs += random_sequences(params, seed)
    vecs += outer_vectors(params, seed)
    vecs += lqg_vectors(params, seed)
    if with_helpers:
        vecs += helper_vectors(seed)
    return vecs


# ---- outer loop ----------------------------------------------------------------------------------------

def _bam(b: int) -> int:
    return b & 0xFFFFFFFF


def outer_vectors(params: FirmwareParams, seed: int = 0) -> list[dict]:
    """Pose estimator (both options) and law: the angle wrap at +-pi, the dth clamp, each clamp of
    the law (du, dq) and the slew limit at their thresholds +-1 LSB, the fix path (has_pose on and
    off, first fix, far fixes), extremes and garbage, random sequences."""
    from ddtrack.firmware.refgen_fixed import sin_bam

    oq = params.fixed.outer
    if oq is None:
        return []
    rnd = random.Random(seed)
    vecs = []
    half_turn = 1 << 31
    # -- estimator: dth at the clamp +-1 (prev sample (a, 0), this sample (x - a, 0): diff4 = x)
    est_steps = []
    for target in (oq.dth_max - 1, oq.dth_max, oq.dth_max + 1, -oq.dth_max - 1, -oq.dth_max, -oq.dth_max + 1):
        x = _solve(target, oq.k_th_shift, 0, oq.k_th)
        if x is not None:
            a = x // 2
            est_steps.append(("clamp", [a, 0, 0, 0, 0, 0], [x - a, 0, 0, 0, 0, 0]))
    for name in ("pose_est_odo", "pose_est_ext"):
        for _, first, second in est_steps:
            # start just below +pi so the clamped turn wraps the heading
            vecs.append({"unit": name, "state": [1 << 50, -(1 << 50), half_turn - 1000, 0, 0, 0, 0],
                         "steps": [first, second, second]})
    # the heading wrap at +-pi both ways, with odometry and with fixes across it
    w = 1 << 24  # 8 rad/s
    for name in ("pose_est_odo", "pose_est_ext"):
        for sign in (1, -1):
            steps = [[sign * w, -sign * w, 0, 0, 0, 0] for _ in range(40)]
            steps += [[w, w, 1, 1 << 40, -(1 << 40), _bam(half_turn + sign * d)] for d in (-3, -1, 0, 1, 3, 1 << 20)]
            steps += [[w, w, 1, 0, 0, _bam(half_turn - sign * (1 << 25))] for _ in range(5)]
            vecs.append({"unit": name, "state": [0, 0, _bam(half_turn - sign * (1 << 26)), 0, 0, 0, 0], "steps": steps})
    # the fix path: none, first adoption, blending, far fixes (62-bit differences), gaps, and garbage
    ext = (-POS_LIMIT, -POS_LIMIT + 1, -1, 0, 1, POS_LIMIT - 1, POS_LIMIT)
    for name in ("pose_est_odo", "pose_est_ext"):
        steps = []
        for k in range(200):
            has = rnd.random() < 0.6
            steps.append([rnd.choice(EXTREMES32) if k % 7 == 0 else rnd.randint(-(1 << 26), 1 << 26),
                          rnd.choice(EXTREMES32) if k % 11 == 0 else rnd.randint(-(1 << 26), 1 << 26),
                          int(has), rnd.choice(ext) if k % 3 == 0 else rnd.randint(-(1 << 56), 1 << 56),
                          rnd.choice(ext) if k % 5 == 0 else rnd.randint(-(1 << 56), 1 << 56), rnd.getrandbits(32)])
        vecs.append({"unit": name, "state": None, "steps": steps})
        vecs.append({"unit": name, "state": [POS_LIMIT, -POS_LIMIT, 0xFFFFFFFF, INT32_MAX, INT32_MIN, 1, 1],
                     "steps": [[rnd.choice(EXTREMES32), rnd.choice(EXTREMES32), rnd.randint(0, 1), rnd.choice(ext),
                                rnd.choice(ext), rnd.choice((0, 1, half_turn - 1, half_turn, 0xFFFFFFFF))]
                               for _ in range(200)]})
    # -- law: du at +-du_max + {-1, 0, 1}: heading 0 (cos = 1, sin = 0), so e_x = dx; no feedforward,
    # so the targets are (du, du), and the slew state starts there: only the clamp decides `limited`
    def clamped(v, lim):
        return max(-lim, min(lim, v))

    # (kx / r steps by more than one LSB per e LSB: the inputs around the threshold, and exact hits if any)
    e_star = round(oq.du_max * 2 ** oq.kx_shift / oq.kx)
    cands = {e for sign in (1, -1) for e in range(sign * e_star - 3, sign * e_star + 4)}
    for target in (oq.du_max - 1, oq.du_max, oq.du_max + 1, -oq.du_max - 1, -oq.du_max, -oq.du_max + 1):
        e = _solve(target, oq.kx_shift, 0, oq.kx)
        if e is not None:
            cands.add(e)
    for e in sorted(cands):
        t = clamped(rshift_round(oq.kx * e, oq.kx_shift), oq.du_max)
        vecs.append({"unit": "pose_law", "state": [t, t], "steps": [[0, 0, e << oq.e_shift, 0, 0, 0, 0, 0]]})
    # dq at +-dq_max + {-1, 0, 1} from the heading term: sin e_th solved, e_th by bisection on sin;
    # targets (dq, -dq)
    for target in (oq.dq_max - 1, oq.dq_max, oq.dq_max + 1):
        sv = _solve(target, oq.kth_shift, 0, oq.kth)
        if sv is None or sv > (1 << 30):
            continue
        b = crossings(lambda x: sin_bam(x, oq), 0, 1 << 30, [sv])
        for th in b:
            for sign in (1, -1):
                t = clamped(rshift_round(oq.kth * sin_bam(_bam(sign * th), oq), oq.kth_shift), oq.dq_max)
                vecs.append({"unit": "pose_law", "state": [t, -t], "steps": [[0, 0, 0, 0, _bam(sign * th), 0, 0, 0]]})
    law = []
    # dq from the u_d e_y term, p saturated and not; the robot moving (ff both wheels)
    for e_y in (1, -1, 1 << 10, 1 << 20, INT32_MAX, INT32_MIN):
        for ff in (1 << 21, -(1 << 21), 1 << 28, INT32_MAX):
            law.append([ff, ff, 0, max(-POS_LIMIT, min(POS_LIMIT, e_y << oq.e_shift)), 0, 0, 0, 0])
    vecs.append({"unit": "pose_law", "state": None, "steps": law})
    # slew: big at dw_max + {-1, 0, 1} from rest (targets = ff with zero error), and far above
    for d in (-1, 0, 1, 2, 1000, 1 << 28):
        for ff in ((oq.dw_max + d, oq.dw_max + d), (oq.dw_max + d, 0), (-(oq.dw_max + d), oq.dw_max // 2)):
            vecs.append({"unit": "pose_law", "state": [0, 0], "steps": [[ff[0], ff[1], 0, 0, 0, 0, 0, 0]] * 3})
    vecs.append({"unit": "pose_law", "state": [INT32_MAX, INT32_MIN],
                 "steps": [[INT32_MIN, INT32_MAX, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0, 0]]})
    # wrap: the estimate's and the desired heading on either side of +-pi
    steps = []
    for a in (half_turn - 1, half_turn, half_turn + 1, half_turn - (1 << 20), half_turn + (1 << 20)):
        for b in (half_turn - 1, half_turn, half_turn + 1, 0, (1 << 31) - (1 << 28)):
            steps.append([1 << 22, 1 << 21, 1 << 48, -(1 << 48), a, 0, 0, b])
    vecs.append({"unit": "pose_law", "state": None, "steps": steps})
    # extremes and garbage
    steps = [[rnd.choice(EXTREMES32), rnd.choice(EXTREMES32), rnd.choice(ext), rnd.choice(ext),
              rnd.choice((0, 1, half_turn - 1, half_turn, 0xFFFFFFFF, rnd.getrandbits(32))), rnd.choice(ext),
              rnd.choice(ext), rnd.getrandbits(32)] for _ in range(300)]
    vecs.append({"unit": "pose_law", "state": [rnd.choice(EXTREMES32), rnd.choice(EXTREMES32)], "steps": steps})
    # random sequences: a tracked circle with small errors, and free draws
    for k in range(4):
        steps = []
        for t in range(300):
            if k % 2:
                steps.append([rnd.randint(INT32_MIN, INT32_MAX), rnd.randint(INT32_MIN, INT32_MAX),
                              rnd.randint(-POS_LIMIT, POS_LIMIT), rnd.randint(-POS_LIMIT, POS_LIMIT),
                              rnd.getrandbits(32), rnd.randint(-POS_LIMIT, POS_LIMIT),
                              rnd.randint(-POS_LIMIT, POS_LIMIT), rnd.getrandbits(32)])
            else:
                th = _bam(int(t * (1 << 32) / 300))
                x = int(math.cos(t / 300 * 2 * math.pi) * 2 ** 54)
                y = int(math.sin(t / 300 * 2 * math.pi) * 2 ** 54)
                err = [int(rnd.gauss(0, 2 ** 46)) for _ in range(2)]
                steps.append([(1 << 22) + rnd.randint(-1 << 18, 1 << 18), (1 << 21) + rnd.randint(-1 << 18, 1 << 18),
                              x, y, th, x + err[0], y + err[1], _bam(th + int(rnd.gauss(0, 1 << 24)))])
        vecs.append({"unit": "pose_law", "state": None, "steps": steps})
        steps = [[rnd.randint(-(1 << 25), 1 << 25), rnd.randint(-(1 << 25), 1 << 25), int(rnd.random() < 0.3),
                  rnd.randint(-(1 << 55), 1 << 55), rnd.randint(-(1 << 55), 1 << 55), rnd.getrandbits(32)]
                 for _ in range(300)]
        vecs.append({"unit": ("pose_est_odo", "pose_est_ext")[k % 2], "state": None, "steps": steps})
    return vecs


# ---- LQG ------------------------------------------------------------------------------------------------

def lqg_vectors(params: FirmwareParams, seed: int = 0) -> list[dict]:
    """LQG edge cases per design (lqg, lqgi); state = (w_r, i_r, t_r, w_l, i_l, t_l, s_r, s_l, v_r, v_l):

    - rounding ties of every estimator row (one input alone, the rest zero), and of I_d;
    - start states at the int32 extremes and at +-s_max +-1 (every row saturates; the integral is
      brought back), previous outputs at +-u_max and beyond;
    - outputs driven into both limits with the wheel's own speed error of both signs (the
      anti-windup sign test), found by scanning the estimate of the wheel speed;
    - seeded random sequences: free int32 draws, admissible random walks, a tracked reference."""
    rnd = random.Random(seed)
    vecs = []
    for unit in ("lqg", "lqgi"):
        q = getattr(params.fixed, unit)
        if q is None:
            continue
        c, sh = q.est, q.est_shift
        # ties: the measured speed (column 4) and current (column 5) alone, from a zero state
        for j in range(3):
            for col, pos in ((4, 0), (5, 2)):
                for x in tie_inputs(c[6 * j + col], sh[j], 0, 4) + tie_inputs(c[6 * j + col], sh[j], 1 << 26, 4):
                    step = [0] * 6
                    step[pos], step[pos + 1] = x, -x
                    vecs.append({"unit": unit, "state": [0] * 10, "steps": [step]})
        for x in tie_inputs(q.i_per_w, q.id_shift, 0, 6) + tie_inputs(q.i_per_w, q.id_shift, 1 << 27, 6):
            vecs.append({"unit": unit, "state": [0] * 10, "steps": [[0, 0, 0, 0, x, -x]]})
        smax = q.s_max if q.integral else 0
        ext = list(EXTREMES32)
        for _ in range(12):
            st = [rnd.choice(ext) for _ in range(6)] + ([rnd.choice((smax + 1, -smax - 1, smax, -smax, INT32_MAX,
                                                                     INT32_MIN)) for _ in range(2)] if q.integral
                                                       else [0, 0])
            st += [rnd.choice((q.u_max, -q.u_max, q.u_max + 1, INT32_MAX, INT32_MIN, 0)) for _ in range(2)]
            steps = [[rnd.choice(ext) for _ in range(6)] for _ in range(6)]
            vecs.append({"unit": unit, "state": st, "steps": steps})
        # every estimator row into both int32 limits: old state, previous output and measurement at the corners
        for bits in range(64):
            sg = [INT32_MAX if bits >> b & 1 else INT32_MIN for b in range(6)]  # w, I, tau, u, y_w, y_i
            st = [sg[0], sg[1], sg[2], sg[0], sg[1], sg[2], 0, 0, sg[3], sg[3]]
            vecs.append({"unit": unit, "state": st, "steps": [[sg[4], sg[4], sg[5], sg[5], 0, 0]]})
        # limits: the estimate of each wheel's speed far from the reference, both signs, with integral
        # states near the limit of the same and of the other sign
        for sign_e in (1, -1):
            for sign_s in (1, -1):
                for mag in (1 << 24, 1 << 27, 1 << 30):
                    st = [sign_e * mag, 0, 0, -sign_e * mag, 0, 0, sign_s * smax, -sign_s * smax, 0, 0]
                    steps = [[sign_e * mag, -sign_e * mag, 0, 0, 0, 0], [0, 0, 0, 0, sign_e * mag, sign_e * mag]]
                    vecs.append({"unit": unit, "state": st, "steps": steps})
        # sequences
        w_lim = 1 << 30
        e_scale = 1 << 20  # 0.5 rad/s of measurement noise
        for k in range(6):
            style = ("free", "walk", "track")[k % 3]
            steps, w = [], [0] * 6
            for t in range(400):
                if style == "free":
                    w = [rnd.randint(INT32_MIN, INT32_MAX) for _ in range(6)]
                elif style == "walk":
                    w = [max(-w_lim, min(w_lim, x + int(rnd.gauss(0, 1 << 22)))) for x in w]
                else:
                    ref = int(w_lim / 30 * math.sin(t / 40.0))
                    w = [ref + int(rnd.gauss(0, e_scale)), -ref + int(rnd.gauss(0, e_scale)),
                         int(rnd.gauss(0, 1 << 24)), int(rnd.gauss(0, 1 << 24)), ref, -ref]
                steps.append(w)
            vecs.append({"unit": unit, "state": None, "steps": _steps6(steps)})
    return vecs
