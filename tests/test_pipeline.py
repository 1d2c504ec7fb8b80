"""Every registered family through the whole path this stage has: generate, write, load,
simulate (the MJCF dropped on a table in MuJoCo), render."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from asmgrasp.parts import FAMILIES, generate_part, load_part, write_part
from asmgrasp.parts.render import contact_sheet


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_family_end_to_end(tmp_path: Path, family: str) -> None:
    part = load_part(write_part(generate_part(FAMILIES[family], 21, 4), tmp_path))
    spec = mujoco.MjSpec.from_file(str(tmp_path / f"{part.name}.xml"))
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.1])
    spec.body(part.name).pos = [0.0, 0.0, 0.005]  # 5 mm above the table, upright
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(750):  # 1.5 s
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    # it rests on its bottom face: back at the table, upright, still
    pos, quat = data.qpos[:3], data.qpos[3:7]
    assert abs(pos[2]) < 0.002, f"rests at z = {pos[2] * 1e3:.2f} mm"
    tilt = 2 * np.degrees(np.arccos(min(1.0, np.hypot(quat[0], quat[3]))))
    assert tilt < 1.0, f"tilted {tilt:.2f} deg"
    assert np.linalg.norm(data.qvel) < 0.01
    png = contact_sheet([part], tmp_path / "sheet.png")
    assert png.stat().st_size > 5_000
