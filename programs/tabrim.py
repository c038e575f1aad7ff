"""TabRIM: one Gibbs sweep over the latent clean features of noisy tabular rows.

The chain state is (x, y): x (N, F) the clean features (categorical codes as floats), y (N,)
the target. In one sweep the Solver first refreshes y (site "y", ``solve("y", x, y)``: a sample
of P(Y | x, D_train) when the conditionals are P(X_i | x_-i, y, D_train), else y unchanged),
then resamples each feature from its full conditional (site "x", ``solve("x", x, i, y, e)``);
the Reweighter weighs the new state against the evidence e (site "e": P(e | x) in the weighted
form, the identity in the folded form, where the emission is inside the "x" conditionals); the
Generator gives P(Y | x, D_train) (site "y"), whose weighted mean over kept sweeps and chains
is P(Y | e). Run it with ``rim.Gibbs`` (the paper: 5 burn-in, 10 kept sweeps); the handlers
come from ``rimppl.tabrim.machine.tabrim_machine``. The loop is over features only: every site is
batched over all rows x chains.

>>> import torch, rimppl as rim
>>> from torch.distributions import Categorical
>>> m = rim.Machine(tabrim,
...     solve={"y": lambda x, y: y,
...            "x": lambda x, i, y, e: Categorical(probs=torch.full((len(x), 2), 0.5))},
...     generate=lambda x: torch.stack([1 - x.mean(-1), x.mean(-1)], -1))
>>> e = torch.tensor([[0.0, 1.0, 1.0]])
>>> res = m.run(rim.Gibbs(chains=4000), (e.clone(), torch.zeros(1, dtype=torch.long)), e)
>>> res.estimate().shape, bool(abs(res.estimate()[0, 1] - 0.5) < 0.02)
(torch.Size([1, 2]), True)
"""

from __future__ import annotations

import rimppl as rim


@rim.program
def tabrim(state, e):
    """One sweep. state: (x (N, F) float, y (N,) long); e: (N, F) noisy rows (NaN = missing)."""
    x, y = state
    y = rim.solve("y", x, y)
    for i in range(x.shape[1]):  # features only; rows and chains are the batch
        x = x.clone()  # the chain's previous state must not change under the handlers' feet
        x[:, i] = rim.solve("x", x, i, y, e)
    x = rim.reweight("e", x, x, e)
    rim.generate("y", x)
    return x, y


__all__ = ["tabrim"]
