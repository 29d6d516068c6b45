"""Grasp analysis: contacts, friction-cone wrench sets, wrench hulls, Monte-Carlo hull IoU, grasp Jacobian.

Modules (see docs/grasp_analysis.md for the estimators and conventions):

* :mod:`g2g.grasp.contacts` — contact maps, hand-side contacts with object normals, FPS anchors;
* :mod:`g2g.grasp.wrench`   — friction cones -> wrenches ``[f; c x f / L]``; hulls per grasp;
* :mod:`g2g.grasp.hull`     — :class:`WrenchHull` (Qhull halfspaces ``A x <= b``), never raising;
* :mod:`g2g.grasp.iou`      — pairwise 3-D IoU by one membership-matrix product (training) and
  the 6-D IoU by uniform sampling inside hulls with a standard error;
* :mod:`g2g.grasp.iou6`     — the same 6-D estimator to a target standard error, fast (the metric's default);
* :mod:`g2g.grasp.jacobian` — quasi-static grasp Jacobian with warp, m = max_j |J_j|;
* :mod:`g2g.grasp.analysis` — all of the above from (hand, object, grasps).

warp is imported only when a Jacobian is computed.
"""

from g2g.grasp.contacts import ContactConfig, GraspContacts, compute_contacts, contact_anchors, contact_map  # noqa: F401
from g2g.grasp.hull import WrenchHull, build_hull, build_hulls, empty_hull  # noqa: F401
from g2g.grasp.iou import (  # noqa: F401
    IoUEstimate,
    halfspaces_to_padded,
    hull_bounds,
    iou_uniform,
    paired_iou_uniform,
    pairwise_iou_loop,
    pairwise_iou_mc,
)
from g2g.grasp.wrench import WrenchConfig, characteristic_length, wrench_hulls, wrench_set  # noqa: F401
