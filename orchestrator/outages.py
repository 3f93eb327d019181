"""What happened to each host's worker during a ``--hosts`` run, one line per host.

    links = Outages()
    links.lost("h2", now)           # its alive token went (zenoh's thread)
    links.back("h2", now)           # ... and came back (zenoh dialled the router again)
    links.exited("h2", rc, now, last_line)  # its launcher ended while the run went on
    links.lines(t0, placed)         # host -> ("host h2: ...", robots counted killed)

A worker whose token goes while its launcher still runs has lost its link to the router,
not its robots: they run on and keep their own links, and the worker reports every fork
and exit again once it is back (orchestrator/worker.py). Only a launcher that ended takes
its host's robots with it (its worker kills them as it ends).
"""

from __future__ import annotations

from collections.abc import Mapping


class Outages:
    """Each host's losses of its router link and its launcher's exit (module docstring)."""

    def __init__(self) -> None:
        self.spans: dict[str, list[list[float | None]]] = {}  # host -> [[lost, back|None]]
        self.ended: dict[str, tuple[int, float, str]] = {}  # host -> (status, when, last line)

    def lost(self, host: str, now: float) -> None:
        self.spans.setdefault(host, []).append([now, None])

    def back(self, host: str, now: float) -> None:
        spans = self.spans.get(host)
        if spans and spans[-1][1] is None:
            spans[-1][1] = now

    def exited(self, host: str, rc: int, now: float, last_line: str) -> None:
        self.ended.setdefault(host, (rc, now, last_line))

    def lines(
        self, t0: float, placed: Mapping[str, list[str]]
    ) -> dict[str, tuple[str, tuple[str, ...]]]:
        """Host -> its line and the robots it counts killed, for the hosts that lost their
        link or their worker; times in seconds after ``t0`` (the start signal)."""
        out = {}
        for host in sorted(set(self.spans) | set(self.ended)):
            spans = self.spans.get(host, [])
            if host in self.ended and spans and spans[-1][1] is None:
                spans = spans[:-1]  # the link that went with the worker: its exit says it
            parts = [self._link_part(spans, t0)] if spans else []
            killed: tuple[str, ...] = ()
            if host in self.ended:
                rc, when, last = self.ended[host]
                killed = tuple(placed.get(host, []))
                parts.append(f"its worker exited with status {rc} at {when - t0:.1f} s "
                             f"({last}): its {len(killed)} robot(s) counted killed")  # fmt: skip
            out[host] = (f"host {host}: " + "; ".join(parts), killed)
        return out

    @staticmethod
    def _link_part(spans: list[list[float | None]], t0: float) -> str:
        at = ", ".join(f"{lost - t0:.1f}" for lost, _ in spans if lost is not None)
        took = [back - lost for lost, back in spans if back is not None and lost is not None]
        what = "its worker's link to the router was lost"
        if len(spans) == 1:
            what += f" at {at} s after the start signal"
        else:
            what += f" {len(spans)} times (at {at} s after the start signal)"
        if spans[-1][1] is None:
            return what + " and not back by the end of the run (its launcher still ran)"
        if len(spans) == 1:
            return what + f" and back {took[0]:.1f} s later"
        return what + f", back each time within {max(took):.1f} s"
