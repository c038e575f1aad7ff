"""The primitives: messages, occurrence numbering, handler binding and the errors they raise."""

from __future__ import annotations

import warnings

import pytest
import torch
from torch import nn
from torch.distributions import Categorical, Normal

import rimppl as rim


@rim.program
def loop(x, z, *, steps=3):
    for _ in range(steps):
        z = rim.reweight("z", rim.solve("z", x, z), z)
    return z


def test_occurrences_are_numbered_per_type_and_name_and_restart_each_call():
    m = rim.Machine(loop, solve=lambda x, z: x + z)
    for _ in range(2):  # a program may be called repeatedly
        with rim.trace() as tr:
            m(torch.ones(1), torch.zeros(1))
        assert [s.address for s in tr.sites] == [
            "solve:z#0",
            "reweight:z#0",
            "solve:z#1",
            "reweight:z#1",
            "solve:z#2",
            "reweight:z#2",
        ]


def test_helper_programs_share_the_outer_numbering():
    @rim.program
    def inner(x, z):
        return rim.solve("z", x, z)

    @rim.program
    def outer(x, z):
        return inner(x, inner(x, z))

    with rim.trace() as tr:
        rim.Machine(outer, solve=lambda x, z: x + z)(torch.ones(1), torch.zeros(1))
    assert [s.occurrence for s in tr.sites] == [0, 1]


def test_handlers_by_name_and_identity_reweighter_default():
    @rim.program
    def two(x):
        a = rim.solve("a", x)
        b = rim.solve("b", a)
        return rim.reweight("b", b, a)

    m = rim.Machine(two, solve={"a": lambda x: x + 1, "b": lambda x: x * 10})
    assert torch.equal(m(torch.zeros(2)), torch.full((2,), 10.0))


def test_missing_handler_names_the_site_and_the_fix():
    m = rim.Machine(loop)
    with pytest.raises(rim.MissingHandlerError, match=r"solve site 'z' has no handler.*solve="):
        m(torch.ones(1), torch.zeros(1))
    m = rim.Machine(loop, solve={"y": lambda x, z: x})
    with pytest.raises(rim.MissingHandlerError, match=r"bound solve sites: \['y'\]"):
        m(torch.ones(1), torch.zeros(1))


