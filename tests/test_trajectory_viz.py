"""clickdiff_lite.viz.trajectory_figure: panel grid of a reverse-diffusion trajectory, and its shape checks."""
from __future__ import annotations

import numpy as np
import pytest

from clickdiff_lite.errors import InputError
from clickdiff_lite.viz import Figure, trajectory_figure


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(0)
    pts = rng.normal(0, 0.03, (64, 3))
    hand = rng.normal(0, 0.01, (4, 12, 3)) + [0.05, 0, 0]  # K = 4 tiny "hands" of 12 vertices
    faces = np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7], [8, 9, 10]])
    return pts, hand, faces


def test_heat_rows_give_r_by_k_panels_and_a_colorbar(scene):
    pts, _, _ = scene
    heat = np.linspace(-1.5, 2.0, 2 * 3 * 64).reshape(2, 3, 64)  # outside [0, 1]: shown clipped, not an error
    fig = trajectory_figure(pts, ["n = 1000", "n = 500", "n = 0"], heat=heat, row_labels=["x_t", "x0"])
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 2 * 3 + 1  # six panels and the colour bar
    assert [ax.get_title() for ax in fig.axes[:3]] == ["n = 1000", "n = 500", "n = 0"]
    assert fig._repr_png_()[:8] == b"\x89PNG\r\n\x1a\n"


def test_hands_over_a_fixed_map_have_a_finger_legend(scene):
    pts, hand, faces = scene
    fig = trajectory_figure(pts, list("abcd"), heat=np.zeros(64), hand_vertices=hand, hand_faces=faces,
                            finger_labels=np.arange(12) % 6 - 1)
    assert len(fig.axes) == 4 + 1
    assert len(fig.legends) == 1 and len(fig.legends[0].get_texts()) == 6  # five fingers and the palm


@pytest.mark.parametrize("kwargs, match", [
    (dict(heat=np.zeros((3, 64))), r"heat must have shape .* K = 4"),             # 3 maps for 4 labels
    (dict(heat=np.zeros((4, 63))), r"heat must have shape"),                      # wrong N
    (dict(heat=np.zeros(64)), r"pass hand_vertices"),                             # fixed map, nothing varies
    (dict(), r"needs heat .* and/or hand_vertices"),
    (dict(hand_vertices=np.zeros((4, 12, 2)), hand_faces=np.zeros((1, 3), int)), r"hand_vertices must have shape"),
    (dict(hand_vertices=np.zeros((4, 12, 3))), r"hand_faces"),
    (dict(heat=np.zeros((2, 4, 64)), hand_vertices=np.zeros((3, 4, 12, 3)), hand_faces=np.zeros((1, 3), int)),
     r"different numbers of rows"),
    (dict(heat=np.zeros((4, 64)), row_labels=["a", "b"]), r"one label per row"),
    (dict(heat=np.full((4, 64), np.nan)), r"NaN"),
])
def test_bad_shapes_raise_input_error(scene, kwargs, match):
    pts, _, _ = scene
    with pytest.raises(InputError, match=match):
        trajectory_figure(pts, list("abcd"), **kwargs)


def test_bad_points_and_labels(scene):
    pts, _, _ = scene
    with pytest.raises(InputError, match=r"obj_points must have shape \(N, 3\)"):
        trajectory_figure(pts[:, :2], ["a"], heat=np.zeros((1, 64)))
    with pytest.raises(InputError, match="labels must be a non-empty sequence"):
        trajectory_figure(pts, [], heat=np.zeros((0, 64)))
