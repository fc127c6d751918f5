"""The cart-pole's equations of motion, written from MuJoCo's own model, and a proved bound on the linear error.

Lagrange's equations of the cart (slider) and the pole (hinge), M(theta) qacc = f(theta, qdot, u), with every
parameter read from `mujoco.MjModel`: the body masses, the pole's centre of mass (body_ipos: the tilted pole's
offset is in), its inertia about the hinge (body_inertia turned by body_iquat), damping, armature, gear, gravity,
timestep. A model they do not describe (another integrator, springs, contacts, ...) is refused. One control period
is MuJoCo's classic RK4 (mj_RungeKutta's tableau), frame_skip times. The same code runs on floats (cross-checked
against mj_forward's qacc and mj_step, tests/test_certify.py), on intervals and on interval dual numbers; the
remainder w = F(x, u) - (A x + B u + c) is enclosed over boxes by the centred mean-value form.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from treegen.certify.interval import Dual, Interval, dcos, dsin
from treegen.errors import TreegenError

# mj_step's own floating point against the exact equations: measured at most ~1e-15 per coordinate over a period
# (tests/test_certify.py); W takes this much more per coordinate, as an assumption stated in every report.
MUJOCO_ROUNDING_ALLOWANCE = 1e-12
_RK4_STAGE = (Fraction(1, 2), Fraction(1, 2), Fraction(1))  # MuJoCo's RK4_A diagonal: stage i uses k_i
_RK4_WEIGHT = (Fraction(1, 6), Fraction(1, 3), Fraction(1, 3), Fraction(1, 6))


@dataclass(frozen=True)
class CartPole:
    """The parameters the equations use, as MuJoCo stores them (float64)."""

    cart_mass: float
    pole_mass: float
    pole_com: tuple  # (px, pz): the pole's centre of mass in its body frame (body_ipos)
    pole_inertia_y: float  # about the axis through the centre of mass parallel to the hinge
    damping: tuple  # (slider, hinge)
    armature: tuple
    gear: float  # force per unit of ctrl (actuator_gear * gainprm[0])
    gravity: float  # g > 0 along -z
    timestep: float
    frame_skip: int
    slider_range: tuple
    hinge_range: tuple

    @classmethod
    def from_model(cls, model, frame_skip: int) -> "CartPole":
        """Read the parameters; refuse a model that is not the planar cart-pole these equations describe."""
        import mujoco

        m = model

        def need(ok, what):
            if not ok:
                raise TreegenError(f"the MuJoCo model is not the cart-pole the certify equations describe: {what}")

        need(m.nbody == 3 and m.njnt == 2 and m.nq == 2 and m.nv == 2 and m.nu == 1,
             "needs world, cart, pole; 2 joints")
        need(list(m.jnt_type) == [mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE], "slide then hinge")
        need(list(m.jnt_bodyid) == [1, 2] and list(m.body_parentid) == [0, 0, 1],
             "slider on the cart, hinge on the pole")
        need(np.array_equal(m.jnt_axis, [[1, 0, 0], [0, 1, 0]]), "slider along x, hinge about y")
        need(not np.any(m.jnt_pos) and not np.any(m.body_pos[1:]), "joints and bodies at the origin")
        need(np.array_equal(m.body_quat[1:], [[1, 0, 0, 0]] * 2), "unrotated bodies")
        need(m.body_ipos[2][1] == 0, "the pole's centre of mass in the x-z plane")
        need(not np.any(m.jnt_stiffness) and not np.any(m.dof_frictionloss), "no springs, no friction loss")
        need(not np.any(m.geom_contype) or not np.any(m.geom_conaffinity), "no contacts possible")
        need(m.neq == 0 and m.ntendon == 0 and not np.any(m.body_gravcomp), "no equality, tendon or gravcomp")
        need(m.opt.density == 0 and m.opt.viscosity == 0 and not np.any(m.opt.wind), "no fluid forces")
        need(m.opt.gravity[0] == 0 and m.opt.gravity[1] == 0 and m.opt.gravity[2] < 0, "gravity along -z")
        need(m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4, "the RK4 integrator")
        need(m.actuator_trntype[0] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[0][0] == 0, "motor on the slider")
        need(m.actuator_dyntype[0] == 0 and m.actuator_gaintype[0] == 0 and m.actuator_biastype[0] == 0
             and not np.any(m.actuator_biasprm[0]) and not m.actuator_forcelimited[0], "a plain motor")
        need(not np.any(m.jnt_margin), "joint limits without margin (inactive inside the range)")
        w, x, y, z = (float(v) for v in m.body_iquat[2])
        row_y = (2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x))  # R's second row
        iyy = sum(r * r * float(i) for r, i in zip(row_y, m.body_inertia[2]))
        return cls(cart_mass=float(m.body_mass[1]), pole_mass=float(m.body_mass[2]),
                   pole_com=(float(m.body_ipos[2][0]), float(m.body_ipos[2][2])), pole_inertia_y=iyy,
                   damping=tuple(float(v) for v in m.dof_damping), armature=tuple(float(v) for v in m.dof_armature),
                   gear=float(m.actuator_gear[0][0] * m.actuator_gainprm[0][0]), gravity=-float(m.opt.gravity[2]),
                   timestep=float(m.opt.timestep), frame_skip=int(frame_skip),
                   slider_range=tuple(float(v) for v in m.jnt_range[0]),
                   hinge_range=tuple(float(v) for v in m.jnt_range[1]))

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}

    # --- the equations, generic over floats, Interval and Dual -------------------------------------------------
    def qacc(self, th, xd, thd, u, const=float):
        """(x_ddot, theta_ddot) from Lagrange's equations; `const` lifts a model parameter into the number type."""
        mc, mp, (px, pz) = const(self.cart_mass), const(self.pole_mass), (const(self.pole_com[0]),
                                                                         const(self.pole_com[1]))
        c, s = dcos(th), dsin(th)
        a = pz * c - px * s  # d(com_x)/d(theta): M12 = m_p a
        along = px * c + pz * s  # -d(com_z)/d(theta) = -a'(theta)
        m11 = mc + mp + const(self.armature[0])
        m22 = const(self.pole_inertia_y) + mp * (_square(px) + _square(pz)) + const(self.armature[1])
        m12 = mp * a
        f1 = const(self.gear) * u - const(self.damping[0]) * xd + mp * along * _square(thd)
        f2 = mp * const(self.gravity) * along - const(self.damping[1]) * thd
        det = m11 * m22 - _square(m12)
        return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det

    def period(self, state, u, const=float, check=None):
        """One control period: frame_skip RK4 steps of MuJoCo's tableau under a held force u. state: 4 numbers."""
        h = const(self.timestep)
        stage = [h * const(a) for a in _RK4_STAGE]  # const(Fraction): its float, or an enclosure of it
        weight = [h * const(b) for b in _RK4_WEIGHT]
        X = list(state)
        for _ in range(self.frame_skip):
            ks = []
            Y = X
            for i in range(4):
                if check is not None:
                    check(Y)
                ks.append((Y[2], Y[3], *self.qacc(Y[1], Y[2], Y[3], u, const)))
                if i < 3:
                    Y = [X[j] + stage[i] * ks[-1][j] for j in range(4)]
            X = [X[j] + sum((weight[i] * ks[i][j] for i in range(1, 4)), weight[0] * ks[0][j]) for j in range(4)]
        return X

    def step(self, states, forces) -> np.ndarray:
        """Float64 successors of rows of states under forces (clipped to ctrlrange by the caller)."""
        S = np.atleast_2d(np.asarray(states, dtype=np.float64))
        U = np.broadcast_to(np.asarray(forces, dtype=np.float64).reshape(-1), (len(S),))
        return np.array(self.period([S[:, j] for j in range(4)], U)).T

    # --- the rigorous remainder ---------------------------------------------------------------------------------
    def _joint_check(self, Y):
        """The limits stay inactive (MuJoCo's constraint solver adds nothing) only strictly inside both ranges."""
        for j, (lo, hi) in ((0, self.slider_range), (1, self.hinge_range)):
            v = Y[j].v if isinstance(Y[j], Dual) else Y[j]
            if np.any(v.lo <= lo) or np.any(v.hi >= hi):
                raise ArithmeticError("a stage's position interval reaches a joint limit")

    def remainder(self, lo, hi, A, B, c, k, b, dlo, dhi):
        """w = F(x, u) - (A x + B u + c) for x in boxes [lo, hi] (n, 4), u = k.x + b + d, d in [dlo, dhi] (n,), as
        w in w0 + J (x - m) + [elo, ehi]: m the box midpoints, w0 (n, 4) and J (n, 4, 4) floats, e proved.

        The centred mean-value form: J is the (midpoint of the) Jacobian at m, and e holds, in outward-rounded
        intervals, the rest: w(m)'s enclosure width, (J(box) - J(m)) (x - m), and the d column. k (4,) or (n, 4) and b
        scalar or (n,): one law for all boxes, or one each. A box where the enclosure fails (an angle or a joint
        limit out of range) gets infinite e. Returns (m, w0, J, elo, ehi)."""
        lo, hi = np.atleast_2d(lo).astype(np.float64), np.atleast_2d(hi).astype(np.float64)
        n = len(lo)
        dlo = np.broadcast_to(np.asarray(dlo, dtype=np.float64), (n,))
        dhi = np.broadcast_to(np.asarray(dhi, dtype=np.float64), (n,))
        k = np.broadcast_to(np.asarray(k, dtype=np.float64), (n, 4))
        b = np.broadcast_to(np.asarray(b, dtype=np.float64), (n,))
        try:
            return self._remainder(lo, hi, A, B, c, k, b, dlo, dhi)
        except ArithmeticError:
            if n == 1:
                m = (lo + hi) / 2
                return m, np.zeros((1, 4)), np.zeros((1, 4, 4)), np.full((1, 4), -np.inf), np.full((1, 4), np.inf)
            parts = [self.remainder(lo[i:i + 1], hi[i:i + 1], A, B, c, k[i], b[i], dlo[i:i + 1], dhi[i:i + 1])
                     for i in range(n)]
            return tuple(np.concatenate([p[j] for p in parts]) for j in range(5))

    def _remainder(self, lo, hi, A, B, c, k, b, dlo, dhi):
        n = len(lo)
        vlo, vhi = np.column_stack([lo, dlo]), np.column_stack([hi, dhi])  # variables x1..x4, d
        mid = (vlo + vhi) / 2
        const = Interval.of  # a Fraction (the RK4 weights) becomes an enclosure, a float stays exact

        def law(V):
            u = const(b) + V[4]
            for j in range(4):
                u = u + V[j] * k[:, j]
            return u

        def linear(V):  # A x + B u + c with u = k.x + b + d, in the same arithmetic
            u = law(V)
            out = []
            for i in range(4):
                acc = const(float(c[i])) + u * float(B[i])
                for j in range(4):
                    acc = acc + V[j] * float(A[i, j])
                out.append(acc)
            return out

        def jac(V):
            G, L = self.period(V[:4], law(V), const, self._joint_check), linear(V)
            return [G[i] - L[i] for i in range(4)]

        eye = np.eye(5)[:, :, None] * np.ones((1, 1, n))
        M = [Interval(mid[:, j]) for j in range(5)]
        w0 = jac(M)  # thin: w(m)
        Jm = jac([Dual(M[j], Interval(eye[j])) for j in range(5)])  # thin: the Jacobian at m
        Jb = jac([Dual(Interval(vlo[:, j], vhi[:, j]), Interval(eye[j])) for j in range(5)])  # over the box
        delta = Interval(vlo.T, vhi.T) - Interval(mid.T)  # (5, n)
        w0m = np.empty((n, 4))
        J = np.empty((n, 4, 4))
        elo, ehi = np.empty((n, 4)), np.empty((n, 4))
        for i in range(4):
            w0m[:, i] = (w0[i].v.lo + w0[i].v.hi) / 2 if isinstance(w0[i], Dual) else (w0[i].lo + w0[i].hi) / 2
            jm = Interval((Jm[i].d.lo + Jm[i].d.hi) / 2)  # (5, n), a float matrix
            J[:, i, :] = jm.lo[:4].T
            # w(x) - w0m - jm[:4] (x - m) is in (w(m) - w0m) + (J(box) - jm) (v - m); the d column is in J(box)
            jb = Jb[i].d - Interval(np.vstack([jm.lo[:4], np.zeros((1, n))]))
            e = (w0[i] - Interval(w0m[:, i])) + (jb * delta).sum(axis=0)
            elo[:, i], ehi[:, i] = e.lo - MUJOCO_ROUNDING_ALLOWANCE, e.hi + MUJOCO_ROUNDING_ALLOWANCE
        bad = ~(np.isfinite(elo).all(axis=1) & np.isfinite(ehi).all(axis=1) & np.isfinite(J).all(axis=(1, 2)))
        elo[bad], ehi[bad] = -np.inf, np.inf
        return mid[:, :4], w0m, J, elo, ehi

    def remainder_box(self, lo, hi, A, B, c, k, b, dlo, dhi) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (n, 4) [wlo, whi] holding w over each box (the centred form, its linear part bounded by |J| hw)."""
        m, w0, J, elo, ehi = self.remainder(lo, hi, A, B, c, k, b, dlo, dhi)
        hw = (np.atleast_2d(hi) - np.atleast_2d(lo)) / 2
        spread = np.einsum("nij,nj->ni", np.abs(J), hw) * (1 + 1e-12)
        return _down_f(w0 - spread + elo), _up_f(w0 + spread + ehi)


def _down_f(v):
    return np.nextafter(np.nextafter(v, -np.inf), -np.inf)


def _up_f(v):
    return np.nextafter(np.nextafter(v, np.inf), np.inf)


def _square(v):
    return v.square() if hasattr(v, "square") else v * v


def cartpole(mj) -> CartPole:
    """The equations of a MujocoPlant's model (its one control period is FRAME_SKIP steps)."""
    from treegen.linear_model import FRAME_SKIP

    return CartPole.from_model(mj.model, FRAME_SKIP)


