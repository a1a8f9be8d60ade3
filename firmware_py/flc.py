"""Mamdani fuzzy wheel-speed controller (paper section V, Table I).

Per wheel: inputs E = w_d - w_meas and dE = E(k) - E(k-1); seven evenly spaced
triangular MFs per universe with shoulders at both ends; MIN for AND and
implication, MAX aggregation, centre of gravity by the midpoint rule on
`resolution` cells (pyfuzzylite's `Centroid` convention).

Evenly spaced triangles overlap only pairwise, so at most two terms of each
input are non-zero (at most four rules fire) and at every output sample at most
two output terms are non-zero; the step uses that, which is exact, not an
approximation.
"""
from __future__ import annotations

from .params import FlcParams
from .wheels import WheelPair

N_TERMS = 7


def fuzzify(x: float, half_width: float) -> tuple[int, float]:
    """Lower active term index i (0..5) and the membership of term i+1."""
    pos = (x + half_width) * (3.0 / half_width)
    if pos <= 0.0:
        return 0, 0.0
    if pos >= 6.0:
        return 5, 1.0
    i = int(pos)
    if i > 5:
        i = 5
    return i, pos - i


def output_grid(p: FlcParams) -> tuple[tuple[float, ...], tuple[int, ...], tuple[float, ...]]:
    """Sample points x_m, lower term j_m and membership of term j_m at x_m."""
    a = p.out_max
    dx = 2.0 * a / p.resolution
    xs, js, los = [], [], []
    for m in range(p.resolution):
        x = -a + (m + 0.5) * dx
        j, hi = fuzzify(x, a)
        xs.append(x)
        js.append(j)
        los.append(1.0 - hi)
    return tuple(xs), tuple(js), tuple(los)


class FlcWheel:
    """One wheel's FLC. `step(e) -> u`."""

    __slots__ = ("p", "e_prev", "u_prev", "saturated", "strength", "_grid")

    def __init__(self, p: FlcParams) -> None:
        self.p = p
        grid_x, grid_j, grid_lo = output_grid(p)
        self._grid = tuple(zip(grid_x, grid_j, grid_lo))
        self.strength = [0.0] * N_TERMS  # per output term, this step
        self.e_prev = 0.0
        self.u_prev = 0.0
        self.saturated = False

    def reset(self) -> None:
        self.e_prev = 0.0
        self.u_prev = 0.0
        self.saturated = False
        for j in range(N_TERMS):
            self.strength[j] = 0.0

    def infer(self, e: float, de: float) -> float:
        """Crisp output of the rule base for inputs (E, dE)."""
        p = self.p
        s = self.strength
        for j in range(N_TERMS):
            s[j] = 0.0
        ie, fe = fuzzify(e, p.e_max)
        id_, fd = fuzzify(de, p.de_max)
        rules = p.rules
        for a, mu_a in ((ie, 1.0 - fe), (ie + 1, fe)):
            if mu_a <= 0.0:
                continue
            row = rules[a]
            for b, mu_b in ((id_, 1.0 - fd), (id_ + 1, fd)):
                w = mu_a if mu_a < mu_b else mu_b
                t = row[b]
                if w > s[t]:
                    s[t] = w
        num = 0.0
        den = 0.0
        for x, j, lo in self._grid:
            s_lo = s[j]
            s_hi = s[j + 1]
            hi = 1.0 - lo
            m_lo = s_lo if s_lo < lo else lo
            m_hi = s_hi if s_hi < hi else hi
            mu = m_lo if m_lo > m_hi else m_hi
            num += mu * x
            den += mu
        if den <= 0.0:
            return 0.0
        return num / den

    def step(self, e: float) -> float:
        p = self.p
        out = self.infer(e, e - self.e_prev)
        self.e_prev = e
        u_raw = self.u_prev + out if p.incremental else out
        u = u_raw
        if u > p.u_max:
            u = p.u_max
        elif u < -p.u_max:
            u = -p.u_max
        self.saturated = u != u_raw
        self.u_prev = u
        return u


class FlcController(WheelPair):
    """Two independent wheel FLCs on e = w_d - w_meas."""

    __slots__ = ()

    def __init__(self, p: FlcParams) -> None:
        super().__init__(p, FlcWheel(p), FlcWheel(p))
