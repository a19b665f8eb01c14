"""Datasets: real GRAB frames (``grab``); later the synthetic grasp generator, ARCTIC and training samples."""
from __future__ import annotations

from .grab import GrabFrames, load_grab_split, load_object_mesh, object_mesh_path, pose_object  # noqa: F401
