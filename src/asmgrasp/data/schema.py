"""The datasets' schema (version :data:`SCHEMA_VERSION`): what a record holds, and where.

A dataset is a Zarr v3 group (a directory) with three arrays over records, chunked one unit (the
trials of one part) per chunk, so that every worker writes only its own chunk files:

* ``depth``: float32, (records, pixels, pixels): the top-down height image before the grasp, m.
* ``real``: float64, (records, columns): the real-valued fields below, side by side.
* ``int``: int64, (records, columns): the integer and boolean fields.

:data:`GRASP_FIELDS` and :data:`INSERTION_FIELDS` (the grasp fields plus the insertion's) name
every field, its table, its columns and its meaning; ``Dataset.field(name)`` reads one. The spec
of the collection (parts, seed, trials per part, simulator settings, noise model, estimate) is in
the group's attributes, the parts themselves in ``units.json``; a unit is complete when its marker
``done/u<unit>`` exists (written, atomically, after its records).
"""

from __future__ import annotations

from dataclasses import dataclass

SCHEMA_VERSION = 1
FORMAT = "asmgrasp-dataset"
KINDS = ("grasps", "insertions")

SPLIT_CODES = {"train": 0, "val": 1, "test": 2}
#: Why a trial ended as it did (``reason``; ``insert_reason`` for insertions).
REASONS = ("ok", "instability", "penetration", "not lifted", "not run")
#: The noise draws of a grasp trial, in the order of ``NoiseModel.draw``.
DRAWS = ("density", "friction_pad", "friction_table", "grasp_dx", "grasp_dy", "grasp_dz", "grasp_dyaw")
#: Insertion attempts kept per record (Peg #1-6; Slot #1-4 and the corner use the first ones).
MAX_ATTEMPTS = 6


@dataclass(frozen=True)
class Field:
    name: str
    table: str  # "real" or "int"
    width: int  # columns (1: a scalar per record)
    doc: str


def _fields(specs: list[tuple[str, str, int, str]]) -> tuple[Field, ...]:
    return tuple(Field(*s) for s in specs)


GRASP_FIELDS: tuple[Field, ...] = _fields(
    [
        ("unit", "int", 1, "the unit (one part) the record belongs to"),
        ("trial", "int", 1, "the trial's slot within its unit"),
        ("family", "int", 1, "the part's family: its record's code (asmgrasp.parts.registry: bracket 0, gear 1, shape 2)"),
        ("part_index", "int", 1, "the part's index: in its family (generated) or in the directory's sorted files"),
        ("split", "int", 1, "SPLIT_CODES: by part, never by trial"),
        ("seed", "int", 1, "the trial's seed (GraspSimulator.run reproduces the trial from it)"),
        ("used", "int", 1, "1 if the slot holds a record (insertions: the grasp lifted and the insertion ran)"),
        ("lifted", "int", 1, "lift success S"),
        ("valid", "int", 1, "0 when the trial ended invalid (see reason)"),
        ("reason", "int", 1, "REASONS"),
        ("steps", "int", 1, "simulation steps"),
        ("part_pose", "real", 7, "the part frame on the table before the grasp (world): x, y, z, qw, qx, qy, qz; m"),
        ("grasp", "real", 4, "gx, gy, gz (m, from the geometric centre, part frame), gtheta (rad)"),
        ("grasp_world", "real", 4, "the executed grasp: hand x, y, z (m, world) and closing-axis yaw (rad)"),
        ("displacement", "real", 4, "dx, dy, dz (m), dtheta (rad): world-aligned, relative to the hand"),
        ("tilt", "real", 1, "angle the part's z axis turned in the hand, rad"),
        ("tilt_roll_pitch", "real", 2, "the part's relative rotation about world x and y, rad"),
        ("draws", "real", len(DRAWS), "the noise draws, DRAWS"),
        ("frame_xy", "real", 2, "the insertion frame seen from above, relative to the image centre, m (the masks' source)"),
        ("centre", "real", 3, "the part's geometric centre before the grasp (world, m): x, y are the image centre"),
        ("max_penetration", "real", 1, "deepest contact seen, m"),
    ]
)

INSERTION_FIELDS: tuple[Field, ...] = GRASP_FIELDS + _fields(
    [
        ("inserted", "int", 1, "1 if the insertion ran to the end (lifted and valid)"),
        ("insert_reason", "int", 1, "REASONS"),
        ("best", "int", 1, "best peg (gears) or best slot (shapes); -1 for brackets and records not inserted"),
        ("gripper_hit", "int", 1, "1 if the gripper touched the fixture in an attempt"),
        ("attempt_success", "int", MAX_ATTEMPTS, "per attempt: 1 success, 0 failure, -1 not tried"),
        ("estimate", "real", 4, "the displacement estimate that corrected the in-hand pose"),
        ("error", "real", 1, "bracket error, m (NaN for gears and shapes)"),
        ("attempt_error", "real", MAX_ATTEMPTS, "per attempt: Attempt.error, m (NaN: not tried)"),
        ("place", "real", 4 * MAX_ATTEMPTS, "per attempt: place_dx, place_dy, place_dz, place_dyaw"),
    ]
)


def fields_of(kind: str) -> tuple[Field, ...]:
    return GRASP_FIELDS if kind == "grasps" else INSERTION_FIELDS


def columns(kind: str) -> dict[str, tuple[str, int, int]]:
    """Field name -> (table, first column, width)."""
    out: dict[str, tuple[str, int, int]] = {}
    at = {"real": 0, "int": 0}
    for f in fields_of(kind):
        out[f.name] = (f.table, at[f.table], f.width)
        at[f.table] += f.width
    return out


def table_widths(kind: str) -> dict[str, int]:
    widths = {"real": 0, "int": 0}
    for f in fields_of(kind):
        widths[f.table] += f.width
    return widths
