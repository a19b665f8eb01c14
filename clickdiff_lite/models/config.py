"""The config mixin every model config dataclass uses (the denoisers' sizes and the two modules' configs).

A config is a frozen dataclass stored in checkpoints as a plain dict (``to_dict``) and rebuilt from it
(``from_dict``). A field that was renamed keeps loading from checkpoints written before the rename: the class lists
``old name -> new name`` in :attr:`DictConfig.RENAMED`, and ``from_dict`` reads the old key as the new field.
"""
from __future__ import annotations

import dataclasses
import warnings
from typing import Any, ClassVar

from ..errors import InputError

__all__ = ["DictConfig", "DiffusionModuleConfig", "renamed_overrides", "resolve_config"]


class DictConfig:
    """Mixin for config dataclasses: ``to_dict()`` / ``from_dict()`` (for checkpoints: tuples -> lists; unknown
    fields are an error that lists the valid ones; the old names in :attr:`RENAMED` are read as the new ones)."""

    #: Field renames, ``{old name: new name}``: ``from_dict`` maps old keys (configs stored in older checkpoints).
    RENAMED: ClassVar[dict[str, str]] = {}

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def upgrade_dict(cls, d: dict[str, Any]) -> dict[str, Any]:
        """``d`` with the old field names of :attr:`RENAMED` replaced by the new ones (both given: an error)."""
        out = dict(d)
        for old, new in cls.RENAMED.items():
            if old in out:
                if new in out:
                    raise InputError(f"{cls.__name__}: give {new!r} (the current name) or {old!r} (its old name), "
                                     f"not both.")
                out[new] = out.pop(old)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]):
        d = cls.upgrade_dict(d)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(fields))
        if unknown:
            raise InputError(f"unknown {cls.__name__} field(s) {unknown}; valid fields: {sorted(fields)}.")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**values)


@dataclasses.dataclass(frozen=True)
class DiffusionModuleConfig(DictConfig):
    """What the Semantic and the Contact Conditional Module share (paper Sec. 4.2, trained as in Sec. 5.1).

    width: the denoiser preset, "quick" (CPU minutes) | "paper" (GPU). n_points: the N the module is trained at.
    timesteps / schedule: the diffusion (paper T = 1000; both modules need the same T for the dual loop, Eq. 4).
    lambda_alpha / lambda_beta: the weights of L_R and of the module's second term (paper 2 and 0.5; 0 turns a
    term off).
    """

    width: str = "quick"
    n_points: int = 512
    timesteps: int = 1000
    schedule: str = "cosine"
    lambda_alpha: float = 2.0
    lambda_beta: float = 0.5


def renamed_overrides(config_cls: type, overrides: dict[str, Any], where: str) -> dict[str, Any]:
    """Keyword overrides of ``config_cls`` fields with old names (``config_cls.RENAMED``) mapped to the new ones,
    with a ``DeprecationWarning`` naming both (``where``: the call that got them, for the message)."""
    old = [k for k in overrides if k in getattr(config_cls, "RENAMED", {})]
    for k in old:
        warnings.warn(f"{where}({k}=...) is deprecated: use {config_cls.RENAMED[k]}=...", DeprecationWarning,
                      stacklevel=3)
    return config_cls.upgrade_dict(overrides) if old else overrides


def resolve_config(config_cls: type, config=None, overrides: dict[str, Any] | None = None, where: str = ""):
    """The config a model is built from: ``config`` (default ``config_cls()``) with keyword ``overrides`` applied
    (old field names of ``config_cls.RENAMED`` accepted with a ``DeprecationWarning``)."""
    config = config if config is not None else config_cls()
    if overrides:
        config = dataclasses.replace(config, **renamed_overrides(config_cls, overrides, where or config_cls.__name__))
    return config

