#!/usr/bin/env python3
"""A damped harmonic oscillator as a Pisces external-program model (docs/plugins.md).

    x'' + 2 zeta omega x' + omega^2 x = 0,   x(0) = 1, x'(0) = 0

Reads one JSON request per line on stdin, {"id": 7, "params": [omega, zeta]}, and writes
one reply per line on stdout, echoing the request's id: {"id": 7, "outputs": [x(t_1), ...,
x(t_n)]} at t_k = k t_final / n, or {"id": 7, "error": "why"}. Usage: oscillator.py
[T_FINAL [N_OBS]] (defaults 10 and 40). Works in both modes: it answers lines until its
stdin ends.
"""
import json
import math
import sys


def trajectory(omega, zeta, t_final, n):
    """Closed-form x(t_k), k = 1..n (under-, critically and over-damped)."""
    out = []
    for k in range(1, n + 1):
        t = k * t_final / n
        if zeta < 1.0:
            wd = omega * math.sqrt(1.0 - zeta * zeta)
            x = math.exp(-zeta * omega * t) * (math.cos(wd * t) + zeta * omega / wd * math.sin(wd * t))
        elif zeta == 1.0:
            x = math.exp(-omega * t) * (1.0 + omega * t)
        else:
            s = omega * math.sqrt(zeta * zeta - 1.0)
            r1, r2 = -zeta * omega + s, -zeta * omega - s
            x = (r1 * math.exp(r2 * t) - r2 * math.exp(r1 * t)) / (r1 - r2)
        out.append(x)
    return out


def main():
    t_final = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 40
    for line in sys.stdin:
        if not line.strip():
            continue
        request = json.loads(line)
        omega, zeta = request["params"]
        if not omega > 0.0 or not zeta >= 0.0:
            reply = {"id": request.get("id"), "error": f"need omega > 0 and zeta >= 0, got {omega}, {zeta}"}
        else:
            reply = {"id": request.get("id"), "outputs": trajectory(omega, zeta, t_final, n)}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
