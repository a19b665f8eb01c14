"""Contact maps and the Semantic Contact Map (paper section 4.1): distances, maps and clicks.

=================  ====================================================================================================
``distance.py``    ``contact_distance`` (B, N) m to the nearest hand vertex; ``finger_distance`` (B, N, 5) m to each
                   finger region; the pruned kernel ``near_pairs``; beside each fast kernel its slow ``*_naive``
                   reference (scipy cKDTree, float64)
``maps.py``        the contact map C (``contact_heatmap``), BM (``binary_map``), GM (``gaussian_map``, the one GM of
                   training and inference), the SCM of Eq. 1 (``semantic_contact_map``) and the official release's
                   encoding (``scm_from_official`` / ``scm_to_official``)
``clicks.py``      ``finger_index`` (the finger parser), ``Click``, ``ClickSCM`` (an SCM from clicks, section 4.1),
                   ``clicks_from_scm``, ``per_finger_iou``, ``click_radius_from_area``
=================  ====================================================================================================

Everything here is batched torch (CPU or CUDA, float32 or float64), chunked so that no ``(B, N, V)`` tensor is held.
Labels of a hand mesh from its skeleton (``finger_labels_from_joints``, ``vertex_normals``) live in
:mod:`clickdiff_lite.hand.labels` and are re-exported here; the GRAB click-rebuild experiment is
:func:`clickdiff_lite.evaluate.grab_click_rebuild_iou`. Layers: this package imports only ``constants``, ``errors``,
``hand`` and ``objects``.
"""
from __future__ import annotations

from ..hand.labels import finger_labels_from_joints, vertex_normals
from ._inputs import DEFAULT_CHUNK_ELEMENTS
from .clicks import (CLICK_RADIUS, Click, ClickSCM, click_radius_from_area, clicks_from_scm, finger_index,
                     per_finger_iou)
from .distance import (CLUSTER_SIZE, contact_distance, contact_distance_naive, finger_distance,
                       finger_distance_naive)
from .maps import (PROXIMITY_SCALE, binary_map, contact_heatmap, gaussian_map, proximity_field, scm_from_official, scm_heatmap,
                   scm_to_official, semantic_contact_map, semantic_contact_map_naive)

__all__ = [
    "contact_distance",
    "contact_distance_naive",
    "finger_distance",
    "finger_distance_naive",
    "contact_heatmap",
    "binary_map",
    "gaussian_map",
    "proximity_field",
    "scm_heatmap",
    "PROXIMITY_SCALE",
    "semantic_contact_map",
    "semantic_contact_map_naive",
    "scm_from_official",
    "scm_to_official",
    "finger_labels_from_joints",
    "vertex_normals",
    "finger_index",
    "Click",
    "CLICK_RADIUS",
    "ClickSCM",
    "clicks_from_scm",
    "per_finger_iou",
    "click_radius_from_area",
    "DEFAULT_CHUNK_ELEMENTS",
    "CLUSTER_SIZE",
]
