"""The planning service's request bodies (pydantic models): what names a part and where it lies
(:class:`PartRequest`), a plan's request, a simulated insertion's and a generated part's, with their
bounds and validators, and ``POST /plan``'s body with its example for the docs.

Every body refuses a field it does not know (a 422 naming it). The names a field takes from a
registry (the families, the planner variants, the preset cells) are checked against the registry
when a request comes and listed in the schema's ``enum`` when the schema is made
(:class:`LiveEnum`): an entry registered after this module was imported (a test's toy) is in both."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from fastapi import Body
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    GetJsonSchemaHandler,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)
from pydantic_core import CoreSchema

from asmgrasp import bounds
from asmgrasp.cell import presets
from asmgrasp.tasks import families

Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
OnTable = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.TABLE.lo, le=bounds.TABLE.hi)]
Yaw = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.ANGLE.lo, le=bounds.ANGLE.hi)]
#: The largest cell file a request carries (``cell_toml``), bytes: a cell is a few hundred.
MAX_CELL_TOML = 16 * 1024
#: What every body refuses: a field it does not know (a 422 naming it, rather than silently ignored).
STRICT_BODY = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class LiveEnum:
    """A string field whose values are a registry's names (``names()``, read at each use): checked
    against the names when a request comes (:meth:`check`: a 422 naming the value and the choices,
    ``hint`` added) and listed as the schema's ``enum`` when the schema is made."""

    kind: str
    names: Callable[[], Sequence[str]]
    hint: str = ""

    def check(self, name: str) -> str:
        choices = list(self.names())
        if name not in choices:
            raise ValueError(f"unknown {self.kind} {name!r}; expected one of {', '.join(choices)}{self.hint}")
        return name

    def __get_pydantic_json_schema__(self, core_schema: CoreSchema, handler: GetJsonSchemaHandler) -> dict[str, Any]:
        schema = dict(handler(core_schema))
        schema["enum"] = list(self.names())
        return schema


def _planned_names() -> tuple[str, ...]:
    from asmgrasp.planner.spec import planned_names

    return planned_names()


FAMILIES = LiveEnum("family", families)  # the families with an assembly task (a family registered later is in it)
PRESETS = LiveEnum("cell", presets, "; or a TOML cell file's text as cell_toml")  # the shipped presets and ASMGRASP_CELLS'
VARIANTS = LiveEnum("variant", _planned_names)  # the registered variants the networks alone choose by
FamilyName = Annotated[str, AfterValidator(FAMILIES.check), FAMILIES]
PresetName = Annotated[str, AfterValidator(PRESETS.check), PRESETS]
VariantName = Annotated[str, AfterValidator(VARIANTS.check), VARIANTS]


class PartRequest(BaseModel):
    """What names a part (an upload and how to read it) and where it lies: what a plan and a
    simulation share."""

    model_config = STRICT_BODY

    mesh_id: str = Field(pattern=r"^[0-9a-f]{64}$")
    family: FamilyName
    units: Literal["m", "mm"] = "m"  # before the frame, which is in these units
    insertion_frame: Annotated[list[Finite], Field(min_length=3, max_length=4)] | None = Field(
        default=None, description="x, y, z (the mesh's units, part frame), yaw (rad, optional); left out: found (auto)"
    )
    pose: tuple[OnTable, OnTable, Yaw] = Field(
        default=(0.0, 0.0, 0.0), description="x, y (m) where the part lies on the table, and its yaw (rad)"
    )

    @field_validator("insertion_frame")
    @classmethod
    def _near_the_part(cls, frame: list[float] | None, info: ValidationInfo) -> list[float] | None:
        if frame is not None:  # in the mesh's units
            limit = bounds.frame_bound(1.0 if info.data.get("units", "m") == "m" else 0.001)
            bounds.check_vector(tuple(frame), (limit, limit, limit, bounds.ANGLE), "insertion_frame", ("x", "y", "z", "yaw"))
        return frame

    decompose: Literal["auto", "slice", "coacd"] = "auto"
    bore_mm: float | None = Field(default=None, ge=3.8, le=100.0, allow_inf_nan=False, strict=True)
    task_id: str | None = Field(
        default=None,
        pattern=r"^[0-9a-f]{64}$",
        description="a user's assembly (POST /tasks: their fixture mesh and this part): verification and simulation "
        "insert into it instead of the family's fixture",
    )
    cell: PresetName | None = Field(
        default=None, description="a preset robot cell (GET /cells); neither this nor cell_toml: the server's default cell"
    )
    cell_toml: str | None = Field(
        default=None,
        max_length=MAX_CELL_TOML,
        description="the text of a TOML cell file (asmgrasp cell show; at most 16 KiB), instead of a preset",
    )

    @field_validator("cell_toml")
    @classmethod
    def _small(cls, text: str | None) -> str | None:
        if text is not None and len(text.encode()) > MAX_CELL_TOML:
            raise ValueError(f"cell_toml is {len(text.encode())} bytes; a cell file is at most {MAX_CELL_TOML} (16 KiB)")
        return text

    @model_validator(mode="after")
    def _one_cell(self) -> PartRequest:
        if self.cell is not None and self.cell_toml is not None:
            raise ValueError(f"give cell (a preset) or cell_toml (a cell file's text), not both; got cell {self.cell!r} too")
        return self

    def part_key(self) -> tuple[Any, ...]:
        """The store's key of the part parsed from the mesh (with the mesh's id). No cell in it: a part
        is its mesh's, whatever the gripper (the cell is resolved per request, nothing of it is kept)."""
        frame: tuple[float, ...] | str = "auto" if self.insertion_frame is None else tuple(self.insertion_frame)
        return (self.family, frame, self.units, self.decompose, self.bore_mm)


