"""Atomic file writes and the user cache folder.

Nothing here downloads anything. A write goes to a temporary file in the target's folder and is then
renamed over the target, so a crash never leaves a half-written checkpoint, dataset or hand model.
"""
from __future__ import annotations

import io
import logging
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """The user cache folder: ``$CLICKDIFF_CACHE_DIR``, else ``$XDG_CACHE_HOME/clickdiff_lite``,
    else ``~/.cache/clickdiff_lite``. Created if missing.

    Raises :class:`~clickdiff_lite.errors.CacheError` (naming the folder, the variable and the fix) when the path is
    a file, cannot be created, or is not writable: the stand-in hand, SDF grids and feature caches are written there.
    """
    from .errors import CacheError

    env = os.environ.get("CLICKDIFF_CACHE_DIR")
    if env:
        root = Path(env).expanduser()
        where = f"CLICKDIFF_CACHE_DIR={env}"
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = Path(base) / "clickdiff_lite"
        where = f"the default cache folder {root}"
    fix = "set CLICKDIFF_CACHE_DIR to a writable folder (e.g. export CLICKDIFF_CACHE_DIR=/tmp/clickdiff_cache)"
    if root.exists() and not root.is_dir():
        raise CacheError(f"{where} is a file, not a folder: {fix}.")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CacheError(f"{where} cannot be created ({e.strerror}): {fix}.") from e
    key = str(root.resolve())
    if key not in _WRITABLE:
        try:  # a real write: permission bits alone say nothing for root or on a read-only file system
            fd, probe = tempfile.mkstemp(prefix=".write-probe.", dir=root)
            os.close(fd)
            os.unlink(probe)
        except OSError as e:
            raise CacheError(f"{where} is not writable ({e.strerror}): {fix}, or make {root} writable.") from e
        _WRITABLE.add(key)
    return root


_WRITABLE: set[str] = set()  # cache folders this process has written to (checked once per folder)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (``os.kill(pid, 0)``; a process of another user counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:  # pragma: no cover - e.g. Windows without the process
        return False
    return True


#: Temporary files of :func:`atomic_write`: ``.<name>.<writer pid>.<8 random chars>.tmp``; before issue 10 the pid
#: was missing (``.<name>.<8 random chars>.tmp``).
_TMP_NAME = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[a-z0-9_]{8}\.tmp$")
_OLD_TMP_NAME = re.compile(r"^\.(?P<name>.+)\.[a-z0-9_]{8}\.tmp$")
#: A temporary file without a pid in its name is a leftover once nothing has written to it for this long (s).
STALE_TMP_SECONDS = 60.0


def remove_stale_temp_files(folder: str | os.PathLike) -> list[Path]:
    """Remove the leftovers of killed :func:`atomic_write` calls in ``folder``; returns the removed paths.

    Only files of the writer's own naming pattern are touched: ``.<name>.<pid>.<random>.tmp`` whose writer pid no
    longer runs on this machine, and pid-less ``.<name>.<random>.tmp`` (the naming before issue 10) not modified for
    :data:`STALE_TMP_SECONDS`. A temporary file of a live writer (this process's other threads included) stays.
    Assumes the folder is not written from another machine at the same time. Errors (e.g. a read-only folder)
    are ignored: cleaning is best effort and never makes a write fail.
    """
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        name = e.name
        if not (name.startswith(".") and name.endswith(".tmp")):
            continue
        m = _TMP_NAME.match(name)
        try:
            if m is not None:
                stale = not process_alive(int(m.group("pid")))
            elif _OLD_TMP_NAME.match(name):
                stale = now - e.stat(follow_symlinks=False).st_mtime > STALE_TMP_SECONDS
            else:
                continue
            if stale and e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                removed.append(Path(e.path))
        except OSError:
            continue
    if removed:
        log.info("removed %d leftover temporary file(s) of killed writes in %s: %s", len(removed), folder,
                 ", ".join(p.name for p in removed))
    return removed


def atomic_write(path: str | os.PathLike, write: Callable[[io.BufferedWriter], Any]) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, fsync it, then rename it onto ``path``.

    The temporary file is ``.<name>.<pid>.<random>.tmp``; leftovers of writers that were killed mid-write are
    removed first (:func:`remove_stale_temp_files`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(path.parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a written file gets the usual permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_save_npz(path: str | os.PathLike, compressed: bool = True, **arrays) -> Path:
    """``numpy.savez[_compressed]`` to ``path`` atomically (``path`` keeps its name, no '.npz' is added)."""
    import numpy as np

    save = np.savez_compressed if compressed else np.savez
    return atomic_write(path, lambda f: save(f, **arrays))


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj, path)`` atomically."""
    import torch

    return atomic_write(path, lambda f: torch.save(obj, f))
