"""Atomic file writes: the one mechanism every writer of the package uses.

A file is written to a temporary file in the destination's folder, flushed and fsynced, then
moved over the destination with :func:`os.replace` (atomic on POSIX and Windows within one file
system), and the folder is fsynced so that the rename itself survives a power loss. A crash or
kill at any point leaves either the old complete file or the new complete file, never a partial
one; the temporary file is removed on any error. Temporary names start with ``.<name>.`` and end
with ``.tmp`` (:data:`TMP_SUFFIX`), so a reader that globs for the real names never sees them; a
writer killed with ``SIGKILL`` cannot remove its temporary file, which
:func:`cleanup_partials` does later.

Whole folders (a dataset's tour, a benchmark's results) are built in a staging folder, made
durable with :func:`sync_tree` and moved into place with :func:`replace_dir`.

Functions:
    atomic_open: context manager, the open temporary file that replaces the destination on exit.
    atomic_write_bytes, atomic_write_text, atomic_write_json: one-call writers.
    default_file_mode: the permission bits ``open(path, "w")`` would give (``0o666`` minus umask).
    cleanup_partials: remove temporary files left by killed writers.
    fsync_dir, sync_tree, replace_dir: durable folders.
    check_output_path: before any work, refuse an output path that is one of the command's
        inputs or cannot be written.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from .errors import UsageError

__all__ = ["check_output_path", "same_file", "json_safe", "file_sha256", "TMP_SUFFIX", "atomic_open", "atomic_write_bytes", "atomic_write_text", "atomic_write_json",
           "default_file_mode", "cleanup_partials", "fsync_dir", "sync_tree", "replace_dir", "user_cache_dir"]

TMP_SUFFIX = ".tmp"


def default_file_mode() -> int:
    """``0o666`` minus the process umask: the permission bits of a file made by ``open(path, "w")``."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def fsync_dir(path: str | os.PathLike) -> None:
    """Flush a folder's entries (a rename or a new file in it) to disk; a no-op where folders
    cannot be opened (Windows)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some file systems refuse to fsync a folder
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "wb", *, file_mode: int | None = None, fsync: bool = True
) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on a clean exit it replaces ``path`` atomically.

    Args:
        path: the destination file (its folder is created when missing).
        mode: ``"wb"`` or ``"w"`` (text, UTF-8).
        file_mode: permission bits of the new file (default: :func:`default_file_mode`, as
            ``open`` would give; ``mkstemp`` alone would make it private).
        fsync: flush the file and its folder to disk before and after the rename (default:
            ``True``). ``False`` still never shows a partial file to a reader, but after a
            power loss the new file may be empty: for caches that rebuild a damaged entry.

    Yields:
        The open temporary file. On an exception it is deleted and ``path`` is untouched.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open: mode must be 'wb' or 'w', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TMP_SUFFIX)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, default_file_mode() if file_mode is None else file_mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if fsync:
        fsync_dir(path.parent)


def atomic_write_bytes(path: str | os.PathLike, data: bytes | Callable[[IO[bytes]], None], **kw: Any) -> None:
    """Write ``data`` (bytes, or a function that writes to the open binary file) atomically.
    Keyword arguments go to :func:`atomic_open`."""
    with atomic_open(path, "wb", **kw) as f:
        data(f) if callable(data) else f.write(data)


def atomic_write_text(path: str | os.PathLike, text: str, **kw: Any) -> None:
    """Write ``text`` (UTF-8) atomically. Keyword arguments go to :func:`atomic_open`."""
    with atomic_open(path, "w", **kw) as f:
        f.write(text)


def atomic_write_json(path: str | os.PathLike, value: Any, *, indent: int | None = 1, **kw: Any) -> None:
    """Write ``value`` as JSON (plus a final newline) atomically. Keyword arguments go to
    :func:`atomic_open`.

    Raises:
        ValueError: ``value`` holds a NaN or infinite float, which standard JSON cannot hold
            (nothing is written).
    """
    atomic_write_text(path, json.dumps(value, indent=indent, allow_nan=False) + "\n", **kw)


def cleanup_partials(folder: str | os.PathLike, name: str | None = None, *, min_age_s: float = 3600.0) -> list[Path]:
    """Remove the temporary files that killed writers of :func:`atomic_open` left in ``folder``.

    Args:
        folder: the destination folder (missing: nothing to do).
        name: only the temporary files of this destination file name (default: all).
        min_age_s: only files last modified at least this many seconds ago, so that a writer
            still at work keeps its file (default: one hour).

    Returns:
        The files removed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    now, removed = time.time(), []
    for p in folder.glob(f".{name or '*'}.*{TMP_SUFFIX}"):
        try:
            if p.is_file() and now - p.stat().st_mtime >= min_age_s:
                p.unlink()
                removed.append(p)
        except FileNotFoundError:  # another process cleaned it first
            pass
    return removed


