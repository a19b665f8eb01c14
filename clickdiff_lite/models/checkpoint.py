"""Checkpoint helpers of the two modules: what they store beside their weights, and loading them back.

A module checkpoint is a :func:`clickdiff_lite.train.save_checkpoint` file (a training run's ``last.pt``) or its
inference copy (:func:`clickdiff_lite.pipeline.export_checkpoint`: the EMA weights only). Its ``extra`` holds what
rebuilds the module: ``kind`` ("semantic" | "contact"), ``config`` (the module config's ``to_dict()``),
``net_config`` (the denoiser's sizes, for reading) and module-specific entries (the contact module's ``hand``).
Every read goes through :func:`clickdiff_lite.train.load_checkpoint` (manifest / CRC checks, ``weights_only``).

- :func:`checkpoint_extra`: that ``extra`` dict for a module.
- :func:`load_module_state`: a checkpoint dict of the wanted ``kind`` (from a path or a loaded dict).
- :func:`module_weights`: its EMA weights (when present and wanted) or its raw weights.
- :func:`module_from_state`: a module of a given class rebuilt from such a checkpoint (what the modules'
  ``from_checkpoint`` run).
- :func:`bundled_checkpoint_dir`: the folder of the bundled checkpoints (``data_samples/checkpoints/<name>``).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..errors import CheckpointError, InputError

__all__ = ["checkpoint_extra", "load_module_state", "module_weights", "module_from_state",
           "bundled_checkpoint_dir"]


def bundled_checkpoint_dir(name: str = "synthetic") -> Path:
    """``data_samples/checkpoints/<name>`` (``paths.data_samples_dir()``)."""
    from ..paths import data_samples_dir

    return data_samples_dir() / "checkpoints" / name


def checkpoint_extra(module, **more) -> dict[str, Any]:
    """What :func:`clickdiff_lite.train.save_checkpoint` stores beside ``module``'s weights to rebuild it:
    ``kind``, ``config`` and ``net_config`` (``module.kind``, ``module.config``, ``module.net_config``), plus
    ``more`` (e.g. the contact module's ``hand``)."""
    return {"kind": module.kind, "config": module.config.to_dict(), "net_config": module.net_config.to_dict(), **more}


def load_module_state(path_or_state, kind: str, map_location="cpu") -> tuple[dict, str]:
    """A checkpoint dict (from a path or already loaded) whose ``extra["kind"]`` is ``kind``, and a name for errors."""
    from ..train import load_checkpoint

    if isinstance(path_or_state, (str, os.PathLike)):
        where = str(path_or_state)
        state = load_checkpoint(path_or_state, map_location=map_location)
    elif isinstance(path_or_state, dict):
        where, state = "<state dict>", path_or_state
    else:
        raise InputError(f"expected a checkpoint path or a loaded checkpoint dict, got {type(path_or_state).__name__}.")
    got = (state.get("extra") or {}).get("kind")
    if got != kind:
        raise CheckpointError(f"checkpoint {where} holds a {got or 'non-module'!r} checkpoint, not a {kind!r} module: "
                              f"pass the {kind} module's .pt file (e.g. data_samples/checkpoints/synthetic/).")
    return state, where


def module_weights(state: dict, ema: bool = True) -> dict:
    """The state dict to load: the EMA weights when the checkpoint has them and ``ema``, else the raw ones."""
    return state["ema"] if ema and state.get("ema") is not None else state["model"]


def module_from_state(cls, path_or_state, *, ema: bool = True, map_location="cpu", **init_kwargs):
    """``(module, state, where)``: a ``cls`` (a module class with ``kind`` and ``config_class``) rebuilt from a
    checkpoint of its kind (config from ``extra["config"]``, then its weights), on ``map_location``, in eval mode.
    ``init_kwargs`` go to ``cls`` (e.g. ``hand``). A config or weights that do not fit are a
    :class:`CheckpointError` naming the checkpoint."""
    state, where = load_module_state(path_or_state, cls.kind, map_location)
    try:
        module = cls(cls.config_class.from_dict(state["extra"]["config"]), **init_kwargs)
        module.load_state_dict(module_weights(state, ema))
    except (KeyError, RuntimeError, InputError) as e:
        raise CheckpointError(f"checkpoint {where} does not match a {cls.__name__} ({type(e).__name__}: {e}).") from e
    return module.to(map_location).eval(), state, where

