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


def check_regular_file(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` if it is missing or a regular file (a link to one included); a directory, pipe,
    socket or device is refused naming ``what`` it should have been: a pipe would block a read
    forever, a device never end it. (A missing file is left to the reader, which says so.)"""
    import stat

    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise InputError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise InputError(f"{what} {str(p)!r} is a directory; expected a file")
    if not stat.S_ISREG(mode):
        raise InputError(f"{what} {str(p)!r} is not a regular file (a pipe, socket or device); expected a file")
    return p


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


# --- pictures: written only over pictures ---------------------------------------------------------

#: The first bytes of every PNG file.
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def check_picture_file(out: str | os.PathLike[str], flag: str = "--out") -> Path:
    """``out`` as a picture this run may write: a ``.png`` name, and either a new file or a regular
    file that already is a PNG picture (by its first bytes). Never a part's JSON, a mesh, a
    dataset, a link, a device or a pipe: those are refused with what they are."""
    path = check_output_file(out, flag)
    if path.suffix.lower() != ".png":
        raise InputError(f"{flag} {str(path)!r} must be a .png file name (a picture is written there)")
    if path.is_symlink():
        raise InputError(f"{flag} {str(path)!r} is a symbolic link; refusing to replace it (give a new .png file name)")
    if path.exists():
        if not path.is_file():
            raise InputError(f"{flag} {str(path)!r} is not a regular file (a device, pipe or socket); refusing to write over it")
        try:
            with open(path, "rb") as fh:
                head = fh.read(len(PNG_MAGIC))
        except OSError as exc:
            raise InputError(f"{flag} {str(path)!r} cannot be read to check it is a picture: {exc.strerror or exc}") from None
        if head != PNG_MAGIC:
            raise InputError(
                f"{flag} {str(path)!r} exists and is not a PNG picture; refusing to overwrite it (give a new .png file name)"
            )
    return path


# --- output directories: recognised by a marker ---------------------------------------------------

#: The file asmgrasp writes into every directory it claims for a verb's output, naming the
#: directory's kind; a directory is written into only when it is new, empty, or of that kind.
MARKER = ".asmgrasp"

#: Per kind, the entries (glob patterns) a directory of that kind holds, and one of them it must
#: hold: how a directory written before markers existed is recognised (it holds nothing else).
KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "run": (("grasps", "insertions", "models", "eval", "report.md", "stage_times.json"), ("grasps", "models", "report.md")),
    "demo": (
        ("parts", "reproduce", "fixtures.png", "*_sheet.png", "trial_*.png", "insert_*.png"),
        ("parts", "reproduce", "fixtures.png"),
    ),
    "parts": (("*.json", "*.stl", "*.xml"), ("*.json",)),
    "fixtures": (("*.json", "*.stl", "*.xml"), ("*.json",)),
    "dataset": (("*",), ("zarr.json",)),
    "models": (("*",), ("checkpoint.json", "config.json", "best", "metrics.json")),
    "report": (("metrics.json", "trials.jsonl", "report.md", "*.png"), ("metrics.json", "trials.jsonl", "report.md")),
    "stats": (("*.png",), ("*.png",)),
    "onnx": (("*.onnx", "*.json"), ("*.onnx", "*.json")),
    "task": (("task.json", "*.json", "*.stl", "*.xml", "frames.png", "adapted"), ("task.json",)),
}

#: What each kind is called in a message.
_KIND_WORDS = {
    "run": "a reproduction run",
    "demo": "a demo run",
    "parts": "a parts directory",
    "fixtures": "a fixtures directory",
    "dataset": "a dataset",
    "models": "a model directory",
    "report": "an evaluation report",
    "stats": "a dataset's plots",
    "onnx": "an ONNX export",
    "task": "a task directory",
}


def _marker_kind(path: Path) -> str | None:
    """The kind the directory's marker names; None without a marker; ``"?"`` for a damaged one."""
    import json

    marker = path / MARKER
    if not marker.exists():
        return None
    try:
        kind = json.loads(marker.read_bytes()).get("kind")
    except (OSError, ValueError, AttributeError):
        return "?"
    return kind if isinstance(kind, str) and kind in KINDS else "?"


def _recognised(kind: str, path: Path, names: list[str]) -> bool:
    """Whether a directory without a marker holds only what ``kind`` writes (and one thing it must)."""
    from fnmatch import fnmatchcase

    allowed, required = KINDS[kind]
    if not all(any(fnmatchcase(n, pat) for pat in allowed) for n in names):
        return False
    if not any(any(fnmatchcase(n, pat) for pat in required) for n in names):
        return False
    if kind in ("parts", "fixtures"):  # every mesh and model has its part file beside it
        stems = {n[:-5] for n in names if n.endswith(".json")}
        return all(n.rsplit(".", 1)[0] in stems for n in names)
    return True


def mark_output_dir(path: Path, kind: str) -> None:
    """Write the marker of ``kind`` into ``path`` (a directory a verb has just written), unless there."""
    import json

    from asmgrasp import __version__

    if (path / MARKER).exists():
        return
    try:
        write_atomic(path / MARKER, (json.dumps({"kind": kind, "written_by": f"asmgrasp {__version__}"}) + "\n").encode())
    except OSError as exc:
        raise InputError(f"cannot write {str(path / MARKER)!r}: {exc.strerror or exc}") from None


def claim_output_dir(out: str | os.PathLike[str], kind: str, flag: str = "--out", create: bool = False) -> Path:
    """``out`` as the output directory of ``kind`` (:data:`KINDS`); with ``create``, created and
    marked now (without: only checked, so that a run that may still refuse its input creates
    nothing; the verb marks it once it has written it: :func:`mark_output_dir`).

    A new or empty directory is claimed; one that holds the marker of ``kind``, or (written before
    markers existed) only entries that ``kind`` writes, is written into again (a resume, a rerun);
    anything else (a directory of parts given as a run, a user's folder of meshes) is refused with
    what it holds, before any work, and nothing in it is touched."""
    if kind not in KINDS:
        raise ValueError(f"unknown output kind {kind!r}")
    path = check_output_dir(out, flag)
    if path.is_dir():
        try:
            names = sorted(e.name for e in path.iterdir() if not e.name.startswith((MARKER, ".asmgrasp-")))
        except OSError as exc:
            raise InputError(f"{flag} {str(path)!r} cannot be listed: {exc.strerror or exc}") from None
        found = _marker_kind(path)
        if found == "?":
            raise InputError(f"{flag} {str(path)!r}: its marker {MARKER} is damaged; give a new or empty directory")
        if found is not None and found != kind:
            raise InputError(
                f"{flag} {str(path)!r} is {_KIND_WORDS[found]}, not {_KIND_WORDS[kind]}; give a new or empty directory"
            )
        if found is None and names and not _recognised(kind, path, names):
            shown = ", ".join(repr(n) for n in names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
            raise InputError(
                f"{flag} {str(path)!r} is not empty and is not {_KIND_WORDS[kind]} (it holds {shown}); "
                "give a new or empty directory"
            )
    if not create:
        return path
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{flag} {str(path)!r} cannot be created: {exc.strerror or exc}") from None
    mark_output_dir(path, kind)
    return path
