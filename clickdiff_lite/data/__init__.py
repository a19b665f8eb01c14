"""Datasets: the one sample format (``dataset``), its features and cache (``features``), the synthetic grasp
generator (``synthetic``, ``bundle``) and real GRAB frames (``grab``).

``load_samples(source="synthetic"|"grab", split, n_points=2048, root=None) -> GraspSamples`` is the entry point
every training and evaluation stage uses; the two-handed sources "arctic" (``arctic``) and "synthetic-bimanual"
(``synthetic_bimanual``, on ``objects.articulated``) give ``BimanualSamples`` (``bimanual``).
"""
from __future__ import annotations

from .dataset import GraspBatchSource, GraspDataset, GraspSamples, rotate_grasp_z  # noqa: F401
from .features import FeatureConfig, compute_features, load_samples, object_surface  # noqa: F401
from .grab import (GrabFrames, RawSelection, load_grab, load_grab_raw, load_grab_split, load_object_mesh,  # noqa: F401
                   object_mesh_path, pose_object)
from .bimanual import BIMANUAL_SOURCES, BimanualRecords, BimanualSamples, load_bimanual_samples  # noqa: F401
