"""The planner's own variants (the paper's ablations, two of ours, the verified and observed
variants), each one registered :class:`~asmgrasp.planner.spec.PlanSpec`, in the reports' order.
The evaluation's oracles are specs too, registered where they are computed
(:mod:`asmgrasp.pipeline.oracles`)."""

from __future__ import annotations

from asmgrasp.planner.spec import (
    ByExpectedSuccess,
    ByInsertion,
    ByQuality,
    First,
    PlanSpec,
    Surest,
    register_spec,
)

RANDOM = register_spec(PlanSpec("random", "the first candidate, no correction", First(), correction="none", colour="#999999"))
GQN_ONLY = register_spec(
    PlanSpec("gqn_only", "the best Q_G, inserted as if the part had not moved", ByQuality(), correction="none", colour="#fdae61")
)
GQN_GDN = register_spec(PlanSpec("gqn_gdn", "the best Q_G, corrected by GDN", ByQuality(), colour="#abd9e9"))
CONFIDENT = register_spec(
    PlanSpec("confident", "of GQN's survivors the one GDN is surest of, corrected by GDN", Surest(), colour="#d7b5d8")
)
FULL_QI = register_spec(PlanSpec("full_qi", "the paper's cascade: ranked by Q_I alone", ByInsertion(), colour="#74add1"))
FULL = register_spec(PlanSpec("full", "the cascade, ranked by Q_G x Q_I (the default)", ByExpectedSuccess(), colour="#2c7bb6"))
VERIFIED = register_spec(
    PlanSpec(
        "verified",
        "full's best K checked in simulation, the best expected outcome taken",
        verification="mean",
        needs="simulator",
        base=("full",),
        colour="#253494",
    )
)
VERIFIED_ROBUST = register_spec(
    PlanSpec(
        "verified_robust",
        "verified with the request's robust score of the draws",
        verification="configured",
        needs="simulator",
        base=("full",),
        colour="#41b6c4",
    )
)
OBSERVED = register_spec(
    PlanSpec(
        "observed",
        "verified's grasp (else full's), the insertion corrected by the in-hand view",
        correction="observed",
        needs="simulator",
        base=("verified", "full"),
        colour="#e31a1c",
    )
)
OBSERVED_ROBUST = register_spec(
    PlanSpec(
        "observed_robust",
        "verified_robust's grasp, the insertion corrected by the in-hand view",
        correction="observed",
        needs="simulator",
        base=("verified_robust",),
        colour="#fb9a99",
    )
)
