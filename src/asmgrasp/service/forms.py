"""The upload forms. ``POST /plan/upload`` (the mesh and a plan's request as multipart form fields):
:class:`PlanForm`, made from :class:`asmgrasp.service.schemas.PlanRequest`'s fields (and so from
:class:`asmgrasp.planner.spec.PlanOptions`'), and read back into one ``PlanRequest``
(:meth:`PlanForm.request`), which checks it once, as ``POST /plan`` checks its JSON body.
``POST /locate``: :class:`LocateForm` (a depth image, its camera, the part's mesh, where in the
image it is); ``POST /plan/located``: :class:`LocatedPlanForm`, the plan's form (without ``pose``:
the camera says where the part lies) with the scene's fields and the camera's pose; ``POST /observe``:
:class:`ObserveForm`, the part's mesh with the fields that name the part, the plan's JSON, the
in-hand camera's depth image, its camera and its pose, and the hand's.

A form carries text; each field is spelled as its value's text: a text field as it is, a number or a
switch as its text (``100``, ``0.5``, ``true``), a list as comma-separated numbers (``pose``:
``0.01,0,0.3``) or as JSON (``tcp``: a 4 x 4 matrix as a list of rows), and ``auto`` for a field
whose unset value is found (``insertion_frame``, ``bore_mm``); a field left out (or empty) takes the
request's default. Only the spelling is read here; what the values must be is ``PlanRequest``'s
alone (a 422 naming the field, in the same ``detail`` as ``/plan``'s), and a field the request does
not know is a 422 naming it.
"""

from __future__ import annotations

import json
from functools import cache, partial
from typing import Any, Literal

from fastapi import UploadFile
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, create_model, field_validator

from asmgrasp.service.schemas import FamilyName, PlanRequest

#: The request's fields the upload itself gives (the kept mesh's id), not the form.
FROM_UPLOAD = ("mesh_id",)
#: How a number or a switch is read from its text (pydantic's reading of text: ``on`` and ``yes`` are true).
SCALARS: dict[str, Any] = {"integer": TypeAdapter(int), "number": TypeAdapter(float), "boolean": TypeAdapter(bool)}
#: The text that spells an unset value of a field that takes none (the frame found, the bore measured).
AUTO = "auto"
#: The fields whose unset value is none rather than found (no ``auto`` to spell it).
UNSET_IS_NONE = ("tcp",)


def _branches(schema: dict[str, Any]) -> list[dict[str, Any]]:
    return list(schema.get("anyOf", [schema]))


def _kinds(schema: dict[str, Any]) -> set[str]:
    """The JSON types a field's schema admits (``null`` included)."""
    return {str(b["type"]) for b in _branches(schema) if "type" in b} | ({"string"} if "enum" in schema else set())


@cache
def _field_kinds() -> dict[str, tuple[frozenset[str], str]]:
    """Each form field's JSON types and its list's item type (the request's types: they change
    with no registry, unlike its enums)."""
    out: dict[str, tuple[frozenset[str], str]] = {}
    for name, schema in PlanRequest.model_json_schema()["properties"].items():
        arrays = [b for b in _branches(schema) if b.get("type") == "array"]
        item = (arrays[0].get("items") or arrays[0].get("prefixItems", [{}])[0]) if arrays else {}
        out[name] = (frozenset(_kinds(schema)), str(item.get("type", "number")))
    return out


def _scalar(text: str, kind: str) -> Any:
    try:
        return SCALARS[kind].validate_strings(text.strip())
    except ValidationError:
        return text  # the request's check names the field and what it takes


def _value(name: str, text: str) -> Any:
    """The value the form's ``text`` spells for the request's field ``name``."""
    kinds, item = _field_kinds()[name]
    if "string" in kinds:
        return text
    if "null" in kinds and text.strip() == AUTO:
        return None
    if "array" in kinds:
        if text.strip().startswith("["):  # JSON: a matrix's rows
            try:
                return json.loads(text)
            except (ValueError, RecursionError):
                return text  # the request's check names the field and what it takes
        return [_scalar(t, item) for t in text.split(",")]
    kind = next((k for k in SCALARS if k in kinds), None)
    return text if kind is None else _scalar(text, kind)