@dataclass
class RemainderBound:
    """A proved bound on sqrt(w' P w) over a set's piece, and how it was found."""

    pnorm: float
    boxes: int  # sub-boxes whose enclosures make up the bound
    rounds: int
    box_half: np.ndarray  # per coordinate: max |w_i| over the enclosures

    def to_dict(self) -> dict:
        return {"P_norm_bound": self.pnorm, "boxes": self.boxes, "refinement_rounds": self.rounds,
                "box_half_width": self.box_half.tolist()}


def _vertex_pnorm(wlo, whi, Ph) -> np.ndarray:
    """max over each box's 16 vertices of |Ph w| (a convex function peaks at a vertex), with a float margin."""
    signs = np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T  # (16, 4)
    V = np.where(signs[None, :, :] == 0, wlo[:, None, :], whi[:, None, :])  # (n, 16, 4)
    return np.linalg.norm(V @ Ph.T, axis=2).max(axis=1) * (1 + 1e-9) + 1e-300


def _centred_pnorm(m, w0, J, elo, ehi, lo, hi, Ph) -> np.ndarray:
    """Per box, a bound on |Ph w| for w in w0 + J (x - m) + e: the linear part at the 16 vertices of the box (it
    keeps the correlation between w's coordinates), plus the 16 vertices of e, with a float margin."""
    signs = np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T  # (16, 4)
    X = np.where(signs[None] == 0, lo[:, None, :], hi[:, None, :]) - m[:, None, :]  # (n, 16, 4)
    lin = w0[:, None, :] + np.einsum("nij,nvj->nvi", J, X)
    first = np.linalg.norm(lin @ Ph.T, axis=2).max(axis=1)
    return (first + _vertex_pnorm(elo, ehi, Ph)) * (1 + 1e-9) + 1e-300


