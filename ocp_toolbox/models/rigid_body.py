"""Rigid-body algorithms over a kinematic tree, written with CasADi ``SX`` (no Pinocchio needed).

The tree is the one :class:`~ocp_toolbox.models.urdf.UrdfModel` reads from Pinocchio: a tuple of
joints, parents first, each a dict with ``kind`` ("revolute", "continuous" or "prismatic"),
``parent`` (index, −1 for the world), ``axis`` (unit vector in the joint's own frame), ``R, p``
(placement in the parent's joint frame), ``mass, lever, inertia`` (the body carried by the joint:
mass, centre of mass and rotational inertia about it, in the joint frame) and ``v`` (index of the
joint in q). Every function here returns expressions of the symbols it is given; the constants
of the tree enter as numbers, so CasADi folds the zeros of aligned axes and placements.

Method
------
Kinematics: joint i, with parent λ(i), has its frame at ``λ(i)X_i · X_J(q_i)`` in the parent's:
rotation R_i = R_i⁰ Rot(a_i, q_i) and origin p_i for a revolute joint, R_i = R_i⁰ and origin
p_i + R_i⁰ a_i q_i for a prismatic one (:func:`local_transforms`).

Mass tensor (:func:`crba`): the composite-rigid-body algorithm in each joint's own frame
(Featherstone, *Rigid Body Dynamics Algorithms*, Springer 2008, Sec. 6.2). A composite body is
(m, h, I): mass, first moment h = Σ m_b c_b and rotational inertia about the frame origin. Leaf
to root, each subtree's triple is moved to the parent frame (x -> R x + p: h -> R h + m p,
I -> R I Rᵀ + m(|p|² 1 − p pᵀ) + 2 (p·Rh) 1 − p (Rh)ᵀ − (Rh) pᵀ) and added there. Joint j moving
its subtree at unit rate gives it the momentum (f, ν) about the frame origin: f = a_j × h_j,
ν = I_j a_j (revolute) or f = m_j a_j, ν = h_j × a_j (prismatic). Carried up the tree
(f -> R f, ν -> R ν + p × R f), it gives the column of M: M_ij = M_ji = a_iᵀ ν (i revolute) or
a_iᵀ f (i prismatic), for i = j and every ancestor i, and 0 otherwise. That is O(n d) entries
for a tree of depth d, each depending only on the joints it must (for the UR5, M does not
involve the base joint: 389 CasADi instructions).

Potential (:func:`potential`): V(q) = −gᵀ Σ_b m_b c_b(q), from the root composites' first
moments; its gradient is Pinocchio's generalized gravity.

Inverse dynamics (:func:`rnea`): the recursive Newton–Euler algorithm (Featherstone, Sec. 5.3)
with spatial vectors in the joint frames, (ω, v) for motion (v the velocity of the frame's
origin) and (n, f) for force (n about the origin). Outward: v_i = X_i v_λ + S_i q̇_i,
a_i = X_i a_λ + S_i q̈_i + v_i ×ₘ S_i q̇_i, with a_0 = (0, −g) for gravity; the body force is
f_i = I_i a_i + v_i ×* I_i v_i with the spatial inertia about the origin,
I (ω, v) = (I_o ω + h × v, m v − h × ω). Inward: τ_i = S_iᵀ f_i and f_λ += X_iᵀ f_i
(f -> R f, n -> R n + p × R f). Its cost is linear in the number of joints (642 instructions
for the UR5's 6), and it never forms M(q) or its derivatives, so the derivatives that the
optimality conditions (10) need are AD of a small graph (see :mod:`ocp_toolbox.equations`).
``tests/test_urdf.py`` checks all three against Pinocchio's ``crba``, ``rnea`` and
``computeGeneralizedGravity`` (and their derivatives against ``computeRNEADerivatives``).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = ["local_transforms", "joint_poses", "crba", "potential", "rnea"]


def rotation(axis: np.ndarray, angle) -> ca.SX:
    """Rodrigues' rotation by ``angle`` about the unit ``axis``: 1 + sin θ K + (1 − cos θ) K²."""
    x, y, z = (float(a) for a in axis)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return ca.SX.eye(3) + ca.sin(angle) * ca.DM(K) + (1 - ca.cos(angle)) * ca.DM(K @ K)


