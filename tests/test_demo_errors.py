"""The click demo's error paths (moved here from notebooks/09_click_to_scm_demo.py, which shows the demo itself).

Every mistake a user can make in the demo is answered by a message that names the offending value and says how
to fix it. The widget never raises on a mistake: it returns False / None and puts the message in its status line
at level "warn"; the library call underneath (``ClickSCM.click``, ``widget_generate_fn``) raises the typed error
(:class:`~clickdiff_lite.errors.InputError`, :class:`~clickdiff_lite.errors.CheckpointError`) whose text the
widget shows.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from clickdiff_lite.constants import FINGERS
from clickdiff_lite.contact import ClickSCM
from clickdiff_lite.errors import CheckpointError, ClickDiffError, InputError
from clickdiff_lite.objects import load_object, sample_points
from clickdiff_lite.pipeline import widget_generate_fn
from clickdiff_lite.viz.widget import ClickWidget, placeholder_generate_fn

torch.set_num_threads(1)

OFF_OBJECT = [0.3, 0.3, 0.3]  # 30 cm from the mug's centroid: nowhere near its surface


@pytest.fixture(scope="module")
def mug():
    mesh = load_object("mug")
    points, normals = sample_points(mesh, 512, seed=0)
    return mesh, points, normals


@pytest.fixture()
def widget(mug, hand):
    mesh, points, normals = mug
    w = ClickWidget(mesh, obj_points=points, normals=normals, generate_fn=placeholder_generate_fn(hand), n_samples=2)
    yield w
    w.close()


def _surface_point(points):
    return points[int(np.argmax(points[:, 0]))]


def test_click_off_the_object_names_the_click_and_the_fix(mug, widget):
    _, points, normals = mug
    with pytest.raises(InputError) as err:
        ClickSCM(points, normals=normals).click(OFF_OBJECT, "ring")
    msg = str(err.value)
    assert "[0.3, 0.3, 0.3]" in msg and "mm from the nearest object point" in msg  # the value, how far off
    assert "click on the object's surface" in msg  # the fix
    # the widget says the same in its status line, and raises nothing
    before = widget.scm.copy()
    assert widget.click(OFF_OBJECT, "ring") is False
    assert widget.status_level == "warn" and msg in widget.status
    assert np.array_equal(widget.scm, before) and widget.clicks == []


def test_unknown_finger_names_the_finger_and_the_valid_ones(mug, widget):
    _, points, normals = mug
    with pytest.raises(InputError) as err:
        ClickSCM(points, normals=normals).click(_surface_point(points), "wrist")
    msg = str(err.value)
    assert "'wrist'" in msg and all(f in msg for f in FINGERS)
    assert widget.click(_surface_point(points), "wrist") is False
    assert widget.status_level == "warn" and "'wrist'" in widget.status and widget.clicks == []


def test_radius_out_of_range_names_the_radius_and_the_fix(mug, widget):
    _, points, normals = mug
    scm = ClickSCM(points, normals=normals)
    with pytest.raises(InputError) as err:
        scm.click(_surface_point(points), "thumb", radius=0.5)
    msg = str(err.value)
    assert "got 0.5" in msg and f"(0, {scm.max_radius}]" in msg and "max_radius=" in msg
    assert widget.click(_surface_point(points), "thumb", radius=0.5) is False
    assert widget.status_level == "warn" and "got 0.5" in widget.status and widget.clicks == []


def test_click_before_any_object_says_what_to_call(hand):
    empty = ClickWidget(generate_fn=placeholder_generate_fn(hand))
    try:
        assert empty.click([0, 0, 0], "thumb") is False
        assert empty.status_level == "warn"
        assert "No object is shown yet" in empty.status and "widget.set_object(mesh)" in empty.status
        assert empty.generate() is None and "widget.set_object(mesh)" in empty.status
    finally:
        empty.close()


def test_generate_without_clicks_says_to_click_first(widget):
    assert widget.generate() is None
    assert widget.status_level == "warn"
    assert "No clicks yet" in widget.status and "click on the object" in widget.status
    assert widget.n_grasps == 0


def test_a_wrong_click_is_undone(mug, widget):
    _, points, _ = mug
    p = _surface_point(points)
    assert widget.click(p, "thumb", radius=0.01) and widget.click(p, "index", radius=0.01)
    assert widget.scm[:, FINGERS.index("index")].sum() > 0
    assert widget.undo() is True  # the index click is gone, the thumb's stays
    assert widget.scm[:, FINGERS.index("index")].sum() == 0 and widget.scm[:, FINGERS.index("thumb")].sum() > 0
    widget.undo()
    assert widget.undo() is False and "Nothing to undo" in widget.status


def test_missing_checkpoint_names_the_files_and_the_training_command(tmp_path):
    folder = tmp_path / "no_checkpoint_here"
    with pytest.raises(CheckpointError) as err:
        widget_generate_fn(folder)
    msg = str(err.value)
    assert isinstance(err.value, ClickDiffError)
    assert str(folder / "semantic_scm.pt") in msg and str(folder / "contact.pt") in msg  # what is missing
    assert "clickdiff-lite train --module semantic" in msg and "clickdiff-lite train --module contact" in msg  # fix


def test_demo_best_of_is_checked_and_labelled():
    """The demo's best-of setting: K > 1 adds best_of and the strict refinement, K = 1 is generate's default, a bad
    K is an InputError that names it."""
    from clickdiff_lite.demo import demo_generate_kwargs
    from clickdiff_lite.errors import InputError
    from clickdiff_lite.refine import RefineConfig

    kw = demo_generate_kwargs(4)
    assert kw["best_of"] == 4 and kw["refine"] == RefineConfig.strict() and kw["rank"] == "refined"
    assert kw["refine"].w_pen > RefineConfig().w_pen and kw["refine"].pen_margin > 0
    assert demo_generate_kwargs(1) == {}
    from clickdiff_lite.demo import DEMO_BEST_OF
    from clickdiff_lite.refine import CHOOSE_BEST_OF, choose_kwargs

    assert DEMO_BEST_OF == CHOOSE_BEST_OF and demo_generate_kwargs() == choose_kwargs()  # the widget's choice too
    for bad in (0, -2, 2.5, True):
        with pytest.raises(InputError, match="best_of"):
            demo_generate_kwargs(bad)