#: The plan request's fields the service takes from :class:`asmgrasp.planner.spec.PlanOptions`
#: (the threads are the server's; the in-hand view is ``/simulate``'s), with the service's bounds.
SERVICE_OPTIONS = ("variant", "candidates", "verify", "verify_draws", "verify_robust", "verify_schedule", "allow_other_gripper")
SERVICE_LIMITS = {"candidates": bounds.CANDIDATES, "verify": bounds.SERVICE_VERIFY, "verify_draws": bounds.SERVICE_VERIFY_DRAWS}


def _option_fields() -> dict[str, Any]:
    """PlanOptions' fields as the body's: their defaults and help, the service's bounds, checked
    strictly (a float or a string is not a count)."""
    import dataclasses
    import typing

    from asmgrasp.planner.spec import SCHEDULES, SCORES, PlanOptions

    hints = typing.get_type_hints(PlanOptions)
    made: dict[str, Any] = {}
    for f in dataclasses.fields(PlanOptions):
        if f.name not in SERVICE_OPTIONS:
            continue
        text = f.metadata["help"].replace("--verify-draws", "verify_draws").replace("--observe", "observe")
        if f.name in SERVICE_LIMITS:
            b = SERVICE_LIMITS[f.name]
            made[f.name] = (int, Field(default=f.default, strict=True, ge=b.lo, le=b.hi, description=text))
        elif f.name == "variant":
            made[f.name] = (VariantName, Field(default=f.default, description=text))
        elif f.name == "verify_robust":
            made[f.name] = (Literal[SCORES], Field(default=f.default, description=text))
        elif f.name == "verify_schedule":
            made[f.name] = (Literal[SCHEDULES], Field(default=f.default, description=text))
        else:
            made[f.name] = (hints[f.name], Field(default=f.default, strict=True, description=text))
    return made


_PlanFields: Any = create_model("PlanFields", __base__=PartRequest, **_option_fields())


#: A rigid transform as a request gives one: x, y, z, qx, qy, qz, qw (m; ROS's quaternion order) or
#: a 4 x 4 (or 3 x 4) matrix as a list of rows; that it is a rotation is checked where it is used
#: (:func:`asmgrasp.planner.robot.pose_from_values`: a 400 naming the field).
Transform = (
    Annotated[list[Finite], Field(min_length=7, max_length=7)]
    | Annotated[list[Annotated[list[Finite], Field(min_length=4, max_length=4)]], Field(min_length=3, max_length=4)]
)


