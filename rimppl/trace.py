"""Trace one execution: every rimppl site (and pyro.sample site) in the order it ran.

A trace records each site's type, name, occurrence, value and log-weight, and builds the
program's data-flow graph: an edge from site A to site B when a value A produced is an argument
of B. The graph is a networkx DiGraph; ``to_dot`` writes Graphviz DOT.

The trace holds references to the values (as Pyro's traces do): under SMC they show the state
after any later in-place resampling. Keep traces short-lived on long runs. A machine run nested
in a handler is its own interpreter's alone, so a trace outside that handler does not record
its sites; enter a trace inside the handler to see them (numbered from 0 in each inner run).

>>> import torch, rimppl as rim
>>> @rim.program
... def rim_loop(x, y, z):
...     for _ in range(2):
...         z = rim.reweight("z", rim.solve("z", x, y, z), z)
...     return rim.generate("y", y, z)
>>> m = rim.Machine(rim_loop, solve=lambda x, y, z: x + y + z, generate=lambda y, z: y + z)
>>> with rim.trace() as tr:
...     _ = m(torch.ones(1), torch.zeros(1), torch.zeros(1))
>>> [s.address for s in tr.sites]
['solve:z#0', 'reweight:z#0', 'solve:z#1', 'reweight:z#1', 'generate:y#0']
>>> sorted(tr.graph().successors("reweight:z#0"))
['reweight:z#1', 'solve:z#1']
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import networkx as nx
import torch
from pyro.poutine.messenger import Messenger

from rimppl.interpreters.containers import tensors

TRACED = ("solve", "generate", "reweight", "sample")
_COLOURS = {"solve": "#d9f2d9", "generate": "#ffe9cc", "reweight": "#f8d7d7", "sample": "#e0e0f8"}


@dataclass
class Site:
    type: str
    name: str
    occurrence: int
    value: Any
    log_weight: torch.Tensor | None
    args: tuple

    @property
    def address(self) -> str:
        return f"{self.type}:{self.name}#{self.occurrence}"


class trace(Messenger):  # noqa: N801 - lower-case like Pyro's handlers
    """Record the sites of what runs inside it (use as a context manager)."""

    def __init__(self) -> None:
        super().__init__()
        self.sites: list[Site] = []
        self._sample_counts: dict[str, int] = {}

    def __enter__(self) -> trace:
        self.sites = []
        self._sample_counts = {}
        super().__enter__()
        return self

    def _postprocess_message(self, msg: dict) -> None:
        if msg["type"] not in TRACED:
            return
        if msg["type"] == "sample":
            occ = self._sample_counts.get(msg["name"], 0)
            self._sample_counts[msg["name"]] = occ + 1
        else:
            occ = msg.get("occurrence", 0)
        self.sites.append(
            Site(msg["type"], msg["name"], occ, msg["value"], msg.get("log_weight"), msg["args"])
        )

    def __getitem__(self, address: str) -> Site:
        for s in self.sites:
            if s.address == address:
                return s
        raise KeyError(f"no site {address!r}; sites: {[s.address for s in self.sites]}")

    def graph(self) -> nx.DiGraph:
        """Data-flow graph: nodes are site addresses, edges run from producer to consumer."""
        g = nx.DiGraph()
        producer: dict[int, str] = {}
        for s in self.sites:
            g.add_node(
                s.address,
                type=s.type,
                name=s.name,
                occurrence=s.occurrence,
                shape=tuple(s.value.shape) if isinstance(s.value, torch.Tensor) else None,
            )
            for a in tensors(s.args):  # inside tuples, dicts and dataclasses alike
                src = producer.get(id(a))
                if src is not None and src != s.address:
                    g.add_edge(src, s.address)
            for v in tensors(s.value):
                producer[id(v)] = s.address
        return g

    def to_dot(self) -> str:
        """The data-flow graph as Graphviz DOT text (colours follow the paper's figures)."""
        g = self.graph()
        lines = ["digraph rim {", "  rankdir=LR;", "  node [shape=box, style=filled];"]
        for node, data in g.nodes(data=True):
            lines.append(f'  "{node}" [fillcolor="{_COLOURS[data["type"]]}"];')
        for a, b in g.edges():
            lines.append(f'  "{a}" -> "{b}";')
        lines.append("}")
        return "\n".join(lines) + "\n"
