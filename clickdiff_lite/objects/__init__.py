"""Object meshes: the procedural library, mesh files (GRAB / ARCTIC), surface sampling, SDF grids.

```
list_objects(split=None) -> list[str]              procedural library names ("train" / "test" subsets)
load_object(name_or_path, center=False) -> trimesh.Trimesh   library name, or .ply/.obj/.stl/... (metres)
check_object_size(points, what) -> float          bounding-box diagonal (m); InputError outside 1 cm - 1.5 m
object_info(name) -> ObjectInfo                    family, split, description, extents, volume, faces
TRAIN_OBJECTS, TEST_OBJECTS, FAMILIES              the split (test families never appear in train)
sample_points(mesh, n, seed) -> (points (n,3) float32, normals (n,3) float32)   area-weighted
sdf_grid(mesh, resolution=128, padding=0.025) -> SDFGrid     signed distance, NEGATIVE inside (m)
SDFGrid.query(points (...,3) torch) -> (...,)      trilinear, differentiable; .to(device); .save/.load
signed_distance(mesh, points (M,3)) -> (M,)        exact-near-surface signed distance without a grid
render_gallery(names, path) -> Path                matplotlib PNG of library objects
list_articulated(split=None), articulated_object(name) -> ArticulatedMesh   two-part hinged objects (ARCTIC-like)
```
Library frame: metres, Z up, origin at the area-weighted surface centroid (``mesh.centroid``).
"""
from __future__ import annotations

from .articulated import ArticulatedMesh, articulated_object, list_articulated
from .io import MESH_SUFFIXES, SIZE_RANGE, check_object_size, load_object
from .library import FAMILIES, TEST_OBJECTS, TRAIN_OBJECTS, ObjectInfo, list_objects, object_info
from .sampling import sample_points
from .sdf import DEFAULT_PADDING, DEFAULT_RESOLUTION, SDFGrid, sdf_grid, signed_distance


def render_gallery(names=None, path="object_gallery.png", **kwargs):
    """Matplotlib picture of library objects (see :func:`clickdiff_lite.objects.gallery.render_gallery`)."""
    from .gallery import render_gallery as _render

    return _render(names, path, **kwargs)


__all__ = [
    "list_objects", "load_object", "object_info", "ObjectInfo", "TRAIN_OBJECTS", "TEST_OBJECTS", "FAMILIES",
    "MESH_SUFFIXES", "sample_points", "sdf_grid", "SDFGrid", "signed_distance", "DEFAULT_RESOLUTION", "DEFAULT_PADDING",
    "render_gallery", "ArticulatedMesh", "articulated_object", "list_articulated",
]
