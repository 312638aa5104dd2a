#!/usr/bin/env python3
"""The Drucker-Prager friction angle that a homogeneous body's critical spin implies
(docs/model.md section 11): solves Omega_c(phi; Y)^2 = (5 k + 4 alpha) / (1/sqrt(3) + 2 alpha),
alpha = 2 sin(phi) / (sqrt(3) (3 - sin(phi))), k = 6 Y cos(phi) / (sqrt(3) (3 - sin(phi))),
for phi, by bisection (Omega_c rises with phi at every Y >= 0).

usage: dp_angle.py Y:OMEGA_C ...   e.g. dp_angle.py 0.1:1.2544 0.01:1.0581 0:0.98"""
import math
import sys


def dp_spin(phi_deg, Y):
    s, c = math.sin(math.radians(phi_deg)), math.cos(math.radians(phi_deg))
    alpha = 2 * s / (math.sqrt(3) * (3 - s))
    k = 6 * Y * c / (math.sqrt(3) * (3 - s))
    return math.sqrt((5 * k + 4 * alpha) / (1 / math.sqrt(3) + 2 * alpha))


def angle(Y, omega):
    lo, hi = 0.01, 89.0
    if not dp_spin(lo, Y) < omega < dp_spin(hi, Y):
        return float("nan")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if dp_spin(mid, Y) < omega:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        Y, om = (float(v) for v in arg.split(":"))
        print("Y %-6g critical spin %.5f  Drucker-Prager spin at 35 deg %.5f  implied angle %.2f deg"
              % (Y, om, dp_spin(35.0, Y), angle(Y, om)))
