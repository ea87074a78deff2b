"""Crash-safe publishing of a results folder: a run writes everything into a staging folder beside
its output folder, and the staging folder then replaces the output as one unit.

A reader of the output folder finds one run's files, never a mix of two runs or a partial file;
a run killed while publishing leaves nothing that the next run does not clean up
(:func:`clean_stale_publish`). Built on :mod:`graph_covis_pyg.io` (:func:`~graph_covis_pyg.io.sync_tree`,
:func:`~graph_covis_pyg.io.replace_dir`, :func:`~graph_covis_pyg.io.cleanup_partials`).

    staging = new_staging(out)
    try:
        ...  # write the run's files under staging
        publish(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
from pathlib import Path

from . import io as _io  # looked up at call time, so that a test can stand in for one step

__all__ = ["new_staging", "publish", "clean_stale_publish", "staging_owner"]

#: Staging folders are ``.<out name>.partial-<pid>-<random>`` beside the output (one file system);
#: ``.old`` marks the previous output during the two renames of :func:`publish`.
_STAGING = re.compile(r"^\.(?P<name>.+)\.partial-(?P<pid>\d+)-[^.]+(?P<old>\.old)?$")
#: Age (s) after which a ``.partial-*`` folder inside the output (an older layout) is stale.
STALE_INSIDE_S = 3600


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's live process
        return True
    return True


def staging_owner(name: str, out_name: str) -> tuple[int, bool] | None:
    """``(pid, is_old)`` of a staging folder called ``name`` of the output ``out_name``, else ``None``."""
    m = _STAGING.match(name)
    if m is None or m["name"] != out_name:
        return None
    return int(m["pid"]), m["old"] is not None


def new_staging(out: Path) -> Path:
    """A fresh, empty staging folder beside ``out`` (created with its parent), for :func:`publish`."""
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-{os.getpid()}-"))


def publish(staging: Path, out: Path) -> Path:
    """Make ``staging`` the folder ``out``, as one unit.

    Its files are flushed to disk, then it replaces ``out`` by renames
    (:func:`graph_covis_pyg.io.replace_dir`), so that a reader of ``out`` finds one run's files,
    never a mix of two or a partial file. A kill between the two renames leaves the previous
    results beside ``out``, which the next run puts back (:func:`clean_stale_publish`).
    """
    _io.sync_tree(staging)
    return _io.replace_dir(staging, out)


def clean_stale_publish(out: Path, subfolders: tuple[str, ...] = ("figures",)) -> list[Path]:
    """Remove what killed runs left while publishing into ``out``, and restore ``out`` if a run
    died between the two renames of :func:`publish`; returns the paths removed or restored.

    Staging folders of runs whose process is gone are deleted (a live run's are kept), as are
    ``.partial-*`` folders inside ``out`` (an older layout) that are over an hour old and
    temporary files of killed :func:`graph_covis_pyg.io.atomic_open` writers in ``out`` and its
    ``subfolders``. When ``out`` is missing and a dead run's ``.old`` folder (the previous
    results, complete) is there, it is put back as ``out``.
    """
    done: list[Path] = []
    parent = out.parent
    stale = []
    if parent.is_dir():
        for p in parent.iterdir():
            owner = staging_owner(p.name, out.name)
            if owner is not None and not _pid_alive(owner[0]):
                stale.append((owner[1], p))
    olds = sorted(p for is_old, p in stale if is_old)
    if olds and not out.exists():
        os.rename(olds[-1], out)  # the complete previous results
        done.append(out)
    for _, p in stale:
        if p.exists() and p != out:
            shutil.rmtree(p, ignore_errors=True)
            done.append(p)
    if out.is_dir():
        now = time.time()
        for p in out.glob(".partial-*"):
            if now - p.stat().st_mtime >= STALE_INSIDE_S:
                shutil.rmtree(p, ignore_errors=True)
                done.append(p)
        for folder in (out, *(out / s for s in subfolders)):
            done += _io.cleanup_partials(folder)
    return done