def sync_tree(folder: str | os.PathLike) -> None:
    """fsync every file and folder under ``folder`` (itself included), so that renaming it into
    place (:func:`replace_dir`) cannot publish files whose data is still only in memory."""
    folder = Path(folder)
    for dirpath, _, filenames in os.walk(folder):
        for fn in filenames:
            fd = os.open(os.path.join(dirpath, fn), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(dirpath)


def replace_dir(src: str | os.PathLike, dst: str | os.PathLike) -> Path:
    """Move the finished folder ``src`` to ``dst`` (same file system), replacing a folder at ``dst``.

    An existing ``dst`` is first renamed to ``<src>.old`` beside ``src``, so that ``dst`` is
    missing only between two renames (never half deleted); it is deleted once ``src`` is in
    place, and put back if that move fails. Call :func:`sync_tree` on ``src`` first for
    durability.

    Returns:
        ``dst`` as a :class:`~pathlib.Path`.
    """
    src, dst = Path(src), Path(dst)
    old = src.with_name(f"{src.name}.old")
    if dst.exists():
        if old.exists():
            shutil.rmtree(old)
        os.rename(dst, old)
        try:
            os.replace(src, dst)
        except BaseException:
            os.rename(old, dst)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(src, dst)
    fsync_dir(dst.parent)
    return dst


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def user_cache_dir(name: str) -> Path:
    """``$XDG_CACHE_HOME/graph-covis/NAME`` (default ``~/.cache/graph-covis/NAME``): where the
    package keeps what it can compute again (features, Manhattan yaws)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "graph-covis" / name


def json_safe(value: Any) -> Any:
    """``value`` (nested dicts, lists, tuples, numbers) with every NaN or infinite float replaced
    by ``None``, so that it writes as standard JSON (``null``: not measured) with
    ``allow_nan=False``. For records of measurements; a prediction that is not finite is refused
    instead."""
    if isinstance(value, float):
        return value if value == value and value not in (float("inf"), float("-inf")) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether ``a`` and ``b`` name one existing file or folder: the same path, a symlink to it
    or a hard link (same device and inode, :func:`os.path.samefile`); ``False`` when either is missing."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):  # missing, unreadable, or a name with a NUL byte
        return False


def _inside(child: Path, folder: Path) -> bool:
    """Whether the existing or future path ``child`` lies in ``folder`` or is it (symlinks resolved)."""
    try:
        child, folder = child.resolve(), folder.resolve()
    except (OSError, RuntimeError, ValueError):
        return False
    return child == folder or folder in child.parents


def check_output_path(
    path: str | os.PathLike,
    *,
    inputs: Sequence[str | os.PathLike | None] = (),
    what: str = "--out",
    folder: bool = False,
    writes: Sequence[str] | None = (),
    make_parents: bool = True,
) -> Path:
    """Check an output path before any work is done; returns it as a :class:`~pathlib.Path`.

    Refuses an output that is one of the command's ``inputs`` (the same path, a symlink to it or a
    hard link to it, which writing would replace) and one that cannot be written: the nearest
    existing folder is probed by creating and removing a temporary file named as
    :func:`atomic_open` names its own, since permission bits alone do not tell (``/proc``,
    read-only mounts, the superuser).

    Args:
        path: the output file, or with ``folder`` the output folder.
        inputs: files and folders the command reads (``None`` entries are skipped).
        what: how the message names the output (e.g. ``"--json"``).
        folder: ``path`` is a folder the command writes files into.
        writes: with ``folder``, the names of the files written in it (an input among them is
            refused); ``None``: the whole folder is replaced, so any input in it is refused.
            An input that is the folder itself is always refused.
        make_parents: the command creates missing parent folders (default); ``False`` refuses
            a missing parent folder.

    Raises:
        UsageError: one line ``WHAT PATH: <reason>``.
    """
    out = Path(path)
    where = f"{what} {os.fspath(path)}"
    text = os.fspath(path)
    if "\0" in text or not text:
        raise UsageError(f"{where}: not a valid path")
    if not folder:
        if out.is_dir():
            raise UsageError(f"{where}: is a folder; give a file name")
        if text.endswith(("/", os.sep)):
            raise UsageError(f"{where}: names a folder; give a file name")
    elif out.exists() and not out.is_dir():
        raise UsageError(f"{where}: exists and is not a folder")
    for given in inputs:
        if given is None or not os.fspath(given):
            continue
        src = Path(given)
        if not folder:
            clash = same_file(out, src)
        elif same_file(out, src):
            clash = True
        elif writes is None:
            clash = _inside(src, out)
        else:
            clash = any(same_file(out / name, src) or (not (out / name).exists() and _inside(src, out / name))
                        for name in writes)
        if clash:
            raise UsageError(f"{where}: is the input {os.fspath(given)}" if not folder or same_file(out, src)
                             else f"{where}: would replace the input {os.fspath(given)}; give another folder")
    target = out if folder else out.parent
    if not target.is_dir():
        nearest = next(a for a in (target, *target.parents) if a.exists() or a == Path(a.anchor))
        if not nearest.is_dir():
            raise UsageError(f"{where}: {nearest} is not a folder")
        if not make_parents:
            raise UsageError(f"{where}: folder {target} does not exist")
        target = nearest
    try:
        fd, probe = tempfile.mkstemp(dir=target, prefix=f".{out.name or 'out'}.", suffix=TMP_SUFFIX)
    except OSError as exc:
        raise UsageError(f"{where}: cannot write there ({exc.strerror or type(exc).__name__})") from exc
    os.close(fd)
    os.unlink(probe)
    return out
