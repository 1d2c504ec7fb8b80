"""The trained model a collection of insertions may correct its estimates with, as collection sees it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from asmgrasp.errors import InputError
from asmgrasp.parts.part import Part


class EstimateModel(Protocol):
    """A trained model whose displacement estimate corrects the insertions, as collection needs it:
    the networks sit above this stage, so the orchestration that collects with one passes it in
    (:class:`asmgrasp.pipeline.estimates.GdnEstimates`). It must pickle (it travels to the workers)."""

    def digest(self, path: str) -> str:
        """The identity of the model at ``path`` (a collection resumes only with the same model)."""
        ...

    def estimator(self, path: str) -> Callable[[Part, Any, Any], Any]:
        """The model at ``path`` (InputError if it is not one) as ``f(part, grasp, grasp_result) -> Displacement``."""
        ...


def needed_model(model: EstimateModel | None, estimate: str) -> EstimateModel:
    """``model``, which reads the estimate ``estimate`` names; InputError saying where one comes from where there is none."""
    if model is None:
        raise InputError(
            f"estimate {estimate!r} names a model: collecting with a model's estimate runs through "
            "asmgrasp.pipeline.estimates (as `asmgrasp collect insertions --estimate MODEL_DIR` does)"
        )
    return model
