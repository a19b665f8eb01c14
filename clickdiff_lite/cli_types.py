"""``type=`` functions of the ``clickdiff-lite`` options: every value is checked when the command line is parsed.

Each raises ``argparse.ArgumentTypeError`` with a one-line message that names the value, what is expected and the
fix; argparse prints it as ``clickdiff-lite train: error: argument --lr: ...`` and exits with code 2 before anything
runs. These functions import nothing heavy (no torch), so ``clickdiff-lite --help`` stays fast.
"""
from __future__ import annotations

import argparse
import math
import os
import re
from pathlib import Path
from typing import Callable

from .constants import FINGERS, MAX_SAMPLES, MESH_SUFFIXES, finger_index
from .errors import InputError

#: Largest learning rate the CLI accepts (Adam diverges far below it; the paper's is 1e-5, the quick preset's 1e-3).
MAX_LR = 1.0
#: Object points: at least what ClickDiff.generate needs, at most what fits a CPU run.
MIN_POINTS, MAX_POINTS = 8, 100_000
#: Mesh file suffixes ``--object`` takes as a path (anything else is a library name, checked when loaded).

_Error = argparse.ArgumentTypeError


def _int(text, what: str) -> int:
    s = str(text).strip()
    if not re.fullmatch(r"[+-]?\d+", s):
        raise _Error(f"{text!r} is not an integer; {what}.")
    return int(s)


