"""Where data lives: the bundled ``data_samples/``, the optional ``../shared`` folder, and the
licensed datasets the user points to with environment variables.

=========================  ==========================================================
``CLICKDIFF_MANO_DIR``     folder with ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` (real MANO)
``CLICKDIFF_GRAB_DIR``     GRAB in GrabNet format (train/val/test npz) or raw GRAB
``CLICKDIFF_ARCTIC_DIR``   ARCTIC's ``arctic_data/data`` folder
``CLICKDIFF_SHARED_DIR``   the project's shared folder (default: ``../shared`` beside the repo)
``CLICKDIFF_DATA_SAMPLES`` the bundled data folder (default: ``data_samples/`` in the repo)
``CLICKDIFF_CACHE_DIR``    cache for the stand-in hand and computed features
=========================  ==========================================================
"""
from __future__ import annotations

import os
from pathlib import Path

#: The repository root (this file is ``<repo>/clickdiff_lite/paths.py``; installs are editable).
REPO_ROOT = Path(__file__).resolve().parents[1]


def _env_path(name: str) -> Path | None:
    value = os.environ.get(name)
    return Path(value).expanduser() if value else None


def data_samples_dir() -> Path:
    """The bundled data folder (``$CLICKDIFF_DATA_SAMPLES`` or ``<repo>/data_samples``)."""
    return _env_path("CLICKDIFF_DATA_SAMPLES") or REPO_ROOT / "data_samples"


def shared_dir() -> Path | None:
    """The project's shared folder if present (``$CLICKDIFF_SHARED_DIR`` or ``<repo>/../shared``), else None.

    A user's fresh clone has none: everything that needs it must skip or fall back cleanly.
    """
    p = _env_path("CLICKDIFF_SHARED_DIR") or REPO_ROOT.parent / "shared"
    return p if p.is_dir() else None


def grab_subset_dir() -> Path | None:
    """The real GRAB subset in GrabNet format (``<shared>/data/grab_subset``), or None when absent."""
    s = shared_dir()
    p = s / "data" / "grab_subset" if s else None
    return p if p is not None and p.is_dir() else None


def grab_dir() -> Path | None:
    """``$CLICKDIFF_GRAB_DIR`` if set, else the shared GRAB subset if present, else None."""
    return _env_path("CLICKDIFF_GRAB_DIR") or grab_subset_dir()


def mano_dir() -> Path | None:
    """``$CLICKDIFF_MANO_DIR`` if set, else None (then the stand-in hand is used)."""
    return _env_path("CLICKDIFF_MANO_DIR")


def arctic_dir() -> Path | None:
    """``$CLICKDIFF_ARCTIC_DIR`` if set, else None."""
    return _env_path("CLICKDIFF_ARCTIC_DIR")
