"""The articulated two-part objects (clickdiff_lite.objects.articulated): closed parts of real size in metres, part
labels, and an articulation that turns only the moving part, about its hinge, by the given angle (checked against
scipy's rotations), without the parts ever meeting over the object's range."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from clickdiff_lite.errors import InputError
from clickdiff_lite.objects import articulated_object, list_articulated, signed_distance
from clickdiff_lite.objects.articulated import BASE, MOVING

#: Bounding box (m) of each object at angle 0, as built: real sizes (a laptop is 32 x 22 cm, scissors 17 cm ...).
SIZES = {"box_lid": (0.16, 0.12, 0.0835), "laptop": (0.32, 0.22, 0.0235), "notebook": (0.148, 0.21, 0.0165),
         "ketchup": (0.06, 0.06, 0.1925), "flipphone": (0.05, 0.095, 0.0215), "scissors": (0.172, 0.078, 0.0075),
         "jewel_box": (0.09, 0.07, 0.0465), "pocket_notebook": (0.074, 0.105, 0.0135), "pliers": (0.16, 0.0426, 0.0115)}


def _part_mesh(a, angle, part):
    v = a.vertices(angle, centered=False)
    keep = np.all(a.parts[a.faces] == part, axis=1)
    return trimesh.Trimesh(v, a.faces[keep], process=True), keep


def test_catalogue_split_and_errors():
    assert len(list_articulated()) >= 5 and set(SIZES) == set(list_articulated())
    assert set(list_articulated("test")) == {"flipphone", "scissors"}
    assert not set(list_articulated("train")) & set(list_articulated("test"))
    with pytest.raises(InputError, match="laptop"):
        articulated_object("laptp")
    a = articulated_object("laptop")
    with pytest.raises(InputError, match=r"outside its range \[0, 2.1\]"):
        a.vertices(2.5)


@pytest.mark.parametrize("name", sorted(SIZES))
def test_parts_closed_real_size_and_labelled(name):
    a = articulated_object(name)
    assert set(np.unique(a.parts)) == {MOVING, BASE}
    labels = a.parts[a.faces]
    assert (labels == labels[:, :1]).all()  # every face lies in one part
    lo, hi = a.angle_range
    for ang in (lo, (lo + hi) / 2, hi):
        for part in (MOVING, BASE):
            m, _ = _part_mesh(a, ang, part)
            assert m.is_watertight and m.is_winding_consistent and m.volume > 0, (name, part, ang)
        whole = a.mesh(ang)
        assert whole.is_watertight and np.allclose(whole.centroid, 0, atol=1e-9)   # centred at every angle
        assert np.array_equal(whole.metadata["parts"], a.parts)
    np.testing.assert_allclose(a.mesh(0.0).extents, SIZES[name], atol=2e-3)       # metres, real size


@pytest.mark.parametrize("name", sorted(SIZES))
def test_articulation_turns_only_the_moving_part_about_its_hinge(name):
    a = articulated_object(name)
    lo, hi = a.angle_range
    v0 = a.vertices(0.0, centered=False)
    m = a.parts == MOVING
    rng = np.random.default_rng(0)
    for ang in rng.uniform(lo, hi, 3):
        v = a.vertices(ang, centered=False)
        assert np.array_equal(v[~m], v0[~m])                                      # the base never moves
        want = Rotation.from_rotvec(a.hinge_axis * ang).apply(v0[m] - a.hinge_point) + a.hinge_point
        assert np.abs(v[m] - want).max() < 1e-12
        # the centred frame is the same motion minus the centroid at that angle
        assert np.allclose(a.vertices(ang) + a.centroid(ang), v, atol=1e-12)
    if name == "laptop":  # opened to 90 deg, the screen stands up: its top reaches the hinge height + its depth
        v = a.vertices(np.pi / 2, centered=False)
        assert v[m, 2].max() == pytest.approx(a.hinge_point[2] + 0.22, abs=1e-3)
        # and it stands behind the hinge line, one screen thickness (6 mm) deep
        assert v[m, 1].max() == pytest.approx(a.hinge_point[1], abs=1e-6)
        assert v[m, 1].min() == pytest.approx(a.hinge_point[1] - 0.006, abs=1e-6)


@pytest.mark.parametrize("name", sorted(SIZES))
def test_parts_never_meet_over_the_range(name):
    a = articulated_object(name)
    lo, hi = a.angle_range
    for ang in np.linspace(lo, hi, 5):
        base, _ = _part_mesh(a, ang, BASE)
        v = a.vertices(ang, centered=False)[a.parts == MOVING]
        assert signed_distance(base, v[:: max(1, len(v) // 3000)]).min() > 0, (name, ang)