def int_in(lo: int, hi: int | None = None, what: str = "") -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` (``hi`` None: no upper bound)."""
    rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
    desc = f"expected an integer {rng}" + (f" ({what})" if what else "")

    def parse(text: str) -> int:
        v = _int(text, desc)
        if v < lo or (hi is not None and v > hi):
            raise _Error(f"{v} is out of range; {desc}.")
        return v

    parse.__name__ = "integer"
    return parse


#: A count: 1, 2, ...
positive_int = int_in(1, None, "a count, at least 1")
#: 0, 1, ...
nonnegative_int = int_in(0, None)
#: Seeds of numpy's and torch's generators: 0 .. 2**63 - 1.
seed = int_in(0, 2 ** 63 - 1, "a seed")
#: Grasps per generate call (ClickDiff.generate's hard cap).
n_samples = int_in(1, MAX_SAMPLES, f"grasps to generate; at most {MAX_SAMPLES} (MAX_SAMPLES) per run")
#: Object points per sample.
n_points = int_in(MIN_POINTS, MAX_POINTS, "object points")
#: torch CPU threads.
threads = int_in(1, 1024, "torch CPU threads")


def float_in(lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False, what: str = "",
             hint: str = "") -> Callable[[str], float]:
    """A finite float in ``[lo, hi]`` (``lo_open`` / ``hi_open``: the bound itself excluded)."""
    rng = ("(" if lo_open else "[") + f"{lo:g}, {hi:g}" + (")" if hi_open else "]")
    desc = f"expected a finite number in {rng}" + (f" ({what})" if what else "")

    def parse(text: str) -> float:
        try:
            v = float(str(text).strip())
        except ValueError:
            raise _Error(f"{text!r} is not a number; {desc}.") from None
        if not math.isfinite(v):
            raise _Error(f"{text!r} is not finite; {desc}.")
        if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
            raise _Error(f"{v:g} is out of range; {desc}." + (f" {hint}" if hint else ""))
        return v

    parse.__name__ = "number"
    return parse


#: Learning rate: (0, MAX_LR].
lr = float_in(0.0, MAX_LR, lo_open=True, what="learning rate",
              hint=f"Above {MAX_LR:g} training diverges; the presets use 1e-3 (quick) and 1e-5 (paper).")
#: EMA decay: [0, 1).
ema_decay = float_in(0.0, 1.0, hi_open=True, what="EMA decay, e.g. 0.999")
#: A loss weight (paper Eqs. 11-12): [0, 1000], 0 switches the term off.
loss_weight = float_in(0.0, 1000.0, what="loss weight; 0 switches the term off")


def _first_file_above(p: Path) -> Path | None:
    """The path itself or the nearest ancestor that exists and is not a folder (then nothing can be created there)."""
    for q in (p, *p.parents):
        if q.exists():
            return None if q.is_dir() else q
    return None


def out_dir(text: str) -> str:
    """An output folder: an existing folder, or a path that can be created (not a file, no file above it)."""
    if not str(text).strip():
        raise _Error("the output folder is empty; give a folder path, e.g. runs/my_run.")
    p = Path(text).expanduser()
    bad = _first_file_above(p)
    if bad == p:
        raise _Error(f"{text!r} is a file; give a folder path (a new or existing folder), e.g. {p.with_suffix('')}_out.")
    if bad is not None:
        raise _Error(f"{text!r} cannot be created: {bad} is a file, not a folder; choose a folder path outside it.")
    return text


def out_file(text: str) -> str:
    """An output file: not an existing folder, and no file among the folders above it."""
    if not str(text).strip():
        raise _Error("the output file path is empty; give a file path, e.g. runs/model.pt.")
    p = Path(text).expanduser()
    if p.is_dir():
        raise _Error(f"{text!r} is a folder; give a file path inside it, e.g. {p / 'model.pt'}.")
    bad = _first_file_above(p.parent)
    if bad is not None:
        raise _Error(f"{text!r} cannot be created: {bad} is a file, not a folder; choose a path in a folder.")
    return text


def existing_dir(text: str) -> str:
    """An existing folder."""
    p = Path(text).expanduser()
    if not p.exists():
        raise _Error(f"{text!r} does not exist; give an existing folder.")
    if not p.is_dir():
        raise _Error(f"{text!r} is a file; give the folder that holds the data.")
    return text


def checkpoint(text: str) -> str:
    """A checkpoint folder, or a name under data_samples/checkpoints/ (a bare name is checked when loaded)."""
    p = Path(text).expanduser()
    if p.exists() and not p.is_dir():
        raise _Error(f"{text!r} is a file; give the checkpoint folder (it holds semantic_scm.pt and contact.pt) or a "
                     "name under data_samples/checkpoints/ such as 'synthetic'.")
    if not p.exists() and ("/" in str(text) or os.sep in str(text)):
        raise _Error(f"{text!r} does not exist; give an existing checkpoint folder (it holds semantic_scm.pt and "
                     "contact.pt) or a name under data_samples/checkpoints/ such as 'synthetic'.")
    if not str(text).strip():
        raise _Error("the checkpoint is empty; give a folder or a name such as 'synthetic'.")
    return text


def object_arg(text: str) -> str:
    """A library object name (checked when loaded: the error lists the names) or an existing mesh file."""
    s = str(text).strip()
    if not s:
        raise _Error("the object is empty; give a library name (e.g. mug) or a mesh file (.ply/.obj/.stl/...).")
    looks_like_path = "/" in s or os.sep in s or s.lower().endswith(MESH_SUFFIXES)
    p = Path(s).expanduser()
    if looks_like_path and not p.is_file():
        why = "is a folder" if p.is_dir() else "does not exist"
        raise _Error(f"{text!r} {why}; give a mesh file (.ply/.obj/.stl/.off/.glb/.gltf) or a library name (e.g. mug).")
    return text


def device(text: str) -> str:
    """auto | cpu | cuda | cuda:N | mps."""
    s = str(text).strip()
    if not re.fullmatch(r"auto|cpu|mps|cuda(:\d+)?", s):
        raise _Error(f"{text!r} is not a device; expected auto, cpu, cuda, cuda:N (e.g. cuda:1) or mps.")
    return s


def click(text: str):
    """``INDEX:FINGER[:RADIUS]`` or ``X,Y,Z:FINGER[:RADIUS]`` -> ``(index or [x, y, z], finger, [radius])``.

    INDEX: an object point index (>= 0); X,Y,Z: a surface point in metres; FINGER: 0-4 or thumb..pinky;
    RADIUS: metres, in (0, 0.03] (a finger pad is about 0.01).
    """
    form = "expected INDEX:FINGER[:RADIUS] or X,Y,Z:FINGER[:RADIUS], e.g. 120:thumb or 0.04,0,0.01:index:0.012"
    parts = str(text).split(":")
    if len(parts) not in (2, 3):
        raise _Error(f"{text!r} has {len(parts)} ':'-separated parts; {form}.")
    where_s, finger_s = parts[0].strip(), parts[1].strip()
    if "," in where_s:
        coords = where_s.split(",")
        if len(coords) != 3:
            raise _Error(f"{text!r}: the point {where_s!r} has {len(coords)} coordinates, not 3; {form}.")
        where = []
        for c in coords:
            try:
                v = float(c)
            except ValueError:
                raise _Error(f"{text!r}: the coordinate {c!r} is not a number (metres); {form}.") from None
            if not math.isfinite(v):
                raise _Error(f"{text!r}: the coordinate {c!r} is not finite (metres); {form}.")
            where.append(v)
    else:
        if not re.fullmatch(r"\d+", where_s):
            raise _Error(f"{text!r}: the point index {where_s!r} is not a non-negative integer; {form}.")
        where = int(where_s)
    try:
        f = finger_index(finger_s)  # the library's one finger parser (0-4 or a name, any case)
    except InputError:
        if re.fullmatch(r"\d+", finger_s):
            raise _Error(f"{text!r}: the finger {finger_s!r} is not 0-4; use 0-4 or one of "
                         f"{', '.join(FINGERS)}.") from None
        raise _Error(f"{text!r}: the finger {finger_s!r} is not 0-4 or one of {', '.join(FINGERS)}.") from None
    finger = f if re.fullmatch(r"\d+", finger_s) else FINGERS[f]  # as given: an id stays an id, a name a name
    if len(parts) == 2:
        return (where, finger)
    r_s = parts[2].strip()
    try:
        r = float(r_s)
    except ValueError:
        raise _Error(f"{text!r}: the radius {r_s!r} is not a number (metres, e.g. 0.01); {form}.") from None
    if not (math.isfinite(r) and 0 < r <= 0.03):
        raise _Error(f"{text!r}: the radius {r_s!r} is not in (0, 0.03] metres (a finger pad is about 0.01).")
    return (where, finger, r)
