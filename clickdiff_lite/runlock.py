"""One training run per output folder: ``<folder>/.lock`` while a run writes it (:class:`RunLock`).

:func:`clickdiff_lite.train.train` holds the lock of its ``out_dir`` on rank 0, so a second run into the same
folder is a clear error instead of two runs overwriting each other's ``last.pt``; a lock left by a killed run is
detected (its pid is gone, or now belongs to a later process) and taken over with one warning.
"""
from __future__ import annotations

import json
import logging
import os
import socket
import time
from pathlib import Path

from .errors import CheckpointError, InputError

log = logging.getLogger(__name__)


def _process_start_time(pid: int) -> str | None:
    """The start time of ``pid`` in clock ticks since boot (Linux ``/proc/<pid>/stat`` field 22), else None; tells a
    live lock owner from an unrelated process that got the same pid later."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
        return text[text.rindex(")") + 2:].split()[19]
    except (OSError, ValueError, IndexError):
        return None


class RunLock:
    """An exclusive lock on a run folder while one training run writes it: ``<folder>/.lock``.

    The lock file is created with ``O_CREAT | O_EXCL`` (atomic on local file systems) and holds JSON
    ``{"pid", "host", "start", "time"}`` of the owner. A second :meth:`acquire` while the owner runs is a
    :class:`CheckpointError` naming the folder, the owner's pid and host, and the fixes. A *stale* lock (owner pid
    no longer running on this host, or that pid now belongs to a process started later, or an unreadable lock file
    older than 10 s) is reported in one warning and taken over. A lock owned by another host cannot be checked
    and is never taken over. :meth:`release` removes the file only while this process still owns it.
    """

    NAME = ".lock"

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.path = self.folder / self.NAME
        self.held = False

    def _read(self) -> tuple[dict | None, str]:
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None, ""
        except OSError:
            return None, "?"
        try:
            owner = json.loads(text)
            return (owner if isinstance(owner, dict) and isinstance(owner.get("pid"), int) else None), text
        except ValueError:
            return None, text

    def _stale_reason(self, owner: dict | None) -> str | None:
        """Why the current lock is stale, or None when its owner may still be running."""
        from ._io import process_alive

        if owner is None:
            try:
                age = time.time() - self.path.stat().st_mtime
            except FileNotFoundError:
                return "it disappeared"
            return f"unreadable lock file, {age:.0f} s old" if age > 10 else None
        if owner.get("host") != socket.gethostname():
            return None
        pid = owner["pid"]
        if not process_alive(pid):
            return f"its owner pid {pid} is not running"
        started = owner.get("start")
        if started is not None and _process_start_time(pid) not in (None, started):
            return f"pid {pid} now belongs to another process"
        return None

    def acquire(self) -> "RunLock":
        """Take the lock (see the class docstring); returns ``self``. A folder that cannot be created or written
        is an :class:`InputError` naming it."""
        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(f"out_dir (--out) {self.folder} is a file, not a folder: choose a folder for the run.")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"out_dir (--out) {self.folder} cannot be created ({e.strerror}): choose a writable "
                             f"folder for the run.") from e
        me = {"pid": os.getpid(), "host": socket.gethostname(), "start": _process_start_time(os.getpid()),
              "time": time.time()}
        for attempt in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner, text = self._read()
                why = self._stale_reason(owner)
                if why is None or attempt == 2:
                    who = (f"pid {owner['pid']} on host {owner.get('host')!r}, since "
                           f"{time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(owner.get('time', 0)))}"
                           if owner else "an unknown process (the lock file is being written or unreadable)")
                    raise CheckpointError(
                        f"run folder {self.folder} is in use by another training run ({who}; lock file {self.path}). "
                        f"Wait for that run to finish, or train into another folder (--out DIR / "
                        f"TrainConfig.out_dir); if you are sure no run writes there, delete {self.path}.") from None
                if text == self._read()[1]:  # take over only the stale lock we inspected, not a fresh one
                    log.warning("taking over the stale lock %s of run folder %s (%s)", self.path, self.folder, why)
                    try:
                        os.unlink(self.path)
                    except FileNotFoundError:
                        pass
                continue
            except OSError as e:
                raise InputError(f"out_dir (--out) {self.folder} is not writable ({e.strerror}): choose a writable "
                                 f"folder for the run.") from e
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(me, f)
            self.held = True
            return self
        raise AssertionError("unreachable")  # pragma: no cover

    def release(self) -> None:
        if not self.held:
            return
        self.held = False
        owner, _ = self._read()
        if owner is not None and owner.get("pid") == os.getpid() and owner.get("host") == socket.gethostname():
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
