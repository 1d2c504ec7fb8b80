"""The evaluation's settings (light to import: the command line builds its options from them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from asmgrasp.config import is_integer_in, setting
from asmgrasp.errors import AsmgraspError, SettingError
from asmgrasp.parts.registry import family_names_text
from asmgrasp.planner.config import PlanConfig

#: Where oracle_model takes its K candidates from.
ORACLE_POOLS = ("candidates", "survivors")


@dataclass(frozen=True)
class EvalConfig:
    """The paired evaluation's settings (defaults: the paper's 500 parts x 200 trials)."""

    family: str = setting(help=family_names_text())
    parts: int = setting(500, "novel parts generated for the evaluation")
    trials: int = setting(200, "placements per part")
    seed: int = setting(0, "the evaluation's seed: novel part i of seed EVAL_SEED_BASE + SEED, and every trial's draws")
    candidates: int = setting(PlanConfig().candidates, "grasp candidates per trial, the same for every variant")
    oracle_candidates: int = setting(50, "K: the candidates the oracles simulate")
    noise: str = setting("default", "noise model")
    bootstrap: int = setting(1000, "bootstrap resamples for the 95% intervals")
    pose_error: bool = setting(
        False,
        "plan on a pose estimate within 5 mm / 5 deg (the paper's real-robot pipeline) whatever the world's camera "
        "(the cell franka_paper_robot's perception)",
    )
    cell: str = setting(
        "franka_hand", "the cell the planner and its verification assume: a preset (asmgrasp cell list) or a TOML cell file"
    )
    world: str | None = setting(
        None, "the cell the trials execute in, when it departs from --cell (a preset or a TOML file; default: --cell)"
    )
    allow_other_gripper: bool = setting(
        False, "evaluate networks trained for another gripper geometry than --cell's (refused without it)"
    )
    parts_dir: str | None = setting(None, "evaluate on the parts of --family in this directory instead (e.g. parts import's)")
    oracle_draws: int = setting(
        1,
        "independent draws per candidate for oracle_model: M > 1 ranks by the mean graded success over them and corrects "
        "by their mean displacement, a perfect model of the expected outcome (1: the issue's one draw)",
    )
    oracle_pool: str = setting(
        "candidates",
        "where the oracles' K come from: candidates (the first K sampled) or survivors (GQN's first K, "
        "the pool the cascade ranks)",
    )
    verify: int = setting(
        0,
        "also evaluate the variant verified: the cascade's best VERIFY grasps checked in simulation under "
        "--verify-draws independent draws each, the best by its mean graded success executed (0: not evaluated)",
    )
    verify_draws: int = setting(4, "independent draws of the unknowns per grasp the variant verified checks")
    verify_robust: str = setting(
        "mean",
        "also evaluate the variant verified_robust: the same check scored by the draws' lower quartile (quantile), "
        "over widened unknowns (widened) or with each draw corrected by its in-hand view (observed); mean: not evaluated",
    )
    oracles: bool = setting(
        True,
        "simulate the oracles (oracle, oracle_model: the evaluation's costliest part); --no-oracles leaves them out "
        "(the planned variants' trials are the same either way)",
    )
    observe: bool = setting(
        False,
        "also evaluate the variant observed: the chosen grasp (verified's with --verify, else full's), and with "
        "--verify-robust observed_robust on verified_robust's grasp (--verify-robust observed: the grasps chosen for the view), "
        "its insertion "
        "corrected by the in-hand view (the held part registered to the view; the prediction where a view is refused)",
    )
    floor_draws: int = setting(
        0, "re-run each chosen grasp under this many more draws: the displacement floor on the chosen grasps (0: none)"
    )
    search: str | None = setting(
        None,
        "what the robot does where the part stops on the fixture above its target, in every trial and the "
        "verification: none, or spiral[:radius=..,pitch=..,force=..,speed=..,time=..] (m, N, m/s, s; a compliant "
        "spiral search until the part drops in) (default: the task's own; none)",
    )

    def __post_init__(self) -> None:
        from asmgrasp.parts.registry import EVAL_SEED_BASE
        from asmgrasp.tasks import families

        def bad(key: str, text: str) -> SettingError:
            return SettingError("EvalConfig", key, text)

        if self.family not in families():
            raise bad("family", f"must be one of {', '.join(families())}, got {self.family!r}")
        for key in ("parts", "trials", "candidates", "oracle_candidates", "bootstrap", "oracle_draws"):
            value = getattr(self, key)
            if not is_integer_in(value, 1):
                raise bad(key, f"must be a positive integer, got {value!r}")
        from asmgrasp import bounds

        for key, bound in (("verify", bounds.VERIFY), ("verify_draws", bounds.VERIFY_DRAWS)):  # the ranges: bounds.py
            value = getattr(self, key)
            if not is_integer_in(value, bound.lo, bound.hi):
                raise bad(key, f"must be an integer in [{bound.lo:g}, {bound.hi:g}], got {value!r}")
        if not is_integer_in(self.floor_draws, 0, 64):
            raise bad("floor_draws", f"must be an integer in [0, 64], got {self.floor_draws!r}")
        from asmgrasp.planner.verify import ROBUST

        if self.verify_robust not in ROBUST:
            raise bad("verify_robust", f"must be one of {', '.join(ROBUST)}, got {self.verify_robust!r}")
        if self.verify_robust != "mean" and not self.verify:
            raise bad("verify_robust", f"{self.verify_robust!r} needs --verify K > 0")
        if self.verify_robust == "observed" and self.observe is False:
            raise bad("verify_robust", "'observed' chooses grasps for the in-hand view: give --observe too")
        if self.oracle_pool not in ORACLE_POOLS:
            raise bad("oracle_pool", f"must be one of {', '.join(ORACLE_POOLS)}, got {self.oracle_pool!r}")
        from asmgrasp.cell import get_cell

        for key in ("cell", "world"):
            value = getattr(self, key)
            if value is not None:
                try:
                    get_cell(value)
                except AsmgraspError as exc:
                    raise bad(key, f"is not a cell: {exc}") from None
        if self.search is not None:
            from asmgrasp.tasks import Search

            if not isinstance(self.search, str):
                raise bad("search", f"must be none, spiral or spiral:key=value,..., got {self.search!r}")
            Search.parse(self.search)
        if not is_integer_in(self.seed, 0, EVAL_SEED_BASE - 1):
            raise bad("seed", f"must be an integer in [0, 2^62), got {self.seed!r}")


def eval_cells(cfg: EvalConfig) -> tuple[Any, Any]:
    """The cell the planner assumes and the one the trials execute in (``world``, default: the same)."""
    from asmgrasp.cell import get_cell

    cell = get_cell(cfg.cell)
    return cell, (get_cell(cfg.world) if cfg.world is not None else cell)


def world_perception(cfg: EvalConfig, world: Any) -> Any:
    """The pose estimate's error in the world: its cell's camera, or with ``pose_error`` the paper's
    real-robot pipeline's (the preset franka_paper_robot's: within 5 mm and 5 deg)."""
    from asmgrasp.cell import get_cell

    return get_cell("franka_paper_robot").perception if cfg.pose_error else world.perception
