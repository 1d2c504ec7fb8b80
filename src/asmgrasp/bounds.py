"""Every numeric input's range, defined once: the CLI checks its flags against these, the service
builds its request fields from them, and the library's configs use them.

Each range is what the physics or the machine can honour, not a guess at typical use: a seed must
fit numpy's 63-bit seed streams as this project draws them; a grasp offset beyond 0.3 m is off any
part the gripper can hold (parts are at most 300 mm across); a planar yaw is taken within two
turns and refused beyond (a yaw of 100 rad is a typo, not a pose); a pose must lie on the table
(0.5 m of the origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from asmgrasp.errors import InputError


@dataclass(frozen=True)
class Bound:
    """A closed range [lo, hi] of a named input, in ``unit``; ``integer``: whole numbers only."""

    lo: float
    hi: float
    unit: str = ""
    integer: bool = False

    def check(self, value: object, name: str) -> None:
        """Raise :class:`InputError` naming ``name`` unless ``value`` is in range (finite, whole if integer)."""
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if isinstance(value, int | float) and ok:
            if self.integer:
                ok = isinstance(value, int) or float(value).is_integer()
            ok = ok and math.isfinite(float(value)) and self.lo <= value <= self.hi
        if not ok:
            kind = "an integer" if self.integer else "a number"
            unit = f" {self.unit}" if self.unit else ""
            raise InputError(f"{name} must be {kind} in [{_text(self.lo)}, {_text(self.hi)}]{unit}, got {value!r}")


def _text(v: float) -> str:
    if v == int(v) and v >= 2**31:
        k = round(math.log2(v + 1))
        return f"2^{k} - 1" if 2**k - 1 == v else f"2^{k}"
    return f"{v:g}"


SEED = Bound(0, 2**63 - 1, integer=True)
CANDIDATES = Bound(1, 20_000, "grasps", integer=True)
WORKERS = Bound(1, 256, "processes", integer=True)
PARTS = Bound(1, 100_000, "parts", integer=True)
TRIALS = Bound(1, 100_000, "trials", integer=True)
EPOCHS = Bound(1, 10_000, "epochs", integer=True)
BATCH = Bound(1, 65_536, "records", integer=True)
LEARNING_RATE = Bound(1e-8, 1.0)
#: A grasp's offset from the part's geometric centre, per axis (m).
GRASP_OFFSET = Bound(-0.3, 0.3, "m")
#: Any planar angle a user gives (a grasp's, a pose's yaw, an estimate's dtheta).
ANGLE = Bound(-4 * math.pi, 4 * math.pi, "rad")
#: Where a part lies on the table, per axis (m).
TABLE = Bound(-0.5, 0.5, "m")
#: A displacement estimate's translation, per axis (m): a part moves in the hand by centimetres.
DISPLACEMENT = Bound(-0.1, 0.1, "m")
#: An insertion frame given in a mesh file's coordinates, per axis (m; in the file's units once
#: scaled): within a part's largest size (300 mm) of the file's origin.
FRAME = Bound(-0.3, 0.3, "m")
#: How many of the cascade's best grasps a verified plan checks in simulation, and the draws per grasp.
VERIFY = Bound(0, 64, "grasps", integer=True)
VERIFY_DRAWS = Bound(1, 64, "draws", integer=True)
#: Simulators a verification runs its draws on at once (threads; planner.verify.verify).
VERIFY_WORKERS = Bound(1, 64, "threads", integer=True)
#: The service's budget per request (16 x 16 insertions take about a minute of one core): a request
#: beyond it is refused (use the command line for more).
SERVICE_VERIFY = Bound(0, 16, "grasps", integer=True)
SERVICE_VERIFY_DRAWS = Bound(1, 16, "draws", integer=True)
#: The service's work queue (asmgrasp.service.queue): requests computing at once, requests waiting
#: for a slot (beyond both: 503), and the budget of one request, wall-clock seconds from its
#: admission (an estimate over it: 422). A slot is a thread: 256 is past any machine this serves on.
SERVICE_IN_FLIGHT = Bound(1, 256, "requests", integer=True)
SERVICE_WAITING = Bound(0, 4096, "requests", integer=True)
SERVICE_BUDGET = Bound(0.1, 3600, "s")
#: Megabytes: upload sizes, the service's store.
MEGABYTES = Bound(0.001, 65_536, "MB")
PORT = Bound(1, 65_535, integer=True)

#: ``adapt --trials``: fewer than 10 trials leave too few insertions to hold a fifth out.
ADAPT_TRIALS = Bound(10, 100_000, "trials", integer=True)

#: The CLI's numeric options (argparse ``dest``) and their ranges.
CLI = {
    "seed": SEED,
    "candidates": CANDIDATES,
    "oracle_candidates": CANDIDATES,
    "oracle_draws": Bound(1, 64, "draws", integer=True),
    "floor_draws": Bound(0, 64, "draws", integer=True),
    "workers": WORKERS,
    "count": PARTS,
    "start": Bound(0, 100_000, integer=True),
    "parts": PARTS,
    "trials": TRIALS,
    "trials_per_part": Bound(1, 10_000, "records", integer=True),
    "epochs": EPOCHS,
    "batch": BATCH,
    "lr": LEARNING_RATE,
    "patience": Bound(1, 10_000, "epochs", integer=True),
    "max": Bound(1, 10_000, "parts", integer=True),
    "port": PORT,
    "max_upload_mb": MEGABYTES,
    "max_store_mb": MEGABYTES,
    "verify": VERIFY,
    "verify_draws": VERIFY_DRAWS,
    "max_faces": Bound(4, 50_000_000, "triangles", integer=True),
    "max_in_flight": SERVICE_IN_FLIGHT,
    "max_waiting": SERVICE_WAITING,
    "budget_s": SERVICE_BUDGET,
}


def frame_bound(scale: float) -> Bound:
    """:data:`FRAME` in a mesh file's units (``scale``: metres per unit)."""
    return Bound(FRAME.lo / scale, FRAME.hi / scale, {1.0: "m", 0.001: "mm"}.get(scale, ""))


def check_vector(values: tuple[float, ...], bounds: tuple[Bound, ...], name: str, parts: tuple[str, ...]) -> None:
    """Each component of ``values`` against its bound, named ``name``'s ``parts[k]``."""
    for v, b, p in zip(values, bounds, parts, strict=False):
        b.check(v, f"{name} {p}")


#: A verb's own range of an option (its ``(stage, command)``), in place of :data:`CLI`'s.
VERB_CLI: dict[tuple[str | None, str | None], dict[str, Bound]] = {("adapt", None): {"trials": ADAPT_TRIALS}}
