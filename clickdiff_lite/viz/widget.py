"""The click widget: click points on an object in meshcat's viewer, pick a finger per click, generate grasps.

Two layers:

* :class:`MeshcatView` (an anywidget): meshcat's bundled viewer (inlined from the installed meshcat package,
  evaluated once per page, no CDN, works offline) replaying a :class:`~clickdiff_lite.viz.scene.Scene`'s
  command bytes (a synced trait, so every view of the widget shows the same scene). A click on the object mesh
  (press and release within 4 px; more is an orbit drag) is raycast in three.js against the object mesh only
  and comes back to Python in ``last_click`` as the picked surface point in the object's frame (metres).
  The camera frames the object (its bounding sphere fills the view: :meth:`Scene.frame`), and meshcat's own
  "Open Controls" panel (dat.GUI: scene tree, save/load) is hidden unless ``show_controls`` is True.
* :class:`ClickWidget` (an ipywidgets VBox): the view plus controls (finger selector in the finger colours,
  contact radius, undo, clear, number of samples, Generate, previous/next grasp, a file row: Save clicks / Load
  clicks (JSON, :func:`clickdiff_lite.io.save_clicks`, the SCM npz beside it) and Save grasp (the shown grasp as
  :meth:`Grasps.save <clickdiff_lite.grasps.Grasps.save>` writes it, with its metrics), a status line).
  :meth:`ClickWidget.load_mesh` shows any mesh file (size checked, watertightness reported, SDF built and cached).

Everything a click does goes through :meth:`ClickWidget.click`, so notebooks, tests and users without a
JavaScript front end get the same behaviour. Mistakes (a click off the object, a click before an object is
shown, Generate with no clicks, a failing generator) put a message in the status line and raise nothing.

``generate_fn`` is pluggable: a :class:`~clickdiff_lite.grasps.GenerateFn`, ``(obj_points (N,3), scm (N,5),
n_samples, seed) -> Grasps`` (:class:`~clickdiff_lite.grasps.Grasps`: ``vertices`` (S,778,3), the hand's ``faces`` /
``finger_labels`` / ``scm_labels``, a ``label`` shown in the status line). :func:`clickdiff_lite.pipeline.
widget_generate_fn` runs a trained ClickDiff; without a checkpoint, :func:`placeholder_generate_fn` gives clearly
labelled placeholder hands (not a model output). The clicks are :class:`clickdiff_lite.contact.Click` objects
(``widget.clicks``), the grasps one :class:`Grasps` (``widget.grasps``). This module imports nothing from
:mod:`clickdiff_lite.models` (tests/test_layers.py).

Two hands (the bimanual ClickDiff, paper Sec. 5): a generate function that says ``hands = ("right", "left")``
(:func:`clickdiff_lite.pipeline_bimanual.widget_generate_fn_bimanual`) is called with the 10-column SCM
:attr:`ClickWidget.bimanual_scm` (N, 10) (right thumb..pinky, then left) and returns the grasps of each hand:
a mapping ``{"right": Grasps, "left": Grasps}`` (or an object with ``.hand(side) -> Grasps``, as
``BimanualGrasps``), S grasps each, grasp i of both hands one two-handed grasp. With such a function the widget
shows a hand selector (right / left); each new click carries the selected hand (``Click.hand``), a left-hand
click's marker has a dark ring around it, and Generate draws both hands of each grasp (the right at
``hands/<i>``, the left at ``hands_left/<i>``, each with its own hand model's faces), browsed together. With a
one-hand generate function (or none) the selector is hidden and a left-hand click is refused with a status
message (the one-hand model has no left hand).
"""
from __future__ import annotations

import html
import json
import logging
import operator
from collections.abc import Mapping
from dataclasses import replace
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from ..constants import FINGER_HEX, FINGERS, N_FINGERS, finger_index
from ..contact.clicks import HANDS, Click
from ..errors import ClickDiffError, InputError
from ..grasps import GenerateFn, Grasps
from . import colors as C
from .scene import Scene, bounding_sphere, display_mesh

log = logging.getLogger(__name__)

try:
    import anywidget
    import ipywidgets as W
    import traitlets as T
except ImportError as e:  # pragma: no cover - both are runtime dependencies
    raise ImportError("clickdiff_lite.viz.widget needs anywidget and ipywidgets: pip install anywidget ipywidgets") from e

STATIC = Path(__file__).parent / "static"
#: Meshcat path of the object mesh clicks are raycast against (relative to the scene root).
OBJECT_NAME = "object"
PLACEHOLDER_LABEL = "PLACEHOLDER, no trained model loaded"
#: Colour (RGB in [0, 1]) of the ring around a left-hand click's marker.
LEFT_RING_RGB = (0.1, 0.1, 0.1)


# ---------------------------------------------------------------------------------------------- front end
@lru_cache(maxsize=1)
def esm_source() -> str:
    """The widget's ES module: a loader that evaluates meshcat's bundled viewer once per page (cached on
    ``globalThis`` under a key with the meshcat version), followed by ``static/clickview.js``."""
    import meshcat

    from .scene import meshcat_bundle

    try:
        from importlib.metadata import version

        mver = version("meshcat")
    except Exception:  # pragma: no cover
        mver = getattr(meshcat, "__version__", "unknown")
    key = json.dumps("__clickdiff_meshcat_" + mver)
    loader = (
        "// meshcat's bundled viewer (the installed meshcat package's viewer/dist/main.min.js), inlined:\n"
        "// evaluated once per page with local module/exports stand-ins, so it touches no globals.\n"
        "function loadMeshCat() {\n"
        f"  const key = {key};\n"
        "  if (globalThis[key]) return globalThis[key];\n"
        "  const module = { exports: {} };\n"
        "  (function (module, exports, define) {\n"
        + meshcat_bundle() +
        "\n  }).call(globalThis, module, module.exports, undefined);\n"
        "  globalThis[key] = module.exports;\n"
        "  return module.exports;\n"
        "}\n"
    )
    return loader + (STATIC / "clickview.js").read_text(encoding="utf-8")


def _scene_state(scene: Scene | None) -> dict:
    if scene is None:
        return {}
    return {"uid": scene.uid, "root": scene.root, "ids": scene.ids, "cmds": scene.commands}


class MeshcatView(anywidget.AnyWidget):
    """Meshcat's viewer replaying a :class:`Scene`; reports clicks on the mesh at ``pick_path``.

    ``last_click`` (set by the front end): ``{seq, hit, point: [x, y, z] m (object frame) or None, face,
    distance (m, camera to hit), pixel: [x, y], size: [w, h], shift}``. ``show_controls``: show meshcat's own
    controls panel ("Open Controls", top right of the view); hidden by default (it covers the view's corner).
    """

    _scene = T.Dict().tag(sync=True)
    pick_path = T.Unicode("/clickdiff/object").tag(sync=True)
    height = T.Int(480).tag(sync=True)
    show_controls = T.Bool(False).tag(sync=True)
    last_click = T.Dict().tag(sync=True)

    def __init__(self, scene: Scene | None = None, **kwargs):
        if "_esm" not in type(self).__dict__:
            type(self)._esm = esm_source()  # read the bundle at first use, not at import
        super().__init__(**kwargs)
        self.scene = scene
        self.refresh()

    def show(self, scene: Scene) -> None:
        """Display another scene (every view starts over)."""
        self.scene = scene
        self.refresh()

    def refresh(self) -> None:
        """Send the scene's current commands; views apply those they have not applied yet."""
        self._scene = _scene_state(self.scene)


