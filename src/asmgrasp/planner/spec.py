"""A planner variant as one registered, validated description: :class:`PlanSpec`.

A spec says how the candidates are ranked (a :class:`Ranking` on the networks' answers), whether
its best grasps are checked in simulation first (its ``verification``), and what the insertion is
corrected by (``correction``: none, GDN's prediction, or the in-hand view). The specs are kept in
:data:`SPECS`, in the order of the reports; the command line's ``--variant`` choices, the API's
``variant``, the service's schema, the evaluation's rows and the report's table all come from it.
A new variant is a spec (and, where it ranks in a new way, a :class:`Ranking`) registered in one
file with :func:`register_spec`::

    class Widest(Ranking):
        def order(self, pool: Pool) -> torch.Tensor:
            return torch.argsort(pool.q_g, descending=True, stable=True)

    register_spec(PlanSpec("widest", "the survivors by Q_G, corrected by GDN", Widest()))

:class:`PlanOptions` is one plan's request (which spec, how many candidates, the verification's K,
draws, score and threads, the in-hand view): the fields the command line's flags, the API's keyword
arguments and the HTTP body are made from, checked once here.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from asmgrasp import bounds
from asmgrasp.config import setting
from asmgrasp.errors import SettingError
from asmgrasp.registry import Registry

if TYPE_CHECKING:
    import torch

#: What a spec corrects the insertion by: nothing, GDN's prediction (a verified spec: its draws'
#: mean displacement), or the in-hand view of the held part (the prediction where it is refused).
CORRECTIONS = ("none", "predicted", "observed")
#: What a spec needs to choose its grasp: the networks alone, a simulator of the part (the
#: verification), or the trial's own draw (the evaluation's oracles: never a planner's choice).
NEEDS = ("networks", "simulator", "truth")
#: How a verification scores a grasp's draws (:mod:`asmgrasp.planner.verify`): ``configured``
#: takes the request's score (``PlanOptions.verify_robust``, ``EvalConfig.verify_robust``).
SCORES = ("mean", "quantile", "widened", "observed")
#: How a verification spends its draws (:func:`asmgrasp.planner.verify.verify`): ``all`` (every
#: checked grasp's, a grasp dropped once it cannot win) or ``halving`` (successive halving).
SCHEDULES = ("all", "halving")


class Pool(Protocol):
    """The networks' answers on the candidates a ranking orders (GQN's survivors or its best),
    each computed when first asked for (:class:`asmgrasp.planner.cascade.Planner` gives it)."""

    @property
    def q_g(self) -> torch.Tensor:
        """Q_G of each candidate of the pool, in the pool's order (best Q_G first)."""

    def rows(self) -> torch.Tensor:
        """The pool's grasps as (N, 4) rows: gx, gy, gz (m, part frame), gtheta (rad)."""

    def spread(self) -> torch.Tensor | None:
        """GDN's predicted std per candidate (x, y, z in m, dtheta in rad), None when it predicts none."""

    def q_i(self) -> torch.Tensor:
        """IQN's Q_I at the chosen tolerance."""

    def grade(self) -> torch.Tensor:
        """The mean Q_I over the tolerances up to the chosen one."""


class Ranking:
    """How a variant orders its pool. ``pool``: ``survivors`` (GQN's, :meth:`Planner.survivors`),
    ``quality`` (the best Q_G, as many as the plan reports) or ``first`` (the first candidate as it
    was drawn, no network run). :meth:`order` returns indices into the pool, best first."""

    pool: str = "survivors"
    #: Whether it reads GDN's predicted spread (a GDN that predicts none cannot run it).
    needs_spread: bool = False

    def order(self, pool: Pool) -> torch.Tensor:
        raise NotImplementedError


class First(Ranking):
    """The first candidate drawn (no network)."""

    pool = "first"


class ByQuality(Ranking):
    """GQN's order: the best Q_G first."""

    pool = "quality"

    def order(self, pool: Pool) -> torch.Tensor:
        import torch

        return torch.arange(len(pool.q_g))


class ByExpectedSuccess(Ranking):
    """The cascade: Q_G x the mean Q_I over the tolerances (the expected task success)."""

    def order(self, pool: Pool) -> torch.Tensor:
        import torch

        return torch.argsort(pool.q_g * pool.grade(), descending=True, stable=True)


class ByInsertion(Ranking):
    """The paper's cascade: Q_I alone at the chosen tolerance."""

    def order(self, pool: Pool) -> torch.Tensor:
        import torch

        return torch.argsort(pool.q_i(), descending=True, stable=True)


class Surest(Ranking):
    """The survivor whose displacement GDN is surest of (the least predicted spread); ties by Q_G."""

    needs_spread = True

    def order(self, pool: Pool) -> torch.Tensor:
        import torch

        from asmgrasp.errors import InputError

        std = pool.spread()
        if std is None:
            raise InputError("variant 'confident' needs a GDN that predicts its spread; these networks' has none")
        return torch.argsort(std[:, :3].norm(dim=1), stable=True)


