"""How a run reports its progress: a tqdm bar on a terminal, plain lines everywhere else.

A log file or a cluster's job output cannot show a progress bar: tqdm's carriage returns turn
the whole run into one enormous line. So when the run's echo stream is not a terminal, or
progress is off (``--no-progress``, ``--set progress=false``), :class:`Progress` prints one
plain line per log interval and one per evaluation instead, and no bar.

>>> train_line({"step": 5, "loss": 1.25, "exact": 0.5, "lr": 1e-3, "elapsed_s": 2.0}, 10, 4.0)
'step 5/10  loss 1.2500  exact 0.500  lr 1.0e-03  4.00 steps/s  elapsed 2.0s'
>>> eval_line({"step": 5, "weights": "ema", "metrics": ["exact", "cell"], "exact": [0.1, 0.25],
...            "cell": [0.5, 0.75], "eval_s": 0.5}, 10)
'step 5/10  eval (ema weights)  exact 0.250  cell 0.750  (0.5 s)'
>>> import io
>>> out = io.StringIO()  # not a terminal: plain lines, no bar
>>> p = Progress(total=10, initial=0, progress=True, echo=out)
>>> p.update(5); p.train({"step": 5, "loss": 1.25, "lr": 1e-3}); p.close()
>>> out.getvalue().startswith("step 5/10  loss 1.2500  lr 1.0e-03"), p.bar.disable
(True, True)
"""

from __future__ import annotations

import time
from typing import TextIO

from tqdm.auto import tqdm


def is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def train_line(record: dict, total: int, steps_per_s: float | None) -> str:
    """One line of a train record: step, loss, exact, lr, steps/s, elapsed."""
    parts = [f"step {record['step']}/{total}", f"loss {record['loss']:.4f}"]
    if "exact" in record:
        parts.append(f"exact {record['exact']:.3f}")
    parts.append(f"lr {record['lr']:.1e}")
    if steps_per_s is not None:
        parts.append(f"{steps_per_s:.2f} steps/s")
    if "elapsed_s" in record:
        parts.append(f"elapsed {_duration(record['elapsed_s'])}")
    return "  ".join(parts)


def eval_line(record: dict, total: int) -> str:
    """One line of an eval record: each metric at the last supervision step."""
    weights = {"ema": "ema weights", "raw": "raw weights"}.get(record.get("weights"), "weights")
    parts = [f"step {record['step']}/{total}", f"eval ({weights})"]
    parts += [f"{m} {record[m][-1]:.3f}" for m in record.get("metrics", [])]
    line = "  ".join(parts)
    return line + (f"  ({record['eval_s']:.1f} s)" if "eval_s" in record else "")


class Progress:
    """The bar or the plain lines of one run (see the module docstring).

    Args:
        total, initial: the run's last step and the step it starts from.
        progress: the config's ``progress`` (a bar on a terminal).
        echo: where plain lines go (the CLI passes stdout); None prints none and keeps the
            bar (what a Python caller of the Trainer gets).
        enabled: False on ranks other than 0 of a distributed run.
        headline: the metric the bar shows after an evaluation.
    """

    def __init__(
        self,
        total: int,
        initial: int,
        *,
        progress: bool,
        echo: TextIO | None = None,
        enabled: bool = True,
        headline: str = "exact",
    ):
        self.total, self.echo, self.headline = total, echo, headline
        self.plain = enabled and echo is not None and not (progress and is_terminal(echo))
        self.bar = tqdm(
            total=total,
            initial=initial,
            unit="step",
            dynamic_ncols=True,
            disable=not (progress and enabled) or self.plain,
        )
        self._step, self._t, self._eval_s = initial, time.perf_counter(), 0.0

    def update(self, n: int = 1) -> None:
        self.bar.update(n)

    def train(self, record: dict) -> None:
        self.bar.set_postfix(loss=f"{record['loss']:.3f}", exact=f"{record.get('exact', 0):.2f}")
        if not self.plain:
            return
        now = time.perf_counter()
        seconds = now - self._t - self._eval_s  # evaluations are not training throughput
        steps = record["step"] - self._step
        rate = steps / seconds if steps > 0 and seconds > 0 else None
        self._step, self._t, self._eval_s = record["step"], now, 0.0
        print(train_line(record, self.total, rate), file=self.echo, flush=True)

    def eval(self, record: dict) -> None:
        if self.headline in record:
            self.bar.set_postfix({f"test_{self.headline}": f"{record[self.headline][-1]:.3f}"})
        if not self.plain:
            return
        self._eval_s += record.get("eval_s", 0.0)
        print(eval_line(record, self.total), file=self.echo, flush=True)

    def close(self) -> None:
        self.bar.close()


def _duration(seconds: float) -> str:
    """12.3s, 4m05s, 2h03m."""
    if seconds < 60:
        return f"{seconds:.1f}s"
    minutes, s = divmod(int(seconds), 60)
    if minutes < 60:
        return f"{minutes}m{s:02d}s"
    return f"{minutes // 60}h{minutes % 60:02d}m"