def _spelled(name: str, schema: dict[str, Any]) -> None:
    """The form field's schema: the request's field's (its enum read now), as the form spells it."""
    field = dict(PlanRequest.model_json_schema()["properties"][name])
    kinds, _ = _field_kinds()[name]
    kept = {k: field[k] for k in ("title", "description") if k in field}
    branches = [b for b in _branches(field) if b.get("type") != "null"]
    auto = "null" in kinds and name not in UNSET_IS_NONE
    if "array" in kinds:
        spelled: dict[str, Any] = {"type": "string"}
        rows = any((b.get("items") or {}).get("type") == "array" for b in branches)
        how = f"comma-separated numbers{', or JSON (a matrix as a list of rows)' if rows else ''}{f', or {AUTO}' if auto else ''}"
        kept["description"] = f"{kept['description']}; the form: {how}" if "description" in kept else f"the form: {how}"
    elif "null" in kinds and "string" not in kinds:
        spelled = {"anyOf": [*branches, {"type": "string", "enum": [AUTO]}]}
    else:
        spelled = branches[0] if len(branches) == 1 else {"anyOf": branches}
        spelled = {k: v for k, v in spelled.items() if k not in ("title", "description", "default")}
    default = field.get("default")
    if isinstance(default, list):
        default = ",".join(f"{v:g}" for v in default)
    elif default is None and auto and "string" not in kinds:
        default = AUTO
    schema.clear()
    schema.update({**spelled, **kept, **({} if default is None else {"default": default})})


def _required(schema: dict[str, Any]) -> None:
    """The form's required fields: the upload and the request's own (its family)."""
    _require(schema, ())


def _require(schema: dict[str, Any], more: tuple[str, ...]) -> None:
    needed = [n for n in PlanRequest.model_json_schema().get("required", []) if n not in FROM_UPLOAD]
    schema["required"] = ["file", *more, *needed]


class Upload(BaseModel):
    """The form's mesh."""

    file: UploadFile = Field(description="the mesh: .stl, .obj or .ply (units: the form's units)")


#: The request's fields as the form's: text, left out by default (the request's default then).
FORM_FIELDS: dict[str, Any] = {
    name: (str | None, Field(default=None, json_schema_extra=partial(_spelled, name)))
    for name in PlanRequest.model_fields
    if name not in FROM_UPLOAD
}
_FormFields: Any = create_model("PlanFormFields", __base__=Upload, **FORM_FIELDS)


class _AsRequest:
    """What a plan's form spells: one :class:`PlanRequest`."""

    def request(self, mesh_id: str) -> PlanRequest:
        """The plan's request the form spells, for the kept mesh ``mesh_id``, checked once by
        :class:`PlanRequest` (a :class:`RequestValidationError`, ``/plan``'s 422, where it is refused)."""
        texts = {name: getattr(self, name, None) for name in FORM_FIELDS}
        given = {name: _value(name, text) for name, text in texts.items() if text is not None}
        try:
            return PlanRequest.model_validate({"mesh_id": mesh_id, **given})
        except ValidationError as exc:
            errors = [{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_url=False)]
            raise RequestValidationError(errors) from None