def local_transforms(tree, q) -> list[tuple[ca.SX, ca.DM | ca.SX]]:
    """Rotation and origin of every joint frame in its parent's frame: λX_i · X_J(q_i)."""
    out = []
    for j in tree:
        qi = q[j["v"]]
        Rp, p = ca.DM(j["R"]), ca.DM(j["p"])
        if j["kind"] == "prismatic":
            out.append((Rp, p + ca.DM(j["R"] @ j["axis"]) * qi))
        else:   # a rotation about the frame's origin: the origin stays at p
            out.append((ca.mtimes(Rp, rotation(j["axis"], qi)), p))
    return out


def joint_poses(tree, q) -> list[tuple[ca.SX, ca.SX]]:
    """World rotation R_i (3 x 3) and origin o_i (3) of every joint frame, as SX of q."""
    out: list[tuple[ca.SX, ca.SX]] = []
    for j, (R, p) in zip(tree, local_transforms(tree, q)):
        if j["parent"] < 0:
            out.append((R, p))
        else:
            R0, o0 = out[j["parent"]]
            out.append((ca.mtimes(R0, R), o0 + ca.mtimes(R0, p)))
    return out


def _transform_inertia(R, p, m, h, inertia):
    """A body (mass m, first moment h, inertia about the origin) moved by x -> R x + p."""
    Rh = ca.mtimes(R, h)
    eye = ca.DM.eye(3)
    inertia = (ca.mtimes([R, inertia, R.T]) + m * (ca.dot(p, p) * eye - ca.mtimes(p, p.T))
               + 2 * ca.dot(p, Rh) * eye - ca.mtimes(p, Rh.T) - ca.mtimes(Rh, p.T))
    return m, Rh + m * p, inertia


def _body(j):
    """Mass, first moment and rotational inertia about the joint frame's origin of a body."""
    m, c = j["mass"], j["lever"]
    return m, m * c, j["inertia"] + m * (c @ c * np.eye(3) - np.outer(c, c))


def composites(tree, xf):
    """The composite bodies of every subtree in its joint's frame: (mass, h, inertia)."""
    comp = [[m, ca.DM(h), ca.DM(inertia)] for m, h, inertia in map(_body, tree)]
    for i in range(len(tree) - 1, -1, -1):     # leaf to root: parents are listed first
        lam = tree[i]["parent"]
        if lam >= 0:
            m, h, inertia = _transform_inertia(*xf[i], *comp[i])
            comp[lam][0] += m
            comp[lam][1] = comp[lam][1] + h
            comp[lam][2] = comp[lam][2] + inertia
    return comp


def crba(tree, q, n: int) -> ca.SX:
    """M(q) (n x n) by the composite-rigid-body algorithm in the joint frames (module
    docstring); M[k, l] couples the joints with ``v`` = k and l."""
    xf = local_transforms(tree, q)
    comp = composites(tree, xf)
    M = ca.SX.zeros(n, n)
    for jx, j in enumerate(tree):
        a = ca.DM(j["axis"])
        m, h, inertia = comp[jx]
        # momentum (linear f, angular nu about the frame origin) of subtree jx per unit rate
        if j["kind"] == "prismatic":
            f, nu = m * a, ca.cross(h, a)
        else:
            f, nu = ca.cross(a, h), ca.mtimes(inertia, a)
        ix = jx
        while True:
            ai = ca.DM(tree[ix]["axis"])
            val = ca.dot(ai, f if tree[ix]["kind"] == "prismatic" else nu)
            M[tree[ix]["v"], j["v"]] = val
            M[j["v"], tree[ix]["v"]] = val
            if tree[ix]["parent"] < 0:
                break
            R, p = xf[ix]                       # the force, in the parent's frame
            f = ca.mtimes(R, f)
            nu = ca.mtimes(R, nu) + ca.cross(p, f)
            ix = tree[ix]["parent"]
    return M


