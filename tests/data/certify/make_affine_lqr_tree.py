"""Writes affine-lqr.json: a 3-leaf tree, the LQR law u = clip(-K x) while |pole_urgency| <= 0.3, full force beyond;
and lqr-1leaf.json: the LQR law alone as a one-leaf affine tree.

    python tests/data/certify/make_affine_lqr_tree.py   (K from treegen.certify.model.lqr: Q = diag(1, 10, 1, 1), R = 1)
"""
from pathlib import Path

from treegen import tree as T
from treegen.certify.model import Plant, lqr
from treegen.features import build

K, _ = lqr(Plant.build())
features = tuple(build("pole_urgency"))
law = tuple((i, float(-K[i])) for i in range(4))
nodes = (T.Node(0, feature=4, threshold=0.3, left=1, right=4),
         T.Node(1, feature=4, threshold=-0.3, left=2, right=3),
         T.Node(2, value=-3.0), T.Node(3, value=0.0, law=law), T.Node(4, value=3.0))
tree = T.Tree(("x", "theta", "x_dot", "theta_dot"), features, nodes,
              provenance={"made_by": "tests/data/certify/make_affine_lqr_tree.py"})
T.save(tree, Path(__file__).with_name("affine-lqr.json"))

one = T.Tree(("x", "theta", "x_dot", "theta_dot"), features, (T.Node(0, value=0.0, law=law),),
             provenance={"made_by": "tests/data/certify/make_affine_lqr_tree.py"})
T.save(one, Path(__file__).with_name("lqr-1leaf.json"))
