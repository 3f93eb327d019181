"""Turn a typed dataclass into argparse flags: one --flag per field, with its default."""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def _field_help(cls: type, name: str) -> str:
    """The trailing ``# comment`` on the field's line in the class source, if any."""
    import inspect

    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return ""
    for line in src.splitlines():
        stripped = line.strip()
        if stripped.startswith(f"{name}:") and "#" in stripped:
            return stripped.split("#", 1)[1].strip()
    return ""


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        typ = hints[f.name]
        default = f.default
        help_ = f"{_field_help(cls, f.name)} (default: {default!r})"
        if typ is bool:
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=default, help=help_
            )
        elif typing.get_origin(typ) is tuple:
            inner = typing.get_args(typ)[0]
            parser.add_argument(flag, type=inner, nargs="+", default=default, help=help_)
        else:
            parser.add_argument(flag, type=typ, default=default, help=help_)


def dataclass_from_args(cls: type[T], ns: argparse.Namespace) -> T:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        value = getattr(ns, f.name)
        kw[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**kw)


def print_table(table: str, csv_path: str, write_csv: Any) -> None:
    """Print a subcommand's table; with a CSV path, also write the rows there and say so."""
    print(table)
    if csv_path:
        write_csv(csv_path)
        print(f"wrote {csv_path}")
