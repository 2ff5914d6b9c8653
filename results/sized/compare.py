#!/usr/bin/env python3
"""The sized-correction runs (results/sized/<exp>) against the committed fixed-correction runs
of the same configuration (docs/results.md (c)): each parameter's mean and sd, and ln Z, with
the difference in units of its Monte Carlo standard error.

    python3 results/sized/compare.py            (from the repository root; standard library only)
    python3 results/sized/compare.py results/sized_t05    (another directory of the twelve)

Standard errors: a mean's from 20 batch means of samples.csv in sample order (duplicates of a
resampled sample are neighbours, so this counts them once), combined over the two runs as
sqrt(se1² + se2²); an sd's the same for the centred squares, sd ≈ sqrt(E[(θ − mean)²]);
ln Z's the two runs' reported standard errors combined.
"""
import csv
import json
import math
import os
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
# The committed fixed-correction run of each experiment with today's kernel (look-ahead):
# E1/E2 in lookahead_check/ (adaptive/ holds the older kernel's), E3–E5 in adaptive/.
BASELINE = {
    "e1_01": "lookahead_check", "e1_10": "lookahead_check", "e1_20": "lookahead_check",
    "e2_01": "lookahead_check", "e2_10": "lookahead_check", "e2_20": "lookahead_check",
    "e3_01": "adaptive", "e3_10": "adaptive", "e4_01": "adaptive", "e4_10": "adaptive",
    "e5_01": "adaptive", "e5_10": "adaptive",
}
BATCHES = 20


def samples(d):
    with open(os.path.join(d, "samples.csv")) as f:
        rows = list(csv.reader(f))
    names = [n for n in rows[0] if n not in ("ln_likelihood", "ln_prior")]
    cols = {n: [float(r[i]) for r in rows[1:]] for i, n in enumerate(rows[0]) if n in names}
    return names, cols


def batch_se(x):
    b = len(x) // BATCHES
    means = [sum(x[k * b:(k + 1) * b]) / b for k in range(BATCHES)]
    m = sum(means) / BATCHES
    return math.sqrt(sum((v - m) ** 2 for v in means) / (BATCHES - 1) / BATCHES)


def moments(x):
    n = len(x)
    m = sum(x) / n
    sq = [(v - m) ** 2 for v in x]
    var = sum(sq) / n
    sd = math.sqrt(var)
    # se of sd from the se of the variance: d sd = d var / (2 sd)
    return m, batch_se(x), sd, batch_se(sq) / (2 * sd)


def summary(d):
    with open(os.path.join(d, "summary.json")) as f:
        s = json.load(f)
    with open(os.path.join(d, "timing.json")) as f:
        t = json.load(f)
    return s, t


def main():
    runs_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join("results", "sized")
    print("| run | exact runs (training + correction) | wall | parameter | mean sized (fixed) | Δ/se | sd sized (fixed) | Δsd/se | ln Z sized (fixed) | Δ/se |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for exp, base in BASELINE.items():
        sized = os.path.join(ROOT, runs_dir, exp)
        fixed = os.path.join(ROOT, "results", base, exp)
        if not os.path.exists(os.path.join(sized, "summary.json")):
            continue
        s1, t1 = summary(sized)
        s0, _ = summary(fixed)
        names, c1 = samples(sized)
        _, c0 = samples(fixed)
        d = s1["diagnostics"]
        z1 = s1["log_evidence"][s1["sampler"]]
        z0 = s0["log_evidence"][s0["sampler"]]
        dz = (z1["value"] - z0["value"]) / math.hypot(z1["std_error"], z0["std_error"])
        runs = f'{d["exact_runs"]} ({d["training_runs"]} + {d["correction"]["model_runs"]})'
        wall = f'{t1["total_seconds"] / 60:.1f} min'
        for i, n in enumerate(names):
            m1, se1, sd1, sse1 = moments(c1[n])
            m0, se0, sd0, sse0 = moments(c0[n])
            dm = (m1 - m0) / math.hypot(se1, se0)
            ds = (sd1 - sd0) / math.hypot(sse1, sse0)
            worst = max(worst, abs(dm), abs(ds))
            head = f"| {exp} ({base}) | {runs} | {wall} |" if i == 0 else "| | | |"
            z = f'| {z1["value"]:.2f} ± {z1["std_error"]:.2f} ({z0["value"]:.2f} ± {z0["std_error"]:.2f}) | {dz:+.1f} |' if i == 0 else "| | |"
            print(f"{head} {n} | {m1:.5g} ({m0:.5g}) | {dm:+.1f} | {sd1:.4g} ({sd0:.4g}) | {ds:+.1f} {z}")
    print(f"\nlargest |Δ/se| of a mean or sd: {worst:.1f}")


if __name__ == "__main__":
    main()
