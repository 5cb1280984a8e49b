"""Small systems whose Lie derivatives are derived by hand in the tests."""

import casadi as ca
import numpy as np

import esiac_sym as es


def siso_rd3():
    """x1' = sin x2, x2' = x3, x3' = -x1 + (2 + cos x1) u, y = x1: r = 3 on |x2| < pi/2.

    Hand derivation: y' = sin x2, y'' = cos(x2) x3,
    y''' = -sin(x2) x3^2 + cos(x2) (-x1 + (2 + cos x1) u),
    so A = cos(x2) (2 + cos x1), b = -sin(x2) x3^2 - cos(x2) x1.
    """
    x = ca.SX.sym("x", 3)
    f = ca.vertcat(ca.sin(x[1]), x[2], -x[0])
    g = ca.vertcat(0, 0, 2 + ca.cos(x[0]))
    s = es.System(name="siso3", x=x, f=f, g=g, h=x[0], domain=([-1, -1, -1], [1, 1, 1]))
    A = lambda v: np.array([[np.cos(v[1]) * (2 + np.cos(v[0]))]])  # noqa: E731
    b = lambda v: np.array([-np.sin(v[1]) * v[2] ** 2 - np.cos(v[1]) * v[0]])  # noqa: E731
    xi = lambda v: np.array([v[0], np.sin(v[1]), np.cos(v[1]) * v[2]])  # noqa: E731
    return s, A, b, xi


def flexible_joint(a=2.0, c=3.0, k_over_j=1.5, inv_j=0.5):
    """Single-link flexible joint (Spong): r = 4.

    x1' = x2, x2' = -a sin x1 - c (x1 - x3), x3' = x4, x4' = k/J (x1 - x3) + u/J, y = x1.
    y''' = -a cos(x1) x2 - c (x2 - x4),
    y'''' = a sin(x1) x2^2 + (a cos x1 + c)(a sin x1 + c (x1 - x3)) + c k/J (x1 - x3) + c/J u.
    """
    x = ca.SX.sym("x", 4)
    f = ca.vertcat(x[1], -a * ca.sin(x[0]) - c * (x[0] - x[2]), x[3], k_over_j * (x[0] - x[2]))
    g = ca.vertcat(0, 0, 0, inv_j)
    s = es.System(name="flexjoint", x=x, f=f, g=g, h=x[0], domain=([-2] * 4, [2] * 4))
    A = lambda v: np.array([[c * inv_j]])  # noqa: E731

    def b(v):
        return np.array([a * np.sin(v[0]) * v[1] ** 2 + (a * np.cos(v[0]) + c) * (a * np.sin(v[0]) + c * (v[0] - v[2]))
                         + c * k_over_j * (v[0] - v[2])])

    def xi(v):
        return np.array([v[0], v[1], -a * np.sin(v[0]) - c * (v[0] - v[2]), -a * np.cos(v[0]) * v[1] - c * (v[1] - v[3])])

    return s, A, b, xi


def mimo_mixed():
    """x1' = x2, x2' = sin x3 + u1, x3' = u2 + x1 u1; y = (x1, x3): r = (2, 1).

    A = [[1, 0], [x1, 1]], b = [sin x3, 0], xi = [x1, x2, x3].
    """
    x = ca.SX.sym("x", 3)
    f = ca.vertcat(x[1], ca.sin(x[2]), 0)
    g = ca.vertcat(ca.horzcat(0, 0), ca.horzcat(1, 0), ca.horzcat(x[0], 1))
    s = es.System(name="mimo", x=x, f=f, g=g, h=ca.vertcat(x[0], x[2]), domain=([-1] * 3, [1] * 3))
    A = lambda v: np.array([[1.0, 0.0], [v[0], 1.0]])  # noqa: E731
    b = lambda v: np.array([np.sin(v[2]), 0.0])  # noqa: E731
    xi = lambda v: np.array([v[0], v[1], v[2]])  # noqa: E731
    return s, A, b, xi


def wide():
    """p > m: x1' = x2, x2' = -x1 + u1 + u2 + cos(x1) u3; y = x1: r = 2, A = [1, 1, cos x1], b = -x1."""
    x = ca.SX.sym("x", 2)
    f = ca.vertcat(x[1], -x[0])
    g = ca.vertcat(ca.horzcat(0, 0, 0), ca.horzcat(1, 1, ca.cos(x[0])))
    s = es.System(name="wide", x=x, f=f, g=g, h=x[0], domain=([-1, -1], [1, 1]))
    A = lambda v: np.array([[1.0, 1.0, np.cos(v[0])]])  # noqa: E731
    b = lambda v: np.array([-v[0]])  # noqa: E731
    xi = lambda v: np.array([v[0], v[1]])  # noqa: E731
    return s, A, b, xi


HAND = {"siso_rd3": siso_rd3, "flexible_joint": flexible_joint, "mimo_mixed": mimo_mixed, "wide": wide}
EXPECTED_RD = {"siso_rd3": (3,), "flexible_joint": (4,), "mimo_mixed": (2, 1), "wide": (2,)}


def random_points(system, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, up = np.array(system.domain[0]), np.array(system.domain[1])
    return lo + rng.random((n, lo.size)) * (up - lo)


def payload_arm(mes, delta=1.5, step=0.01, iterations=2):
    """The URDF two-link arm (examples/urdf/two_link_arm.urdf) with a payload of 0-3 kg at the second link's tip,
    certainty equivalence in torque form (es.PhysicalParameters), poles at -4 rad/s, a sigmoid reference."""
    import os

    urdf = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "urdf",
                        "two_link_arm.urdf")
    P = es.library.Payload("link2", mass=(0.0, 3.0), offset=(1.0, 0.0, 0.0))
    s = es.library.from_urdf(urdf, gravity=(0, -9.8, 0), payload=P, name="arm_payload")
    t = ca.SX.sym("t")
    q_d = 1 / (1 + ca.exp(-t))
    spec = es.Design(reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)), gains=es.PoleGains([[-4, -4]] * 2),
                     uncertainty=es.PhysicalParameters(), mes=mes,
                     scenarios=[es.Scenario("m", delta=[delta], iterations=iterations,
                                            integrator=es.IntegratorSpec(method="rk4", step=step))])
    return es.design(s, spec)
