"""The trees the plant certificates (verify/certify-*.toml) certify, each a simple analytic law.

    python examples/certify_plants/make_trees.py        # writes verify/trees/{mountain_car,pendulum,cartpole}.json

Each is a textbook law. MountainCar's tree is fit by scikit-learn on sampled observations (seed below) and read
through treegen.sklearn_reader; Pendulum's and CartPole's laws are written as trees directly (tree.py).
Deterministic: the same seed gives the same bytes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import scipy.linalg
from sklearn.tree import DecisionTreeRegressor

from treegen import tree as tree_mod
from treegen.sklearn_reader import tree_from_sklearn
from treegen.tree import Feature, Node, Tree

SEED = 0
OUT = Path(__file__).resolve().parents[2] / "verify" / "trees"


def _identity(names):
    return [Feature(n, ((i, 1.0),)) for i, n in enumerate(names)]


def mountain_car() -> Tree:
    """Energy pumping: push along the velocity (left at rest), but brake a leftward swing past x = -1.0 so the car
    never hits the left wall. Three leaves: splits on the velocity and the position."""
    rng = np.random.default_rng(SEED)
    X = np.column_stack([rng.uniform(-1.2, 0.6, 4000), rng.uniform(-0.07, 0.07, 4000)])
    X[:400, 1] = 0.0  # at rest: push left (the oracle's tie)
    y = np.where((X[:, 1] > 0) | (X[:, 0] <= -1.0), 1.0, -1.0)
    model = DecisionTreeRegressor(max_leaf_nodes=3, random_state=SEED).fit(X, y)
    names = ("position", "velocity")
    return tree_from_sklearn(model, _identity(names),
                             {"oracle": "u = +1 if velocity > 0 or position <= -1.0 else -1 (energy pumping, braked "
                                        "before the left wall)",
                              "fit": f"DecisionTreeRegressor(max_leaf_nodes=3), seed {SEED}"},
                             inputs=names, action=("force", -1.0, 1.0))


def _pendulum_lqr():
    """Discrete LQR of Pendulum-v1 linearised at the top (theta_dot first, then theta, dt 0.05)."""
    dt = 0.05
    A = np.array([[1 + 15 * dt * dt, dt], [15 * dt, 1.0]])
    B = np.array([[3 * dt * dt], [3 * dt]])
    Q, R = np.diag([1.0, 0.1]), np.array([[0.1]])
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A).ravel()  # u = -K (theta, theta_dot)


PUMP_GAIN = 4.0  # N m per rad/s of the continuous pump's laws: full torque within 0.5 rad/s of each switch


def pendulum() -> Tree:
    """Swing-up with a continuous law (no switching surface to chatter on, so the closed loop is Lipschitz away
    from the catch): above cos(theta) 0.9 the LQR law on (sin theta, theta_dot); below it pump energy with
    u = clip(k theta_dot) while |theta_dot| <= h/2, and u = clip(-k (theta_dot -+ h)) beyond, h = 5.2 - 2.4 cos theta
    the homoclinic speed (approximated): full torque along the motion below it, braking above. The laws agree on
    each split (theta_dot = +-h/2), so the pump is continuous."""
    names = ("cos_theta", "sin_theta", "theta_dot")
    a, b, k = 5.2, -2.4, PUMP_GAIN
    feats = (Feature("cos_theta", ((0, 1.0),)), Feature("sin_theta", ((1, 1.0),)),
             Feature("theta_dot", ((2, 1.0),)),
             Feature("speed_over", ((2, 1.0), (0, -b)), -a), Feature("speed_under", ((2, 1.0), (0, b)), a),
             Feature("half_over", ((2, 1.0), (0, -b / 2)), -a / 2),
             Feature("half_under", ((2, 1.0), (0, b / 2)), a / 2))
    K = _pendulum_lqr()
    nodes = (Node(0, feature=0, threshold=0.9, left=1, right=6),
             Node(1, feature=5, threshold=0.0, left=2, right=5),       # theta_dot <= h/2
             Node(2, feature=6, threshold=0.0, left=3, right=4),       # theta_dot <= -h/2
             Node(3, value=0.0, law=((4, -k),)),                       # fast to the left: -k (theta_dot + h)
             Node(4, value=0.0, law=((2, k),)),                        # |theta_dot| <= h/2: pump along it
             Node(5, value=0.0, law=((3, -k),)),                       # fast to the right: -k (theta_dot - h)
             Node(6, value=0.0, law=((1, float(-K[0])), (2, float(-K[1])))))
    return Tree(names, feats, nodes, "torque", -2.0, 2.0,
                {"oracle": "LQR at the top (cos theta > 0.9), a continuous energy pump below", "lqr_K": K.tolist(),
                 "pump": f"u = clip({k:g} theta_dot) for |theta_dot| <= h/2, clip(-{k:g} (theta_dot -+ h)) beyond, "
                         f"h = {a:g} {b:+g} cos theta"})


SLIDING_POLES = (0.995, 0.96, 0.8)  # real and apart, so a box of the sliding dynamics' modal coordinates is invariant


def cartpole() -> Tree:
    """A sliding surface s = c x of the Euler-linearised CartPole-v1, thresholded: push right (1) iff s > 0.
    c is Ackermann's formula for sliding surfaces, c = e4' [B AB A^2B A^3B]^-1 p(A), p the cubic whose roots are
    SLIDING_POLES, so the sliding dynamics have exactly those real poles; c is scaled so c B = -1 per newton."""
    g, mc, mp, l, dt = 9.8, 1.0, 0.1, 0.5, 0.02
    tm = mc + mp
    den = l * (4.0 / 3.0 - mp / tm)
    Ac = np.zeros((4, 4))
    Ac[0, 1] = Ac[2, 3] = 1
    Ac[3, 2] = g / den
    Ac[1, 2] = -mp * l * (g / den) / tm
    Bc = np.array([0, 1 / tm + mp * l / (tm * tm * den), 0, -1 / (tm * den)])
    A, B = np.eye(4) + dt * Ac, (dt * Bc).reshape(4, 1)
    ctrb = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(4)])
    p = np.poly(SLIDING_POLES)
    pA = sum(coef * np.linalg.matrix_power(A, 3 - i) for i, coef in enumerate(p))
    c = np.linalg.solve(ctrb.T, np.eye(4)[3]) @ pA
    c = -c / float(c @ B[:, 0])
    names = ("x", "x_dot", "theta", "theta_dot")
    feature = Feature("sliding_surface", tuple((i, float(v)) for i, v in enumerate(c)))
    nodes = (Node(0, feature=0, threshold=0.0, left=1, right=2), Node(1, value=0.0), Node(2, value=1.0))
    return Tree(names, (feature,), nodes, "push", 0.0, 1.0,
                {"oracle": "push right iff the sliding surface c x > 0 (Ackermann's formula, real sliding poles "
                           f"{list(SLIDING_POLES)})", "surface": c.tolist()})


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, make, plant in (("mountain_car", mountain_car, "MountainCarContinuous-v0"),
                              ("pendulum", pendulum, "Pendulum-v1"), ("cartpole", cartpole, "CartPole-v1")):
        tree = make()
        tree.plant = plant  # the tree file names its plant, so certify finds it without --plant
        tree_mod.save(tree, OUT / f"{name}.json")
        print(OUT / f"{name}.json")


if __name__ == "__main__":
    main()
