"""--set KEY=VALUE: dotted keys, YAML values, unknown keys rejected."""

from __future__ import annotations

import pytest

from vo.errors import InputError
from vo.overrides import apply_overrides, parse_assignment

DOC = {"frontend": {"grid_cell_px": 30, "fb_max_px": 0.2}, "lidar": {"enabled": True}, "list": [1, 2]}


def test_values_are_typed_and_input_is_not_mutated():
    out = apply_overrides(DOC, ["frontend.grid_cell_px=40", "lidar.enabled=false", "list.1=5"], source="cfg")
    assert out["frontend"]["grid_cell_px"] == 40
    assert out["lidar"]["enabled"] is False
    assert out["list"] == [1, 5]
    assert DOC["frontend"]["grid_cell_px"] == 30


@pytest.mark.parametrize(
    "assignment", ["frontend.grid_cel_px=40", "backend.x=1", "frontend.grid_cell_px.x=1"]
)
def test_unknown_key_is_an_error_naming_it(assignment):
    with pytest.raises(InputError, match="cfg: unknown key"):
        apply_overrides(DOC, [assignment], source="cfg")


@pytest.mark.parametrize("text", ["novalue", "=3", "a..b=1"])
def test_malformed_assignment(text):
    with pytest.raises(InputError):
        parse_assignment(text)
