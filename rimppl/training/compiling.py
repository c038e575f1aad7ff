"""torch.compile for a Reasoner's networks: which modules, when it pays, and a graph count.

What is compiled: the tensor code of every program, never the program itself. A RIM runs as
Python (the program, its interpreter and Pyro's global handler stack) around calls of small
networks; ``compile_reasoner`` compiles, in place, each module such a call reaches: the
network f (f_L and f_H for HRM), every Reweighter bound to a reweight site (the gated EMA's
gate, the lookback transformer, even the fixed EMA's arithmetic), and the LM and halting
heads. The interpreter and the effect handlers stay eager, so Unroll, SMC and Gibbs run the
same compiled networks. Each region compiles to one graph with no break (tests/test_compiling.py
proves it per program with ``fullgraph=True``); AOTAutograd compiles its backward as well.

Shapes: training batches keep their shape (ACT resets rows by ``torch.where``, never by
slicing), so after the first step of each grad mode (the no-grad recursions, then the last
one with gradients) nothing recompiles. ``dynamic=False``: a new batch size (an evaluation's
last partial batch) compiles its own graph rather than a slower shape-generic one.
``GraphCount`` counts every graph compiled, so a caller can check that a warmed-up run
compiles nothing more.

``decide_compile`` is the ``compile = auto | on | off`` policy; its rule (auto compiles when
the run is long enough to repay the compile time) is derived from measurements in
benchmarks/compile_speed.py and stated on ``AUTO_MIN_STEPS``.

>>> import torch
>>> from rimppl.models.trm import TRMConfig
>>> from rimppl.training.reasoner import Reasoner
>>> r = Reasoner("rima", TRMConfig(vocab_size=5, seq_len=4, dim=8, heads=2, layers=1,
...                                puzzle_emb_len=1), cycles=1, steps=1)
>>> count = compile_reasoner(r, backend="eager")
>>> sorted(count.modules)[2:]
['trm.lm_head', 'trm.net', 'trm.q_head']
>>> decide_compile("off", steps=10**6, device=torch.device("cpu")).enabled
False
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

CHOICES = ("auto", "on", "off")
_ALIASES = {"true": "on", "1": "on", "yes": "on", "false": "off", "0": "off", "no": "off"}

# The shortest run ``auto`` compiles on a CPU, in optimizer steps still to run. Measured with
# benchmarks/compile_speed.py (one thread, a cold compile cache, per-step medians): compiling
# pays for itself after 1200 (sudoku4-cpu, whose compile is the process's first and carries
# inductor's start-up), 221 (sudoku6-cpu), 160 (maze-cpu when it was attention) and 66 (arc-cpu)
# steps; with a warm cache (a resume on the same machine) after 52 and 12. At 600, each CPU
# preset whose run outlasts its break-even compiles (sudoku6 1200 steps, maze 3000, arc 600)
# and sudoku4-cpu (500 steps) stays eager. Remeasured after the faster weight gradient of
# widening layers (models/wide_linear.py), load ~6.7: 368 (sudoku4-cpu, cold, first in the
# process), 214 (maze-cpu as MLP-T) and 127 (arc-cpu) steps. The rule is kept: sudoku4-cpu's
# 500 steps would repay a cold compile by about 25 s, inside the compile time's spread, and
# a lower rule would switch 450-step sudoku6-cpu variant runs from eager to compiled. On CUDA
# the kernel launches that compiling fuses away are a larger share of a small network's step,
# so ``auto`` always compiles there.
AUTO_MIN_STEPS = 600


def parse_choice(value: Any, key: str = "compile") -> str:
    """``auto``/``on``/``off`` from a config value; JSON booleans of old run configs map to
    on/off. Anything else fails, naming the key and the choices.

    >>> parse_choice(True), parse_choice("Off"), parse_choice("auto")
    ('on', 'off', 'auto')
    """
    if isinstance(value, bool):
        return "on" if value else "off"
    text = str(value).strip().lower()
    text = _ALIASES.get(text, text)
    if text not in CHOICES:
        from rimppl.training.config import ConfigError

        raise ConfigError(f"{key}={value!r}: must be one of {CHOICES}")
    return text


@dataclass(frozen=True)
class Decision:
    """Whether a run uses an option (compile, bf16) and the reason, for the run's header."""

    enabled: bool
    reason: str

    def __str__(self) -> str:
        return f"{'on' if self.enabled else 'off'} ({self.reason})"


def decide_compile(choice: Any, *, steps: int, device: torch.device) -> Decision:
    """The ``compile`` policy for a run with ``steps`` optimizer steps still to run.

    >>> decide_compile("auto", steps=500, device=torch.device("cpu"))
    Decision(enabled=False, reason='auto: 500 steps < 600, too short to repay compiling on CPU')
    """
    choice = parse_choice(choice)
    if choice != "auto":
        return Decision(choice == "on", f"compile={choice}")
    if device.type == "cuda":
        return Decision(True, "auto: CUDA")
    if steps >= AUTO_MIN_STEPS:
        return Decision(True, f"auto: {steps} steps >= {AUTO_MIN_STEPS} repay compiling")
    return Decision(False, f"auto: {steps} steps < {AUTO_MIN_STEPS}, too short to repay "
                           f"compiling on {device.type.upper()}")  # fmt: skip


