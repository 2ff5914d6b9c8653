#!/usr/bin/env python3
"""The banana log-likelihood as a Pisces log-likelihood program (docs/plugins.md).

    ln L(x, y) = ln N(x; 0, a^2) + ln N(y - b (x^2 - a^2); 0, c^2)

the same ln L as the in-tree `[target] type = "banana"` (models/src/toy/banana.rs), with the
same floating-point operations in the same order (Python floats are IEEE doubles and
math.log is the C library's log), so that a run gives the same samples bit for bit.

Reads one JSON request per line on stdin, {"id": 7, "params": [x, y]}, and writes one reply
per line on stdout, echoing the request's id: {"id": 7, "ln_likelihood": -3.2}, or
{"id": 7, "error": "why"}. Usage: banana_lnl.py [A [B [C]]] (defaults 1 1 1). Works in both
modes: it answers lines until its stdin ends.
"""
import json
import math
import sys


def ln_normal(x, mu, sd):
    """ln N(x; mu, sd^2), as pisces_models::toy::ln_normal."""
    z = (x - mu) / sd
    return -0.5 * z * z - math.log(sd) - 0.5 * math.log(2.0 * math.pi)


def ln_likelihood(x, y, a, b, c):
    return ln_normal(x, 0.0, a) + ln_normal(y - b * (x * x - a * a), 0.0, c)


def main():
    given = [float(v) for v in sys.argv[1:4]]
    a, b, c = given + [1.0] * (3 - len(given))
    for line in sys.stdin:
        if not line.strip():
            continue
        request = json.loads(line)
        params = request["params"]
        if len(params) != 2:
            reply = {"id": request.get("id"), "error": f"expected 2 parameters, got {len(params)}"}
        else:
            value = ln_likelihood(params[0], params[1], a, b, c)
            if math.isnan(value):
                reply = {"id": request.get("id"), "error": f"ln L is NaN at {params}"}
            else:
                # JSON has no infinities: null is ln L = -inf (a zero likelihood).
                reply = {"id": request.get("id"), "ln_likelihood": None if value == -math.inf else value}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