@dataclass(frozen=True)
class PlanSpec:
    """A planner variant: its ``name`` and one line of ``help``; how it ranks (``ranking``, None
    for a spec that chooses by simulation alone); ``verification`` (None, or the score its checked
    grasps' draws get: one of :data:`SCORES` or ``configured``); ``correction`` (:data:`CORRECTIONS`);
    ``needs`` (:data:`NEEDS`); ``base``: the specs whose plan it starts from, the first the run has
    (a verified spec checks ``full``'s best grasps; ``observed`` executes verified's grasp, else
    full's); ``colour``: its bars in the report."""

    name: str
    help: str
    ranking: Ranking | None = None
    verification: str | None = None
    correction: str = "predicted"
    needs: str = "networks"
    base: tuple[str, ...] = ()
    colour: str = "#999999"

    def __post_init__(self) -> None:
        def bad(key: str, text: str) -> SettingError:
            return SettingError("PlanSpec", key, f"{text} (spec {self.name!r})")

        if not self.name or not self.name.replace("_", "").isalnum():
            raise bad("name", f"must be a word of letters, digits and underscores, got {self.name!r}")
        if self.correction not in CORRECTIONS:
            raise bad("correction", f"must be one of {', '.join(CORRECTIONS)}, got {self.correction!r}")
        if self.needs not in NEEDS:
            raise bad("needs", f"must be one of {', '.join(NEEDS)}, got {self.needs!r}")
        if self.verification is not None and self.verification not in (*SCORES, "configured"):
            raise bad("verification", f"must be None, configured or one of {', '.join(SCORES)}, got {self.verification!r}")
        if self.ranking is None and not self.base and self.needs != "truth":
            raise bad("ranking", "a spec needs a ranking or a base spec to start from")
        if self.verification is not None and self.needs == "networks":
            raise bad("needs", "a verified spec needs the simulator")

    @property
    def planned(self) -> bool:
        """Whether the networks alone choose its grasp (a ``--variant`` of ``asmgrasp plan``)."""
        return self.needs == "networks" and self.correction != "observed"


#: Every registered spec, in the reports' order.
SPECS: Registry[PlanSpec] = Registry("planner variant")


def register_spec(spec: PlanSpec) -> PlanSpec:
    """Add ``spec`` (one per name); returns it."""
    if not isinstance(spec, PlanSpec):
        raise OptionTypeError("register_spec", "spec", f"must be a PlanSpec, got {type(spec).__name__}")
    return SPECS.register(spec.name, spec)


def unregister_spec(name: str) -> None:
    """Remove a spec (a test's toy variant)."""
    SPECS.unregister(name)


def get_spec(name: str) -> PlanSpec:
    """The spec called ``name``; an InputError naming the choices otherwise."""
    return SPECS.lookup(name)


def planned_names() -> tuple[str, ...]:
    """The specs the networks alone choose by (what ``asmgrasp plan --variant`` takes), in order."""
    return tuple(name for name, spec in SPECS.items() if spec.planned)


def variants_help() -> str:
    """``--variant``'s help: each planned spec and its line."""
    return "; ".join(f"{name}: {SPECS[name].help}" for name in planned_names())


class OptionTypeError(SettingError, TypeError):
    """A request's field of the wrong type (a count given as a string, a switch as ``"true"``): a
    ``TypeError`` for a Python caller, a :class:`SettingError` naming the field for the rest."""