class PlanRequest(_PlanFields):
    """A plan's request: the part (:class:`PartRequest`), the trial ``seed`` (the candidates; where
    the part is dropped without a pose) and the plan's options, made from
    :class:`asmgrasp.planner.spec.PlanOptions`' fields and checked by it once (:meth:`options`)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"mesh_id": "0" * 64, "family": "gear", "units": "mm", "pose": [0.01, 0.0, 0.3]}]  # frame: auto
        },
    )

    seed: int = Field(default=0, strict=True, ge=bounds.SEED.lo, le=bounds.SEED.hi)
    tcp: Transform | None = Field(
        default=None,
        description="the flange-to-TCP transform (m): x, y, z, qx, qy, qz, qw or a 4 x 4 matrix as a list of rows; the "
        "answer's robot poses are then the flange's that put the TCP there (left out: the TCP's own; docs/robot.md)",
    )

    @model_validator(mode="after")
    def _one_check(self) -> PlanRequest:
        self.options()  # PlanOptions' own check (e.g. a verification of another variant): a 422 naming the field
        return self

    def options(self) -> Any:
        """The request as :class:`asmgrasp.planner.spec.PlanOptions` (the server's threads)."""
        from asmgrasp.errors import SettingError
        from asmgrasp.planner.spec import PlanOptions

        try:
            return PlanOptions(**{name: getattr(self, name) for name in SERVICE_OPTIONS}, limits=SERVICE_LIMITS)
        except SettingError as exc:
            raise ValueError(f"{exc.setting} {exc.text}") from None


Offset = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.GRASP_OFFSET.lo, le=bounds.GRASP_OFFSET.hi)]
Moved = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.DISPLACEMENT.lo, le=bounds.DISPLACEMENT.hi)]


class SimulateRequest(PartRequest):
    """A simulated insertion (``asmgrasp sim insert``) of ``grasp`` on the part, corrected by
    ``estimate``: a plan's request and what it answered (``grasp``, ``predicted_displacement``)."""

    grasp: tuple[
        Offset, Offset, Offset, Annotated[float, Field(allow_inf_nan=False, strict=True, ge=-math.pi / 2, lt=math.pi / 2)]
    ] = Field(description="gx, gy, gz (m, from the geometric centre, part frame), gtheta (rad, [-pi/2, pi/2))")
    estimate: tuple[Moved, Moved, Moved, Annotated[float, Field(allow_inf_nan=False, strict=True, gt=-math.pi, le=math.pi)]] = (
        Field(
            description="the displacement the robot corrects by: dx, dy, dz (m, world-aligned for the part at pose), dtheta (rad)"
        )
    )
    seed: int = Field(
        default=0, strict=True, ge=bounds.SEED.lo, le=bounds.SEED.hi, description="the trial's seed (placement, noise)"
    )
    observe: bool = Field(
        default=False,
        strict=True,
        description="correct the insertion by the in-hand view instead (the held part seen after the lift and its mesh "
        "registered; the estimate kept where the view is refused): the answer adds what the view gave and its picture",
    )
    search: str | None = Field(
        default=None,
        max_length=200,
        description="what the robot does where the part stops on the fixture above its target: none, or spiral "
        "(a compliant spiral search under a force limit; spiral:radius=0.002,pitch=0.00025,force=1,speed=0.01,time=4 "
        "in m, N, m/s, s) (default: the task's own; none)",
    )

    @field_validator("search")
    @classmethod
    def _a_search(cls, search: str | None) -> str | None:
        if search is not None:
            from asmgrasp.errors import InputError
            from asmgrasp.tasks import Search

            try:
                Search.parse(search)
            except InputError as exc:  # a 422 naming the field
                raise ValueError(str(exc)) from None
        return search


class GeneratedRequest(BaseModel):
    """A generated part's mesh (``POST /meshes/generated``): part ``index`` of ``family`` under ``seed``."""

    model_config = STRICT_BODY

    family: FamilyName
    index: int = Field(default=0, strict=True, ge=0, le=100_000)
    seed: int = Field(default=0, strict=True, ge=bounds.SEED.lo, le=bounds.SEED.hi)


#: ``POST /plan``'s body, with an example for the docs (and the fuzz's explicit phase).
PlanBody = Annotated[
    PlanRequest,
    Body(
        openapi_examples={
            "a gear, its frame found": {"value": {"mesh_id": "0" * 64, "family": "gear", "units": "mm", "pose": [0.01, 0.0, 0.3]}}
        }
    ),
]
