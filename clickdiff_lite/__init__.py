"""clickdiff_lite: a Jupyter-first workbook reproducing ClickDiff (ACM MM 2024).

Click points on an object, say which finger touches each one: that Semantic Contact Map (SCM) drives the
Semantic Conditional Module (SCM + object points -> contact map) and the Contact Conditional Module
(contact map + object points -> MANO hand parameters), trained with the Tactile-Guided Constraint (TGC).
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import CacheError, ClickDiffError, InputError, ModelFileError, DataError, CheckpointError  # noqa: F401


def __getattr__(name):  # ClickDiff pulls in torch and the models: import it on first use
    if name == "ClickDiff":
        from .models.dual import ClickDiff

        return ClickDiff
    raise AttributeError(f"module 'clickdiff_lite' has no attribute {name!r}")
