"""Independent SymPy reference model of the 3-PSS prismatic Delta robot (test helper).

Nothing here uses :mod:`pdr_gym.dynamics` or :mod:`pdr_gym.kinematics` formulas: the
equations of motion are derived by :class:`sympy.physics.mechanics.LagrangesMethod`
from particles, a potential energy, applied forces and the holonomic constraints.

Model
-----
Generalised coordinates ``q = (z_1, z_2, z_3, P_x, P_y, P_z)``, ``z_i = l + d_i``,
``z`` up, gravity ``g`` along ``-z``. Carriage ``i`` is a particle of effective mass
``m = m_c + m_L`` moving on the vertical line through ``(x_i, y_i)``,
``x_i = (R - r) cos beta_i``, ``y_i = (R - r) sin beta_i``, ``beta_i = (i-1) 2 pi/3``;
the platform is a particle of mass ``M = m_MP + 3 m_L`` at ``P``. (Link mass split
half/half, link rotational inertia neglected.)

    K = 1/2 M |P_dot|^2 + 1/2 m sum_i z_dot_i^2,   V = M g P_z + m g sum_i z_i,
    h_i = (P_x - x_i)^2 + (P_y - y_i)^2 + (P_z - z_i)^2 - L^2 = 0.

Lagrange's equations of the first kind, in the convention used throughout this
module (the ``lambda`` returned by :meth:`SympyDelta.solve_forward` etc.)::

    d/dt(dL/dq_dot_j) - dL/dq_j = Q_j + sum_i lambda_i dh_i/dq_j,

with ``Q = (Q_1, Q_2, Q_3, F_x, F_y, F_z)``. SymPy's own multipliers ``lam_i`` enter
its ``eom`` as ``... - Q + A^T lam = 0`` (``lam_coeffs = -A``), i.e.
``lambda = -lam``; the conversion is checked symbolically at build time.

The 9 equations (6 equations of motion and the 3 twice-differentiated constraints
``A q_ddot + A_dot q_dot = 0``) are linear in ``(q_ddot, lambda, Q_1..3)``; they are
lambdified once as ``E(x) @ [q_ddot, lambda, Q_123] = e(x, F)`` and partitioned
numerically for forward (unknowns ``q_ddot, lambda``) or inverse (unknowns
``P_ddot, lambda, Q_123`` for given ``z_ddot``) problems.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

__all__ = ["SympyDelta", "get_model", "param_values"]

PARAM_NAMES = ("rho", "L", "m", "M", "g")


def param_values(params) -> tuple[float, ...]:
    """Numeric values of the reference's parameters, taken from the raw fields of ``params``.

    The effective masses are formed here from ``m_c, m_L, m_MP`` (not from the
    project's ``carriage_mass``/``platform_mass`` properties).
    """
    rho = params.R - params.r
    m = params.m_c + params.m_L
    M = params.m_MP + 3.0 * params.m_L
    return (rho, params.L, m, M, params.g)


class SympyDelta:
    """Symbolic derivation (once) and numeric solvers of the reference model."""

    def __init__(self) -> None:
        t = me.dynamicsymbols._t
        rho, Lk, m, M, g = sp.symbols("rho L_link m M g", positive=True)
        z = me.dynamicsymbols("z1:4")
        Px, Py, Pz = me.dynamicsymbols("P_x P_y P_z")
        q = list(z) + [Px, Py, Pz]

        Qs = sp.symbols("Q1:4")
        Fs = sp.symbols("F_x F_y F_z")

        N = me.ReferenceFrame("N")
        O = me.Point("O")
        O.set_vel(N, 0)
        beta = [sp.Integer(i) * 2 * sp.pi / 3 for i in range(3)]
        xy = [(rho * sp.cos(b), rho * sp.sin(b)) for b in beta]

        particles = []
        forces = []
        for i in range(3):
            Ci = O.locatenew(f"C{i + 1}", xy[i][0] * N.x + xy[i][1] * N.y + z[i] * N.z)
            Ci.set_vel(N, Ci.pos_from(O).dt(N))
            pa = me.Particle(f"carriage{i + 1}", Ci, m)
            pa.potential_energy = m * g * z[i]
            particles.append(pa)
            forces.append((Ci, Qs[i] * N.z))
        Pp = O.locatenew("P", Px * N.x + Py * N.y + Pz * N.z)
        Pp.set_vel(N, Pp.pos_from(O).dt(N))
        plat = me.Particle("platform", Pp, M)
        plat.potential_energy = M * g * Pz
        particles.append(plat)
        forces.append((Pp, Fs[0] * N.x + Fs[1] * N.y + Fs[2] * N.z))

        Lag = me.Lagrangian(N, *particles)
        h = sp.Matrix(
            [(Px - xy[i][0]) ** 2 + (Py - xy[i][1]) ** 2 + (Pz - z[i]) ** 2 - Lk**2 for i in range(3)]
        )
        lm = me.LagrangesMethod(Lag, q, forcelist=forces, frame=N, hol_coneqs=list(h))
        eom = lm.form_lagranges_equations()  # 6 x 1, contains SymPy's lam_i
        lam_sp = list(lm.lam_vec)

        # plain symbols for numerics
        qs = sp.symbols("q1:7")
        vs = sp.symbols("v1:7")
        as_ = sp.symbols("a1:7")
        lams = sp.symbols("lambda1:4")
        rep = {}
        for qi, vi, ai, qq in zip(q, vs, as_, qs):
            rep[qi.diff(t, 2)] = ai
            rep[qi.diff(t)] = vi
            rep[qi] = qq
        # our convention: lambda = -lam (checked below)
        rep.update({ls: -lo for ls, lo in zip(lam_sp, lams)})

        eom_s = sp.Matrix([sp.expand(e.xreplace(rep)) for e in eom])
        hdd = sp.Matrix([sp.expand(hi.diff(t, 2).xreplace(rep)) for hi in h])
        A = h.xreplace(rep).jacobian(qs)

        # sanity: the multiplier coefficients of the EOM (our convention) are -A^T,
        # i.e. eom = [d/dt dL/dqd - dL/dq] - Q - A^T lambda
        assert sp.simplify(eom_s.jacobian(lams) + A.T) == sp.zeros(6, 3)
        # sanity: the twice-differentiated constraint is A q_ddot + (...), linear in q_ddot
        assert sp.simplify(hdd.jacobian(as_) - A) == sp.zeros(3, 6)

        eqs = eom_s.col_join(hdd)  # 9 equations, == 0
        unknowns = list(as_) + list(lams) + list(Qs)  # 12 unknown-able columns
        E = eqs.jacobian(unknowns)
        zero = {u: 0 for u in unknowns}
        e = -eqs.xreplace(zero)  # E @ x = e
        assert sp.simplify(E * sp.Matrix(unknowns) - e - eqs) == sp.zeros(9, 1)

        args = (qs, vs, Fs, (rho, Lk, m, M, g))
        self._E = sp.lambdify(args, E, "numpy")
        self._e = sp.lambdify(args, e, "numpy")
        self._A = sp.lambdify(((qs), (rho, Lk, m, M, g)), A, "numpy")
        self._h = sp.lambdify(((qs), (rho, Lk, m, M, g)), h.xreplace(rep), "numpy")
        # symbolic objects kept for inspection
        self.eqs, self.A_sym, self.h_sym = eqs, A, h.xreplace(rep)

    # ------------------------------------------------------------------ numerics
    def constraint(self, q, pv) -> np.ndarray:
        return np.asarray(self._h(tuple(q), tuple(pv)), dtype=float).reshape(3)

    def A(self, q, pv) -> np.ndarray:
        return np.asarray(self._A(tuple(q), tuple(pv)), dtype=float).reshape(3, 6)

    def system(self, q, v, F, pv) -> tuple[np.ndarray, np.ndarray]:
        E = np.asarray(self._E(tuple(q), tuple(v), tuple(F), tuple(pv)), dtype=float).reshape(9, 12)
        e = np.asarray(self._e(tuple(q), tuple(v), tuple(F), tuple(pv)), dtype=float).reshape(9)
        return E, e

    def platform_velocity(self, q, z_dot, pv) -> np.ndarray:
        """``P_dot`` from ``A q_dot = 0`` for given ``z_dot`` (own symbolic ``A``)."""
        A = self.A(q, pv)
        return np.linalg.solve(A[:, 3:], -A[:, :3] @ np.asarray(z_dot, float))

    def solve_forward(self, q, v, Q, F, pv) -> tuple[np.ndarray, np.ndarray]:
        """KKT solve for ``(q_ddot (6), lambda (3))`` given actuator ``Q (3)`` and platform force ``F``."""
        E, e = self.system(q, v, F, pv)
        K = E[:, :9]  # [[Mq, -A^T], [A, 0]]
        rhs = e - E[:, 9:] @ np.asarray(Q, float)
        x = np.linalg.solve(K, rhs)
        return x[:6], x[6:9]

    def solve_inverse(self, q, v, z_ddot, F, pv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Solve for ``(Q (3), P_ddot (3), lambda (3))`` given carriage accelerations ``z_ddot``."""
        E, e = self.system(q, v, F, pv)
        cols = list(range(3, 12))  # P_ddot, lambda, Q
        rhs = e - E[:, :3] @ np.asarray(z_ddot, float)
        x = np.linalg.solve(E[:, cols], rhs)
        return x[6:9], x[:3], x[3:6]


@functools.lru_cache(maxsize=1)
def get_model() -> SympyDelta:
    return SympyDelta()
