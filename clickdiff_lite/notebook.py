"""The preamble the training notebooks share (03, 04, 06): CPU threads, the size preset, the data source.

``PRESET, SIZE, SOURCE = notebook_setup({"quick": {...}, "paper": {...}})``: ``CLICKDIFF_PRESET=paper`` picks the
larger sizes (anything else the quick ones, the CI default); the data are the bundled synthetic grasps, or the GRAB
subset when those are absent (:func:`clickdiff_lite.evaluate.available_data`). It prints what it chose.
"""
from __future__ import annotations

import os

from .errors import DataError


def notebook_setup(sizes: dict[str, dict], threads: int = 2) -> tuple[str, dict, str]:
    """``(preset, sizes[preset], data source)`` for a notebook, with torch limited to ``threads`` CPU threads, or to
    ``$OMP_NUM_THREADS`` when that is set (a parallel test run, ``pytest -n``, sets it to 1 for every kernel: two
    threads per process on a busy 2-core machine spin-wait and run several times slower).

    sizes: ``{"quick": {...}, "paper": {...}}``, the notebook's own sizes per preset. Raises :class:`DataError`
    (with the command that makes data) when there are no training data at all.
    """
    import torch

    from .evaluate import available_data

    env = os.environ.get("OMP_NUM_THREADS", "")
    if env.strip().isdigit() and int(env) > 0:
        threads = int(env)
    torch.set_num_threads(min(threads, os.cpu_count() or 1))
    preset = "paper" if os.environ.get("CLICKDIFF_PRESET", "quick") == "paper" else "quick"
    size = sizes[preset]
    source = available_data()
    print("preset:", preset, size, "| data:", source)
    if source is None:
        raise DataError("no training data: restore data_samples/synthetic/grasps.npz (`clickdiff-lite make-data "
                        "--force` regenerates it), or point CLICKDIFF_GRAB_DIR at GRAB frames.")
    return preset, size, source
