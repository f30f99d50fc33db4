"""Configs: frozen dataclasses loaded from YAML and validated on load.

A wrong key, a wrong type or a value out of range is one `InputError` naming
the file, the line and the dotted field. Range checks live in field metadata
(`bounded(default, lo=..., hi=...)`, `choice(default, *options)`), so the
dataclass is the whole schema.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from ttjax.errors import InputError


def bounded(default, *, lo=None, hi=None, lo_open=False, hi_open=False, doc: str = ""):
    """A dataclass field whose value must lie in [lo, hi] (open ends on request)."""
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open,
                                                        "hi_open": hi_open, "doc": doc})


def choice(default, *options, doc: str = ""):
    """A dataclass field whose value must be one of `options`."""
    return dataclasses.field(default=default, metadata={"choices": tuple(options), "doc": doc})


def nested(cls):
    """A nested dataclass field defaulting to `cls()`."""
    return dataclasses.field(default_factory=cls)


# ---------------------------------------------------------------- YAML with lines
class _LineLoader(yaml.SafeLoader):
    pass


def _construct_mapping(loader, node, deep=False):
    mapping = {}
    lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in mapping:
            raise InputError(f"duplicate key '{key}'", file=getattr(loader, "_file", None),
                             line=key_node.start_mark.line + 1)
        mapping[key] = loader.construct_object(value_node, deep=True)
        lines[key] = key_node.start_mark.line + 1
    return _Mapping(mapping, lines)


class _Mapping(dict):
    """A dict that remembers the YAML line of each key."""

    def __init__(self, data, lines):
        super().__init__(data)
        self.lines = lines


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_yaml(path: str | Path) -> dict:
    from ttjax.errors import read_text

    path = Path(path)
    if not path.is_file() and not path.is_dir():
        raise InputError("config file not found", file=str(path))
    text = read_text(path, what="YAML config")
    loader = _LineLoader(text)
    loader._file = str(path)
    try:
        data = loader.get_single_data()
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise InputError(f"not valid YAML ({getattr(err, 'problem', err)})", file=str(path),
                         line=(mark.line + 1) if mark else None) from None
    finally:
        loader.dispose()
    if data is None:
        data = _Mapping({}, {})
    if not isinstance(data, dict):
        raise InputError("top level must be a mapping of keys to values", file=str(path), line=1)
    return data


# ---------------------------------------------------------------- overrides
def apply_overrides(data: dict, overrides: list[str] | None, *, source: str = "--set") -> dict:
    """Apply `key.sub=value` strings (values parsed as YAML scalars) to `data`."""
    for item in overrides or []:
        if "=" not in item:
            raise InputError(f"'{item}' is not key=value", file=source)
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        node = data
        parts = key.strip().split(".")
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], dict):
                node[p] = _Mapping({}, {})
            node = node[p]
        node[parts[-1]] = value
        if isinstance(node, _Mapping):
            node.lines[parts[-1]] = None
    return data


# ---------------------------------------------------------------- dataclass build
def _is_dataclass_type(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _check_type(value, tp, where):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _check_type(value, a, where)
            except InputError as e:  # try the next member
                errors.append(e)
        raise errors[0]
    if origin is typing.Literal:
        if value not in args:
            raise InputError(f"must be one of {list(args)}, got {value!r}", **where)
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise InputError(f"must be a list, got {value!r}", **where)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise InputError(f"must have {len(args)} entries, got {len(value)}", **where)
            return tuple(_check_type(v, a, where) for v, a in zip(value, args))
        inner = args[0] if args else Any
        out = [_check_type(v, inner, where) for v in value]
        return tuple(out) if origin is tuple else out
    if tp is bool:
        if not isinstance(value, bool):
            raise InputError(f"must be true or false, got {value!r}", **where)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"must be an integer, got {value!r}", **where)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"must be a number, got {value!r}", **where)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise InputError(f"must be a string, got {value!r}", **where)
        return value
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            raise InputError(f"must be a mapping, got {value!r}", **where)
        return dict(value)
    return value


def _check_meta(value, meta, where):
    if "choices" in meta and value not in meta["choices"]:
        raise InputError(f"must be one of {list(meta['choices'])}, got {value!r}", **where)
    lo, hi = meta.get("lo"), meta.get("hi")
    vals = value if isinstance(value, (tuple, list)) else (value,)
    for v in vals:
        if not isinstance(v, (int, float)):
            continue
        if lo is not None and (v < lo or (meta.get("lo_open") and v == lo)):
            op = ">" if meta.get("lo_open") else ">="
            raise InputError(f"must be {op} {lo}, got {v!r}", **where)
        if hi is not None and (v > hi or (meta.get("hi_open") and v == hi)):
            op = "<" if meta.get("hi_open") else "<="
            raise InputError(f"must be {op} {hi}, got {v!r}", **where)


def from_dict(cls, data: dict, *, file: str | None = None, prefix: str = ""):
    """Build dataclass `cls` from a (YAML) mapping, validating every field."""
    if not isinstance(data, dict):
        raise InputError(f"must be a mapping, got {data!r}", file=file, field=prefix or None)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    lines = getattr(data, "lines", {})
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise InputError(f"unknown key (known: {known})", file=file, line=lines.get(key),
                             field=f"{prefix}{key}")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        where = dict(file=file, line=lines.get(name), field=f"{prefix}{name}")
        tp = hints[name]
        value = data[name]
        if _is_dataclass_type(tp):
            kwargs[name] = from_dict(tp, value, file=file, prefix=f"{prefix}{name}.")
            continue
        value = _check_type(value, tp, where)
        _check_meta(value, f.metadata, where)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as err:
        if isinstance(err, InputError):
            raise
        raise InputError(str(err), file=file, field=prefix.rstrip(".") or None) from None


def to_dict(obj) -> dict:
    """A plain, YAML/JSON-friendly dict of a (nested) config dataclass."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out


def load(cls, path: str | Path, overrides: list[str] | None = None):
    """Load YAML `path` into dataclass `cls`, applying `--set key=value` overrides."""
    data = apply_overrides(load_yaml(path), overrides)
    return from_dict(cls, data, file=str(path))
