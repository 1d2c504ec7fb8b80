"""``asmgrasp serve``: the planning service."""

from __future__ import annotations

import argparse

from asmgrasp.cli.base import command


def _serve_arguments(p: argparse.ArgumentParser) -> None:
    from asmgrasp.service.launch import add_serve_arguments

    add_serve_arguments(p)


@command("serve", None, "the planning service (HTTP; OpenAPI at /openapi.json)", _serve_arguments)
def serve(args: argparse.Namespace) -> None:
    from asmgrasp.service.launch import serve

    serve(args)
