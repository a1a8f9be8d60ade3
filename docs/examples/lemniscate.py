"""Writes docs/examples/lemniscate.csv, the worked example of docs/trajectories.md.

Lemniscate of Bernoulli, half-width a = 1.5 m, one lap in 40 s, sampled every 0.1 s (not the
controller's 10 ms: ddtrack resamples it), no theta column (ddtrack takes the tangent heading):

    s = 2 pi t / 40,  x = a cos s / (1 + sin^2 s),  y = a sin s cos s / (1 + sin^2 s)

Run: python docs/examples/lemniscate.py
"""
from pathlib import Path

import numpy as np

A, T, DT = 1.5, 40.0, 0.1

t = np.round(np.arange(round(T / DT) + 1) * DT, 10)
s = 2.0 * np.pi * t / T
den = 1.0 + np.sin(s) ** 2
x, y = A * np.cos(s) / den, A * np.sin(s) * np.cos(s) / den
out = Path(__file__).with_name("lemniscate.csv")
with open(out, "w", encoding="utf-8") as f:
    f.write("# lemniscate of Bernoulli, a = 1.5 m, 40 s, every 0.1 s: docs/examples/lemniscate.py\n")
    f.write("t,x,y\n")
    for row in zip(t, x, y):
        f.write(",".join(f"{v:.6f}" for v in row) + "\n")
print(f"wrote {out} ({len(t)} samples)")