# ---------------------------------------------------------------------------------------------- placeholder
def placeholder_generate_fn(hand=None, n_rotations: int = 512) -> GenerateFn:
    """A stand-in for ClickDiff.generate until a trained model is wired: **not a model output**.

    Each grasp is the hand at rest pose, rigidly rotated (the best of ``n_rotations`` seeded random rotations)
    and translated so that the fingertips of the clicked fingers lie, in least squares, on the SCM's
    per-finger centroids. Returns a :class:`~clickdiff_lite.grasps.GenerateFn` ``(obj_points, scm, n_samples, seed)
    -> Grasps`` whose result has ``label = PLACEHOLDER_LABEL``, the hand's ``faces`` / ``finger_labels`` /
    ``scm_labels``, no ``mano`` / ``joints`` / ``contact_maps``, and ``info["tip_residual_m"]`` (S,) the mean
    fingertip-to-centroid distance. ``hand`` defaults to ``clickdiff_lite.hand.load_hand()``.
    """
    state = {"hand": hand}

    def generate(obj_points, scm, n_samples: int = 4, seed: int = 0) -> Grasps:
        import time

        from scipy.spatial.transform import Rotation

        t0 = time.perf_counter()
        if state["hand"] is None:
            from ..hand import load_hand

            state["hand"] = load_hand()
        h = state["hand"]
        pts = np.asarray(obj_points, dtype=np.float64)
        s = np.asarray(scm, dtype=np.float64)
        fingers = [f for f in range(N_FINGERS) if s[:, f].sum() > 0]
        if not fingers:
            raise InputError("the SCM touches no point: click on the object first.")
        target = np.stack([pts[s[:, f] > 0].mean(0) for f in fingers])  # (K, 3)
        rest = np.asarray(getattr(h, "rest_vertices"), dtype=np.float64)
        tips = rest[list(np.asarray(getattr(h, "tip_ids")))][fingers]  # (K, 3)
        rng = np.random.default_rng(seed)
        R = Rotation.random(n_rotations, random_state=rng).as_matrix()  # (M, 3, 3)
        rt = np.einsum("mij,kj->mki", R, tips)
        t = (target[None] - rt).mean(1)  # (M, 3)
        res = np.linalg.norm(rt + t[:, None] - target[None], axis=-1).mean(1)
        best = np.argsort(res)[:n_samples]
        verts = np.einsum("mij,vj->mvi", R[best], rest) + t[best][:, None]
        return Grasps(vertices=verts.astype(np.float32), obj_points=pts.astype(np.float32),
                      scm=s.astype(np.float32), faces=h.faces, finger_labels=h.finger_labels,
                      scm_labels=getattr(h, "scm_labels", h.finger_labels), label=PLACEHOLDER_LABEL,
                      info={"seed": int(seed), "tip_residual_m": res[best], "seconds": time.perf_counter() - t0})

    generate.label = PLACEHOLDER_LABEL
    return generate


