#!/usr/bin/env python3
"""A program model that misbehaves on purpose, chosen by its parameters (a, b):
a < -5 crash, a > 100 hang, 50 < a <= 100 garbage line, b > 50 wrong output count,
b < -50 an error reply; otherwise y_i = a + b * 0.5 * i, i = 0..5 (the model of
tests/data/line.toml)."""
import json
import os
import sys
import time

sys.stderr.write(f"misbehave started, pid {os.getpid()}\n")
sys.stderr.flush()
for line in sys.stdin:
    request = json.loads(line)
    a, b = request["params"]
    if a < -5:
        sys.stderr.write("misbehave: crashing on purpose\n")
        sys.stderr.flush()
        os._exit(3)
    if a > 100:
        time.sleep(3600)
    if a > 50:
        reply = "this is not json"
    elif b > 50:
        reply = json.dumps({"id": request.get("id"), "outputs": [1.0, 2.0]})
    elif b < -50:
        reply = json.dumps({"id": request.get("id"), "error": "b is too negative"})
    else:
        reply = json.dumps({"id": request.get("id"), "outputs": [a + b * 0.5 * i for i in range(6)]})
    sys.stdout.write(reply + "\n")
    sys.stdout.flush()