class PlanForm(_FormFields, _AsRequest):
    """``POST /plan/upload``'s form: the mesh (``file``) and :class:`PlanRequest`'s fields as text
    (see the module's docstring); a field it does not know is refused (422)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_required)


#: A camera's files as a form takes them, the scene's fields of ``/locate`` and ``/plan/located``.
SCENE_FIELDS: dict[str, Any] = {
    "depth": (
        UploadFile,
        Field(
            description="the depth image: a 16-bit PNG (times depth_scale, else the camera file's, else 1 mm per unit), "
            ".npy / .npz in metres, or a ROS 2 bag file (.mcap, .db3) or ROS 1 .bag with its CameraInfo"
        ),
    ),
    "camera": (
        UploadFile | str | None,
        Field(
            default=None,
            description="the camera: a file (BOP camera.json, a ROS CameraInfo YAML) or the text fx,fy,cx,cy (pixels; "
            "the size the depth image's) or fx,fy,cx,cy,width,height; left out: a bag's CameraInfo",
        ),
    ),
    "roi": (
        str | None,
        Field(default=None, max_length=200, description="X,Y,W,H (pixels): the region the part is in (a detector's box)"),
    ),
    "mask": (
        UploadFile | None,
        Field(default=None, description="a mask of the part (.png, nonzero its pixels, or .npy), the depth image's size"),
    ),
    "depth_scale": (
        float | None,
        Field(default=None, gt=0, allow_inf_nan=False, description="metres per unit of a 16-bit PNG or bag image"),
    ),
    "topic": (str | None, Field(default=None, max_length=300, description="a bag's depth image topic")),
}


class LocateForm(create_model("LocateFormFields", **SCENE_FIELDS)):  # type: ignore[misc]
    """``POST /locate``'s form: the depth image, its camera, the part's mesh (``mesh``, in
    ``units``) and where in the image it is (``roi`` or ``mask``; neither: anywhere above the table)."""

    model_config = ConfigDict(extra="forbid")

    mesh: UploadFile = Field(description="the part's mesh: .stl, .obj or .ply, in units")
    units: Literal["m", "mm", "cm", "in"] = Field(default="m", description="the mesh's units")


#: The camera's pose as a form spells it.
CAMERA_POSE = (
    str,
    Field(
        max_length=2000,
        description="the camera's pose in the robot base frame: x,y,z,qx,qy,qz,qw (m) or its 4 x 4 matrix as JSON rows",
    ),
)
_LocatedFields: Any = create_model(
    "LocatedPlanFormFields",
    __base__=Upload,
    **{k: v for k, v in FORM_FIELDS.items() if k != "pose"},
    **SCENE_FIELDS,
    camera_pose=CAMERA_POSE,
)


def _located_required(schema: dict[str, Any]) -> None:
    _require(schema, ("depth", "camera_pose"))


class LocatedPlanForm(_LocatedFields, _AsRequest):
    """``POST /plan/located``'s form: the plan's (:class:`PlanForm`, but ``pose``: the part lies
    where the camera sees it) with the scene's fields and ``camera_pose``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_located_required)


#: The plan's request's fields that name its part (and its cell and assembly): ``/observe`` reads
#: the part again from its mesh with them, as the plan read it.
PART_FIELDS = ("family", "units", "insertion_frame", "decompose", "bore_mm", "task_id", "cell", "cell_toml")
_ObserveFields: Any = create_model(
    "ObserveFormFields",
    __base__=Upload,
    **{k: v for k, v in FORM_FIELDS.items() if k in PART_FIELDS},
    plan=(
        UploadFile | str,
        Field(
            description="the plan's JSON: what POST /plan (/plan/upload, /plan/located) answered for this part, or what "
            "asmgrasp plan --json printed (its robot.view: where the hand holds the part over the in-hand camera); "
            "an upload or the text"
        ),
    ),
    **{k: v for k, v in SCENE_FIELDS.items() if k in ("depth", "camera", "depth_scale", "topic")},
    camera_pose=CAMERA_POSE,
    hand_pose=(
        str | None,
        Field(
            default=None,
            max_length=2000,
            description="where the hand was when the image was taken: the TCP's pose in the robot base frame (the "
            "flange's where the plan was made with tcp), as camera_pose; left out: the plan's robot.view.pose",
        ),
    ),
)


def _observe_required(schema: dict[str, Any]) -> None:
    _require(schema, ("plan", "depth", "camera_pose"))


