"""Topology files: the three formats, every validation error, generators, shipped files."""

from __future__ import annotations

import json
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from orchestrator.formats import load_topology
from orchestrator.generate import grid, line, random_geometric, ring
from orchestrator.topology import Topology, TopologyError

REPO = Path(__file__).resolve().parents[2]
SHIPPED = ["ring10", "line10", "grid3x3", "rgg10", "rgg50"]


def write(tmp_path: Path, name: str, content: object) -> Path:
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def test_our_format_reads_ids_positions_endpoints(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "t.json",
        {
            "format": "gnnl2-topology",
            "version": 1,
            "name": "tri",
            "robots": [0, {"id": "b", "pos": [1, 2]}, {"id": "c", "endpoint": "tcp/10.0.0.5:7447"}],
            "links": [[0, "b"], ["b", "c"], ["c", 0]],
            "meta": {"anything": [1, 2]},
        },
    )
    topo = load_topology(path)
    assert topo.ids == ("0", "b", "c") and topo.name == "tri"
    assert topo.robot("b").pos == (1.0, 2.0) and topo.robot("c").endpoint == "tcp/10.0.0.5:7447"
    assert topo.neighbors("b") == ("0", "c") and topo.lambda2() == pytest.approx(3.0)


def test_networkx_node_link_and_edge_list_read_the_same_graph(tmp_path: Path) -> None:
    g = nx.petersen_graph()
    data = nx.node_link_data(g, edges="links")
    from_nl = load_topology(write(tmp_path, "p.json", data))
    lines = "# petersen\n" + "\n".join(f"{a} {b} {{}}" for a, b in g.edges) + "\n"
    from_el = load_topology(write(tmp_path, "p.edges", lines))
    want = float(sorted(np.linalg.eigvalsh(nx.laplacian_matrix(g).toarray()))[1])
    assert len(from_nl) == len(from_el) == 10
    assert from_nl.lambda2() == pytest.approx(want) == from_el.lambda2()


def test_edge_list_with_commas_and_lone_ids(tmp_path: Path) -> None:
    topo = load_topology(write(tmp_path, "e.txt", "a,b\nb c  # comment\n\nc\n"))
    assert topo.ids == ("a", "b", "c") and topo.links == (("a", "b"), ("b", "c"))


BAD = [
    ({"robots": [0, 1], "links": [[0, 2]]}, "unknown robot '2'"),
    ({"robots": [0, 1], "links": [[0, 1], [1, 1]]}, "self-loop"),
    ({"robots": [0, 1], "links": [[0, 1], [1, 0]]}, "duplicate link 1-0"),
    ({"robots": [0, 0, 1], "links": [[0, 1]]}, "duplicate robot id '0'"),
    ({"robots": [], "links": []}, "empty"),
    ({"robots": [0], "links": []}, "at least 2 robots"),
    ({"robots": [0, 1, 2, 3], "links": [[0, 1], [2, 3]]}, "disconnected (2 components"),
    ({"robots": [0, 1], "links": [[0, 1]], "colour": 1}, "unknown key(s) ['colour']"),
    ({"robots": [{"id": 0, "speed": 1}, 1], "links": [[0, 1]]}, "unknown key(s) ['speed']"),
    ({"robots": ["a b", 1], "links": []}, "'a b' is not valid"),
    ({"robots": ["a\n", 1], "links": []}, "'a\\n' is not valid"),  # `$` before a newline
    ({"robots": [0, 1], "links": [[0]]}, "expected [id, id]"),
    ({"robots": [{"id": 0, "pos": [1]}, 1], "links": [[0, 1]]}, "has pos [1]"),
    ({"robots": [{"id": 0, "endpoint": "7447"}, 1], "links": [[0, 1]]}, "has endpoint"),
    (
        {"robots": [{"id": 0, "endpoint": "tcp/10.0.0.5:7447\n"}, 1], "links": [[0, 1]]},
        "has endpoint",
    ),
    ({"links": [[0, 1]]}, "missing 'robots'"),
    ({"robots": [0, 1], "links": [[0, 1]], "version": 3}, "version 3"),
    (
        {"nodes": [{"id": 0}, {"id": 1}], "links": [{"source": 0, "target": 1, "w": 2}]},
        "unweighted",
    ),
    ({"directed": True, "nodes": [{"id": 0}], "links": []}, "directed"),
]


@pytest.mark.parametrize(("content", "problem"), BAD)
def test_bad_files_raise_one_line_naming_file_and_problem(
    tmp_path: Path, content: object, problem: str
) -> None:
    path = write(tmp_path, "bad.json", content)
    with pytest.raises(TopologyError) as err:
        load_topology(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and problem in msg and "\n" not in msg


@pytest.mark.parametrize(
    ("name", "content", "problem"),
    [
        ("m.json", '{"robots": [0, 1], "links": [[0, 1]]', "malformed JSON at line 1"),
        ("e.txt", "0 1 2\n", "line 1: expected 'a b'"),
        ("missing.json", None, "cannot read"),
    ],
)
def test_malformed_and_missing_files(
    tmp_path: Path, name: str, content: str | None, problem: str
) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    with pytest.raises(TopologyError, match=problem):
        load_topology(path)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_topologies_load_and_match_networkx(name: str) -> None:
    topo = load_topology(REPO / "topologies" / f"{name}.json")
    g = nx.Graph(list(topo.links))
    assert topo.is_connected() and all(r.pos is not None for r in topo.robots)
    assert topo.lambda2() == pytest.approx(sorted(nx.laplacian_spectrum(g))[1], abs=1e-9)


def test_generators_and_round_trip(tmp_path: Path) -> None:
    assert ring(6).lambda2() == pytest.approx(1.0)
    assert len(line(5).links) == 4 and len(grid(3, 4).links) == 17
    topo = random_geometric(12, 0.45, seed=3)
    again = load_topology(topo.write(tmp_path / "r.json"))
    assert (again.robots, again.links) == (topo.robots, topo.links)
    assert again.meta["generator"] == "rgg" and again.source == str(tmp_path / "r.json")
    assert random_geometric(12, 0.45, seed=3) == topo != random_geometric(12, 0.45, seed=4)


def test_random_geometric_links_follow_the_range() -> None:
    topo = random_geometric(30, 0.3, seed=1)
    pos = {r.id: np.array(r.pos) for r in topo.robots}
    for a in topo.ids:
        for b in topo.ids:
            if a < b:
                assert topo.has_link(a, b) == (np.linalg.norm(pos[a] - pos[b]) < 0.3)


def test_without_gives_the_surviving_topology() -> None:
    topo = line(4)
    rest = topo.without(["1"])
    assert rest.ids == ("0", "2", "3") and not rest.is_connected() and rest.lambda2() == 0.0
    assert Topology.build(["a", "b"], [["a", "b"]]).lambda2() == pytest.approx(2.0)
