#!/usr/bin/env python3
"""Exact ln Z of the in-tree cubic class (oscillator_polynomial.toml) on both data sets.

For a fixed noise level s the cubic is a linear-Gaussian model, y ~ N(0, (s β)² I + 5² X Xᵀ)
(X the Vandermonde matrix at τ = t/10, β from the data's meta), so ln p(y | s) is closed form;
the uniform prior on s ∈ [0, 0.5] is integrated by the midpoint rule on 4000 cells (8000 give
the same digits). Plain Python 3, no packages; from the repository root:
    python3 examples/compare/exact_cubic.py
"""
import json
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))
TAU = [k / 20 for k in range(1, 21)]
X = [[t**j for j in range(4)] for t in TAU]
PRIOR_SD = 5.0


def ln_marginal(y, sigma):
    """ln N(y; 0, sigma² I + PRIOR_SD² X Xᵀ) by a Cholesky factorisation."""
    n = len(y)
    c = [[PRIOR_SD**2 * sum(X[i][k] * X[j][k] for k in range(4)) + (sigma**2 if i == j else 0.0)
          for j in range(n)] for i in range(n)]
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            v = c[i][j] - sum(low[i][k] * low[j][k] for k in range(j))
            low[i][j] = math.sqrt(v) if i == j else v / low[j][j]
    z = [0.0] * n
    for i in range(n):
        z[i] = (y[i] - sum(low[i][k] * z[k] for k in range(i))) / low[i][i]
    return -0.5 * sum(v * v for v in z) - sum(math.log(low[i][i]) for i in range(n)) - 0.5 * n * math.log(2 * math.pi)


def ln_evidence(path, cells=4000, s_max=0.5):
    data = json.load(open(path))
    y, beta = data["values"], data["meta"]["beta"]["all"]
    h = s_max / cells
    vals = [ln_marginal(y, (i + 0.5) * h * beta) for i in range(cells)]
    top = max(vals)
    return top + math.log(sum(math.exp(v - top) for v in vals) * h / s_max)


for name, path in [("oscillator data", "../plugins/oscillator.json"), ("cubic data", "data/cubic.json")]:
    print(f"cubic class, {name}: ln Z = {ln_evidence(os.path.join(HERE, path)):.4f}")
