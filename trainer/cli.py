"""Turn a typed dataclass into argparse flags: one --flag per field, with its default."""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def arg(default: Any, help: str) -> Any:
    """One option of a subcommand's config dataclass, declared once: its default and its
    one-line help (the field's metadata, read by `add_dataclass_args`)."""
    return dataclasses.field(default=default, metadata={"help": help})


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type) -> None:
    """One --flag per field of ``cls``, each declared with `arg` (a field without help is
    an error: every flag has its help line)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        typ = hints[f.name]
        default = f.default
        if not f.metadata.get("help"):
            raise TypeError(f"{cls.__name__}.{f.name}: declare it with trainer.cli.arg (no help)")
        help_ = f"{f.metadata['help']} (default: {default!r})"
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
