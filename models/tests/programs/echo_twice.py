#!/usr/bin/env python3
"""The line model of misbehave.py (y_i = a + b * 0.5 * i, i = 0..5), answered correctly but
written twice at request N (argv[1], default 7), the reproducer of a reply line too many.
With --no-id the replies leave out the request's id (an old-style program); with
--null-error every reply carries "error": null."""
import json
import sys

twice_at = int(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1].isdigit() else 7
no_id = "--no-id" in sys.argv
null_error = "--null-error" in sys.argv
count = 0
for line in sys.stdin:
    if not line.strip():
        continue
    count += 1
    request = json.loads(line)
    a, b = request["params"]
    reply = {"outputs": [a + b * 0.5 * i for i in range(6)]}
    if not no_id and "id" in request:
        reply["id"] = request["id"]
    if null_error:
        reply["error"] = None
    text = json.dumps(reply) + "\n"
    sys.stdout.write(text * (2 if count == twice_at else 1))
    sys.stdout.flush()
