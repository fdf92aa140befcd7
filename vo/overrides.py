"""``--set KEY=VALUE`` overrides with dotted keys, shared by scene files and VO configurations.

An unknown key is an error (never silently ignored); values are parsed as YAML scalars/lists so that
``--set a.b=40``, ``--set a.c=[1, 2]`` and ``--set a.d=true`` give an int, a list and a bool.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from vo.errors import InputError


def parse_assignment(text: str) -> tuple[str, Any]:
    """Split ``"a.b.c=VALUE"`` into the dotted key and the YAML-parsed value."""
    if "=" not in text:
        raise InputError(f"--set {text!r}: expected KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise InputError(f"--set {text!r}: empty key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        raise InputError(f"--set {key}: cannot parse value {raw!r}: {' '.join(str(e).split())}") from None
    return key, value


def apply_overrides(
    data: Mapping[str, Any], assignments: Sequence[str], *, source: str, allow_new: bool = False
) -> dict[str, Any]:
    """Return a deep copy of ``data`` with every ``KEY=VALUE`` of ``assignments`` applied.

    Keys must already exist in ``data`` (the caller passes the document merged with its defaults),
    unless ``allow_new``. ``source`` names the document in error messages.
    """
    out = copy.deepcopy(dict(data))
    for text in assignments:
        key, value = parse_assignment(text)
        node: Any = out
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
                continue
            if not isinstance(node, dict) or (part not in node and not allow_new):
                raise InputError(f"{source}: unknown key {'.'.join(parts[: i + 1])!r} (from --set {key})")
            node = node.setdefault(part, {})
        last = parts[-1]
        if isinstance(node, list) and last.isdigit() and int(last) < len(node):
            node[int(last)] = value
        elif isinstance(node, dict) and (last in node or allow_new):
            node[last] = value
        else:
            raise InputError(f"{source}: unknown key {key!r} (from --set {key})")
    return out