# ---------------------------------------------------------------------------------------------- the widget
class ClickWidget(W.VBox):
    """Click-to-SCM widget (see the module docstring).

    Args:
        obj: the object, a trimesh mesh (metres, object frame: centroid at the origin), or None to set later.
        obj_points: (N, 3) object points the SCM is defined on; default ``objects.sample_points(obj, n_points, seed)``.
        normals: (N, 3) normals of ``obj_points`` (given to ClickSCM; sampled with the default points).
        generate_fn: a :class:`~clickdiff_lite.grasps.GenerateFn`, ``(obj_points (N,3), scm (N,5), n_samples, seed)
            -> Grasps`` (e.g. ``clickdiff_lite.pipeline.widget_generate_fn()``); None: Generate says that no model
            is loaded. A two-handed one (``generate_fn.hands == ("right", "left")``, e.g.
            ``clickdiff_lite.pipeline_bimanual.widget_generate_fn_bimanual()``) gets the (N, 10) SCM and returns
            ``{"right": Grasps, "left": Grasps}``; the widget then shows the hand selector (module docstring).
        hand_faces, finger_labels: for drawing generated hands, when the Grasps have no ``faces``/``finger_labels``
            (default: from ``clickdiff_lite.hand.load_hand()``).
        scm_factory: ``(obj_points, normals) -> ClickSCM``-like object (default ``contact.ClickSCM``).
        radius: default contact radius (m); n_samples: default number of grasps; height: viewer height (px).
        show_controls: show meshcat's own controls panel in the viewer (hidden by default; also
            ``widget.view.show_controls = True`` later).
    """

    def __init__(self, obj=None, obj_points=None, normals=None, *, generate_fn: GenerateFn | None = None,
                 hand_faces=None, finger_labels=None, scm_factory: Callable | None = None, n_points: int = 2048,
                 seed: int = 0, radius: float = 0.01, n_samples: int = 4, height: int = 480,
                 show_controls: bool = False):
        self._generate_fn = generate_fn
        self.hand_faces = hand_faces
        self.finger_labels = finger_labels
        self.scm_factory = scm_factory
        self.n_points = int(n_points)
        self.seed = int(seed)
        self.obj = None
        self.obj_points = None
        self.obj_normals = None
        self.clicker = None
        #: the grasps shown (the generator's finite ones), None before Generate or after a change of the clicks;
        #: with a two-handed generator, the right hand's (both: :attr:`grasps_by_hand`)
        self.grasps: Grasps | None = None
        #: the grasps shown per hand: ``{"right": grasps}`` (one hand) or ``{"right": ..., "left": ...}``; {} before
        #: Generate
        self.grasps_by_hand: dict[str, Grasps] = {}
        self.current = 0
        self.messages: list[tuple[str, str]] = []
        self._finger = 0
        self._hand = "right"
        self._n_generated = 0
        self._transfer = None
        self._sdf = None
        self._reset_click_cache()
        self.scene = Scene()
        self.view = MeshcatView(self.scene, height=height, pick_path=self.scene.path(OBJECT_NAME),
                                show_controls=bool(show_controls))
        self.view.observe(self._on_last_click, names="last_click")
        self._build_controls(radius, n_samples)
        super().__init__(children=[self._top, self.view, self._bottom, self._files, self._status_html],
                         layout=W.Layout(width="100%"))
        self._update_browser()
        if obj is not None:
            self.set_object(obj, obj_points, normals)
        else:
            self._say("No object shown yet: call widget.set_object(mesh).", "info")

    # ------------------------------------------------------------------ the generator and its hands
    @property
    def generate_fn(self) -> GenerateFn | None:
        """The grasp generator Generate runs (see the class docstring); setting it shows or hides the hand
        selector (shown for a two-handed generator) and, for a one-hand one, selects the right hand."""
        return self._generate_fn

    @generate_fn.setter
    def generate_fn(self, fn) -> None:
        self._generate_fn = fn
        self._update_hand_selector()

    @property
    def hands(self) -> tuple[str, ...]:
        """The hands the generate function makes: ``("right", "left")`` when it says so (``generate_fn.hands``),
        else ``("right",)`` (a one-hand model, the placeholder, or no model)."""
        hands = tuple(getattr(self._generate_fn, "hands", None) or ("right",))
        return hands if set(hands) <= set(HANDS) else ("right",)

    @property
    def two_handed(self) -> bool:
        """True when the generate function makes both hands (the hand selector is shown)."""
        return "left" in self.hands

    @property
    def hand(self) -> str:
        """The selected hand, "right" or "left": the hand of the next click. Setting "left" with a one-hand
        generate function puts a message in the status line and keeps "right"; another value is an InputError."""
        return self._hand

    @hand.setter
    def hand(self, value) -> None:
        if value not in HANDS:
            msg = f"hand must be one of {HANDS}, got {value!r}."
            self._say(msg, "warn")
            raise InputError(msg)
        if value not in self.hands:
            self._say(self._one_hand_message(), "warn")
            value = "right"
        self._hand = value
        sel = getattr(self, "_hand_sel", None)
        if sel is not None and sel.value != value:
            sel.value = value

    def _one_hand_message(self) -> str:
        name = str(getattr(self._generate_fn, "label", "") or "")
        who = ("no model is loaded" if self._generate_fn is None else
               "this widget's generate function" + (f" ({name})" if name else "") + " makes the right hand only")
        return (f"Left-hand click refused: {who}. For two hands pass generate_fn=clickdiff_lite.pipeline_bimanual."
                "widget_generate_fn_bimanual() (the bimanual ClickDiff); the clicks stay right-hand clicks.")

    def _update_hand_selector(self) -> None:
        sel = getattr(self, "_hand_sel", None)
        if sel is None:
            return
        sel.layout.display = None if self.two_handed else "none"
        if not self.two_handed and self._hand != "right":
            self._hand = "right"
            sel.value = "right"

    def _on_hand_selected(self, change) -> None:
        if change["new"] != self._hand:
            self.hand = change["new"]

    # ------------------------------------------------------------------ controls
    def _build_controls(self, radius, n_samples):
        self._hand_sel = W.ToggleButtons(options=[("right hand", "right"), ("left hand", "left")], value="right",
                                         tooltips=["clicks are the right hand's fingers",
                                                   "clicks are the left hand's fingers (ringed markers)"],
                                         style={"button_width": "80px"}, layout=W.Layout(width="auto"))
        self._hand_sel.observe(self._on_hand_selected, names="value")
        self._finger_buttons = []
        for f, name in enumerate(FINGERS):
            b = W.Button(description=name, tooltip=f"clicks touch the object with the {name}",
                         layout=W.Layout(width="80px"))
            b.style.button_color = FINGER_HEX[f]
            b.style.text_color = "white"
            b.on_click(lambda _b, f=f: self._set_finger(f))
            self._finger_buttons.append(b)
        self._radius = W.FloatSlider(value=radius * 1000, min=3.0, max=30.0, step=1.0, description="radius mm",
                                     readout_format=".0f", layout=W.Layout(width="230px"))
        self._undo = W.Button(description="Undo", icon="undo", layout=W.Layout(width="80px"))
        self._clear = W.Button(description="Clear", icon="trash", layout=W.Layout(width="80px"))
        self._undo.on_click(lambda _b: self.undo())
        self._clear.on_click(lambda _b: self.clear())
        self._top = W.HBox([self._hand_sel, *self._finger_buttons, self._radius, self._undo, self._clear],
                           layout=W.Layout(flex_flow="row wrap", align_items="center"))
        self._update_hand_selector()
        self._n = W.IntSlider(value=n_samples, min=1, max=16, description="samples", layout=W.Layout(width="230px"))
        self._gen = W.Button(description="Generate", icon="hand-paper-o", button_style="success",
                             layout=W.Layout(width="110px"))
        self._gen.on_click(lambda _b: self.generate())
        self._prev = W.Button(description="", icon="chevron-left", tooltip="previous grasp", layout=W.Layout(width="40px"))
        self._next = W.Button(description="", icon="chevron-right", tooltip="next grasp", layout=W.Layout(width="40px"))
        self._prev.on_click(lambda _b: self.prev_grasp())
        self._next.on_click(lambda _b: self.next_grasp())
        self._which = W.HTML(value="", layout=W.Layout(width="230px"))
        self._all = W.Checkbox(value=False, description="show all", indent=False, layout=W.Layout(width="90px"))
        self._all.observe(lambda _c: self._show_current(), names="value")
        self._raw = W.Checkbox(value=False, description="raw sample", indent=False, layout=W.Layout(width="110px"),
                               tooltip="show the diffusion sample before refinement")
        self._raw.observe(lambda _c: self._redraw_hands(), names="value")
        self._bottom = W.HBox([self._n, self._gen, self._prev, self._which, self._next, self._all, self._raw],
                              layout=W.Layout(flex_flow="row wrap", align_items="center"))
        self._path = W.Text(value="clicks.json", description="file", layout=W.Layout(width="320px"),
                            tooltip="clicks file (JSON) for Save / Load clicks; Save grasp writes a folder named after it")
        self._save_clicks = W.Button(description="Save clicks", icon="save", layout=W.Layout(width="110px"))
        self._load_clicks = W.Button(description="Load clicks", icon="folder-open", layout=W.Layout(width="110px"))
        self._save_grasp = W.Button(description="Save grasp", icon="download", layout=W.Layout(width="110px"))
        self._save_clicks.on_click(lambda _b: self.save_clicks())
        self._load_clicks.on_click(lambda _b: self.load_clicks())
        self._save_grasp.on_click(lambda _b: self.save_grasp())
        self._files = W.HBox([self._path, self._save_clicks, self._load_clicks, self._save_grasp],
                             layout=W.Layout(flex_flow="row wrap", align_items="center"))
        self._status_html = W.HTML(value="")
        self._set_finger(0)

    def _set_finger(self, f: int) -> None:
        self._finger = int(f)
        for i, b in enumerate(self._finger_buttons):
            sel = i == self._finger
            b.style.font_weight = "bold" if sel else "normal"
            b.layout.border = "3px solid #222" if sel else "3px solid transparent"

    @property
    def finger(self) -> int:
        """The selected finger (0..4 = thumb..pinky); set it with an int or a name."""
        return self._finger

    @finger.setter
    def finger(self, value) -> None:
        self._set_finger(finger_index(value))

    @property
    def radius(self) -> float:
        """Contact radius of the next click, metres."""
        return float(self._radius.value) / 1000.0

    @radius.setter
    def radius(self, value: float) -> None:
        self._radius.value = float(value) * 1000.0

    @property
    def n_samples(self) -> int:
        return int(self._n.value)

    @n_samples.setter
    def n_samples(self, value: int) -> None:
        self._n.value = int(value)

    # ------------------------------------------------------------------ status line
    def _say(self, text: str, level: str = "info") -> None:
        self.messages.append((level, text))
        color = {"info": "#333", "ok": "#1a7f37", "warn": "#9a6700", "error": "#cf222e"}[level]
        icon = {"info": "", "ok": "", "warn": "&#9888; ", "error": "&#10006; "}[level]
        self._status_html.value = (f'<div class="clickdiff-status" data-level="{level}" '
                                   f'style="color:{color};font-family:sans-serif;font-size:13px">'
                                   f"{icon}{html.escape(text)}</div>")
        log.info("status (%s): %s", level, text)  # shown in the widget; not repeated on stderr

    @property
    def status(self) -> str:
        """The status line's current message (plain text)."""
        return self.messages[-1][1] if self.messages else ""

    @property
    def status_level(self) -> str:
        """"info", "ok", "warn" or "error"."""
        return self.messages[-1][0] if self.messages else "info"

    # ------------------------------------------------------------------ object
    def set_object(self, obj, obj_points=None, normals=None, *, check_size: bool = True) -> None:
        """Show ``obj`` (trimesh mesh, metres, centred) and start a new, empty SCM on ``obj_points`` (N, 3).

        ``check_size``: refuse a mesh whose size is implausible in metres (e.g. millimetres;
        :func:`clickdiff_lite.objects.check_object_size`), ``False`` to accept it.

        All or nothing: the mesh, the points and the normals are checked (shapes, finite values, face indices) and
        the new SCM builder, display mesh and colour transfer are built *before* anything is replaced. On an error
        (an :class:`~clickdiff_lite.errors.InputError` naming the input) the widget keeps its previous object, clicks,
        grasps and scene exactly. On success the clicks and grasps of the previous object are cleared (they refer
        to its points).
        """
        if not (hasattr(obj, "vertices") and hasattr(obj, "faces")):
            raise InputError(f"set_object needs a triangle mesh (trimesh.Trimesh), got {type(obj).__name__}: "
                             "load one with clickdiff_lite.objects.load_object(name_or_path).")
        verts = _finite_array("the mesh's vertices (obj.vertices)", obj.vertices, (None, 3), np.float64)
        from ..objects import check_object_size

        check_object_size(verts, "the mesh (set_object)", check=check_size)
        faces = np.asarray(obj.faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or not np.issubdtype(faces.dtype, np.integer):
            raise InputError(f"the mesh's faces (obj.faces) must be a non-empty (F, 3) integer array, got shape "
                             f"{faces.shape} dtype {faces.dtype}: pass a triangle mesh (trimesh.Trimesh).")
        if faces.min() < 0 or faces.max() >= len(verts):
            raise InputError(f"the mesh's faces index vertices {faces.min()}..{faces.max()}, but it has {len(verts)} "
                             "vertices: repair the mesh (e.g. trimesh's mesh.remove_unreferenced_vertices()).")
        if obj_points is None:
            obj_points, normals = _sample(obj, self.n_points, self.seed)
        pts = _finite_array("obj_points", obj_points, (None, 3), np.float32)
        nrm = None if normals is None else _finite_array("normals", normals, pts.shape, np.float32)
        factory = self.scm_factory
        if factory is None:
            from ..contact import ClickSCM

            factory = lambda p, n: ClickSCM(p, normals=n)  # noqa: E731
        clicker = factory(pts, nrm)
        display_v, display_f = display_mesh(verts, faces, max_faces=40000)
        transfer = C.transfer_weights(pts, display_v)
        centre, radius = bounding_sphere(display_v)
        # everything is checked and built: commit
        self.obj, self.obj_points, self.clicker = obj, pts, clicker
        self.obj_normals = nrm
        self._sdf = None
        self._display_v, self._display_f, self._transfer = display_v, display_f, transfer
        self._reset_click_cache()
        self.grasps = None
        self.grasps_by_hand = {}
        self.current = 0
        self.scene = Scene()
        self.scene.frame(centre, radius)  # the camera looks at the object's bounding sphere and fills the view
        self._paint()
        self.view.show(self.scene)
        self._update_browser()
        closed = bool(getattr(obj, "is_watertight", True))
        self._say(f"Object shown ({len(pts)} points" + ("" if closed else "; the mesh is NOT watertight: penetration "
                  "numbers are approximate") + "). Pick a finger, then click on the object.", "info" if closed else "warn")

    def load_mesh(self, name_or_path, *, check_size: bool = True, build_sdf: bool = True) -> dict:
        """Show a library object or any mesh file (metres; centred on its centroid, as ``clickdiff-lite demo`` does,
        so clicks files and grasps of both share a frame): ``objects.load_object(name_or_path, center=True)``, then
        :meth:`set_object`. ``check_size``: refuse a mesh whose size is implausible in metres (an
        :class:`InputError` that says to divide by 1000 for millimetres); ``build_sdf``: build its signed distance
        grid now (cached in memory and on disk, ``objects.sdf_grid``; Save grasp measures penetration with it).
        Returns the mesh's facts (:func:`clickdiff_lite.objects.io.mesh_summary`: vertices, faces, watertight,
        size, file hash); the status line reports them. Errors (a missing file, a mesh in mm) raise, and the widget
        keeps its previous object."""
        from ..objects import load_object
        from ..objects.io import mesh_summary

        mesh = load_object(name_or_path, center=True, check_size=check_size)
        self.set_object(mesh, check_size=check_size)
        facts = mesh_summary(mesh)
        if build_sdf:
            _ = self.sdf
        closed = facts["watertight"]
        self._say(f"{facts['name']}: {facts['vertices']} vertices, {facts['faces']} faces, "
                  f"{facts['diagonal_m'] * 100:.1f} cm across, " + ("watertight" if closed else
                  "NOT watertight (penetration numbers approximate)") + ("; SDF ready" if build_sdf else "")
                  + f"; {len(self.obj_points)} points. Pick a finger, then click on the object.",
                  "info" if closed else "warn")
        return facts

    @property
    def sdf(self):
        """The shown object's signed distance grid (``objects.sdf_grid``: negative inside, metres), built at first
        use and cached; None before an object is shown."""
        if self.obj is None:
            return None
        if self._sdf is None:
            from ..objects import sdf_grid

            self._sdf = sdf_grid(self.obj)
        return self._sdf

    def _paint(self) -> None:
        """Repaint the object with the current SCM and update the click markers: only the markers of clicks added
        or removed since the last paint are drawn or deleted, so one click costs the same at any click count."""
        self.scene.add_mesh(OBJECT_NAME, self._display_v, self._display_f, vertex_colors=self.vertex_colors(),
                            material="phong")
        raw = self._raw_clicks()
        keep = _common_prefix(self._markers, raw)
        if keep == 0 and self._markers:
            self.scene.delete("clicks")
        else:
            for k in range(len(self._markers) - 1, keep - 1, -1):
                self.scene.delete(f"clicks/{k}")
        for k in range(keep, len(raw)):
            c = Click.coerce(raw[k], k=k)
            self.scene.add_marker(f"clicks/{k}", c.point, 0.0025, color=C.marker_rgb(c.finger))
            if self._hand_of(raw[k]) == "left":  # a left-hand click: a dark ring around the marker, on the surface
                rv, rf = _ring(c.point, self._click_normal(c), 0.0045, 0.0008)
                self.scene.add_mesh(f"clicks/{k}/left", rv, rf, color=LEFT_RING_RGB, material="basic")
        self._markers = list(raw)

    def _click_normal(self, c: Click) -> np.ndarray:
        """(3,) unit normal at a click: its point's normal when the points have normals, else the direction from
        the object's centre (the ring of a left-hand marker lies in the plane it is normal to)."""
        if self.obj_normals is not None and 0 <= c.index < len(self.obj_normals):
            n = np.asarray(self.obj_normals[c.index], dtype=np.float64)
        else:
            n = np.asarray(c.point, dtype=np.float64) - np.asarray(self.obj_points, dtype=np.float64).mean(0)
        norm = float(np.linalg.norm(n))
        return n / norm if norm > 1e-12 else np.array([0.0, 0.0, 1.0])

    # ------------------------------------------------------------------ SCM state
    @property
    def scm(self) -> np.ndarray:
        """(N, 5) float32 in {0, 1} (1 = touched), or zeros (0, 5) before an object is shown."""
        if self.clicker is None:
            return np.zeros((0, N_FINGERS), np.float32)
        if getattr(self.clicker, "click_weights", None) is None:
            return _np(self.clicker.scm).astype(np.float32)
        return (self._current_weights() > 0).astype(np.float32)

    @property
    def weights(self) -> np.ndarray:
        """(N, 5) float32 in [0, 1]: each click's fall-off (per finger, the maximum over its clicks)."""
        if self.clicker is None:
            return np.zeros((0, N_FINGERS), np.float32)
        return self._current_weights().copy()

    def _reset_click_cache(self) -> None:
        self._wcache: list[tuple[object, int, np.ndarray]] = []  # (click, finger, (N,) float32 weights) per click
        self._wclicks: list = []  # the same clicks alone (what the builder's click list is compared with)
        self._wmax: np.ndarray | None = None  # (N, 5) float32: per finger, the maximum of the cached weights
        self._markers: list = []  # the clicks whose markers are drawn, in order
        self._click_hands: list[tuple[object, str]] = []  # (the builder's click, its hand): the builder has no hand

    def _raw_clicks(self) -> list:
        return list(getattr(self.clicker, "clicks", [])) if self.clicker is not None else []

    def _hand_of(self, raw) -> str:
        """The hand of one of the builder's clicks (matched by identity; "right" unless recorded otherwise)."""
        for c, side in reversed(self._click_hands):
            if c is raw:
                return side
        return "right"

    def _set_hand_of_last(self, side: str) -> None:
        if side != "right":
            self._click_hands.append((self._raw_clicks()[-1], side))

    def _current_weights(self) -> np.ndarray:
        """(N, 5) float32 weights of the current clicks, cached per click.

        With a builder that exposes ``click_weights(click)`` (``contact.ClickSCM``), each click's (N,) weights are
        computed once, when it is first seen, and kept; a new click costs one geodesic row and one maximum (O(N),
        whatever the number of earlier clicks). Undo/clear (or any change of the builder's click list, detected by
        identity) drops the cache entries from the first changed click on and rebuilds the maximum from the kept
        ones, so the result is always exactly the builder's own ``weights`` (float32 rounding is monotonic, so the
        maximum of rounded weights is the rounded maximum). Other builders: their ``weights``, as they are.
        """
        per_click = getattr(self.clicker, "click_weights", None)
        if per_click is None:
            return _np(self.clicker.weights).astype(np.float32)
        raw = self._raw_clicks()
        keep = _common_prefix(self._wclicks, raw)
        if keep < len(self._wcache) or self._wmax is None:
            del self._wcache[keep:], self._wclicks[keep:]
            w = np.zeros((int(self.obj_points.shape[0]), N_FINGERS), np.float32)
            for _, f, wc in self._wcache:
                np.maximum(w[:, f], wc, out=w[:, f])
            self._wmax = w
        for c in raw[keep:]:
            f = Click.coerce(c).finger
            wc = np.asarray(per_click(c), dtype=np.float64).astype(np.float32).reshape(-1)
            self._wcache.append((c, f, wc))
            self._wclicks.append(c)
            np.maximum(self._wmax[:, f], wc, out=self._wmax[:, f])
        return self._wmax

    @property
    def clicks(self) -> list[Click]:
        """The clicks so far, oldest first: :class:`clickdiff_lite.contact.Click` objects (``point`` (x, y, z) m,
        ``finger`` 0..4, ``radius`` m, ``index`` into ``obj_points``, ``hand`` "right" / "left", the hand selected
        when it was made: the builder records no hand, the widget does); a custom ``scm_factory``'s clicks are read
        with ``Click.coerce``. ``ClickDiff.generate_from_clicks`` takes them as they are; ``Click.to_dict()`` is
        their JSON form."""
        out = []
        for k, c in enumerate(self._raw_clicks()):
            click, side = Click.coerce(c, k=k), self._hand_of(c)
            out.append(click if click.hand == side else replace(click, hand=side))
        return out

    @property
    def bimanual_weights(self) -> np.ndarray:
        """(N, 10) float32 in [0, 1]: the click weights per hand, right thumb..pinky then left thumb..pinky (the
        two-handed model's SCM layout); zeros (0, 10) before an object is shown."""
        if self.clicker is None:
            return np.zeros((0, 2 * N_FINGERS), np.float32)
        raw = self._raw_clicks()
        w = np.zeros((int(self.obj_points.shape[0]), 2 * N_FINGERS), np.float32)
        sides = [self._hand_of(c) for c in raw]
        if getattr(self.clicker, "click_weights", None) is not None:
            self._current_weights()  # per-click weights, cached
            for (c, f, wc), side in zip(self._wcache, sides):
                col = HANDS.index(side) * N_FINGERS + f
                np.maximum(w[:, col], wc, out=w[:, col])
        elif len(set(sides)) <= 1:  # one hand: the builder's own weights in that hand's columns
            h = HANDS.index(sides[0]) if sides else 0
            w[:, h * N_FINGERS:(h + 1) * N_FINGERS] = self._current_weights()
        else:  # a builder without per-click weights: replay each hand's clicks on a fresh builder
            for h, side in enumerate(HANDS):
                b = self._new_builder()
                for c, sd in zip(raw, sides):
                    if sd == side:
                        cc = Click.coerce(c)
                        b.click(cc.index if cc.index >= 0 else np.asarray(cc.point), cc.finger, radius=cc.radius)
                w[:, h * N_FINGERS:(h + 1) * N_FINGERS] = _np(b.weights).astype(np.float32)
        return w

    @property
    def bimanual_scm(self) -> np.ndarray:
        """(N, 10) float32 in {0, 1}: the SCM per hand (right thumb..pinky, then left), what a two-handed
        generate function gets; :attr:`scm` is both hands' clicks together (what is painted)."""
        return (self.bimanual_weights > 0).astype(np.float32)

    def _new_builder(self):
        factory = self.scm_factory
        if factory is None:
            from ..contact import ClickSCM

            factory = lambda p, n: ClickSCM(p, normals=n)  # noqa: E731
        return factory(self.obj_points, self.obj_normals)

    def vertex_colors(self) -> np.ndarray:
        """(V, 3) colours currently painted on the displayed object mesh."""
        return C.apply_transfer(self._transfer, C.scm_colors(self.scm, self.weights))

    # ------------------------------------------------------------------ actions
    def click(self, point, finger=None, radius: float | None = None, hand: str | None = None) -> bool:
        """Add a click: ``point`` (3,) metres in the object frame, or an object point index; ``finger`` 0..4 or
        a name (default: the selected finger); ``radius`` m (default: the slider); ``hand`` "right" / "left"
        (default: the selected hand; "left" needs a two-handed generate function). Returns True if it was added;
        otherwise the status line says why."""
        if self.clicker is None:
            self._say("No object is shown yet: call widget.set_object(mesh) before clicking.", "warn")
            return False
        side = self._hand if hand is None else hand
        if side not in HANDS:
            self._say(f"Click ignored: hand must be one of {HANDS}, got {side!r}.", "warn")
            return False
        if side not in self.hands:
            self._say(self._one_hand_message(), "warn")
            return False
        try:
            f = self._finger if finger is None else finger_index(finger)
            r = self.radius if radius is None else float(radius)
            self.clicker.click(point if np.ndim(point) == 0 else np.asarray(point, dtype=np.float64), f, radius=r)
        except (ClickDiffError, ValueError, TypeError) as e:  # bad point / finger / radius: say so, never raise
            self._say(f"Click ignored: {e}", "warn")
            return False
        self._set_hand_of_last(side)
        self._scm_changed()
        c = Click.coerce(self._raw_clicks()[-1])
        if self.two_handed:  # the points this hand's finger touches
            n = int(self.bimanual_scm[:, HANDS.index(side) * N_FINGERS + c.finger].sum())
        else:
            n = int(self.scm[:, c.finger].sum())
        p = np.asarray(c.point) * 1000
        who = ("left-hand " if side == "left" else "") + c.finger_name
        self._say(f"{who} click at ({p[0]:.0f}, {p[1]:.0f}, {p[2]:.0f}) mm, radius "
                  f"{c.radius * 1000:.0f} mm: {n} points touched by the {c.finger_name}. "
                  f"{self._scm_summary()}", "ok")
        return True

    def undo(self) -> bool:
        """Remove the last click. Returns False (and says so) when there is none."""
        if self.clicker is None or not self._raw_clicks():
            self._say("Nothing to undo.", "info")
            return False
        self.clicker.undo()
        self._scm_changed()
        self._say(f"Last click undone. {self._scm_summary()}", "info")
        return True

    def clear(self) -> None:
        """Remove every click (and the generated grasps)."""
        if self.clicker is None:
            self._say("Nothing to clear: no object is shown.", "info")
            return
        self.clicker.clear()
        self._scm_changed()
        self._say("All clicks cleared.", "info")

    def _scm_summary(self) -> str:
        per = self.scm.sum(0).astype(int)
        parts = [f"{FINGERS[f]} {per[f]}" for f in range(N_FINGERS) if per[f]]
        n_left = sum(self._hand_of(c) == "left" for c in self._raw_clicks()) if self._click_hands else 0
        return (f"SCM: {len(self._raw_clicks())} clicks" + (f" ({n_left} of the left hand)" if n_left else "")
                + ", points per finger: " + (", ".join(parts) if parts else "none") + ".")

    def _scm_changed(self) -> None:
        if self._click_hands:  # forget the hands of undone / cleared clicks
            live = {id(c) for c in self._raw_clicks()}
            self._click_hands = [(c, sd) for c, sd in self._click_hands if id(c) in live]
        self._drop_grasps()
        self._paint()
        self.view.refresh()

    def _on_last_click(self, change) -> None:
        msg = change["new"] or {}
        if not msg:
            return
        if not msg.get("hit"):
            if msg.get("reason") == "no object" or self.clicker is None:
                self._say("No object is shown yet: call widget.set_object(mesh) before clicking.", "warn")
            else:
                self._say("That click missed the object: click on its surface (drag to orbit the view).", "warn")
            return
        self.click(msg.get("point"))

    # ------------------------------------------------------------------ generation and browsing
    def generate(self, n_samples: int | None = None, seed: int | None = None) -> Grasps | dict | None:
        """Run ``generate_fn`` on the current SCM and draw the grasps. Returns the :class:`Grasps` drawn (also
        ``widget.grasps``: the generator's finite grasps, ``info["seed"]`` the seed used, ``info["n_nonfinite"]``
        how many were dropped), or None with a status message (no object, no clicks, no model, or the generator
        failed: raised, returned something other than Grasps, or only non-finite vertices).

        A two-handed generate function gets :attr:`bimanual_scm` (N, 10); its ``{"right": Grasps, "left":
        Grasps}`` are drawn together (a two-handed grasp is dropped when either hand is non-finite) and returned as
        that dict (also :attr:`grasps_by_hand`; ``widget.grasps`` is the right hand's)."""
        if self.clicker is None:
            self._say("No object is shown yet: call widget.set_object(mesh), click on it, then Generate.", "warn")
            return None
        if not self._raw_clicks():
            self._say("No clicks yet: click on the object (one or more fingers) before Generate.", "warn")
            return None
        if self.generate_fn is None:
            self._say("No model loaded: pass generate_fn=... (clickdiff_lite.pipeline.widget_generate_fn() for a "
                      "trained ClickDiff, or placeholder_generate_fn() for an untrained placeholder).", "warn")
            return None
        sides = self.hands
        if not self.two_handed and any(c.hand == "left" for c in self.clicks):
            self._say("Generate refused: there are left-hand clicks but the generate function makes the right hand "
                      "only; undo them or pass a two-handed generate_fn (clickdiff_lite.pipeline_bimanual."
                      "widget_generate_fn_bimanual()).", "warn")
            return None
        n = self.n_samples if n_samples is None else int(n_samples)
        s = self.seed + self._n_generated if seed is None else int(seed)
        scm = self.bimanual_scm if self.two_handed else self.scm
        try:
            extra = {}
            if getattr(self.generate_fn, "accepts_normals", False) and self.obj_normals is not None:
                extra["normals"] = self.obj_normals
            if getattr(self.generate_fn, "accepts_sdf", False) and self.obj is not None:
                from ..objects import sdf_grid

                extra["sdf"] = sdf_grid(self.obj)  # built once per mesh (cached): the refinement's object SDF
            if extra:
                out = self.generate_fn(self.obj_points, scm, n, s, **extra)
            else:
                out = self.generate_fn(self.obj_points, scm, n, s)
            per_hand = _per_hand(out, sides)
            finite = np.logical_and.reduce([g.finite() for g in per_hand.values()])
            if not finite.any():
                raise InputError(f"generate_fn returned non-finite vertices (NaN or inf) for all {len(finite)} "
                                 "grasps; nothing is drawn. Check the model (a checkpoint with NaN weights?) and its "
                                 "inputs.")
            topology = {side: self._topology(g, side) for side, g in per_hand.items()}
        except Exception as e:  # noqa: BLE001 - the widget must stay usable; the message says what failed
            log.exception("generate_fn failed")
            self._say(f"Generate failed: {type(e).__name__}: {e}", "error")
            return None
        self._n_generated += 1
        self._drop_grasps()
        n_bad = int((~finite).sum())
        # the broken grasps (and their rows of every per-grasp field) are dropped: never drawn, never browsed
        self.grasps_by_hand = {}
        for side, g in per_hand.items():
            grasps = g.select(np.flatnonzero(finite))
            grasps.faces, grasps.finger_labels = topology[side]
            grasps.label = grasps.label or str(getattr(self.generate_fn, "label", "") or "")
            grasps.info.update(seed=s, n_nonfinite=n_bad)
            self.grasps_by_hand[side] = grasps
        self.grasps = self.grasps_by_hand["right"]
        verts = self._draw_hands()
        self.current = 0
        self._show_current(refresh=False)
        # zoom out enough to see most of the hands; the object (the camera's target) stays the focus
        hand_r = float(np.linalg.norm(verts.reshape(-1, 3) - self.scene.target, axis=1).max())
        if 0.8 * hand_r > self.scene.radius:
            self.scene.set_camera(radius=0.8 * hand_r)
        self.view.refresh()
        self._update_browser()
        label = self.grasps.label
        dist = self.click_distances(0)
        n_ok = len(self.grasps)
        failed = (f" {n_bad} of {n_bad + n_ok} grasps FAILED (non-finite vertices, not drawn)." if n_bad else "")
        what = "two-handed grasps" if self.two_handed else "grasps"
        self._say(f"{n_ok} {what} generated (seed {s})" + (f" [{label}]" if label else "")
                  + f".{failed} Grasp 1: clicked fingers are {np.mean(dist) * 1000:.1f} mm from their clicks on "
                  "average.", "error" if n_bad else ("warn" if label == PLACEHOLDER_LABEL else "ok"))
        return dict(self.grasps_by_hand) if self.two_handed else self.grasps

    def _topology(self, g: Grasps, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(faces (F, 3), finger_labels (V,)) a hand of ``side`` is drawn with: the Grasps' own, else (right) the
        widget's ``hand_faces`` / ``finger_labels``, else ``load_hand(side)``'s."""
        faces = g.faces if g.faces is not None else (self.hand_faces if side == "right" else None)
        labels = g.finger_labels if g.finger_labels is not None else (self.finger_labels if side == "right" else None)
        if faces is None or labels is None:
            from ..hand import load_hand

            h = load_hand(side) if side != "right" else load_hand()
            faces = h.faces if faces is None else faces
            labels = h.finger_labels if labels is None else labels
        return np.asarray(faces), np.asarray(labels)

    def click_distances(self, grasp: int | None = None) -> np.ndarray:
        """(K,) metres: for each click, the distance from the clicked point to the nearest vertex of the clicked
        finger's fingertip region (the Grasps' ``scm_labels == finger`` when it has them, else ``finger_labels ==
        finger``) of grasp ``grasp`` (default: the one shown); :func:`clickdiff_lite.metrics.click_deviation` / 1000."""
        from ..metrics import click_deviation

        if self.grasps is None:
            raise InputError("no grasps yet: call generate() first.")
        i = self.current if grasp is None else int(grasp)
        if not self.two_handed_grasps:
            g = self.shown_grasps
            lab = g.scm_labels if g.scm_labels is not None else g.finger_labels
            return click_deviation(g.vertices[i:i + 1], self.clicks, lab)[0] / 1000.0
        clicks = self.clicks  # two hands: each click against its own hand
        out = np.zeros(len(clicks))
        for side, g in self.shown_grasps_by_hand.items():
            ks = [k for k, c in enumerate(clicks) if c.hand == side]
            if ks:
                lab = g.scm_labels if g.scm_labels is not None else g.finger_labels
                out[ks] = click_deviation(g.vertices[i:i + 1], [clicks[k] for k in ks], lab)[0] / 1000.0
        return out

    @property
    def n_grasps(self) -> int:
        return 0 if self.grasps is None else len(self.grasps)

    def show_grasp(self, i: int) -> None:
        """Show grasp ``i`` (an int; wraps around). A non-integer ``i`` is an InputError naming it."""
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            msg = f"show_grasp(i): i must be an integer grasp index (0 = the first grasp), got {i!r}."
            self._say(msg, "warn")
            raise InputError(msg)
        if self.n_grasps == 0:
            self._say("No grasps to browse: press Generate first.", "info")
            return
        self.current = int(i) % self.n_grasps
        self._show_current()
        label = self._label()
        self._say(f"Grasp {self.current + 1} / {self.n_grasps}" + (f" [{label}]" if label else "")
                  + f": clicked fingers are {np.mean(self.click_distances()) * 1000:.1f} mm from their clicks "
                  "on average.", "info")

    def next_grasp(self) -> None:
        self.show_grasp(self.current + 1)

    def prev_grasp(self) -> None:
        self.show_grasp(self.current - 1)

    @property
    def shown_grasps(self) -> Grasps | None:
        """The grasps drawn: ``grasps`` (refined by default), or their raw diffusion samples
        (``grasps.unrefined()``) while the "raw sample" box is ticked."""
        if self.grasps is None:
            return None
        return self.grasps.unrefined() if self._raw.value else self.grasps

    @property
    def shown_grasps_by_hand(self) -> dict[str, Grasps]:
        """:attr:`grasps_by_hand` as drawn (each hand's raw samples while "raw sample" is ticked)."""
        return {side: (g.unrefined() if self._raw.value else g) for side, g in self.grasps_by_hand.items()}

    @property
    def two_handed_grasps(self) -> bool:
        """True when the grasps shown are two-handed (both hands drawn)."""
        return "left" in self.grasps_by_hand

    def _draw_hands(self) -> np.ndarray:
        """(Re)draw every hand of :attr:`shown_grasps` (and, two-handed, the left hands at ``hands_left/<i>``);
        returns their vertices (S, V, 3), or (2S, V, 3) right then left."""
        g = self.shown_grasps
        verts = g.vertices.detach().cpu().numpy().astype(np.float32)
        for i, v in enumerate(verts):
            self.scene.add_hand(f"hands/{i}", v, g.faces, finger_labels=g.finger_labels)
        if self.two_handed_grasps:
            gl = self.shown_grasps_by_hand["left"]
            left = gl.vertices.detach().cpu().numpy().astype(np.float32)
            for i, v in enumerate(left):
                self.scene.add_hand(f"hands_left/{i}", v, gl.faces, finger_labels=gl.finger_labels)
            verts = np.concatenate([verts, left])
        return verts

    def _redraw_hands(self) -> None:
        """The "raw sample" box changed: draw the other version of the same grasps."""
        if self.grasps is None:
            return
        self._draw_hands()
        self._show_current()
        kind = "raw diffusion samples" if self._raw.value else (
            "refined grasps" if self.grasps.refined else "grasps (not refined)")
        self._say(f"Showing the {kind}; grasp {self.current + 1}: clicked fingers are "
                  f"{np.mean(self.click_distances()) * 1000:.1f} mm from their clicks on average.", "info")

    def _show_current(self, refresh: bool = True) -> None:
        two = self.two_handed_grasps
        for i in range(self.n_grasps):
            self.scene.set_visible(f"hands/{i}", bool(self._all.value) or i == self.current)
            if two:
                self.scene.set_visible(f"hands_left/{i}", bool(self._all.value) or i == self.current)
        self._update_browser()
        if refresh:
            self.view.refresh()

    def _label(self) -> str:
        if self.grasps is None:
            return ""
        label = self.grasps.label or getattr(self.generate_fn, "label", "") or ""
        return "placeholder" if label == PLACEHOLDER_LABEL else str(label)

    def _drop_grasps(self) -> None:
        if self.grasps is not None:
            self.scene.delete("hands")
            if self.two_handed_grasps:
                self.scene.delete("hands_left")
        self.grasps = None
        self.grasps_by_hand = {}
        self.current = 0
        self._update_browser()

    def _update_browser(self) -> None:
        n = self.n_grasps
        label = self._label()
        tag = (f' <span style="color:#9a6700;font-size:11px">{html.escape(label)}</span>' if label else "")
        self._which.value = (f"<b>grasp {self.current + 1} / {n}</b>{tag}" if n else "<i>no grasps yet</i>")
        self._prev.disabled = self._next.disabled = n < 2

    # ------------------------------------------------------------------ files
    @property
    def file_path(self) -> str:
        """The path in the file box (Save / Load clicks; Save grasp writes the folder ``<stem>_grasp`` beside it)."""
        return self._path.value

    @file_path.setter
    def file_path(self, value) -> None:
        self._path.value = str(value)

    def save_clicks(self, path=None):
        """Write the clicks (and ``<stem>.scm.npz``, the SCM they make) to ``path`` (default: the file box), with
        the object's name or mesh file + SHA-256 (:func:`clickdiff_lite.io.save_clicks`). Returns the path, or
        None with a status message (no object, no clicks, a write error)."""
        from ..io import save_clicks

        path = self.file_path if path is None else str(path)
        if self.clicker is None or not self._raw_clicks():
            self._say("No clicks to save: click on the object first.", "warn")
            return None
        try:
            out = save_clicks(path, self.clicks, self.obj, scm=self.scm, obj_points=self.obj_points)
        except (ClickDiffError, OSError) as e:
            self._say(f"Save clicks failed: {e}", "error")
            return None
        self._say(f"Saved {len(self.clicks)} clicks to {out} (and the SCM to {out.stem}.scm.npz).", "ok")
        return out

    def load_clicks(self, path=None) -> bool:
        """Replace the clicks by those of a clicks file (default: the file box): each is applied to the shown
        object at its point (snapped, so a file made on another sampling of the same object works). Returns True
        when every click applied; the status line says how many did, and warns when the file was made on another
        object or another version of the mesh file."""
        from ..io import load_clicks

        path = self.file_path if path is None else str(path)
        if self.clicker is None:
            self._say("No object is shown yet: call widget.set_object(mesh) (or load_mesh(path)) before loading "
                      "clicks.", "warn")
            return False
        try:
            cf = load_clicks(path)
        except ClickDiffError as e:
            self._say(f"Load clicks failed: {e}", "error")
            return False
        self.clicker.clear()
        applied = refused = 0
        for c in cf.clicks:
            if c.hand not in self.hands:  # a left-hand click with a one-hand generate function
                refused += 1
                continue
            try:
                self.clicker.click(np.asarray(c.point, dtype=np.float64), c.finger, radius=c.radius)
                self._set_hand_of_last(c.hand)
                applied += 1
            except (ClickDiffError, ValueError) as e:
                log.info("click from %s not applied: %s", path, e)
        self._scm_changed()
        if refused:
            note = (f" {refused} left-hand clicks were not applied: " + self._one_hand_message().split(": ", 1)[1])
            self._say(f"Loaded {applied} of {len(cf.clicks)} clicks from {path}.{note} {self._scm_summary()}", "warn")
            return False
        name = str(getattr(self.obj, "metadata", {}).get("name", ""))
        same = cf.object_matches(self.obj)
        other = (same is False) or (same is None and cf.name != name)
        note = (f" They were made on {cf.object}, not on the object shown ({name or 'unnamed'})." if other else "")
        ok = applied == len(cf.clicks)
        self._say(f"Loaded {applied} of {len(cf.clicks)} clicks from {path}" + ("" if ok else " (the others are off "
                  "this object's surface)") + f".{note} {self._scm_summary()}", "ok" if ok and not other else "warn")
        return ok

    def save_grasp(self, folder=None, which: int | None = None):
        """Write the shown grasp (``which``: another index of :attr:`shown_grasps`) into ``folder`` (default
        ``<file box stem>_grasp``) with :meth:`Grasps.save <clickdiff_lite.grasps.Grasps.save>`: its MANO params
        (npz), hand mesh (.obj, .ply), the object mesh and ``grasps.json`` with its metrics
        (:func:`clickdiff_lite.demo.grasp_report`: click deviation, penetration against the object's SDF, contact)
        and the clicks; the clicks file (``clicks.json`` and its SCM npz) goes into the same folder. Returns
        ``{what: Path}``, or None with a status message."""
        from types import SimpleNamespace

        from ..demo import grasp_report
        from ..io import save_clicks

        if self.grasps is None:
            self._say("No grasp to save: press Generate first.", "warn")
            return None
        i = self.current if which is None else int(which) % self.n_grasps
        folder = Path(str(Path(self.file_path).with_suffix("")) + "_grasp") if folder is None else Path(folder)
        if self.two_handed_grasps:
            return self._save_two_handed(folder, i)
        try:
            g = self.shown_grasps.select([i])
            lab = g.scm_labels if g.scm_labels is not None else g.finger_labels
            report = grasp_report(g.vertices, g.joints, self.obj, self.clicks, SimpleNamespace(scm_labels=lab),
                                  sdf=self.sdf, volume=False)
            report.update(grasp_index=i, raw_sample=bool(self._raw.value), label=g.label)
            files = g.save(folder, mesh=self.obj, metrics=report, clicks=self.clicks)
            files["clicks"] = save_clicks(folder / "clicks.json", self.clicks, self.obj, scm=self.scm,
                                          obj_points=self.obj_points)
        except (ClickDiffError, OSError) as e:
            self._say(f"Save grasp failed: {e}", "error")
            return None
        self._say(f"Saved grasp {i + 1} to {folder}: grasps.npz, hand_0.obj / .ply, object.ply, grasps.json "
                  f"(click deviation {report['click_deviation_mm']:.1f} mm, deepest penetration "
                  f"{report['penetration_depth_mm']:.1f} mm), clicks.json.", "ok")
        return files

    def _save_two_handed(self, folder: Path, i: int):
        """save_grasp for a two-handed grasp: each hand into ``folder/<side>_hand`` (:meth:`Grasps.save`, its metrics
        measured against that hand's clicks; none for a hand without clicks), ``clicks.json`` in ``folder``."""
        from types import SimpleNamespace

        from ..demo import grasp_report
        from ..io import save_clicks

        clicks = self.clicks
        files, parts = {}, []
        try:
            for side, gg in self.shown_grasps_by_hand.items():
                g = gg.select([i])
                mine = [c for c in clicks if c.hand == side]
                report = None
                if mine:
                    lab = g.scm_labels if g.scm_labels is not None else g.finger_labels
                    report = grasp_report(g.vertices, g.joints, self.obj, mine, SimpleNamespace(scm_labels=lab),
                                          sdf=self.sdf, volume=False)
                    report.update(grasp_index=i, raw_sample=bool(self._raw.value), label=g.label, hand=side)
                    parts.append(f"{side}: click deviation {report['click_deviation_mm']:.1f} mm, deepest "
                                 f"penetration {report['penetration_depth_mm']:.1f} mm")
                for k, v in g.save(folder / f"{side}_hand", mesh=self.obj, metrics=report, clicks=mine or None).items():
                    files[f"{side}_{k}"] = v
            files["clicks"] = save_clicks(folder / "clicks.json", clicks, self.obj, scm=self.scm,
                                          obj_points=self.obj_points)
        except (ClickDiffError, OSError) as e:
            self._say(f"Save grasp failed: {e}", "error")
            return None
        self._say(f"Saved two-handed grasp {i + 1} to {folder}: right_hand/ and left_hand/ (grasps.npz, hand_0.obj / "
                  f".ply, grasps.json), clicks.json (" + "; ".join(parts) + ").", "ok")
        return files

    # ------------------------------------------------------------------ misc
    def to_html(self, path=None, **kw):
        """Static HTML of what the viewer shows now (see :meth:`Scene.to_html`)."""
        return self.scene.to_html(path, **kw)


def _per_hand(out, sides: tuple[str, ...]) -> dict[str, Grasps]:
    """A generate function's result as ``{side: Grasps}`` for ``sides``: one hand, a :class:`Grasps`; two hands,
    a mapping ``{"right": Grasps, "left": Grasps}`` or an object with ``.hand(side) -> Grasps`` (as
    ``BimanualGrasps``), the same number of grasps each. Anything else is an :class:`InputError` saying what to
    return."""
    if sides == ("right",):
        if not isinstance(out, Grasps):
            raise InputError(f"generate_fn returned {type(out).__name__}, not clickdiff_lite.grasps.Grasps: "
                             "return Grasps(vertices=(S, 778, 3), faces=..., finger_labels=..., label=...).")
        return {"right": out}
    if isinstance(out, Mapping):
        per = {side: out.get(side) for side in sides}
    elif callable(getattr(out, "hand", None)):
        per = {side: out.hand(side) for side in sides}
    else:
        per = {}
    if not per or not all(isinstance(g, Grasps) for g in per.values()):
        raise InputError(f"the two-handed generate_fn returned {type(out).__name__}; return {{'right': Grasps, "
                         "'left': Grasps}} (each vertices (S, 778, 3) with its hand's faces / finger_labels), or an "
                         "object with .hand(side) -> Grasps (BimanualGrasps).")
    lengths = {side: len(g) for side, g in per.items()}
    if len(set(lengths.values())) != 1:
        raise InputError(f"the two-handed generate_fn returned different numbers of grasps per hand {lengths}: "
                         "grasp i of each hand makes one two-handed grasp.")
    return per


def _ring(center, normal, radius: float, tube: float, n: int = 24, m: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """A torus around ``center`` (3,) m in the plane normal to ``normal`` (3,): ring ``radius`` and ``tube``
    radius in metres, ``n`` x ``m`` quads. Returns (vertices (n*m, 3) float32 m, faces (2*n*m, 3) int)."""
    c = np.asarray(center, dtype=np.float64).reshape(3)
    z = np.asarray(normal, dtype=np.float64).reshape(3)
    z = z / np.linalg.norm(z)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    u = np.linspace(0, 2 * np.pi, n, endpoint=False)[:, None]  # around the ring
    v = np.linspace(0, 2 * np.pi, m, endpoint=False)[None, :]  # around the tube
    radial = np.cos(u)[..., None] * x + np.sin(u)[..., None] * y  # (n, 1, 3)
    pts = c + (radius + tube * np.cos(v))[..., None] * radial + (tube * np.sin(v))[..., None] * z  # (n, m, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = i * m + j, ((i + 1) % n) * m + j
    cc, d = ((i + 1) % n) * m + (j + 1) % m, i * m + (j + 1) % m
    faces = np.concatenate([np.stack([a, b, cc], -1).reshape(-1, 3), np.stack([a, cc, d], -1).reshape(-1, 3)])
    return pts.reshape(-1, 3).astype(np.float32), faces.astype(np.int64)


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _common_prefix(a: list, b: list) -> int:
    """Length of the longest common prefix of two lists, items compared by identity."""
    if all(map(operator.is_, a, b)):  # the usual case (clicks only added): one pass in C, ~10x the loop's speed
        return min(len(a), len(b))
    n = 0
    for x, y in zip(a, b):
        if x is not y:
            break
        n += 1
    return n


def _finite_array(name: str, x, shape: tuple, dtype) -> np.ndarray:
    """``x`` as a numpy array of ``dtype`` with ``shape`` (None = any size, at least 1) and only finite values,
    else an :class:`InputError` naming ``name``, what was given and the fix."""
    try:
        a = np.asarray(_np(x), dtype=dtype)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be a numeric array of shape {_shape_text(shape)}, got {type(x).__name__} "
                         f"({e}).") from None
    ok = a.ndim == len(shape) and all(e is None or e == n for e, n in zip(shape, a.shape))
    if not ok or a.size == 0:
        raise InputError(f"{name} must have shape {_shape_text(shape)} with at least one row, got {a.shape}.")
    bad = ~np.isfinite(a)
    if bad.any():
        rows = np.flatnonzero(bad.reshape(len(a), -1).any(1))
        raise InputError(f"{name} has {len(rows)} rows with NaN or inf values (first: row {rows[0]} = "
                         f"{a[rows[0]].tolist()}): pass finite coordinates in metres (drop or repair those rows, "
                         f"e.g. {name}[np.isfinite({name}).all(1)]).")
    return a


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join("N" if e is None else str(e) for e in shape) + ")"


def _sample(mesh, n: int, seed: int):
    """Object points and normals (N, 3) float32 of ``mesh``: ``objects.sample_points`` (area-weighted, seeded)."""
    from ..objects import sample_points

    p, nrm = sample_points(mesh, n, seed=seed)
    return _np(p).astype(np.float32), _np(nrm).astype(np.float32)
