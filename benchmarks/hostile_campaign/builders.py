"""The named functions the case files refer to, and the value language they are written in.

A case file is JSON; where JSON cannot say a value, a tagged object says it:

* ``{"$bytes": "..."}``: bytes, one character a byte (``\\u00ff`` is the byte 0xff);
* ``{"$float": "nan"}`` (``inf``, ``-inf``): a float JSON has no token for;
* ``{"$rep": [value, n]}``: ``value * n``; ``{"$cat": [a, b, ...]}``: strings, bytes or lists joined;
* ``{"$build": NAME, key: value, ...}``: what the builder ``NAME`` makes of the keyword arguments
  (a mesh's bytes, a multipart body, a damaged cell file: :data:`BUILDERS`);
* ``{"$random_bytes": n}``: ``n`` bytes of the campaign's random stream (``--seed``), drawn in the
  order the cases stand in the files;
* ``{"$port": i}``: the i-th of 40 ports drawn once from the campaign's random stream;
* ``{"$on_request": NAME, key: value, ...}``: bytes the builder ``NAME`` makes when the request is
  sent, given the placeholder filler (a body whose length depends on the mesh ids).

A case's ``setup`` is a list of steps ``[STEP, arg, ...]`` (:data:`STEPS`), two of which name an
edit of their own (``edit_json``: :data:`JSON_EDITS`, ``edit_text``: :data:`TEXT_EDITS`).
"""

from __future__ import annotations

import functools
import random
from collections.abc import Callable, Iterator
from typing import Any

BUILDERS: dict[str, Callable[..., Any]] = {}
ON_REQUEST: dict[str, Callable[..., bytes]] = {}
STEPS: dict[str, Callable[..., None]] = {}
JSON_EDITS: dict[str, Callable[..., Any]] = {}
TEXT_EDITS: dict[str, Callable[..., str | bytes]] = {}
TAGS = ("$bytes", "$float", "$rep", "$cat", "$build", "$random_bytes", "$port", "$on_request")
PORTS = 40  # ports drawn at once for the serve cases


def _register(table: dict[str, Any], name: str) -> Callable[[Any], Any]:
    def add(fn: Any) -> Any:
        if name in table:
            raise ValueError(f"{name!r} is registered twice")
        table[name] = fn
        return fn

    return add


def builder(name: str) -> Callable[[Any], Any]:
    """Register a builder of a value (``{"$build": name, ...}``)."""
    return _register(BUILDERS, name)


def on_request(name: str) -> Callable[[Any], Any]:
    """Register a builder of a raw request made when it is sent (``{"$on_request": name, ...}``)."""
    return _register(ON_REQUEST, name)


def step(name: str) -> Callable[[Any], Any]:
    """Register a setup step (``[name, arg, ...]`` in a case's ``setup``)."""
    return _register(STEPS, name)


def json_edit(name: str) -> Callable[[Any], Any]:
    """Register an edit of a JSON file (``["edit_json", path, name, arg, ...]``)."""
    return _register(JSON_EDITS, name)


def text_edit(name: str) -> Callable[[Any], Any]:
    """Register an edit of a text file (``["edit_text", path, name, arg, ...]``)."""
    return _register(TEXT_EDITS, name)


def _tag(v: dict[str, Any]) -> str | None:
    tags = [k for k in v if k.startswith("$")]
    return tags[0] if len(tags) == 1 and tags[0] in TAGS else None


def names_used(v: Any) -> Iterator[tuple[str, str]]:
    """Every (table, name) a value refers to: ("builder", NAME) and ("on_request", NAME); an
    unknown tag as ("tag", TAG)."""
    if isinstance(v, list):
        for x in v:
            yield from names_used(x)
    elif isinstance(v, dict):
        tags = [k for k in v if k.startswith("$")]
        if tags and _tag(v) is None:
            yield "tag", ",".join(tags)
        if "$build" in v:
            yield "builder", v["$build"]
        if "$on_request" in v:
            yield "on_request", v["$on_request"]
        for k, x in v.items():
            if k not in ("$build", "$on_request", "$bytes", "$float"):
                yield from names_used(x)


class Resolver:
    """Turns a case file's values into Python values; one per campaign, so that the random values
    come from one stream (``seed``) in the order the cases stand."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.ports: list[int] | None = None

    def __call__(self, v: Any) -> Any:
        if isinstance(v, list):
            return [self(x) for x in v]
        if not isinstance(v, dict):
            return v
        tag = _tag(v)
        if tag is None:
            return {k: self(x) for k, x in v.items()}
        arg = v[tag]
        kw = {k: self(x) for k, x in v.items() if k != tag}
        if tag == "$bytes":
            return str(arg).encode("latin-1")
        if tag == "$float":
            return float(arg)
        if tag == "$rep":
            value, n = self(arg)
            return value * n
        if tag == "$cat":
            parts = self(arg)
            return functools.reduce(lambda a, b: a + b, parts)
        if tag == "$build":
            return BUILDERS[arg](**kw)
        if tag == "$on_request":
            return functools.partial(ON_REQUEST[arg], **kw)
        if tag == "$random_bytes":
            return bytes(self.rng.randrange(256) for _ in range(int(arg)))
        if self.ports is None:  # "$port"
            self.ports = self.rng.sample(range(20000, 60000), PORTS)
        return str(self.ports[int(arg)])
