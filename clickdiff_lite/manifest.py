"""Checkpoint manifests and file-integrity checks (issue 10, row 6).

A checkpoint folder may hold ``MANIFEST.json`` beside its ``.pt`` files::

    {"format": "clickdiff_lite.manifest/1",
     "files": {"contact.pt": {"sha256": "<64 hex digits>", "size": 928732}, ...}}

:func:`clickdiff_lite.train.load_checkpoint` checks a file against the manifest of its folder when that manifest
lists it (:func:`verify_manifest`): a different SHA-256 or size is a :class:`~clickdiff_lite.errors.CheckpointError`
naming the file, both digests and the fix. :func:`clickdiff_lite.pipeline.export_checkpoint` records every file it
writes (:func:`update_manifest`); ``python -m clickdiff_lite.manifest DIR [FILE.pt ...]`` (re)records the ``.pt``
files of a folder by hand, e.g. after replacing a bundled checkpoint on purpose.

Files without a manifest entry (training runs' ``last.pt``, checkpoints from elsewhere) still get the zip
container's own CRC-32 of every record checked (:func:`check_zip_crc`): ``torch.save`` stores one per record, but
``torch.load`` does not verify them, so damaged tensor bytes would otherwise load silently.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import Iterable, Iterator

from .errors import CheckpointError

MANIFEST_NAME = "MANIFEST.json"
MANIFEST_FORMAT = "clickdiff_lite.manifest/1"


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """The SHA-256 of the file's bytes, as 64 lowercase hex digits (read in ``chunk``-byte pieces)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


def file_entry(path: str | os.PathLike) -> dict:
    """``{"sha256": hex digest, "size": bytes}`` of one file."""
    p = Path(path)
    return {"sha256": sha256_file(p), "size": p.stat().st_size}


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The ``files`` mapping (name -> entry) of ``folder/MANIFEST.json``; None when the folder has none.

    A manifest that is not valid JSON in this layout is a :class:`CheckpointError` naming it."""
    path = Path(folder) / MANIFEST_NAME
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        files = data["files"]
        if data.get("format") != MANIFEST_FORMAT or not isinstance(files, dict):
            raise ValueError(f"expected format {MANIFEST_FORMAT!r} with a 'files' mapping")
        for name, entry in files.items():
            if not (isinstance(entry, dict) and isinstance(entry.get("sha256"), str) and isinstance(entry.get("size"), int)):
                raise ValueError(f"entry {name!r} needs 'sha256' (str) and 'size' (int)")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"checkpoint manifest {path} is unreadable ({type(e).__name__}: {e}): restore it "
                              f"(e.g. `git checkout -- {path}` for a bundled folder) or rewrite it from the files "
                              f"you trust with `python -m clickdiff_lite.manifest {path.parent}`.") from e
    return files


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive ``flock`` on the folder itself, so two exports into one folder (tools/train_bundled.sh runs two
    at a time) do not lose each other's manifest entries. No lock file is left behind; without ``fcntl``
    (Windows) or on file systems that refuse directory locks this is a no-op."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:
            pass
        yield
    finally:
        os.close(fd)  # closing releases the lock


def update_manifest(folder: str | os.PathLike, paths: Iterable[str | os.PathLike] | None = None) -> Path:
    """Record the SHA-256 and size of ``paths`` (default: every ``*.pt`` in ``folder``) in ``folder/MANIFEST.json``,
    keeping the other entries and dropping entries of files that no longer exist. Written atomically
    (:func:`clickdiff_lite._io.atomic_write_text`) under a folder lock. Returns the manifest path."""
    from ._io import atomic_write_text

    folder = Path(folder)
    names = sorted(p.name for p in folder.glob("*.pt")) if paths is None else [Path(p).name for p in paths]
    for n in names:
        if not (folder / n).is_file():
            raise CheckpointError(f"cannot record {folder / n} in {folder / MANIFEST_NAME}: the file does not exist.")
    with _folder_lock(folder):
        try:
            files = dict(read_manifest(folder) or {})
        except CheckpointError:
            if paths is not None:
                raise
            files = {}  # rewriting every file's entry from scratch: the old manifest is not needed
        files.update({n: file_entry(folder / n) for n in names})
        files = {n: e for n, e in sorted(files.items()) if (folder / n).is_file()}
        text = json.dumps({"format": MANIFEST_FORMAT, "files": files}, indent=2) + "\n"
        return atomic_write_text(folder / MANIFEST_NAME, text)


def verify_manifest(path: str | os.PathLike) -> bool:
    """Check ``path`` against the manifest of its folder. Returns True when it is listed and matches, False when
    the folder has no manifest or the manifest does not list the file; raises :class:`CheckpointError` (naming the
    file, both digests and the fix) when it is listed and differs."""
    path = Path(path)
    files = read_manifest(path.parent)
    if not files or path.name not in files:
        return False
    want = files[path.name]
    got_size = path.stat().st_size
    got = sha256_file(path)
    if got != want["sha256"] or got_size != want["size"]:
        raise CheckpointError(
            f"checkpoint {path} does not match its manifest {path.parent / MANIFEST_NAME}: SHA-256 {got} "
            f"({got_size} bytes), the manifest records {want['sha256']} ({want['size']} bytes). The file is damaged "
            f"or was replaced: restore it (e.g. `git checkout -- {path}` for a bundled checkpoint) or re-export it "
            f"(clickdiff_lite.pipeline.export_checkpoint / `clickdiff-lite train ... --export {path}`, which "
            f"updates the manifest); if you replaced it on purpose, record it with "
            f"`python -m clickdiff_lite.manifest {path.parent} {path.name}`.")
    return True


def check_zip_crc(path: str | os.PathLike) -> None:
    """Verify the CRC-32 of every record of a ``torch.save`` zip archive; a mismatch or a broken archive is a
    :class:`CheckpointError` naming the file and the record. Files that are not zip archives (the legacy
    ``torch.save`` format) and records stored without a CRC (``torch.serialization.set_crc32_options(False)``
    writes 0) are not checked."""
    path = Path(path)
    if not zipfile.is_zipfile(path):
        return
    record = "?"
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                record = info.filename
                if info.CRC == 0 and info.file_size:
                    continue
                with zf.open(info) as f:
                    while f.read(1 << 20):
                        pass
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as e:
        raise CheckpointError(f"checkpoint {path} is damaged: record {record!r} fails its zip CRC-32 check "
                              f"({type(e).__name__}: {e}). Restore the file or re-export it from its training run "
                              f"(clickdiff_lite.pipeline.export_checkpoint).") from e


def _main(argv=None) -> int:
    """``python -m clickdiff_lite.manifest DIR [FILE.pt ...]``: record the files (default all ``*.pt``) of DIR."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m clickdiff_lite.manifest", description=_main.__doc__)
    ap.add_argument("folder")
    ap.add_argument("files", nargs="*", help="names of .pt files in FOLDER (default: all)")
    args = ap.parse_args(argv)
    folder = Path(args.folder)
    if not folder.is_dir():
        ap.error(f"{folder} is not a folder")
    out = update_manifest(folder, [folder / f for f in args.files] or None)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(_main())
