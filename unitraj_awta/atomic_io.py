"""Writes that never leave a half-written file under the final name.

Every result file here (metrics, evaluations, caches' manifests, study tables, checksums, plots) is
written the same way: to a temporary name in the same folder (``<name>.tmp-<host>-<pid>``, so two
machines writing into one shared folder never collide), flushed to disk, then renamed over the final
name. A killed or failed write (disk full) leaves the old file, or none, and no temporary behind.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np


def tmp_suffix() -> str:
    """`.tmp-<host>-<pid>`: unique across the machines writing into one shared output."""
    host = "".join(c for c in socket.gethostname().split(".")[0] if c.isalnum() or c == "-") or "host"
    return f".tmp-{host}-{os.getpid()}"


@contextmanager
def replacing(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside `path` for writing; on a clean exit, flush it to disk and rename it
    to `path`; on an error, delete it and re-raise. A name, not a suffix, is passed to writers such as
    ``np.savez`` (which would append ``.npz``) or ``savefig`` (which picks a format from the suffix):
    they get the open file."""
    path = Path(path)
    tmp = path.with_name(path.name + tmp_suffix())
    try:
        with open(tmp, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with replacing(path, "w") as f:
        f.write(text)


def write_json_atomic(path: str | os.PathLike, obj: Any, *, indent: int = 2, sort_keys: bool = False) -> None:
    """`obj` as JSON plus a final newline. `sort_keys=False` keeps the order of `obj`, which a table
    built from the file may rely on."""
    write_text_atomic(path, json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")


def write_npz_atomic(path: str | os.PathLike, *, compressed: bool = False, **arrays: Any) -> None:
    """`arrays` as an npz at exactly `path` (no ``.npz`` appended), zip-deflated if `compressed`.
    Arrays must not be object arrays: an npz read with ``allow_pickle=False`` could not load them."""
    save = np.savez_compressed if compressed else np.savez
    with replacing(path) as f:
        save(f, **arrays)
