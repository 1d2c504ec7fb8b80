"""Shared plumbing for every stage that writes: atomic writes, pictures, and output paths checked
before work starts.

Files are written whole or not at all (:func:`write_atomic`: a temporary file, then a rename), so
a reader never sees half a file. A run that can only fail at its end (a read-only file system, a path under a regular file, a
directory where a file should go) is refused at its start instead, with the path and what is
wrong, so that minutes of work are never thrown away at the last write.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from asmgrasp.errors import InputError


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


#: Mode of written files: what ``open`` would give under the process umask (mkstemp gives 0600).
FILE_MODE = _file_mode()


def write_atomic(path: Path, data: bytes) -> None:
    """Write bytes to ``path`` via a temporary file and a rename: readers never see half a file."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_figure(fig: Any, out: Path) -> Path:
    """Write a matplotlib figure as PNG atomically and close it; an unwritable path is an InputError."""
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    out = Path(out)
    try:
        write_atomic(out, buf.getvalue())
    except OSError as exc:
        raise InputError(f"cannot write picture {str(out)!r}: {exc.strerror or exc}") from None
    return out


def _nearest_existing(path: Path) -> Path:
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def _probe_writable(directory: Path, flag: str, path: Path) -> None:
    try:
        fd, probe = tempfile.mkstemp(prefix=".asmgrasp-probe-", dir=directory)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{flag} {str(path)!r}: {str(directory)!r} is not writable ({exc.strerror or exc})") from None


def check_output_dir(out: str | os.PathLike[str], flag: str = "--out") -> Path:
    """``out`` as a directory this run can create or write into: not a file, not under a file,
    on a writable file system. Creates nothing."""
    if not str(out).strip():
        raise InputError(f"{flag} must name a directory, got ''")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {str(path)!r} is a file; expected a directory")
    base = _nearest_existing(path.absolute())
    if not base.is_dir():
        raise InputError(f"{flag} {str(path)!r}: {str(base)!r} is a file, so nothing can be made under it")
    _probe_writable(base, flag, path)
    return path


def check_output_file(out: str | os.PathLike[str], flag: str = "--out") -> Path:
    """``out`` as a file this run can write: not a directory, its directory existing and writable."""
    if not str(out).strip():
        raise InputError(f"{flag} must name a file, got ''")
    path = Path(out)
    if path.is_dir():
        raise InputError(f"{flag} {str(path)!r} is a directory; expected a file name")
    parent = path.absolute().parent
    if not parent.exists():
        base = _nearest_existing(parent)
        if not base.is_dir():
            raise InputError(f"{flag} {str(path)!r}: {str(base)!r} is a file, so nothing can be made under it")
        raise InputError(f"{flag} {str(path)!r}: directory {str(path.parent)!r} does not exist")
    if not parent.is_dir():
        raise InputError(f"{flag} {str(path)!r}: {str(path.parent)!r} is a file, not a directory")
    _probe_writable(parent, flag, path)
    return path
