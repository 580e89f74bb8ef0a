"""Solve the cylinder pin geometry of models/excavator.xml and print it with its moment arms.

For each joint the cylinder runs from a pin on the parent link (distance ``a`` from the joint,
angle ``alpha`` in the parent frame) to a pin on the child link (distance ``b``, angle ``beta``
in the child frame). With psi = theta + beta - alpha the triangle gives

    h(theta)^2 = a^2 + b^2 - 2 a b cos(psi),    dh/dtheta = a b sin(psi) / h.

Choices (see models/README.md): the joint range, the closed length z (paper Table 1), the
stroke as a fraction of z typical of 20-t excavator cylinders, and the triangle angle psi at
the closed end. ``a`` and ``b`` then follow from h(closed end) = z and h(other end) = z + S.

Run: python tools/pin_geometry.py
"""

import math

DEG = math.pi / 180

#         joint range [deg]   closed at   z [m]  stroke/z  psi at closed [deg]  alpha [deg]
SPEC = {
    "boom": ((-30.0, 60.0), "lo", 1.88, 0.70, 30.0, -70.0),
    "arm": ((-150.0, -40.0), "hi", 1.97, 0.73, -30.0, 165.0),
    "bucket": ((-80.0, 30.0), "hi", 1.62, 0.70, -30.0, 170.0),
}


def solve(rng, closed, z, ratio, psi_c_deg, alpha_deg):
    span = (rng[1] - rng[0]) * DEG
    stroke = round(ratio * z, 3)
    h0, h1 = z, z + stroke
    psi0 = psi_c_deg * DEG
    # the far end: psi grows in magnitude away from the closed end
    psi1 = psi0 + math.copysign(span, psi0)
    c0, c1 = math.cos(psi0), math.cos(psi1)
    # h0^2 = s - 2 p c0, h1^2 = s - 2 p c1 with s = a^2 + b^2, p = a b
    p = (h1**2 - h0**2) / (2 * (c0 - c1))
    s = h0**2 + 2 * p * c0
    apb, amb = math.sqrt(s + 2 * p), math.sqrt(s - 2 * p)
    big, small = (apb + amb) / 2, (apb - amb) / 2
    theta_c = rng[0] if closed == "lo" else rng[1]
    beta = psi_c_deg + alpha_deg - theta_c
    return stroke, big, small, beta


def main():
    for joint, (rng, closed, z, ratio, psi_c, alpha) in SPEC.items():
        stroke, big, small, beta = solve(rng, closed, z, ratio, psi_c, alpha)
        a, b = (small, big) if joint == "boom" else (big, small)
        print(f"{joint}: range {rng} deg, z = {z} m, stroke = {stroke} m")
        print(f"  parent pin a = {a:.6f} m at alpha = {alpha} deg; child pin b = {b:.6f} m at beta = {beta} deg")
        ax, az = a * math.cos(alpha * DEG), a * math.sin(alpha * DEG)
        bx, bz = b * math.cos(beta * DEG), b * math.sin(beta * DEG)
        print(f"  parent pin offset from joint: ({ax:.6f}, {az:.6f}); child pin: ({bx:.6f}, {bz:.6f})")
        for th in (rng[0], 0.5 * (rng[0] + rng[1]), rng[1]):
            psi = (th + beta - alpha) * DEG
            h = math.sqrt(a * a + b * b - 2 * a * b * math.cos(psi))
            print(f"    theta {th:7.1f} deg: h = {h:.4f} m, dh/dtheta = {a * b * math.sin(psi) / h:+.4f} m/rad")


if __name__ == "__main__":
    main()
