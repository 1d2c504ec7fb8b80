"""One registry helper for part families, tasks and noise models: the same lookups, the same
one-line refusal naming the choices, a name registered once."""

from __future__ import annotations

import pytest

from asmgrasp.errors import InputError
from asmgrasp.registry import Registry


def test_a_registry_keeps_order_refuses_a_second_entry_and_names_the_choices() -> None:
    r: Registry[int] = Registry("widget", {"a": 1, "b": 2})
    assert list(r) == ["a", "b"] and r.lookup("b") == 2 and "a" in r
    with pytest.raises(ValueError, match="a widget named 'a' is registered already"):
        r.register("a", 3)
    with pytest.raises(InputError, match=r"^unknown widget 'c'; expected one of a, b$"):
        r.lookup("c")
    with pytest.raises(InputError, match=r"^unknown widget \['a'\]; expected one of x, a, b$"):
        r.lookup(["a"], also=("x",))  # type: ignore[arg-type]  # a parsed file's list
    r.unregister("a")
    r.unregister("a")  # gone already: nothing to do
    assert list(r) == ["b"]


def test_families_tasks_and_noise_models_answer_an_unknown_name_alike() -> None:
    from asmgrasp.parts.registry import get_family
    from asmgrasp.sim.noise import get_noise_model
    from asmgrasp.tasks import get_task

    with pytest.raises(InputError, match=r"^unknown family 'cog'; expected one of bracket, gear, shape$"):
        get_family("cog")
    with pytest.raises(InputError, match=r"^unknown task 'peg'; expected one of corner, pegs, slots$"):
        get_task("peg")
    with pytest.raises(InputError, match=r"^unknown noise model 'loud'; expected one of default, exact$"):
        get_noise_model("loud")
