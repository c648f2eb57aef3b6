"""Nested-dataclass configs: one typed tree is the CLI defaults, the saved record and the cache key.

Convention: every dataclass field carries an attribute docstring (a string literal right after it)
stating units and, where there is one, the paper's value. A node may define ``check(where)`` that
raises ``ConfigError`` naming the first field out of range (``require``); ``with_overrides`` runs
every node's check (``check_tree``), so an override never reaches an estimator unchecked.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hybrid_tio.core import atomic
from hybrid_tio.core.errors import ConfigError

C = TypeVar("C")


def to_dict(cfg: Any) -> Any:
    """Dataclass tree -> plain dict (YAML/JSON-safe)."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {str(k): to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, Path):
        return str(cfg)
    return cfg


def from_dict(cls: type[C], data: dict | None, where: str = "config") -> C:
    """Plain dict -> dataclass ``cls``; unknown keys raise ``ConfigError`` naming the key path."""
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        tp, val = hints[f.name], data[f.name]
        kwargs[f.name] = _coerce(tp, val, f"{where}.{f.name}")
    return cls(**kwargs)


def _coerce(tp: Any, val: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, val, where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if val is None:
            return None
        return _coerce(args[0], val, where) if len(args) == 1 else val
    if origin is typing.Literal:
        if val not in typing.get_args(tp):
            raise ConfigError(f"{where}: {val!r} not one of {typing.get_args(tp)}")
        return val
    if origin in (list, tuple):
        if not isinstance(val, (list, tuple)):
            raise ConfigError(f"{where}: expected a list")
        args = typing.get_args(tp)
        inner = args[0] if args else Any
        typed = inner is not Any and inner is not Ellipsis
        seq = [_coerce(inner, v, f"{where}[{i}]") if typed else v for i, v in enumerate(val)]
        return tuple(seq) if origin is tuple else seq
    if tp is float:
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {val!r}")
        return float(val)
    if tp is int:
        if isinstance(val, bool) or not isinstance(val, int):
            raise ConfigError(f"{where}: expected an integer, got {val!r}")
        return val
    if tp is bool:
        if not isinstance(val, bool):
            raise ConfigError(f"{where}: expected true/false, got {val!r}")
        return val
    if tp is str:
        if not isinstance(val, str):
            raise ConfigError(f"{where}: expected a string, got {val!r}")
        return val
    if tp is Path:
        return Path(val)
    return val


def save_yaml(path: str | Path, cfg: Any) -> None:
    """Write the config tree as YAML, atomically."""
    atomic.write_text(path, yaml.safe_dump(to_dict(cfg), sort_keys=False))


def load_yaml(path: str | Path, cls: type[C]) -> C:
    """Read a YAML config (``yaml.safe_load``) into ``cls``."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return from_dict(cls, data, str(path))


def config_hash(cfg: Any, *extra: str) -> str:
    """Stable short hash of a config tree plus extra strings (e.g. a code revision): a cache key."""
    blob = json.dumps(to_dict(cfg), sort_keys=True, default=str) + "|".join(extra)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass's fields (used for CLI help and docs)."""
    import ast
    import inspect
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs: dict[str, str] = {}
    for a, b in itertools.pairwise(body):
        is_field = isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
        is_doc = isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)
        if is_field and is_doc:
            docs[a.target.id] = " ".join(b.value.value.split())
    return docs


Rule = tuple[str, bool, str]
"""(field name, holds, what the field must be), e.g. ``("lag_s", self.lag_s > 0, "must be > 0 s")``."""


def require(node: Any, where: str, rules: Iterable[Rule]) -> None:
    """Raise ``ConfigError`` for the first rule that does not hold, naming ``where.field`` and its value."""
    for name, holds, why in rules:
        if not holds:
            raise ConfigError(f"{where}.{name} = {getattr(node, name)!r}: {why}")


def positive(node: Any, *names: str) -> list[Rule]:
    """Rules ``field > 0`` for each of ``names`` (NaN fails too)."""
    return [(n, getattr(node, n) > 0, "must be > 0") for n in names]


def check_tree(cfg: Any, where: str) -> None:
    """Run ``check(where)`` of every dataclass node of ``cfg`` that has one, children first, each with its
    dotted path (``where.child``)."""
    if not dataclasses.is_dataclass(cfg):
        return
    for f in dataclasses.fields(cfg):
        check_tree(getattr(cfg, f.name), f"{where}.{f.name}")
    check = getattr(cfg, "check", None)
    if callable(check):
        check(where)


def describe(cfg: Any, indent: str = "") -> str:
    """The tree as YAML with each field's docstring (``field_docs``) as a trailing comment."""
    docs = field_docs(type(cfg))
    lines = []
    for f in dataclasses.fields(cfg):
        value, doc = getattr(cfg, f.name), docs.get(f.name)
        comment = f"  # {doc}" if doc else ""
        if dataclasses.is_dataclass(value):
            lines.append(f"{indent}{f.name}:{comment}")
            lines.append(describe(value, indent + "  "))
        else:
            scalar = yaml.safe_dump(to_dict(value), default_flow_style=True, width=10**6).strip()
            scalar = scalar.removesuffix("...").strip()
            lines.append(f"{indent}{f.name}: {scalar}{comment}")
    return "\n".join(lines)


def parse_key_values(items: Iterable[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` items as ``{KEY: VALUE}`` (both stripped; VALUE may hold ``=``); ``ValueError`` naming
    the first item without ``=``."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"{item!r} is not KEY=VALUE")
        key, value = item.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def with_overrides(cfg: C, params: dict[str, Any] | None, where: str = "params") -> C:
    """A copy of ``cfg`` with dotted-key overrides applied, e.g. ``{"smoother.lag_s": 3.0}``.

    String values (from ``--set KEY=VALUE``) are read as YAML scalars (``3`` -> 3, ``true`` -> True,
    ``null`` -> None); the result is typed through ``from_dict`` and range-checked (``check_tree``),
    so a bad key or value raises ``ConfigError`` naming the key.
    """
    tree = to_dict(cfg)
    for key, value in (params or {}).items():
        if isinstance(value, str):
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                raise ConfigError(f"{where}: {key}={value!r} is not a valid value") from None
        node = tree
        parts = str(key).split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise ConfigError(f"{where}: {key!r} is not a field of {type(cfg).__name__}")
            node = node[p]
        if parts[-1] not in node:
            raise ConfigError(f"{where}: unknown key {key!r}; allowed here: {sorted(node)}")
        node[parts[-1]] = value
    out = from_dict(type(cfg), tree, where)
    check_tree(out, where)
    return out
