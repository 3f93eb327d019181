"""The argparse parser of the three CLIs (agent, orchestrator, trainer): no abbreviations,
one-line errors, and a "did you mean" hint for a near-miss flag or subcommand.

    p = StrictParser(prog="orchestrator")   # its subparsers are StrictParsers too
    p.parse_args(["--kil", "robot=3"])      # orchestrator: error: unrecognized arguments:
                                            # --kil robot=3 (did you mean --kill?); exit 2

A flag is taken only as written: ``--kil`` is not ``--kill`` (argparse's ``allow_abbrev``
is off in every parser and subparser).
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from collections.abc import Iterable, Sequence
from typing import Any, NoReturn

_CHOICE = re.compile(r"invalid choice: '([^']*)'")


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """`` (did you mean X?)`` for the closest candidate, or '' when none is close."""
    close = difflib.get_close_matches(word, sorted(set(candidates)), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""


class StrictParser(argparse.ArgumentParser):
    """argparse without abbreviations; `error` prints one line with a hint, exit 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        ns, extras = super().parse_known_args(args, namespace)
        # a subcommand's parser sees its own flags: refuse an unknown one here, where the
        # hint can name this subcommand's flags (argparse leaves it to the top parser)
        flags = [a for a in extras if a.startswith("--") or re.fullmatch(r"-[A-Za-z]", a)]
        if flags:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns, extras

    def hint(self, message: str) -> str:
        """The did-you-mean for an error message: an unknown flag or subcommand."""
        if message.startswith("unrecognized arguments: "):
            for word in message.split(": ", 1)[1].split():
                if word.startswith("-"):
                    return did_you_mean(word.split("=", 1)[0], self._option_strings())
            return ""
        m = _CHOICE.search(message)
        if m is not None:
            choices = [c for a in self._actions if a.choices for c in a.choices]
            return did_you_mean(m.group(1), (str(c) for c in choices))
        return ""

    def _option_strings(self) -> list[str]:
        return [s for a in self._actions for s in a.option_strings if s.startswith("--")]

    def error(self, message: str) -> NoReturn:
        """One line on stderr, exit 2 (no usage dump: ``--help`` shows it)."""
        print(f"{self.prog}: error: {message}{self.hint(message)}", file=sys.stderr)
        sys.exit(2)
