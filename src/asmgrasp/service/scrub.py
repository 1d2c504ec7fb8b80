"""What the service's messages say of files: the upload as the client called it
(:func:`client_name`), and every other path on the server replaced (:func:`scrub`), so that no
message names a file on the server."""

from __future__ import annotations

import re


def client_name(filename: str | None) -> str:
    """The upload's name as the client sent it, for messages: its last path component, printable
    characters only, at most 100; "the mesh" where that leaves nothing."""
    base = re.split(r"[/\\]", filename or "")[-1]
    base = "".join(ch for ch in base if ch.isprintable()).strip()[:100]
    return base or "the mesh"


# an absolute path of two or more components (POSIX or Windows), not inside a word
_PATH = re.compile(r"(?<![\w.~-])(?:[A-Za-z]:)?(?:[/\\][^\s'\"/\\,;:()\[\]]+){2,}[/\\]?")


def scrub(message: str, replace: dict[str, str] | None = None) -> str:
    """``message`` without server paths: each key of ``replace`` (a path) becomes its value, then
    any other absolute path ``<path>``."""
    for path, name in sorted((replace or {}).items(), key=lambda kv: -len(kv[0])):
        if path:
            message = message.replace(path, name)
    return _PATH.sub("<path>", message)
