"""Config files as YAML: parsing with the line of every key, ``--set`` overrides, writing.

The schema (``hyperjax.studies.config``) reads a study's data through ``parse_yaml``, which
records the 1-based line of every key path (so that an error names ``file:line``), refuses
duplicate keys, alias bombs and characters YAML does not allow; ``apply_overrides`` applies
the command line's ``key.path=value`` settings; ``dump_yaml`` writes resolved configs and the
stored designs (``hyperjax.studies.designs``) in a stable block style.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

import yaml

from hyperjax.errors import ConfigError

# YAML: a config is small; an alias-expanded document of more nodes than this is refused
MAX_YAML_NODES = 200_000


# ---------------------------------------------------------------- YAML with line numbers


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e-6 (no dot) as a float, as YAML 1.2 does."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)

Path_ = tuple[str | int, ...]


def _node_lines(
    node: yaml.Node, path: Path_, lines: dict[Path_, int], source: str, budget: list | None = None
) -> None:
    """Record the 1-based line of every key path below ``node``; reject duplicate keys.

    ``budget`` counts the nodes visited with aliases expanded: a document that expands to more
    than MAX_YAML_NODES (a YAML alias bomb) is refused before anything uses it.
    """
    budget = [MAX_YAML_NODES] if budget is None else budget
    budget[0] -= 1
    if budget[0] < 0:
        raise ConfigError(
            f"{source}: the YAML expands to more than {MAX_YAML_NODES} values (through "
            "aliases '*name'?); a config is a few hundred values: write it out plainly"
        )
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        seen: dict[Any, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value
            if key in seen:
                raise ConfigError(
                    f"{source}:{key_node.start_mark.line + 1}: duplicate key "
                    f"{format_path((*path, key))!r} (first defined on line {seen[key]})"
                )
            seen[key] = key_node.start_mark.line + 1
            _node_lines(value_node, (*path, key), lines, source, budget)
            lines[(*path, key)] = key_node.start_mark.line + 1
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _node_lines(item, (*path, i), lines, source, budget)


def parse_yaml(text: str, source: str = "<config>") -> tuple[Any, dict[Path_, int]]:
    """Parse YAML text; return (data, {key path: line}). Syntax errors raise ConfigError.

    Example:
        >>> data, lines = parse_yaml("grid:\\n  delay: [0, 1e-2]\\n")
        >>> data["grid"]["delay"], lines[("grid", "delay")]
        ([0, 0.01], 2)
    """
    try:
        loader = _Loader(text)  # checks every character: NUL and control characters fail here
    except yaml.reader.ReaderError as exc:
        raise ConfigError(_reader_message(exc, text, source)) from None
    try:
        node = loader.get_single_node()
        if node is None:
            return None, {}
        data = loader.construct_document(node)
    except RecursionError:
        raise ConfigError(f"{source}: the YAML is nested too deeply to be a config") from None
    except yaml.reader.ReaderError as exc:
        raise ConfigError(_reader_message(exc, text, source)) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        problem = exc.problem or "invalid YAML"
        context = f" ({exc.context})" if exc.context else ""
        raise ConfigError(f"{where}: YAML syntax error: {problem}{context}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: YAML error: {exc}") from None
    finally:
        loader.dispose()
    lines: dict[Path_, int] = {}
    try:
        _node_lines(node, (), lines, source)
    except RecursionError:
        raise ConfigError(f"{source}: the YAML is nested too deeply to be a config") from None
    return data, lines


def _reader_message(exc: yaml.reader.ReaderError, text: str, source: str) -> str:
    """Where and which character YAML refused (a NUL, a control character)."""
    before = text[: exc.position]
    line, column = before.count("\n") + 1, exc.position - (before.rfind("\n") + 1) + 1
    char = exc.character if isinstance(exc.character, str) else chr(exc.character)
    return (
        f"{source}:{line}:{column}: the character {char!r} (#x{ord(char):04x}) is not allowed "
        "in YAML; a config is plain text: remove it or save the file again as UTF-8 text"
    )


def format_path(path: Iterable[str | int]) -> str:
    """Return a key path as written in messages: ``solvers[1].v_min``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "<root>"


def _split_path(key: str) -> list[str | int]:
    """Split ``a.b[1].c`` or ``a.b.1.c`` into ['a', 'b', 1, 'c']."""
    parts: list[str | int] = []
    for token in key.replace("[", ".").replace("]", "").split("."):
        if token == "":
            raise ConfigError(f"--set {key!r}: empty key in the path")
        parts.append(int(token) if token.isdigit() else token)
    return parts


def apply_overrides(data: dict, overrides: Sequence[str], lines: dict[Path_, int]) -> dict:
    """Apply ``key.path=value`` overrides in place (value read as YAML: scalar, list or map).

    Missing mapping keys are created (the schema then rejects unknown ones); list indices must
    exist. Overridden paths are marked in ``lines`` so that messages say '--set'.
    """
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key.path=value")
        key, raw = item.split("=", 1)
        path = _split_path(key.strip())
        try:
            value = yaml.load(raw, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
        except (yaml.YAMLError, RecursionError) as exc:
            why = "nested too deeply" if isinstance(exc, RecursionError) else exc
            raise ConfigError(f"--set {key}: cannot read {raw!r} as YAML ({why})") from None
        node: Any = data
        for depth, part in enumerate(path):
            last = depth == len(path) - 1
            where = format_path(path[: depth + 1])
            if isinstance(node, list):
                if not isinstance(part, int) or not -len(node) <= part < len(node):
                    raise ConfigError(
                        f"--set {key}: {where}: no such list index (length {len(node)})"
                    )
            elif isinstance(node, dict):
                if isinstance(part, int):
                    raise ConfigError(
                        f"--set {key}: {format_path(path[:depth])} is a mapping, not a list"
                    )
                if not last and part not in node:
                    node[part] = {}
            else:
                raise ConfigError(
                    f"--set {key}: {format_path(path[:depth])} is a value, not a section"
                )
            if last:
                node[part] = value
            else:
                node = node[part]
        lines[tuple(path)] = -1
        for sub in [p for p in lines if p[: len(path)] == tuple(path) and len(p) > len(path)]:
            lines[sub] = -1  # sub-keys now come from the override
    return data


def dump_yaml(data: Any) -> str:
    """Return data as block-style YAML in the key order given."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
