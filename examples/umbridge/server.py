#!/usr/bin/env python3
"""A small UM-Bridge server for examples/umbridge: two models on one port.

- `line`: the forward model y_i = a + b x_i at x = 0, 0.5, ..., 2.5 (input [2], output [6]);
  config `{"slope_scale": s}` multiplies b (default 1).
- `gauss`: the log-density of a 2-D Gaussian (mean (0.5, -0.3), sds 0.4 and 0.7,
  correlation 0.5) (input [2], output [1]).

Run it with the reference package (scripts/install-umbridge.sh):

    target/umbridge-venv/bin/python examples/umbridge/server.py 4242

It serves 4 requests at a time (max_workers) and listens on every interface (the package
has no host argument): on a shared machine, firewall the port or use a container.
"""
import math
import sys

import umbridge


class Line(umbridge.Model):
    def __init__(self):
        super().__init__("line")

    def get_input_sizes(self, config):
        return [2]

    def get_output_sizes(self, config):
        return [6]

    def __call__(self, parameters, config):
        a, b = parameters[0]
        b *= float(config.get("slope_scale", 1.0))
        return [[a + b * x for x in [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]]]

    def supports_evaluate(self):
        return True


class Gauss(umbridge.Model):
    def __init__(self):
        super().__init__("gauss")

    def get_input_sizes(self, config):
        return [2]

    def get_output_sizes(self, config):
        return [1]

    def __call__(self, parameters, config):
        x, y = parameters[0]
        m1, m2, s1, s2, r = 0.5, -0.3, 0.4, 0.7, 0.5
        z1, z2 = (x - m1) / s1, (y - m2) / s2
        q = (z1 * z1 - 2.0 * r * z1 * z2 + z2 * z2) / (1.0 - r * r)
        return [[-0.5 * q - math.log(2.0 * math.pi * s1 * s2 * math.sqrt(1.0 - r * r))]]

    def supports_evaluate(self):
        return True


if __name__ == "__main__":
    port = int(sys.argv[1]) if len(sys.argv) > 1 else 4242
    umbridge.serve_models([Line(), Gauss()], port, max_workers=4)
