"""Run a team of gnn-agent processes from a topology file, inject faults, report lambda_2."""

import orchestrator._startup  # noqa: F401 - first: the CLI's Ctrl-C before the run exists
from orchestrator.faults import Delay, Drop, Kill, Partition, Stall
from orchestrator.formats import load_topology
from orchestrator.results.summary import RunSummary, Summary, load_summary
from orchestrator.team import Team
from orchestrator.topology import Robot, Topology, TopologyError

__all__ = [
    "Delay",
    "Drop",
    "Kill",
    "Partition",
    "Robot",
    "RunSummary",
    "Stall",
    "Summary",
    "Team",
    "Topology",
    "TopologyError",
    "load_summary",
    "load_topology",
]
