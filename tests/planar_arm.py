"""An independent planar 3-link model of the attachment, written from paper Table 1 and eq. 5.

Link k has absolute angle phi_k = theta_1 + ... + theta_k; its centre of mass sits at distance
l_k from its joint, delta_k off the link line. D(theta) from the COM Jacobians; the velocity
product terms from the centripetal accelerations of the COMs (planar: omega x I omega = 0);
G(theta) from the potential energy. Used by the tests only, never by the package.
"""

import numpy as np


class PlanarArm:
    def __init__(self, L, l, delta, m, inertia, g=9.81):
        self.L, self.l, self.delta = np.asarray(L), np.asarray(l), np.asarray(delta)
        self.m, self.I, self.g = np.asarray(m), np.asarray(inertia), g

    def _terms(self, q):
        """For COM k: list of (r, angle, first joint index) segments whose sum is its position."""
        phi = np.cumsum(q)
        out = []
        for k in range(3):
            segs = [(self.L[j], phi[j], j) for j in range(k)]
            segs.append((self.l[k], phi[k] + self.delta[k], k))
            out.append(segs)
        return out

    def com_positions(self, q):
        return np.array([sum(r * np.array([np.cos(a), np.sin(a)]) for r, a, _ in segs) for segs in self._terms(q)])

    def com_jacobians(self, q):
        Js = []
        for segs in self._terms(q):
            J = np.zeros((2, 3))
            for r, a, j in segs:
                d = r * np.array([-np.sin(a), np.cos(a)])
                J[:, : j + 1] += d[:, None]  # segment j turns with joints 0..j
            Js.append(J)
        return Js

    def mass_matrix(self, q):
        D = np.zeros((3, 3))
        for k, J in enumerate(self.com_jacobians(q)):
            Jw = np.array([1.0 if j <= k else 0.0 for j in range(3)])
            D += self.m[k] * J.T @ J + self.I[k] * np.outer(Jw, Jw)
        return D

    def coriolis(self, q, qd):
        """C(theta, theta_dot) theta_dot."""
        w = np.cumsum(qd)
        c = np.zeros(3)
        for k, (segs, J) in enumerate(zip(self._terms(q), self.com_jacobians(q))):
            acc = np.zeros(2)
            for r, a, j in segs:
                acc -= r * w[j] ** 2 * np.array([np.cos(a), np.sin(a)])
            c += self.m[k] * J.T @ acc
        return c

    def gravity(self, q):
        return sum(self.m[k] * self.g * J[1] for k, J in enumerate(self.com_jacobians(q)))

    def tip(self, q):
        phi = np.cumsum(q)
        return sum(self.L[j] * np.array([np.cos(phi[j]), np.sin(phi[j])]) for j in range(3))
