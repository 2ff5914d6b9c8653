#!/usr/bin/env python3
"""Regenerate the toy data sets of examples/toy (deterministic: fixed seeds, Python's
own Mersenne Twister, no third-party packages). The files are written next to this
script, from whatever directory it is run:

    python3 examples/toy/make_data.py

Each data file records its seed, noise level and nominal parameters in `meta`."""
import json, math, os, random

HERE = os.path.dirname(os.path.abspath(__file__))

def here(name):
    return os.path.join(HERE, name)

def write(path, values, channel, nominal, sigma, seed, description):
    data = {
        "values": values,
        "channels": [channel] * len(values),
        "meta": {"seed": seed, "nominal": nominal, "description": description},
    }
    with open(here(path), "w") as f:
        json.dump(data, f, indent=1)
        f.write("\n")

# Linear-Gaussian, 2 parameters: rows [1, x] at x = 0, 0.25, ..., 1.75 (intercept and slope,
# correlated a posteriori); theta = (0.8, -0.5); sigma = 0.5.
rng = random.Random(11)
xs = [0.25 * i for i in range(8)]
design2 = [[1.0, x] for x in xs]
theta2 = [0.8, -0.5]
y2 = [round(sum(a * t for a, t in zip(row, theta2)) + rng.gauss(0.0, 0.5), 6) for row in design2]
write("linear_gaussian_2d.json", y2, "y", {"a": 0.8, "b": -0.5}, 0.5, 11,
      "y = a + b x at x = 0, 0.25, ..., 1.75 plus N(0, 0.5^2) noise (make_data.py)")

# Linear-Gaussian, 6 parameters: a 30 x 6 design with N(0,1) entries (seed 12, written to
# linear_gaussian_6d_design.csv); theta = (1, -0.5, 0.25, 0, 0.75, -1); sigma = 0.8.
rng = random.Random(12)
design6 = [[round(rng.gauss(0.0, 1.0), 4) for _ in range(6)] for _ in range(30)]
with open(here("linear_gaussian_6d_design.csv"), "w") as f:
    f.write("# 30 x 6 design matrix, N(0,1) entries (make_data.py, seed 12)\n")
    for row in design6:
        f.write(", ".join(f"{v:.4f}" for v in row) + "\n")
theta6 = [1.0, -0.5, 0.25, 0.0, 0.75, -1.0]
y6 = [round(sum(a * t for a, t in zip(row, theta6)) + rng.gauss(0.0, 0.8), 6) for row in design6]
write("linear_gaussian_6d.json", y6, "y", {f"theta{i+1}": t for i, t in enumerate(theta6)}, 0.8, 12,
      "y = X theta plus N(0, 0.8^2) noise, X in linear_gaussian_6d_design.csv (make_data.py)")

# Polynomial classes: degree-2 truth y = 0.5 - 1.0 x + 1.5 x^2 at 21 points on [-1, 1];
# sigma = 0.25.
rng = random.Random(13)
xp = [round(-1.0 + 0.1 * i, 10) for i in range(21)]
cp = [0.5, -1.0, 1.5]
yp = [round(cp[0] + cp[1] * x + cp[2] * x * x + rng.gauss(0.0, 0.25), 6) for x in xp]
write("polynomial_data.json", yp, "y", {"c0": 0.5, "c1": -1.0, "c2": 1.5}, 0.25, 13,
      "y = 0.5 - x + 1.5 x^2 at x = -1, -0.9, ..., 1 plus N(0, 0.25^2) noise (make_data.py)")
# Linear-Gaussian, 4 parameters, concentrated: a 30 x 4 design with N(0,1) entries (seed 14,
# written into linear_gaussian_4d.toml); theta = (0.5, -1, 0.25, 1.5); sigma = 0.5; with the
# N(0, 5^2) priors of the configuration the posterior sd is about 50x below the prior's.
rng = random.Random(14)
design4 = [[round(rng.gauss(0.0, 1.0), 4) for _ in range(4)] for _ in range(30)]
theta4 = [0.5, -1.0, 0.25, 1.5]
y4 = [round(sum(a * t for a, t in zip(row, theta4)) + rng.gauss(0.0, 0.5), 6) for row in design4]
write("linear_gaussian_4d.json", y4, "y", {f"theta{i+1}": t for i, t in enumerate(theta4)}, 0.5, 14,
      "y = X theta plus N(0, 0.5^2) noise, X in linear_gaussian_4d.toml (make_data.py)")
print("design4 rows:")
for row in design4:
    print("  [" + ", ".join(f"{v:.4f}" for v in row) + "],")
print("design2 y:", y2)
print("poly y:", yp)