def _split(lo, hi):
    """Each box into its 16 half-size children."""
    mid = (lo + hi) / 2
    signs = np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T
    clo = np.where(signs[None] == 0, lo[:, None], mid[:, None]).reshape(-1, 4)
    chi = np.where(signs[None] == 0, mid[:, None], hi[:, None]).reshape(-1, 4)
    return clo, chi


def ellipsoid_remainder(cp: CartPole, plant, center, P, Ph, r, H, g, k, b, u_err, grid: int = 4,
                        rounds: int = 2, keep: float = 0.7, max_boxes: int = 20000) -> RemainderBound:
    """Prove sqrt(w' P w) <= bound for every x with (x - center)' P (x - center) <= r and H x <= g, under the law
    u = k.x + b (+- u_err): a grid of boxes over the ellipsoid's bounding box, those that surely miss the set dropped,
    the worst ones (bound above keep x the largest) split in 16 for `rounds` rounds."""
    half = np.sqrt(r * np.diag(np.linalg.inv(P))) * (1 + 1e-6) + 1e-12
    edges = [np.linspace(c - h, c + h, grid + 1) for c, h in zip(center, half)]
    cells = np.array(np.meshgrid(*[np.arange(grid)] * 4, indexing="ij")).reshape(4, -1).T
    lo = np.column_stack([edges[j][cells[:, j]] for j in range(4)])
    hi = np.column_stack([edges[j][cells[:, j] + 1] for j in range(4)])
    H = np.asarray(H, dtype=np.float64).reshape(-1, 4)
    g = np.asarray(g, dtype=np.float64)

    def meets(lo, hi):
        m, hw = (lo + hi) / 2, (hi - lo) / 2
        d = m - center
        # (m + t - c)' P (m + t - c) >= d'Pd - 2 |Pd|.hw - hw'|P|hw over |t| <= hw: a box beyond r misses the set
        low = (np.einsum("ij,jk,ik->i", d, P, d) - 2 * np.einsum("ij,ij->i", np.abs(d @ P), hw)
               - np.einsum("ij,jk,ik->i", hw, np.abs(P), hw))
        ok = low <= r * (1 + 1e-9) + 1e-15
        if len(H):
            hmin = m @ H.T - hw @ np.abs(H).T
            ok &= np.all(hmin <= g + 1e-9 * (1 + np.abs(g)), axis=1)
        return ok

    done_lo, done_hi, done_b = [], [], []
    bound = np.zeros(0)
    rnd = 0
    for rnd in range(rounds + 1):
        sel = meets(lo, hi)
        lo, hi = lo[sel], hi[sel]
        if not len(lo):
            break
        m, w0, J, elo, ehi = cp.remainder(lo, hi, plant.A, plant.B, plant.c, k, b, -u_err, u_err)
        bound = _centred_pnorm(m, w0, J, elo, ehi, lo, hi, Ph)
        hw = (hi - lo) / 2
        spread = np.einsum("nij,nj->ni", np.abs(J), hw)
        wlo, whi = w0 - spread + elo, w0 + spread + ehi
        top = max([bound.max()] + [d.max() for d in done_b])
        worst = bound > keep * top
        if rnd == rounds or len(lo) + 15 * int(worst.sum()) > max_boxes or not np.isfinite(top):
            done_lo.append(wlo), done_hi.append(whi), done_b.append(bound)
            break
        done_lo.append(wlo[~worst]), done_hi.append(whi[~worst]), done_b.append(bound[~worst])
        lo, hi = _split(lo[worst], hi[worst])
    if not done_b or not sum(len(d) for d in done_b):
        return RemainderBound(0.0, 0, rnd, np.zeros(4))
    allb = np.concatenate(done_b)
    mag = np.maximum(np.abs(np.vstack(done_lo)), np.abs(np.vstack(done_hi))).max(axis=0)
    return RemainderBound(float(allb.max()), int(len(allb)), rnd, mag)
