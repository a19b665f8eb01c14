"""Shared test fixtures. Tests that need ``../shared`` (the real GRAB subset) skip with a reason when it is absent.

- ``hand``: the right hand model (the stand-in unless ``CLICKDIFF_MANO_DIR`` is set), built once per session;
- ``toy``: ``toy(s, n, seed, n_objects)`` -> small grasp-like samples (:mod:`_toy_grasps`), cached per arguments;
- ``tiny_clickdiff``: an untrained ClickDiff (N = 64 points, T = 50 steps) whose contact normaliser is fitted on
  ``toy(6, 64, 1)``: a model for pipeline checks, not for numbers;
- ``grab_subset``: the path of ``../shared/data/grab_subset``.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

# Keep every test's stand-in hand and feature caches out of the user's home folder.
os.environ.setdefault("CLICKDIFF_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache" / "tests"))

#: Points and diffusion steps of ``tiny_clickdiff``.
TINY_N, TINY_T = 64, 50


@pytest.fixture(scope="session")
def hand():
    """The right hand (:func:`clickdiff_lite.hand.load_hand`), loaded once for the whole session."""
    from clickdiff_lite.hand import load_hand

    return load_hand()


@pytest.fixture(scope="session")
def toy(hand):
    """``toy(s=8, n=128, seed=0, n_objects=2)`` -> :class:`GraspSamples` of toy grasps, cached per arguments."""
    from _toy_grasps import toy_samples

    made = {}

    def make(s: int = 8, n: int = 128, seed: int = 0, n_objects: int = 2):
        key = (s, n, seed, n_objects)
        if key not in made:
            made[key] = toy_samples(hand, s=s, n=n, seed=seed, n_objects=n_objects)
        return made[key]

    return make


@pytest.fixture(scope="session")
def tiny_clickdiff(hand, toy):
    """An untrained ClickDiff (N = 64, T = 50), seeded, in eval mode."""
    import torch

    from clickdiff_lite.models.contact_module import ContactModule
    from clickdiff_lite.models.dual import ClickDiff
    from clickdiff_lite.models.semantic_module import SemanticModule

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        sem = SemanticModule(n_points=TINY_N, timesteps=TINY_T).eval()
        con = ContactModule(n_points=TINY_N, timesteps=TINY_T, hand=hand).fit_normalizer(toy(6, TINY_N, 1).mano).eval()
    return ClickDiff(sem, con)


@pytest.fixture(scope="session")
def grab_subset():
    """Path of ``../shared/data/grab_subset``; skips the test when the shared folder is absent."""
    from clickdiff_lite.paths import grab_subset_dir

    p = grab_subset_dir()
    if p is None:
        pytest.skip("../shared/data/grab_subset is absent (a fresh clone has no ../shared): real-GRAB check skipped")
    return p
