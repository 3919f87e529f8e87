"""`--set` overrides: "key.path=value" strings (values parsed as TOML, bare words as strings) or a
{"key.path": value} dict applied to a copy of the raw scene dict before validation."""
from __future__ import annotations

import copy
import re
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ..errors import SceneError
from .validation import _describe, _join, _one_line


def apply_overrides(data: dict, overrides, path) -> dict:
    """Return a copy of `data` with overrides set: ["a.b=value", ...] (values parsed as TOML,
    bare words as strings) or {"a.b": value}. Paths index arrays: "fluid_blocks.0.velocity"."""
    data = copy.deepcopy(data)
    for key, value in _override_items(overrides, path):
        _set_path(data, _split_key(key, path), value, path)
    return data


def _override_items(overrides, path) -> list:
    if not overrides:
        return []
    if isinstance(overrides, dict):
        return [(str(k), v) for k, v in overrides.items()]
    if isinstance(overrides, str):
        overrides = [overrides]
    items = []
    for text in overrides:
        if not isinstance(text, str) or "=" not in text:
            raise SceneError(path, "--set", _one_line(f"expected key.path=value, got {text!r}"))
        key, _, value = text.partition("=")
        items.append((key.strip(), _parse_value(value.strip())))
    return items


def _parse_value(text: str):
    """A TOML value, or the text itself when it is not one (so `solver.name=wcsph` works)."""
    try:
        parsed = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if len(parsed) == 1 else text


def _split_key(key: str, path) -> list:
    segs = re.sub(r"\[(\d+)\]", r".\1", key).split(".")
    if not key or any(not s.strip() for s in segs):
        raise SceneError(path, "--set", _one_line(f"expected key.path=value, got bad key path {key!r}"))
    return [s.strip() for s in segs]


def _set_path(data: dict, segs: list, value, path) -> None:
    node, shown = data, ""
    for i, seg in enumerate(segs):
        last = i == len(segs) - 1
        if isinstance(node, dict):
            if last:
                node[seg] = value
                return
            if seg not in node:
                if segs[i + 1].isdigit():
                    raise SceneError(path, _join(shown, seg), "cannot index a missing array")
                node[seg] = {}
            node, shown = node[seg], _join(shown, seg)
        elif isinstance(node, list):
            if not seg.isdigit():
                raise SceneError(path, shown, f"is an array: expected an index, got {seg!r}")
            idx = int(seg)
            if idx >= len(node):
                raise SceneError(path, shown, f"index {idx} out of range ({len(node)} entries)")
            if last:
                node[idx] = value
                return
            node, shown = node[idx], f"{shown}[{idx}]"
        else:
            raise SceneError(path, shown, f"cannot set {seg!r} inside {_describe(node)}")