def test_a_handler_bound_to_a_name_no_site_uses_is_warned_about_once():
    """reweight={"zz": ema} (a typo for "z") used to run TRM's identity Reweighter in silence:
    RIMA's results under TRM's name."""
    ema = lambda c, p: 0.5 * c + 0.5 * p  # noqa: E731
    m = rim.Machine(loop, solve=lambda x, z: x + z, reweight={"zz": ema, "z": ema},
                    generate={"y": lambda y: y})  # fmt: skip
    with pytest.warns(rim.UnusedHandlerWarning) as caught:
        m(torch.ones(1), torch.zeros(1))
    (w,) = caught
    assert "no site used the generate handler(s) ['y'] (the generate sites that ran: [])" in (
        str(w.message)
    )
    assert "reweight handler(s) ['zz'] (the reweight sites that ran: ['z'])" in str(w.message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m(torch.ones(1), torch.zeros(1))  # once per machine
        m.run(rim.SMC(particles=2), torch.ones(1), torch.zeros(1))
        used = rim.Machine(loop, solve=lambda x, z: x + z, reweight={"z": ema})
        used(torch.ones(1), torch.zeros(1))  # every name used: nothing to say
        assert torch.allclose(used(torch.ones(1), torch.zeros(1), steps=1), torch.tensor([0.5]))


def test_primitive_outside_a_machine_is_an_error():
    with pytest.raises(rim.RimError, match="outside a Machine"):
        rim.solve("z", torch.ones(1))
    with pytest.raises(rim.RimError, match="outside a Machine"):
        loop(torch.ones(1), torch.zeros(1))


def test_reweight_shape_mismatch_is_caught_at_the_site():
    @rim.program
    def bad(z):
        return rim.reweight("z", torch.zeros(2, 3), z)

    with pytest.raises(rim.SiteShapeError, match=r"reweight site 'z'.*\(2, 3\).*\(2, 4\)"):
        rim.Machine(bad)(torch.zeros(2, 4))


def test_site_names_must_be_strings():
    @rim.program
    def bad(z):
        return rim.solve(3, z)

    with pytest.raises(TypeError, match="site name must be a str"):
        rim.Machine(bad, solve=lambda z: z)(torch.zeros(1))


def test_categorical_under_unroll_asks_for_a_point_value():
    @rim.program
    def pick(z):
        return rim.solve("z", z)

    m = rim.Machine(pick, solve=lambda z: Categorical(logits=z))
    with pytest.raises(rim.UnsupportedSiteError, match="Categorical.*mean is undefined.*'smc'"):
        m(torch.zeros(2, 3))


def test_a_categorical_at_a_gibbs_generate_site_is_refused_without_suggesting_gibbs():
    """Gibbs averages generate sites (the estimand), so it cannot sample one either."""

    @rim.program
    def sweep(z):
        z = rim.solve("z", z)
        rim.generate("g", z)
        return z

    m = rim.Machine(
        sweep,
        solve=lambda z: Normal(torch.zeros_like(z), 1.0),
        generate=lambda z: Categorical(logits=torch.stack([z, -z], -1)),
    )
    with pytest.raises(rim.UnsupportedSiteError) as err:
        m.run(rim.Gibbs(chains=2, burn_in=0, samples=1), torch.zeros(3))
    assert "generate site 'g' returned a Categorical" in str(err.value)
    assert "OneHotCategorical" in str(err.value) and "gibbs" not in str(err.value)


def test_unknown_interpreter_and_bad_options():
    m = rim.Machine(loop, solve=lambda x, z: x)
    with pytest.raises(rim.UnknownInterpreterError, match=r"'mcmc'.*\['gibbs', 'smc', 'unroll'\]"):
        m.run("mcmc", torch.ones(1), torch.zeros(1))
    with pytest.raises(rim.UnknownInterpreterError, match="bad options"):
        rim.interpreter("smc", chains=3)
    with pytest.raises(rim.UnknownInterpreterError, match="not an interpreter"):
        rim.Machine(loop, interpreter=42)


class Mix(nn.Module):
    def __init__(self):
        super().__init__()
        self.weight = nn.Parameter(torch.tensor(0.3))

    def forward(self, candidate, previous):
        return self.weight * candidate + (1 - self.weight) * previous


def test_machine_is_a_module_whose_handlers_train_move_and_save():
    gate = nn.Linear(3, 3)
    m = rim.Machine(
        loop,
        solve={"z": nn.Bilinear(3, 3, 3)},
        reweight={"z": lambda c, p: torch.sigmoid(gate(c)) * c},
    )
    m2 = rim.Machine(loop, solve=nn.Bilinear(3, 3, 3), reweight=Mix())
    assert {k.split(".")[0] for k in m.state_dict()} == {"solve_handlers"}
    assert sorted(m2.state_dict()) == [
        "reweight_handler.weight",
        "solve_handler.bias",
        "solve_handler.weight",
    ]
    m2.double()
    out = m2(torch.ones(2, 3, dtype=torch.float64), torch.zeros(2, 3, dtype=torch.float64))
    assert out.dtype == torch.float64
    out.sum().backward()
    assert m2.solve_handler.weight.grad is not None
    state = m2.state_dict()
    m3 = rim.Machine(loop, solve=nn.Bilinear(3, 3, 3), reweight=Mix()).double()
    m3.load_state_dict(state)
    assert torch.equal(m3(torch.ones(2, 3).double(), torch.zeros(2, 3).double()), out)


def test_handler_specs_are_validated():
    with pytest.raises(TypeError, match="not callable"):
        rim.Machine(loop, solve={"z": 3})
    with pytest.raises(TypeError, match="callable or a mapping"):
        rim.Machine(loop, solve=3)


def test_same_machine_runs_under_every_interpreter():
    m = rim.Machine(loop, solve=lambda x, z: Normal(x + z, 0.1))
    x, z = torch.ones(2), torch.zeros(2)
    assert m(x, z).shape == (2,)
    assert m.run(rim.SMC(particles=5), x, z).values.shape == (2, 5)
    assert m.run(("smc", {"particles": 3}), x, z).values.shape == (2, 3)
    g = m.run(rim.Gibbs(chains=4, burn_in=0, samples=2), z, x)
    assert g.state.shape == (2, 4)
