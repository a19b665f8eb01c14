"""Error types of clickdiff_lite.

Every error the library raises on bad input is a :class:`ClickDiffError`. Messages name the offending
input and value, what was expected, and how to fix it, e.g.::

    InputError: obj_points must have shape (B, N, 3), got (2048, 3). Add a batch dimension: obj_points[None].
"""
from __future__ import annotations


class ClickDiffError(Exception):
    """Base class of every error raised on purpose by clickdiff_lite."""


class InputError(ClickDiffError, ValueError):
    """An argument has the wrong shape, dtype, range or value."""


class ModelFileError(ClickDiffError, FileNotFoundError):
    """A hand-model folder (MANO) is missing, incomplete, or laid out differently than expected."""


class DataError(ClickDiffError, FileNotFoundError):
    """A dataset folder (GRAB, ARCTIC, data_samples) is missing or not in the expected layout."""


class CheckpointError(ClickDiffError):
    """A checkpoint file is missing, corrupt, or does not match the model it is loaded into."""


class CacheError(ClickDiffError, OSError):
    """The cache folder (``CLICKDIFF_CACHE_DIR``) cannot be used: not a folder, or not writable."""


def check_shape(name: str, x, expected: tuple, hint: str = "") -> None:
    """Raise :class:`InputError` unless ``x.shape`` matches ``expected``.

    ``expected`` holds ints or ``None`` (any size), e.g. ``(None, None, 3)`` for ``(B, N, 3)``.
    """
    shape = tuple(getattr(x, "shape", ()))
    ok = len(shape) == len(expected) and all(e is None or e == s for e, s in zip(expected, shape))
    if not ok:
        want = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise InputError(f"{name} must have shape {want}, got {shape}." + (f" {hint}" if hint else ""))
