"""A trained GDN as the estimate that corrects collected insertions (the IQN's training data).

The data stage cannot import the networks (they train on its datasets); collection takes any
:class:`asmgrasp.data.estimate.EstimateModel`, and this is the GDN's.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from asmgrasp.models.predict import gdn_estimate, load_gdn, model_digest
from asmgrasp.parts.part import Part


@dataclass(frozen=True)
class GdnEstimates:
    """GDN's displacement estimate from what a robot knows before the insertion (the depth image
    before the grasp, the part's pose in it, the commanded grasp)."""

    def digest(self, path: str) -> str:
        return model_digest(path)

    def estimator(self, path: str) -> Callable[[Part, Any, Any], Any]:
        return functools.partial(_estimate, load_gdn(path))


def _estimate(net: Any, part: Part, grasp: Any, result: Any) -> Any:
    return gdn_estimate(net, part, result, grasp)


def estimate_model(estimate: str) -> GdnEstimates | None:
    """What reads a collection's ``--estimate``: None for ``zero`` and ``true``, else a GDN."""
    return None if estimate in ("zero", "true") else GdnEstimates()
