"""The table ``rimppl eval --interpreter smc`` prints: a few columns, a legend under it; the
full rows (every metric, the weight, the particle diagnostics) are in results.json.

Shown: method, decoder, K, calls, the task's first two metrics (and its headline metric
when it is not among them) and, with a verifier, ``some_particle_verified``.

>>> rows = [dict(method="smc", decoder="vote", particles=4, weight="verifier", calls=16,
...              exact=0.5, cell=0.75, blank=0.6, distinct_answers=2.0, mean_ess=3.1)]
>>> print("\\n".join(table_lines(rows, headline="exact")))
     method    decoder    K   calls     exact      cell
        smc       vote    4      16    0.5000    0.7500
"""

from __future__ import annotations

from rimppl.evaluation.compare import DIAGNOSTIC_FIELDS, ROW_FIELDS

SHOWN_DIAGNOSTICS = ("some_particle_verified",)

LEGEND = """\
method: unroll = the deterministic reasoner; independent = K noisy runs, never weighed;
  smc = K noisy particles weighed by --weight and resampled when their ESS is low
decoder: how one answer per problem is picked from its K particles: best = the highest
  weight; vote = the answer holding the most weight (independent: the most particles);
  verified = the heaviest that passes the verifier; verifier / qhalt / top1 / halt_first =
  fewest defects / highest halting logit / most confident over the steps / first to halt;
  over every supervision step's answers: first_verified = the first step's verified answer
  (none verifies: best_weight_any_step); best_weight_any_step = the answer with the highest
  potential (the weight's exp(-lambda x defects), sigmoid(q_halt) or sigmoid(value)) at any
  step; vote_all_steps = the vote over every step's answers; best_value = the answer at the
  step with the highest learned value (no verifier); unroll: its number of supervision steps
K: particles per problem; calls: network calls per problem (K x supervision steps x
  recursions x (latent updates + 1), + K x move_steps per weighing with --move-steps): rows
  with equal calls cost the same
some_particle_verified: share of problems where some particle's answer verifies (blank: n/a)
results.json holds every row in full: its weight, every metric, distinct_answers (distinct
  final answers among the K), mean_ess (mean ESS after each weighing), resampled_steps, and
  settings (the particle settings the row ran with)"""


def shown_columns(rows: list[dict], headline: str) -> list[str]:
    """The metric columns of the printed table (the rest stays in results.json)."""
    skip = set(ROW_FIELDS) | set(DIAGNOSTIC_FIELDS) | {"settings"}
    metrics = [k for k in rows[0] if k not in skip]
    cols = metrics[:2] + ([headline] if headline in metrics[2:] else [])
    return cols + [d for d in SHOWN_DIAGNOSTICS if any(d in r for r in rows)]


def table_lines(rows: list[dict], headline: str) -> list[str]:
    cols = shown_columns(rows, headline)
    widths = [max(8, len(c)) for c in cols]  # whole names: a cut name reads as a typo
    dw = max([10] + [len(str(r["decoder"])) for r in rows])
    head = f"{'method':>11} {'decoder':>{dw}} {'K':>4} {'calls':>7}  "
    lines = [head + "  ".join(f"{c:>{w}}" for c, w in zip(cols, widths, strict=True))]
    for r in rows:
        cells = "  ".join(
            f"{r[c]:{w}.4f}" if isinstance(r.get(c), float) else " " * w
            for c, w in zip(cols, widths, strict=True)
        )
        lines.append(
            f"{r['method']:>11} {r['decoder']:>{dw}} {r['particles']:>4} {r['calls']:>7}  " + cells
        )
    return lines


def legend_lines(rows: list[dict]) -> list[str]:
    """The legend, less the line of a column the table does not show."""
    lines = LEGEND.splitlines()
    if not any("some_particle_verified" in r for r in rows):
        lines = [line for line in lines if not line.startswith("some_particle_verified")]
    return lines
