"""Shared test fixtures. Tests that need ``../shared`` (the real GRAB subset) skip with a reason when it is absent."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

# Keep every test's stand-in hand and feature caches out of the user's home folder.
os.environ.setdefault("CLICKDIFF_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "tests"))


@pytest.fixture(scope="session")
def grab_subset():
    """Path of ``../shared/data/grab_subset``; skips the test when the shared folder is absent."""
    from clickdiff_lite.paths import grab_subset_dir

    p = grab_subset_dir()
    if p is None:
        pytest.skip("../shared/data/grab_subset is absent (a fresh clone has no ../shared): real-GRAB check skipped")
    return p
