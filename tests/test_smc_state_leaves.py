"""Resampling moves every particle tensor that passed a site, whatever holds it: a tuple, a
named tuple, a list, a dict or a dataclass instance (frozen or not, nested). SMC oracle: each
particle carries its initial index as a tag; after the run every tag equals the ancestor SMC
reports for that particle. Gibbs oracle: the same sweeps with the state in a plain tuple."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NamedTuple

import pytest
import torch

import rimppl as rim
from rimppl.interpreters.containers import hidden_rows

K = 8


@dataclass
class State:
    z: torch.Tensor
    tag: torch.Tensor


@dataclass(frozen=True)
class Frozen:
    z: torch.Tensor
    tag: torch.Tensor


@dataclass
class Outer:
    inner: dict


class Pair(NamedTuple):
    z: torch.Tensor
    tag: torch.Tensor


# (make(z, tag) -> container, z of it, tag of it)
HOLDERS = {
    "tuple": (lambda z, t: (z, t), lambda s: s[0], lambda s: s[1]),
    "namedtuple": (Pair, lambda s: s.z, lambda s: s.tag),
    "list": (lambda z, t: [z, t], lambda s: s[0], lambda s: s[1]),
    "dict": (lambda z, t: {"z": z, "tag": t}, lambda s: s["z"], lambda s: s["tag"]),
    "dataclass": (State, lambda s: s.z, lambda s: s.tag),
    "frozen dataclass": (Frozen, lambda s: s.z, lambda s: s.tag),
    "dataclass in a dict in a dataclass": (
        lambda z, t: Outer({"s": State(z, t)}),
        lambda s: s.inner["s"].z,
        lambda s: s.inner["s"].tag,
    ),
}


def _machine(kind: str) -> rim.Machine:
    make, z_of, tag_of = HOLDERS[kind]

    @rim.program
    def walk(x):
        s = rim.solve("init", x)
        for _ in range(4):
            z = rim.solve("z", z_of(s))
            z = rim.reweight("w", z, z_of(s))
            s = rim.solve("keep", make(z, tag_of(s)))
        return s

    def init(x):  # the tag is the particle's initial index within its problem
        tag = (torch.arange(x.shape[0]) % K).float()[:, None]
        return make(x.clone(), tag)

    return rim.Machine(
        walk,
        solve={"init": init, "keep": lambda s: s, "z": lambda z: rim.Gaussian(z + 1.0, 1.0)},
        reweight={"w": lambda c, p: rim.Weighted(c, -4.0 * (c[:, 0] - 2.0) ** 2)},
    )


@pytest.mark.parametrize("kind", list(HOLDERS))
def test_resampling_moves_tensors_inside_every_container_with_their_ancestors(kind):
    torch.manual_seed(0)
    res = _machine(kind).run(rim.SMC(particles=K, resample="always"), torch.zeros(3, 1))
    _, z_of, tag_of = HOLDERS[kind]
    tags = tag_of(res.values)
    assert tags.shape == (3, K, 1) and z_of(res.values).shape == (3, K, 1)
    assert (res.ancestors != torch.arange(K)).any()  # resampling did move particles
    assert torch.equal(tags[..., 0].long(), res.ancestors)


def _gibbs_machine(kind: str) -> rim.Machine:
    make, z_of, tag_of = HOLDERS[kind]

    @rim.program
    def sweep(s, x):
        z = z_of(s)
        z.copy_(rim.solve("z", z))  # an in-place sweep of the chain's own memory
        rim.reweight("w", z, z, x)
        rim.generate("z", z)
        return make(z, tag_of(s))

    return rim.Machine(
        sweep,
        solve={"z": lambda z: rim.Gaussian(0.5 * z + 1.0, 1.0)},
        reweight={"w": lambda c, p, x: rim.Weighted(c, -4.0 * (c[:, 0] - 2.0) ** 2)},
        generate={"z": lambda z: z},
    )


@pytest.mark.parametrize("kind", list(HOLDERS))
def test_gibbs_chains_in_any_container_run_as_the_tuple_state_does(kind):
    """Oracle: the same sweeps with the state in a plain tuple, seed for seed; resampling
    moves the tag with its chain (tag = the chain's index at the start)."""
    make, z_of, tag_of = HOLDERS[kind]
    x = torch.zeros(3, 1)
    tag = torch.zeros(3, 1)
    runs = {}
    for holder in ("tuple", kind):
        torch.manual_seed(0)
        state = HOLDERS[holder][0](torch.zeros(3, 1), tag)
        gibbs = rim.Gibbs(chains=K, burn_in=1, samples=4, resample="always")
        runs[holder] = _gibbs_machine(holder).run(gibbs, state, x)
    plain, held = runs["tuple"], runs[kind]
    assert torch.equal(plain.samples["z"], held.samples["z"])
    assert torch.equal(HOLDERS["tuple"][1](plain.state), z_of(held.state))
    assert tag_of(held.state).shape == (3, K, 1)


class Opaque:
    """A plain class: neither a pytree container nor a dataclass."""

    def __init__(self, z: torch.Tensor, label: str = "") -> None:
        self.z, self.label = z, label


def test_particle_rows_inside_a_plain_object_are_refused_not_left_behind():
    """An object SMC cannot look into passed its sites and kept its tensors on the old
    particles at every resampling: a twin of its tensor sent as a plain tensor through the
    same site ended elsewhere. Now the site names the attribute and the fix; a plain object
    without particle rows (a label, per-problem values) and a module still pass."""

    @rim.program
    def walk(x, carrier):
        s = carrier(x.clone())
        for _ in range(3):
            r = rim.solve("r", x)
            s = rim.solve("s", s, r)
            rim.reweight("w", r, r)
        return s

    machine = rim.Machine(
        walk,
        solve={
            "r": lambda x: torch.randn(x.shape),
            "s": lambda s, r: type(s)(s.z + r) if isinstance(s, Opaque) else s + r,
        },
        reweight=lambda c, p: rim.Weighted(c, 3 * c),
    )
    smc = rim.SMC(particles=K, resample="always")
    with pytest.raises(rim.SiteShapeError, match=r"solve site 's': Opaque\.z holds particle rows"):
        machine.run(smc, torch.zeros(2), carrier=Opaque)
    res = machine.run(smc, torch.zeros(2), carrier=lambda z: z)  # the same walk as a tensor
    assert res.values.shape == (2, K)

    net = torch.nn.Linear(2, 2)

    @rim.program
    def labelled(x):
        return rim.solve("x", x, Opaque(torch.zeros(2), "per problem"), net)

    m = rim.Machine(labelled, solve=lambda x, box, module: x + box.z.sum())
    assert m.run(rim.SMC(particles=K), torch.zeros(2)).values.shape == (2, K)


@pytest.mark.filterwarnings("ignore::rimppl.UnusedHandlerWarning")  # 'keep' ran in 1 case
@pytest.mark.parametrize(
    "start, keep_site, where",
    [
        # given with one row per problem: Gibbs could not repeat it per chain (nor copy it)
        (torch.zeros(2, 1), False, "the state given to Gibbs"),
        # made in the sweep from chain rows: it passes no site, so only the state shows it
        (None, False, "the state a Gibbs sweep returned"),
        (None, True, "solve site 'keep'"),
    ],
)
def test_gibbs_refuses_chain_rows_inside_a_plain_object(start, keep_site, where):
    """A plain object in the chain state was neither repeated per chain, copied nor re-indexed:
    resampling left its tensors on the old chains and the final state kept them flat
    (B*C, ...), not (B, C, ...). Now the state given, its site or the state the sweep returns
    names the attribute and the fix; the same chains as a tensor, and a plain object without
    chain rows and a module as site arguments, still pass."""

    @rim.program
    def sweep(s, x):
        z = rim.solve("z", x)
        rim.reweight("w", z, z)
        rim.generate("z", z)
        new = Opaque(z) if isinstance(s, Opaque) else z
        return rim.solve("keep", new) if keep_site else new

    machine = rim.Machine(
        sweep,
        solve={"z": lambda x: rim.Gaussian(x + 1.0, 1.0), "keep": lambda s: s},
        reweight=lambda c, p: rim.Weighted(c, -4.0 * (c[:, 0] - 2.0) ** 2),
        generate=lambda z: z,
    )
    gibbs = rim.Gibbs(chains=K, burn_in=1, samples=3, resample="always")
    x = torch.zeros(2, 1)
    with pytest.raises(rim.SiteShapeError, match=where + r": Opaque\.z holds "):
        machine.run(gibbs, Opaque(start), x)
    assert machine.run(gibbs, torch.zeros(2, 1), x).state.shape == (2, K, 1)  # as a tensor

    net = torch.nn.Linear(1, 1)

    @rim.program
    def labelled(s):
        rim.generate("s", s)
        return rim.solve("s", s, Opaque(torch.zeros(2), "per problem"), net)

    m = rim.Machine(labelled, solve=lambda s, box, module: s + box.z.sum(), generate=lambda s: s)
    res = m.run(rim.Gibbs(chains=K, burn_in=0, samples=2), torch.zeros(2, 1))
    assert res.state.shape == (2, K, 1)


class History(list):
    """A list subclass: torch's pytrees take it for a leaf, so SMC never saw inside."""


class Record(dict):
    pass


class Row(tuple):
    pass


class Slotted:
    __slots__ = ("z", "label")

    def __init__(self, z: torch.Tensor) -> None:
        self.z, self.label = z, "slots"


class Mixed(Slotted):
    """Slots inherited, and a __dict__ of its own: both are searched."""

    def __init__(self, z: torch.Tensor) -> None:
        super().__init__(torch.zeros(1))
        self.history = [torch.zeros(2), z]


# (make(z) -> an object holding the particle tensor z out of SMC's sight, its path)
HIDDEN = {
    "list subclass": (lambda z: History([z]), "History[0]"),
    "dict subclass": (lambda z: Record(z=z), "Record['z']"),
    "tuple subclass": (lambda z: Row((1, z)), "Row[1]"),
    "set": (lambda z: {z}, "set item"),
    "slots": (Slotted, "Slotted.z"),
    "list in an attribute": (lambda z: Opaque([torch.zeros(2), z]), "Opaque.z"),
    "dict of tuples in an attribute": (lambda z: Opaque({"a": (1, z)}), "Opaque.z"),
    "plain object in a plain object": (lambda z: Opaque(Opaque(z)), "Opaque.z.z"),
    "slots and a __dict__": (Mixed, "Mixed.history"),
    "in a dataclass in a list subclass": (lambda z: History([State(z, z)]), "History[0]"),
}


@pytest.mark.parametrize("kind", list(HIDDEN))
def test_rows_hidden_in_subclasses_slots_and_nested_plain_objects_are_refused(kind):
    """The object passes its site once and is kept while the particles are resampled; a twin
    of its tensor that SMC does track ended on other particles than the hidden copy (a silent
    wrong answer for every holder here: hidden_rows looked only at __dict__ tensors directly).
    Now the site names the path and the fix."""
    make, path = HIDDEN[kind]

    @rim.program
    def walk(x):
        z = rim.solve("z", x)
        held = rim.solve("keep", make(z * 1.0))  # the copy of z is only inside ``held``
        twin = rim.solve("twin", z)
        for _ in range(3):
            rim.reweight("w", rim.solve("z", x), z)
        return held, twin

    machine = rim.Machine(
        walk,
        solve={"z": lambda x: rim.Gaussian(x + 1.0, 1.0), "keep": lambda h: h, "twin": torch.clone},
        reweight=lambda c, p: rim.Weighted(c, -4.0 * (p - 2.0) ** 2),
    )
    with pytest.raises(rim.SiteShapeError, match=r"solve site 'keep': " + re.escape(path) + " "):
        machine.run(rim.SMC(particles=K, resample="always"), torch.zeros(2))


def test_hidden_rows_ends_on_reference_cycles_and_ignores_what_is_no_state():
    a, b = Opaque(None), Opaque(None)
    a.z, b.z = b, a  # a cycle without particle rows
    assert hidden_rows(a, 3) == []
    loop = History()
    loop.append(loop)
    loop.append(torch.zeros(3))
    assert hidden_rows(loop, 3) == ["History[1]"]
    shared = Opaque(torch.zeros(3))
    assert hidden_rows([Opaque(shared), Opaque(shared)], 3) == ["Opaque.z.z"]  # once
    # Modules, classes, functions and Python modules hold no state of a run.
    held = Opaque([torch.nn.Linear(3, 3), Opaque, torch, lambda: None, torch.zeros(2, 3)])
    assert hidden_rows(held, 3) == []
    assert hidden_rows((History([torch.zeros(2)]), Slotted(torch.zeros(2))), 3) == []


def test_gibbs_refuses_a_slots_state():
    """A __slots__ state was neither repeated per chain nor copied: the given state is refused."""

    @rim.program
    def sweep(s, x):
        rim.generate("z", s.z)
        return s

    m = rim.Machine(sweep, generate=lambda z: z)
    with pytest.raises(rim.SiteShapeError, match=r"the state given to Gibbs: Slotted\.z holds"):
        m.run(rim.Gibbs(chains=K, burn_in=0, samples=1), Slotted(torch.zeros(2, 1)), torch.zeros(2))