class ObserveForm(_ObserveFields, _AsRequest):
    """``POST /observe``'s form: the part's mesh (``file``) with the fields the plan read it with
    (``family``, ``units``, ``insertion_frame``, ...), the plan's JSON, the in-hand camera's depth
    image and camera (the scene's fields, as ``/locate``'s), ``camera_pose`` and ``hand_pose``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_observe_required)


def refuse_orphans(req: PlanRequest) -> None:
    """A 422 (``/plan``'s, naming the field) for a verification's field the request gave without
    ``verify`` (it would do nothing): :func:`asmgrasp.planner.spec.orphans` on the fields given, as
    the command line refuses ``--verify-draws`` without ``--verify``."""
    from asmgrasp.planner.spec import orphans

    found = orphans(req, sorted(req.model_fields_set))
    if found:
        child, parent = found[0]
        text = f"{child} needs {parent} K > 0: without it nothing is verified for it to shape"
        raise RequestValidationError([{"loc": ("body", child), "msg": text, "type": "value_error"}])


class MeshForm(BaseModel):
    """``POST /meshes``' form: the mesh and its units; a field it does not know is refused (422)."""

    model_config = ConfigDict(extra="forbid")

    file: UploadFile = Field(description="the mesh: .stl, .obj or .ply")
    units: Literal["m", "mm"] = Field(default="m", description="the mesh's units")


class TaskForm(BaseModel):
    """``POST /tasks``' form: the fixture's mesh (``file``, in ``fixture_units``) and the part a
    kept mesh names (``mesh_id``, read as ``/plan`` reads it); a field it does not know is refused (422)."""

    model_config = ConfigDict(extra="forbid")

    file: UploadFile = Field(description="the fixture's mesh: .stl, .obj or .ply")
    mesh_id: str = Field(description="the part: a kept mesh (POST /meshes)")
    family: FamilyName = Field(description="the part's family")
    units: Literal["m", "mm"] = Field(default="m", description="the part mesh's units")
    insertion_frame: str = Field(default="auto", description="the part's insertion frame: x,y,z[,yaw] or auto")
    decompose: Literal["auto", "slice", "coacd"] = Field(default="auto", description="how the part is decomposed")
    fixture_units: Literal["m", "mm"] = Field(default="m", description="the fixture mesh's units")
    frame: str = Field(default="auto", description="the mating frame in the fixture file: x,y,z[,yaw] or auto (found)")
    hold: bool = Field(default=False, description="judge the part held in the hand (default: released and settled)")
    feature: int | None = Field(
        default=None, ge=1, le=100_000, description="with frame auto: the mating feature's number (asmgrasp tasks features)"
    )
    near: str | None = Field(
        default=None, max_length=100, description="with frame auto: the feature nearest x,y (the fixture file's units)"
    )
    axis: str = Field(
        default="down",
        max_length=100,
        description="the way the part goes in: down (from above, the default), +x, -x, +y, -y or X,Y,0 (a socket in a wall; "
        "tasks import --axis)",
    )

    @field_validator("axis")
    @classmethod
    def _an_axis(cls, axis: str) -> str:
        """What ``tasks import --axis`` takes (:func:`asmgrasp.tasks.side.parse_axis`)."""
        from asmgrasp.errors import InputError
        from asmgrasp.tasks.side import parse_axis

        try:
            parse_axis(axis)
        except InputError as exc:
            raise ValueError(str(exc).replace("--axis", "axis")) from None
        return axis

    @field_validator("near")
    @classmethod
    def _a_point(cls, near: str | None) -> str | None:
        """Two finite numbers, x,y."""
        import math

        if near is None:
            return near
        try:
            values = [float(v) for v in near.split(",")]
        except ValueError:
            raise ValueError(f"near must be x,y (numbers), got {near[:80]!r}") from None
        if len(values) != 2 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"near must be x,y (two finite numbers), got {near[:80]!r}")
        return near

    @field_validator("frame")
    @classmethod
    def _a_frame(cls, frame: str) -> str:
        """3 or 4 finite numbers (a yaw within two turns: 1e9 is a typo, not a turn to wrap) or auto."""
        import math

        from asmgrasp import bounds

        if frame.strip() == AUTO:
            return frame
        try:
            values = [float(v) for v in frame.split(",")]
        except ValueError:
            raise ValueError(f"frame must be x,y,z[,yaw] (numbers) or auto, got {frame[:80]!r}") from None
        if len(values) not in (3, 4) or not all(math.isfinite(v) for v in values):
            raise ValueError(f"frame must be 3 or 4 finite numbers x,y,z[,yaw] or auto, got {frame[:80]!r}")
        if len(values) == 4:
            bounds.ANGLE.check(values[3], "frame yaw")
        return frame
