"""The ARCTIC reader (clickdiff_lite.data.arctic) on fixtures written in ARCTIC's raw layout by this test: the
dict-of-dicts ``.mano.npy``, the (T, 7) ``.object.npy`` in millimetres, a two-part ``mesh.obj`` (mm) with its
``parts.json``. Expected values are computed here independently (scipy rotations, smplx with ARCTIC's own
``flat_hand_mean=False``), not with the reader's helpers."""
from __future__ import annotations

import contextlib
import io
import json
import os

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from clickdiff_lite.data import arctic
from clickdiff_lite.errors import DataError

T = 4


def _write_fixture(root, rng, name="box", seq="s01/box_grab_01"):
    raw = root / "raw_seqs" / seq
    raw.parent.mkdir(parents=True)
    hands = {side: dict(rot=rng.normal(0, 0.5, (T, 3)), pose=rng.normal(0, 0.2, (T, 45)),
                        trans=rng.normal(0, 0.1, (T, 3)), shape=rng.normal(0, 0.5, 10),
                        fitting_err=np.abs(rng.normal(0, 1e-3, T))) for side in ("right", "left")}
    np.save(raw.with_name(raw.name + ".mano.npy"), hands, allow_pickle=True)
    obj = np.zeros((T, 7))
    obj[:, 0] = np.linspace(0.0, 1.2, T)                  # articulation, rad
    obj[:, 1:4] = rng.normal(0, 0.7, (T, 3))              # rotation, axis-angle
    obj[:, 4:7] = rng.normal(0, 300.0, (T, 3))            # translation, mm
    np.save(raw.with_name(raw.name + ".object.npy"), obj)
    # a two-part template in mm: a base (label 1 -> parts_ids 2) and a lid (label 0 -> parts_ids 1, articulated)
    v = np.array([[0, 0, 0], [100, 0, 0], [0, 80, 0], [0, 0, 30], [100, 0, 30], [0, 80, 30]], dtype=float)
    parts = [1, 1, 1, 0, 0, 0]
    tpl = root / "meta" / "object_vtemplates" / name
    tpl.mkdir(parents=True)
    (tpl / "mesh.obj").write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "f 1 2 3\nf 4 5 6\n")
    (tpl / "parts.json").write_text(json.dumps(parts))
    return hands, obj, v, np.array(parts)


def test_units_and_articulation(tmp_path, hand):
    rng = np.random.default_rng(0)
    hands, obj, v_mm, parts = _write_fixture(tmp_path, rng)
    seq = arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean={"right": hand.hands_mean,
                                                                         "left": hand.hands_mean})
    assert seq.object_name == "box" and seq.n_frames == T
    assert np.allclose(seq.obj_trans, obj[:, 4:7] / 1000.0)     # the file holds millimetres
    assert np.allclose(seq.articulation, obj[:, 0]) and np.allclose(seq.obj_rot, obj[:, 1:4])
    v, faces, ids = arctic.object_template(tmp_path, "box")
    assert np.allclose(v, v_mm / 1000.0) and faces.shape == (2, 3) and list(ids) == list(parts + 1)
    posed = arctic.object_vertices(tmp_path, "box", seq.articulation, seq.obj_rot, seq.obj_trans)
    assert posed.shape == (T, 6, 3)
    for t in range(T):  # independently: the lid about -z by the angle, then R, then + t (metres)
        lid = Rotation.from_rotvec(np.array([0, 0, -1.0]) * obj[t, 0]).apply(v_mm[3:] / 1000.0)
        local = np.concatenate([v_mm[:3] / 1000.0, lid])
        want = Rotation.from_rotvec(obj[t, 1:4]).apply(local) + obj[t, 4:7] / 1000.0
        assert np.allclose(posed[t], want, atol=1e-9)
    # at angle 0 the lid sits where the template has it; the base never articulates
    base_only = arctic.object_vertices(tmp_path, "box", np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3)))
    assert np.allclose(base_only[0], v_mm / 1000.0)


def test_hands_mean_conversion_matches_arctics_own_mano(tmp_path, hand):
    """Our hand layer (flat_hand_mean=True) on the converted parameters gives the hand that smplx.MANO with
    ARCTIC's flat_hand_mean=False gives on ARCTIC's raw values."""
    smplx = pytest.importorskip("smplx")
    rng = np.random.default_rng(1)
    hands, _, _, _ = _write_fixture(tmp_path, rng)
    seq = arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean={"right": hand.hands_mean,
                                                                         "left": hand.hands_mean})
    assert np.abs(hand.hands_mean).max() > 0.01  # the conversion is not a no-op for this hand
    with contextlib.redirect_stdout(io.StringIO()):
        theirs = smplx.MANO(model_path=str(hand.model_path.parent), is_rhand=True, use_pca=False,
                            flat_hand_mean=False)
    r = hands["right"]
    f = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        want = theirs(global_orient=f(r["rot"]), hand_pose=f(r["pose"]), transl=f(r["trans"]),
                      betas=f(np.tile(r["shape"], (T, 1)))).vertices
        got = hand(f(seq.right)).vertices
    assert torch.allclose(got, want, atol=1e-5)
    assert np.allclose(seq.right[:, 3:48], r["pose"] + hand.hands_mean)


def test_bad_files_are_clear_errors_and_pickles_cannot_run_code(tmp_path, hand):
    hm = {"right": hand.hands_mean, "left": hand.hands_mean}
    with pytest.raises(DataError, match="raw_seqs"):
        arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean=hm)
    rng = np.random.default_rng(2)
    _write_fixture(tmp_path, rng)
    mano = tmp_path / "raw_seqs" / "s01" / "box_grab_01.mano.npy"
    sentinel = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {sentinel}",))

    arr = np.empty((), dtype=object)
    arr[()] = {"right": Evil()}
    np.save(mano, arr, allow_pickle=True)
    with pytest.raises(DataError, match="box_grab_01.mano.npy"):
        arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean=hm)
    assert not sentinel.exists()
    np.save(mano, {"right": {"rot": np.zeros((T, 3))}}, allow_pickle=True)
    with pytest.raises(DataError, match="left"):
        arctic.read_sequence(tmp_path, "s01/box_grab_01", hands_mean=hm)
    (tmp_path / "meta" / "object_vtemplates" / "box" / "parts.json").write_text(json.dumps([0, 1]))
    with pytest.raises(DataError, match="parts.json"):
        arctic.object_template(tmp_path, "box")
    with pytest.raises(DataError, match="object_vtemplates"):
        arctic.object_template(tmp_path, "laptop")
