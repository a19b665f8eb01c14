"""Collect the jupytext percent notebooks under notebooks/ for nbval.

With ``--nbval`` or ``--nbval-lax`` every ``notebooks/NN_*.py`` file is read through jupytext and run cell by
cell in the current environment, with ``notebooks/`` as the kernel's working directory. Failures are reported as
``notebooks/NAME.py::Cell N``. Relies on nbval 0.11's ``IPyNbFile`` (pinned in pyproject.toml).
Without those flags the notebooks are plain files and nothing here runs.
"""
from __future__ import annotations

import re

import pytest

_NOTEBOOK = re.compile(r"^\d\d_.*\.py$")


def pytest_collect_file(file_path, parent):
    opt = parent.config.option
    if not (getattr(opt, "nbval", False) or getattr(opt, "nbval_lax", False)):
        return None
    if file_path.parent.name != "notebooks" or not _NOTEBOOK.match(file_path.name):
        return None
    return JupytextNotebook.from_parent(parent, path=file_path)


try:  # nbval and jupytext are test extras; without them the notebooks are simply not collected.
    import jupytext
    import nbformat
    from nbval.plugin import IPyNbFile
except ImportError:  # pragma: no cover
    JupytextNotebook = None  # type: ignore[assignment]

    def pytest_collect_file(file_path, parent):  # noqa: F811
        return None

else:

    class JupytextNotebook(IPyNbFile):
        """nbval's notebook file, read from a jupytext percent ``.py`` file instead of ``.ipynb``."""

        def collect(self):
            real_read = nbformat.read

            def read(fp, as_version=4, **kwargs):
                return jupytext.read(str(fp), as_version=as_version)

            nbformat.read = read
            try:
                yield from super().collect()
            finally:
                nbformat.read = real_read
