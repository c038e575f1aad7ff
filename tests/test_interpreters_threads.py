"""Machines run from several threads at once: every run sees its own handlers only, and an
exception inside a run leaves no messenger behind on Pyro's stack."""

from __future__ import annotations

import threading
import time

import pytest
import torch
from pyro.poutine.runtime import _PYRO_STACK

import rimppl as rim
from rimppl import _runtime


@rim.program
def walk(x, *, steps=5):
    for _ in range(steps):
        x = rim.reweight("x", rim.solve("x", x), x)
    return x


def adder(c):
    def solve(x):
        time.sleep(0)  # give the other threads every chance to interleave
        return x + c

    return solve


def run_threads(target, n_threads):
    errors, threads = [], []

    def guarded(i):
        try:
            target(i)
        except BaseException as err:  # noqa: BLE001 - reported below
            errors.append(err)

    for i in range(n_threads):
        threads.append(threading.Thread(target=guarded, args=(i,)))
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not any(t.is_alive() for t in threads)
    return errors


@pytest.mark.parametrize("interp", ["unroll", "smc", "gibbs"])
def test_threads_running_machines_at_once_see_their_own_handlers(interp):
    results: dict[int, list] = {}

    def work(i):
        m = rim.Machine(walk, solve=adder(float(i + 1)))
        out = []
        for _ in range(40):
            x = torch.zeros(2)
            if interp == "unroll":
                out.append(m(x))
            elif interp == "smc":
                out.append(m.run(rim.SMC(particles=3), x).values)
            else:
                out.append(m.run(rim.Gibbs(chains=2, burn_in=0, samples=1), x).state)
        results[i] = out

    assert run_threads(work, 4) == []
    for i, outs in results.items():
        for v in outs:
            assert torch.equal(v, torch.full_like(v, 5.0 * (i + 1)))
    assert _PYRO_STACK == []


def test_an_exception_inside_a_run_leaves_no_stale_messenger():
    def failing(x):
        time.sleep(0)
        raise ValueError("handler failed")

    good = rim.Machine(walk, solve=adder(1.0))
    bad = rim.Machine(walk, solve=failing)
    results: dict[int, list] = {}

    def work(i):
        out = []
        for r in range(30):
            if (i + r) % 2:
                with pytest.raises(ValueError, match="handler failed"):
                    bad.run(rim.SMC(particles=2), torch.zeros(1))
            else:
                out.append(good.run(rim.SMC(particles=2), torch.zeros(1)).values)
        results[i] = out

    assert run_threads(work, 3) == []
    assert _PYRO_STACK == []
    for outs in results.values():
        assert all(torch.equal(v, torch.full((1, 2), 5.0)) for v in outs)
    # A later run, in this thread and in a new one, is correct.
    assert torch.equal(good(torch.zeros(1)), torch.full((1,), 5.0))
    out = []
    assert run_threads(lambda i: out.append(good(torch.zeros(1))), 1) == []
    assert torch.equal(out[0], torch.full((1,), 5.0))


def test_rimppl_stacks_are_per_thread():
    """While one thread is inside a run, another thread has no handlers bound."""
    inside, release = threading.Event(), threading.Event()

    def slow(x):
        inside.set()
        release.wait(30)
        return x

    m = rim.Machine(walk, solve=slow)
    t = threading.Thread(target=lambda: m(torch.zeros(1), steps=1))
    t.start()
    try:
        assert inside.wait(30)
        assert _runtime.bindings() == [] and _runtime.counters() == []
        with pytest.raises(rim.RimError, match="outside a Machine"):
            rim.solve("x", torch.zeros(1))
    finally:
        release.set()
        t.join(30)


def test_a_pyro_handler_inside_a_program_stays_with_its_thread():
    from pyro import poutine

    @rim.program
    def scaled(x, s):
        with poutine.scale(scale=s):
            return rim.reweight("x", rim.solve("x", x), x)

    def work(i):
        s = float(i + 1)
        m = rim.Machine(
            scaled, solve=adder(0.0), reweight=lambda c, p: rim.Weighted(c, -torch.ones(len(c)))
        )
        for _ in range(30):
            res = m.run(rim.SMC(particles=2), torch.zeros(1), s)
            assert torch.allclose(res.log_evidence, torch.tensor([-s]))

    assert run_threads(work, 3) == []
