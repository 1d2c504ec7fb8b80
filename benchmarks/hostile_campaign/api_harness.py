"""Run one API case (see :class:`.cases.ApiCase`) in this interpreter: ``prep`` then ``code`` from
the JSON file ``argv[1]``, in the current directory (the case's workspace); what ``code`` raised
written as JSON to ``argv[2]`` (``prep``'s failure: ``{"prep_failed": ...}``)."""

from __future__ import annotations

import json
import math
import sys
import traceback
from pathlib import Path


def main() -> None:
    case = json.loads(Path(sys.argv[1]).read_text())
    out = Path(sys.argv[2])
    import numpy as np

    from asmgrasp import api
    from asmgrasp.errors import AsmgraspError

    W = Path.cwd()
    ns: dict = {"api": api, "np": np, "W": W, "Path": Path, "math": math, "json": json}
    ns["gear"] = lambda: api.load_part(str(W / "gears" / "gear_00000.json"))
    ns["peg"] = lambda: api.load_part(str(W / "pegs" / "peg.json"))
    ns["task"] = lambda: api.load_task(str(W / "task_peg"))
    try:
        exec(compile(case["prep"], "<prep>", "exec"), ns)
    except BaseException as exc:  # the case's own inputs could not be made: not the case
        out.write_text(json.dumps({"prep_failed": f"{type(exc).__name__}: {exc}"}))
        return
    rec: dict = {"raised": None}
    try:
        exec(compile(case["code"], "<case>", "exec"), ns)
        value = ns.get("result")
        rec["result"] = repr(value)[:300] if value is not None else None
    except BaseException as exc:
        frames = traceback.extract_tb(exc.__traceback__)
        rec.update(
            raised=type(exc).__name__,
            message=str(exc),
            input_error=isinstance(exc, AsmgraspError),
            value_or_type=isinstance(exc, (TypeError, ValueError)),
            os_error=isinstance(exc, OSError),
            last_frame=frames[-1].filename if frames else "",
            trace="".join(traceback.format_exception(type(exc), exc, exc.__traceback__))[-1500:],
        )
    out.write_text(json.dumps(rec))


if __name__ == "__main__":
    main()