@dataclass
class GraphCount:
    """The graphs compiled for one model's modules (``graphs`` grows on each compile and
    recompile); ``modules``: the qualified names of the modules compiled."""

    modules: list[str] = field(default_factory=list)
    graphs: int = 0
    seconds: float = 0.0  # time spent in the backend (graph lowering and code generation)
    options: dict[str, Any] = field(default_factory=dict)  # inductor options compiled with


class _Counting:
    """A torch.compile backend that counts and times the graphs another backend compiles."""

    def __init__(self, backend: str, mode: str | None, dynamic: bool | None, count: GraphCount):
        if backend == "inductor":
            self.inner = torch._TorchCompileInductorWrapper(mode, count.options or None, dynamic)
        else:
            if mode is not None:
                raise ValueError(f"mode={mode!r} applies to the inductor backend only")
            self.inner = torch._dynamo.lookup_backend(backend)
        self.count = count

    def __call__(self, gm, example_inputs):
        import time

        t0 = time.perf_counter()
        try:
            return self.inner(gm, example_inputs)
        finally:
            self.count.graphs += 1
            self.count.seconds += time.perf_counter() - t0


def compile_targets(model: nn.Module) -> dict[str, nn.Module]:
    """The modules of a Reasoner that its programs call: {qualified name: module}."""
    wanted: dict[int, str] = {}
    candidates = [model.trm.net, model.trm.lm_head, model.trm.q_head]
    if getattr(model, "net_h", None) is not None:
        candidates.append(model.net_h)
    candidates += list(model.machine_reweighters().values())
    for m in candidates:
        wanted[id(m)] = ""
    found = {}
    for name, m in model.named_modules():
        if id(m) in wanted and id(m) not in found:
            found[id(m)] = (name, m)
    return {name: m for name, m in found.values()}


def compile_reasoner(
    model: nn.Module,
    *,
    backend: str = "inductor",
    mode: str | None = None,
    fullgraph: bool = True,
    dynamic: bool | None = False,
) -> GraphCount:
    """Compile ``model``'s networks in place (state_dict keys unchanged); returns their count.

    ``fullgraph=True`` makes a graph break an error rather than a silent slow path. A
    ``copy.deepcopy`` of a compiled module is eager again (torch drops the compiled call), so
    compile an EMA copy on its own.

    On a CPU inductor writes each graph's wrapper (the code that allocates the buffers and
    calls the kernels and matmuls) in C++ rather than Python (``cpp_wrapper``): a RIM calls
    its small networks many times a step, and the Python wrapper's per-call work (buffer
    views, size checks) was about 3% of a sudoku6-cpu step (one thread, CPU time per step:
    0.383 -> 0.371 s side by side in one process; benchmarks/trm_vs_reference.py). Compile
    time is unchanged (47 s cold for tests/test_compiling.py's inductor test either way).
    """
    count = GraphCount()
    if backend == "inductor" and _on_cpu(model):
        count.options["cpp_wrapper"] = True
    counting = _Counting(backend, mode, dynamic, count)
    for name, module in compile_targets(model).items():
        module.compile(backend=counting, fullgraph=fullgraph, dynamic=dynamic)
        count.modules.append(name)
    # A model's modules share code objects (train and EMA copies, f_L and f_H, every shape of
    # evaluation batch): each (module, grad mode, shape) is a cache entry of that code, so
    # allow more than torch's default of 8 before it falls back to eager.
    config = torch._dynamo.config
    key = "recompile_limit" if hasattr(config, "recompile_limit") else "cache_size_limit"
    setattr(config, key, max(getattr(config, key), 64))
    return count


def _on_cpu(model: nn.Module) -> bool:
    first = next(model.parameters(), None)
    return first is None or first.device.type == "cpu"


def compile_for_eval(model: nn.Module, choice: Any, *, passes: int, device) -> Decision:
    """Decide (``passes``: batched forward passes the evaluation runs, each counted like a
    training step) and compile ``model`` in place if the decision says so; for ``rimppl eval``
    and SMC over a reasoner, whose compiled networks serve every interpreter."""
    decision = decide_compile(choice, steps=passes, device=torch.device(device))
    if decision.enabled:
        compile_reasoner(model)
    return decision


__all__ = [
    "compile_for_eval",
    "AUTO_MIN_STEPS",
    "CHOICES",
    "Decision",
    "GraphCount",
    "compile_reasoner",
    "compile_targets",
    "decide_compile",
    "parse_choice",
]
