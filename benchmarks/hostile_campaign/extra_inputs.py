"""The good inputs a second campaign's cases use beyond :func:`.workspace.build_inputs`' (built only
when the selected cases name them): a task directory (a peg imported as a shape, its chamfered
blind hole imported with ``tasks import``: ``task_peg/``, the part in ``pegs/``, the meshes in
``task_src/``), a camera's view of a box on the table (``scene/``: ``depth.npy``, ``depth.npz``,
``depth.png`` in mm, ``camera.json`` (BOP), ``camera.yaml`` (ROS CameraInfo), ``camera_pose.txt``,
``box.stl`` in m, ``mask.png``, ``mask.npy`` and ``bag/``, a ROS 2 bag of the same), and a plan's
JSON (``plan.json``, ``asmgrasp plan --part gears/gear_00000.json --json``)."""

from __future__ import annotations

import subprocess
from pathlib import Path

from .paths import ASMGRASP
from .steps import run_tool

#: What :func:`build_extra` makes (a case whose ``uses`` names one of them needs it).
EXTRA = ("task_peg", "pegs", "task_src", "scene", "plan.json")


def _task(base: Path, env: dict[str, str]) -> None:
    from .scene_files import peg_fixture, peg_part

    src = base / "task_src"
    src.mkdir()
    (src / "peg.stl").write_bytes(peg_part())
    run_tool(
        [
            ASMGRASP,
            "parts",
            "import",
            str(src / "peg.stl"),
            "--family",
            "shape",
            "--units",
            "mm",
            "--name",
            "peg",
            "--out",
            str(base / "pegs"),
        ],
        base,
        env,
        300,
    )
    (src / "fixture.stl").write_bytes(peg_fixture())
    run_tool(
        [ASMGRASP, "tasks", "import", str(src / "fixture.stl"), "--part", str(base / "pegs" / "peg.json"), "--units", "mm",
         "--out", str(base / "task_peg")],
        base, env, 300,
    )  # fmt: skip


def _scene(base: Path) -> None:
    from .scene_files import write_scene

    write_scene(base / "scene")


def _plan(base: Path, env: dict[str, str]) -> None:
    res = subprocess.run(
        [ASMGRASP, "plan", "--part", str(base / "gears" / "gear_00000.json"), "--json"],
        cwd=base, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if res.returncode != 0:
        raise SystemExit(f"building the inputs failed: plan --json\n{res.stderr[-3000:]}")
    (base / "plan.json").write_text(res.stdout)


def build_extra(base: Path, env: dict[str, str]) -> None:
    """The second campaign's inputs, in ``base`` (after :func:`.workspace.build_inputs`)."""
    _task(base, env)
    _scene(base)
    _plan(base, env)
