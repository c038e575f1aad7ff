"""Traces record every site and build the program's data-flow graph."""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import pytest
import torch
from torch.distributions import Normal

import rimppl as rim


@rim.program
def rim_loop(x, y, z, *, cycles=2, steps=2):
    for _ in range(cycles):
        for _ in range(steps):
            z = rim.reweight("z", rim.solve("z", x, y, z), z)
        y = rim.reweight("y", rim.generate("y", y, z), y)
    return y


M = rim.Machine(
    rim_loop,
    solve=lambda x, y, z: Normal(x + y + z, 1.0),
    generate=lambda y, z: y + z,
    reweight={"y": lambda c, p: rim.Weighted(c, -c.pow(2).sum(-1))},
)
ARGS = (torch.ones(2, 3), torch.zeros(2, 3), torch.zeros(2, 3))


def test_trace_records_type_name_occurrence_value_and_log_weight():
    with rim.trace() as tr:
        out = M(*ARGS)
    assert len(tr.sites) == 2 * (2 * 2 + 2)
    last = tr.sites[-1]
    assert (last.type, last.name, last.occurrence) == ("reweight", "y", 1)
    assert last.value is out
    assert torch.equal(last.log_weight, -out.pow(2).sum(-1))
    assert tr["reweight:z#0"].log_weight is None  # identity reweighter: no weight
    with pytest.raises(KeyError, match="no site"):
        tr["solve:q#0"]


def test_data_flow_graph_follows_values_between_sites():
    with rim.trace() as tr:
        M(*ARGS)
    g = tr.graph()
    assert isinstance(g, nx.DiGraph) and nx.is_directed_acyclic_graph(g)
    assert g.number_of_nodes() == 12
    # the first generate reads z from the last inner reweight and y from nowhere (an input)
    assert set(g.predecessors("generate:y#0")) == {"reweight:z#1"}
    assert set(g.predecessors("solve:z#2")) == {"reweight:z#1", "reweight:y#0"}
    assert g.nodes["solve:z#0"]["shape"] == (2, 3)
    dot = tr.to_dot()
    assert dot.startswith("digraph rim {") and '"reweight:z#1" -> "generate:y#0";' in dot


def test_trace_under_smc_sees_particle_batched_values():
    with rim.trace() as tr:
        M.run(rim.SMC(particles=5), *ARGS)
    assert tr["solve:z#0"].value.shape == (10, 3)
    assert tr["reweight:y#0"].log_weight.shape == (10,)


@dataclass(frozen=True)
class _State:
    z: torch.Tensor
    step: int


@rim.program
def dataclass_loop(x, state):
    for _ in range(2):
        state = rim.solve("s", x, state)
    return rim.generate("y", state)


def test_data_flow_graph_follows_tensors_held_in_dataclasses():
    """A site that returns a dataclass state feeds the next site that reads it (torch's
    pytree sees a dataclass as one opaque leaf, so these edges were missing)."""
    machine = rim.Machine(
        dataclass_loop,
        solve=lambda x, s: _State(x + s.z, s.step + 1),
        generate=lambda s: s.z * 2,
    )
    with rim.trace() as tr:
        machine(torch.ones(2, 3), _State(torch.zeros(2, 3), 0))
    g = tr.graph()
    assert set(g.predecessors("solve:s#1")) == {"solve:s#0"}
    assert set(g.predecessors("generate:y#0")) == {"solve:s#1"}