@dataclass(frozen=True)
class PlanOptions:
    """One plan's request: the spec (``variant``; with ``verify`` K > 0 the full cascade's best K
    checked in simulation, the spec ``verified``), the candidates, the verification's draws, score
    and threads, and whether the plan is executed with the in-hand view. Checked here once; the
    command line's flags, the API's keyword arguments and the HTTP body are made from these fields."""

    variant: str = setting(
        "full", "how the candidates are ranked (a registered planner variant)", choices=lambda: variants_help()
    )
    candidates: int = setting(1000, "grasp candidates sampled (centre in the bounding box, gtheta uniform)")
    verify: int = setting(
        0,
        "check the full cascade's best K grasps in simulation (the part where it lies, under --verify-draws "
        "draws of its unknown density, friction and execution error) and take the one that inserts best "
        "(variant verified; 0: no check, the default)",
    )
    verify_draws: int = setting(4, "draws per checked grasp (default 4)")
    verify_robust: str = setting(
        "mean",
        "how the draws score a grasp: mean (default), quantile (their lower quartile first), widened "
        "(draws over the cell's unknowns widened: slipperier pads, a wider density range, twice the robot's errors) "
        "or observed (each draw's insertion corrected by its in-hand view: a grasp chosen for the view; with --observe)",
    )
    verify_workers: int | None = setting(
        None, "simulate N draws at once, on N copies of the simulator in threads (default: this machine's cores)"
    )
    verify_schedule: str = setting(
        "all",
        "how the check spends its draws: all (every checked grasp's draws, a grasp dropped once it cannot win; "
        "the default) or halving (successive halving: one draw of each checked grasp, then the better half with "
        "twice the draws, until one is left, whose other draws are grasp trials only, for its correction: 6 "
        "insertions and 2 grasp trials for K = M = 4, a choice that may differ)",
    )
    observe: bool = setting(
        False,
        "then execute the plan in simulation with the insertion corrected by the in-hand view (the held part "
        "seen by the cell's in-hand camera and its mesh registered; the prediction kept where the view is refused) "
        "and report the observed displacement beside the predicted one (variant observed)",
    )
    search: str | None = setting(
        None,
        "what the robot does where the part stops on the fixture above its seat, in the verification and the "
        "execution: none, or spiral (a compliant spiral search under a force limit until the part drops in; "
        "spiral:radius=0.002,pitch=0.00025,force=1,speed=0.01,time=4 in m, N, m/s, s) (default: the task's own; none)",
    )
    allow_other_gripper: bool = setting(
        False, "plan with networks trained for another gripper geometry (refused without it; the plan names both)"
    )
    limits: dict[str, bounds.Bound] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        def bad(key: str, text: str) -> SettingError:
            return SettingError("PlanOptions", key, text)

        limits = {"candidates": bounds.CANDIDATES, "verify": bounds.VERIFY, "verify_draws": bounds.VERIFY_DRAWS}
        limits.update(self.limits)
        if self.verify_workers is not None:
            limits["verify_workers"] = bounds.VERIFY_WORKERS
        for key, bound in limits.items():
            value, text = getattr(self, key), f"must be an integer in [{bound.lo:g}, {bound.hi:g}]"
            if isinstance(value, bool) or not isinstance(value, int):
                raise OptionTypeError("PlanOptions", key, f"{text}, got the {type(value).__name__} {value!r}")
            if not bound.lo <= value <= bound.hi:
                raise bad(key, f"{text}, got {value!r}")
        for key in ("variant", "verify_robust", "verify_schedule"):
            if not isinstance(getattr(self, key), str):
                raise OptionTypeError("PlanOptions", key, f"must be a name (a str), got {getattr(self, key)!r}")
        if self.variant not in planned_names():
            raise bad("variant", f"must be one of {', '.join(planned_names())}, got {self.variant!r}")
        if self.verify and self.variant != "full":
            raise bad("verify", f"checks the full cascade's plan; got variant {self.variant!r}")
        if self.verify_robust not in SCORES:
            raise bad("verify_robust", f"must be one of {', '.join(SCORES)}, got {self.verify_robust!r}")
        if self.verify_robust == "observed" and self.observe is False:
            raise bad("verify_robust", "'observed' chooses grasps for the in-hand view: give observe (--observe) too")
        if self.verify_schedule not in SCHEDULES:
            raise bad("verify_schedule", f"must be one of {', '.join(SCHEDULES)}, got {self.verify_schedule!r}")
        if self.search is not None:
            from asmgrasp.tasks import Search

            if not isinstance(self.search, str):
                raise bad("search", f"must be none, spiral or spiral:key=value,..., got {self.search!r}")
            Search.parse(self.search)
        for key in ("observe", "allow_other_gripper"):
            if not isinstance(getattr(self, key), bool):
                raise OptionTypeError("PlanOptions", key, f"must be true or false, got {getattr(self, key)!r}")

    def spec(self) -> PlanSpec:
        """The spec this request plans with: ``verified`` where it checks grasps, else its variant."""
        return get_spec("verified" if self.verify else self.variant)

    def workers(self) -> int:
        """The verification's threads: as asked, else this machine's cores (at most one per draw)."""
        import os

        return self.verify_workers if self.verify_workers is not None else min(os.cpu_count() or 1, self.verify_draws)


#: The request's fields that only shape the verification, each with the field that turns it on: given
#: while that is off (``verify`` 0) they would do nothing, and are refused, by the CLI (the flags
#: typed), the API (the fields given by name) and HTTP (the body's fields) alike.
PARENTS = {"verify_draws": "verify", "verify_robust": "verify", "verify_workers": "verify", "verify_schedule": "verify"}


def orphans(values: Any, given: Iterable[str], parents: dict[str, str] | None = None) -> list[tuple[str, str]]:
    """(child, parent) for each name in ``given`` (what a caller set, not a default) whose parent
    in ``parents`` (default :data:`PARENTS`) is off (false, 0 or None) in ``values`` (an object of
    those fields: a :class:`PlanOptions`, an ``EvalConfig``); in ``given``'s order."""
    table = PARENTS if parents is None else parents
    return [(n, table[n]) for n in given if n in table and not getattr(values, table[n])]


def check_given(options: PlanOptions, given: Iterable[str]) -> PlanOptions:
    """``options`` unless one of the ``given`` fields is an orphan (:func:`orphans`): a
    :class:`SettingError` naming it and its parent ("verify_draws needs verify K > 0")."""
    for child, parent in orphans(options, given):
        raise SettingError("PlanOptions", child, f"needs {parent} K > 0: without it nothing is verified for it to shape")
    return options
