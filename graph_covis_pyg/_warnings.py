"""Silencing of known upstream warnings that users of the command lines cannot act on.

Only the entry points call :func:`quiet_upstream_warnings` (``graph-covis``,
``python -m graph_covis_pyg``, ``python -m benchmarks.*``, ``python -m datasets.synthetic``),
before anything imports ``torch_geometric``; importing the package changes no warning filter.
"""
from __future__ import annotations

import contextlib
import sys
import warnings
from collections.abc import Iterator

__all__ = ["UPSTREAM_WARNINGS", "quiet_upstream_warnings", "one_line_warnings"]

#: ``(message regex, category, module regex)`` of each silenced warning. ``torch_geometric``
#: scripts a few functions with ``torch.jit.script`` at import time, which torch >= 2.9 reports
#: as deprecated (attributed to ``torch.jit._script``, or to the caller in another torch release);
#: ``torch.load`` warns about a raw pickle's protocol before refusing it.
UPSTREAM_WARNINGS: tuple[tuple[str, type[Warning], str], ...] = (
    (r"`torch\.jit\.script` is (deprecated|not supported in Python)", FutureWarning, r"torch(_geometric)?(\.|$)"),
    # torch.load(weights_only=True) of a raw pickle (not torch's zip format) warns before failing;
    # the checkpoint loader then says in one line that the file is not a checkpoint of ours.
    (r"Detected pickle protocol \d+ in the checkpoint", UserWarning, r"torch(\.|$)"),
)


def quiet_upstream_warnings() -> None:
    """Ignore the warnings of :data:`UPSTREAM_WARNINGS` in this process (every other warning
    still shows). Idempotent."""
    for message, category, module in UPSTREAM_WARNINGS:
        warnings.filterwarnings("ignore", message=message, category=category, module=module)


@contextlib.contextmanager
def one_line_warnings(prog: str) -> Iterator[None]:
    """Within the block, every warning shown is one stderr line, ``PROG: warning: MESSAGE``
    (Python's default is two, with a file name and a source line users cannot act on)."""
    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        print(f"{prog}: warning: {text}", file=file if file is not None else sys.stderr)

    previous = warnings.showwarning
    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous
