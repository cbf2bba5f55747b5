"""Findings about a YAML document (a profile, a scenario): the path in YAML notation, its
line, the offending value and the rule, collected from pydantic and from the composed node
tree, so that every error can say where it is."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml
from pydantic import ValidationError


@dataclass(frozen=True, slots=True)
class Issue:
    """One finding about a profile: ``path`` in YAML notation, the rule and the value."""

    path: str
    rule: str
    value: Any = None
    severity: str = "error"
    line: int | None = None

    def __str__(self) -> str:
        where = self.path or "<root>"
        if self.line is not None:
            where += f" (line {self.line})"
        value = "" if self.value is None else f" [value: {_short(self.value)}]"
        return f"{self.severity}: {where}: {self.rule}{value}"


class ProfileError(ValueError):
    """A profile that must not be used; ``issues`` lists every error found."""

    def __init__(self, source: str, issues: list[Issue]) -> None:
        self.source = source
        self.issues = issues
        lines = "\n".join(f"  {issue}" for issue in issues)
        super().__init__(f"{source}: {len(issues)} error(s)\n{lines}")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def format_path(loc: tuple[Any, ...]) -> str:
    """('cables', 3, 'winch', 'drum_radius_m') → 'cables[3].winch.drum_radius_m'."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def line_index(text: str) -> dict[str, int]:
    """YAML path → 1-based line of its key or item, from the composed node tree."""
    index: dict[str, int] = {}

    def walk(node: yaml.Node, path: str) -> None:
        index.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                child = f"{path}.{key.value}" if path else str(key.value)
                index[child] = key.start_mark.line + 1
                walk(value, child)
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                walk(item, f"{path}[{i}]")

    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return index
    if root is not None:
        walk(root, "")
    return index


def pydantic_issues(error: ValidationError) -> list[Issue]:
    issues = []
    for item in error.errors(include_url=False):
        loc = tuple(p for p in item["loc"] if not (isinstance(p, str) and p.startswith("function")))
        kind = item["type"]
        if kind == "extra_forbidden":
            rule = "unknown key (not part of the profile schema)"
        elif kind == "missing":
            rule = "required field missing"
        else:
            rule = item["msg"]
        value = None if kind == "missing" else item.get("input")
        issues.append(Issue(format_path(loc), rule, value))
    return issues


def nearest_line(lines: dict[str, int], path: str) -> int | None:
    while path:
        if path in lines:
            return lines[path]
        cut = max(path.rfind("."), path.rfind("["))
        path = path[:cut] if cut > 0 else ""
    return None