def potential(tree, gravity, q) -> ca.SX:
    """V(q) = −Σ_b m_b gᵀ c_b(q), with the first moments Σ m_b c_b of the composite bodies."""
    xf = local_transforms(tree, q)
    comp = composites(tree, xf)
    h_world = ca.SX.zeros(3)
    for i, j in enumerate(tree):
        if j["parent"] < 0:
            R, p = xf[i]
            h_world = h_world + ca.mtimes(R, comp[i][1]) + comp[i][0] * p
    return -ca.dot(ca.DM(np.asarray(gravity, dtype=float)), h_world)


def rnea(tree, gravity, q, dq, ddq, n: int) -> ca.SX:
    """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (n) by the recursive Newton–Euler algorithm (module
    docstring). ``gravity`` None leaves gravity out (then ``rnea(q, 0, a)`` is M(q) a)."""
    xf = local_transforms(tree, q)
    zero = ca.DM.zeros(3)
    g0 = zero if gravity is None else ca.DM(-np.asarray(gravity, dtype=float))
    vel, acc, force = [], [], []
    for j, (R, r) in zip(tree, xf):
        lam = j["parent"]
        (w0, v0), (dw0, dv0) = ((zero, zero), (zero, g0)) if lam < 0 else (vel[lam], acc[lam])
        E = R.T                                  # parent -> joint coordinates
        w, v = ca.mtimes(E, w0), ca.mtimes(E, v0 - ca.cross(r, w0))
        dw, dv = ca.mtimes(E, dw0), ca.mtimes(E, dv0 - ca.cross(r, dw0))
        a = ca.DM(j["axis"])
        qd, qdd = dq[j["v"]], ddq[j["v"]]
        sw, sv = (zero, a) if j["kind"] == "prismatic" else (a, zero)
        w, v = w + sw * qd, v + sv * qd
        # a_i = X a_λ + S q̈ + v_i ×ₘ S q̇, with (ω, v) ×ₘ (ω', v') = (ω × ω', ω × v' + v × ω')
        dw = dw + sw * qdd + ca.cross(w, sw * qd)
        dv = dv + sv * qdd + ca.cross(w, sv * qd) + ca.cross(v, sw * qd)
        m, h, inertia = (ca.DM(x) if isinstance(x, np.ndarray) else x for x in _body(j))
        # f = I a + v ×* I v, with (ω, v) ×* (n, f) = (ω × n + v × f, ω × f)
        n_v, f_v = ca.mtimes(inertia, w) + ca.cross(h, v), m * v + ca.cross(w, h)
        nn = ca.mtimes(inertia, dw) + ca.cross(h, dv) + ca.cross(w, n_v) + ca.cross(v, f_v)
        ff = m * dv + ca.cross(dw, h) + ca.cross(w, f_v)
        vel.append((w, v))
        acc.append((dw, dv))
        force.append([nn, ff])
    tau = [None] * n
    for i in range(len(tree) - 1, -1, -1):
        j = tree[i]
        nn, ff = force[i]
        tau[j["v"]] = ca.dot(ca.DM(j["axis"]), ff if j["kind"] == "prismatic" else nn)
        lam = j["parent"]
        if lam >= 0:
            R, r = xf[i]
            Rf = ca.mtimes(R, ff)
            force[lam][0] = force[lam][0] + ca.mtimes(R, nn) + ca.cross(r, Rf)
            force[lam][1] = force[lam][1] + Rf
    return ca.vertcat(*tau)
