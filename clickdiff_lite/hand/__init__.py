"""The hand model: real MANO through smplx when the user has it, otherwise the built-in stand-in (NOT MANO).

``load_hand(side="right", model_dir=None, device="cpu") -> HandModel``; ``HandModel(params (B, 61))`` ->
``HandOutput(vertices (B, 778, 3), joints (B, 21, 3))``. See ``mano.py`` (the layer), ``standin.py`` (the built-in
model file), ``parts.py`` (finger / segment / SCM labels from skinning weights), ``labels.py`` (finger labels of any
posed mesh from its skeleton, torch vertex normals), ``prior.py`` (the GRAB grasp prior).
"""
from __future__ import annotations

from .labels import finger_labels_from_joints  # noqa: F401
from .mano import HandModel, HandOutput, load_hand  # noqa: F401
from .parts import labels_from_weights  # noqa: F401
from .prior import GraspPrior, load_grasp_prior  # noqa: F401
