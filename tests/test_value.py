"""The learned value: a particle weight and a selector without a verifier, and its alignment
(rank AUROC per step, against a brute-force pair count)."""

from __future__ import annotations

import json
import math

import pytest
import torch
import torch.nn.functional as F

from rimppl.cli import main
from rimppl.evaluation.alignment import alignment, auroc, exact_rows, midranks
from rimppl.evaluation.decoders import Steps, best_value
from rimppl.evaluation.particles import ParticleConfig, ParticleError, run_particles
from rimppl.models.answer_weights import AnswerWeight
from rimppl.models.trm import TRMConfig
from rimppl.tasks import TASKS
from rimppl.tasks.base import Split
from rimppl.training.reasoner import Reasoner


def _pairs(scores, labels) -> float:
    """The definition: over every (positive, negative) pair, 1 if the positive scores higher,
    1/2 on a tie."""
    pos = [s for s, y in zip(scores.tolist(), labels.tolist(), strict=True) if y]
    neg = [s for s, y in zip(scores.tolist(), labels.tolist(), strict=True) if not y]
    wins = sum(1.0 if p > n else 0.5 if p == n else 0.0 for p in pos for n in neg)
    return wins / (len(pos) * len(neg))


@pytest.mark.parametrize("seed", range(6))
def test_rank_auroc_equals_the_brute_force_pair_count_with_ties(seed):
    g = torch.Generator().manual_seed(seed)
    n = int(torch.randint(2, 60, (1,), generator=g))
    scores = torch.randint(0, 5, (n,), generator=g).float()  # many ties
    labels = torch.rand(n, generator=g) < 0.4
    labels[0], labels[1] = True, False  # both classes
    assert auroc(scores, labels) == pytest.approx(_pairs(scores, labels), abs=1e-12)
    assert auroc(-scores, labels) == pytest.approx(1 - _pairs(scores, labels), abs=1e-12)


def test_midranks_and_one_class_and_nan_scores():
    assert midranks(torch.tensor([2.0, 2.0, 1.0, 5.0])).tolist() == [2.5, 2.5, 1.0, 4.0]
    assert math.isnan(auroc(torch.tensor([0.1, 0.2]), torch.tensor([False, False])))
    with pytest.raises(ValueError, match="NaN"):
        auroc(torch.tensor([math.nan, 1.0]), torch.tensor([True, False]))


def test_alignment_is_one_auroc_per_step_against_the_final_correctness():
    labels = torch.tensor([[1, 2], [3, 4], [5, 6]])
    split = Split("t", labels, labels, torch.zeros(3, dtype=torch.long))
    final = torch.tensor([[1, 2], [0, 4], [5, 9]])  # only row 0 exactly right
    correct = exact_rows(split, final)
    assert correct.tolist() == [True, False, False]
    assert exact_rows(split, final, ignore_label=6).tolist() == [True, False, True]
    value = torch.tensor([[0.0, 1.0, 2.0], [3.0, 1.0, 2.0]])  # step 1 misranks, step 2 ranks
    out = alignment({"value": value}, correct)
    assert out == {"value_auroc": [0.0, 1.0]}


def test_the_value_weight_is_log_sigmoid_of_the_value_in_both_forms():
    value = lambda y: y[:, 0, 0]  # noqa: E731  the "head" reads one number off y
    y_prev, y = torch.tensor([[[0.0]], [[1.0]]]), torch.tensor([[[2.0]], [[-1.0]]])
    tokens = torch.zeros(2, 1, dtype=torch.long)
    q = lambda y: torch.zeros(y.shape[0], 2)  # noqa: E731
    pot = AnswerWeight(None, q, weight="value", form="potential", value_logits=value)
    inc = AnswerWeight(None, q, weight="value", form="increment", value_logits=value)
    want = F.logsigmoid(y[:, 0, 0])
    assert torch.allclose(pot(y, y_prev, tokens).log_weight, want)
    assert torch.allclose(inc(y, y_prev, tokens).log_weight, want - F.logsigmoid(y_prev[:, 0, 0]))
    with pytest.raises(ValueError, match="value head"):
        AnswerWeight(None, q, weight="value")


def test_best_value_takes_the_highest_value_over_every_step_and_particle():
    S, b, K, L = 3, 2, 2, 1
    answers = torch.arange(S * b * K).view(S, b, K, L)  # every (step, problem, particle) apart
    value = torch.zeros(S, b, K)
    value[1, 0, 1] = 5.0  # problem 0: step 2, particle 1
    value[:, 1, 0] = 7.0  # problem 1: a tie over steps -> the latest step
    q = torch.zeros(S, b, K)
    steps = Steps(answers, q, None, torch.full((S, b, K), 0.5), torch.zeros(S, b, K), value)
    chosen, _ = best_value(steps)
    assert chosen[:, 0].tolist() == [answers[1, 0, 1, 0].item(), answers[2, 1, 0, 0].item()]


def _reasoner(task, value: bool) -> Reasoner:
    meta = task.meta
    net = TRMConfig(vocab_size=meta.vocab_size, seq_len=meta.seq_len, dim=16, layers=1,
                    puzzle_emb_len=1, value_head=value)  # fmt: skip
    return Reasoner("trm", net, cycles=1, steps=1)


def test_value_weight_and_best_value_need_a_value_head_and_run_with_one():
    task = TASKS.build("sudoku", grid="4x4", num_blanks=6, test_size=3)
    cfg = ParticleConfig(particles=4, weight="value", noise=0.3)
    with pytest.raises(ParticleError, match="weight value needs a value head.*--set value=true"):
        run_particles(_reasoner(task, False), task, task.test_split(), cfg, sup_steps=2)
    named = ParticleConfig(particles=4, weight="qhalt", decoders="best,best_value")
    with pytest.raises(ParticleError, match="best_value needs a value head"):
        run_particles(_reasoner(task, False), task, task.test_split(), named, sup_steps=2)
    out = run_particles(_reasoner(task, True), task, task.test_split(), cfg, sup_steps=2)
    assert "best_value" in out.answers and out.answers["best_value"].shape == (3, 16)
    plain = ParticleConfig(particles=4, weight="qhalt")
    assert (
        "best_value"
        not in run_particles(
            _reasoner(task, False), task, task.test_split(), plain, sup_steps=2
        ).answers
    )


def _strict_json(path):
    """results.json parsed as strict JSON: NaN or Infinity (not JSON) fail the test."""

    def refuse(constant):
        raise AssertionError(f"{path} holds {constant}, which is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


TINY = ["--preset", "tiny", "--set", "train_steps=4", "eval_every=0", "threads=1",
        "progress=false"]  # fmt: skip


def test_cli_weight_value_without_a_value_head_is_one_line_and_eval_reports_alignment(
    tmp_path, capsys
):
    plain, valued = tmp_path / "plain", tmp_path / "valued"
    assert main(["train", "--out", str(plain), *TINY]) == 0
    assert main(["train", "--out", str(valued), *TINY, "value=true"]) == 0
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(plain), "--interpreter", "smc", "--weight",
                 "value", "--out", str(tmp_path / "e0")]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("rimppl eval: error: --weight value needs a value")
    assert "--set value=true" in err
    # the decoder that needs the head is refused as early: before any header or work
    flags = ["--weight", "qhalt", "--decoders", "best,best_value", "--out", str(tmp_path / "e0")]
    assert main(["eval", "--checkpoint", str(plain), "--interpreter", "smc", *flags]) == 2
    said = capsys.readouterr()
    assert said.out == "" and said.err.count("\n") == 1
    assert said.err.startswith("rimppl eval: error: decoders: best_value needs a value head")
    out = tmp_path / "e1"
    assert main(["eval", "--checkpoint", str(valued), "--no-progress", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "alignment (ema): AUROC at each step" in text and "value_auroc" in text
    al = _strict_json(out / "results.json")["results"]["ema"]["alignment"]
    assert len(al["value_auroc"]) == len(al["q_halt_auroc"]) == 3  # N_sup of tiny
    # 4 steps of training: no row is right, so no AUROC exists; said, and null in the JSON
    assert al["final_exact_rows"] == 0 and al["value_auroc"] == [None, None, None]
    assert "n/a: no row's final answer is right" in text
    out = tmp_path / "e2"
    assert main(["eval", "--checkpoint", str(plain), "--no-progress", "--out", str(out)]) == 0
    al = json.loads((out / "results.json").read_text())["results"]["ema"]["alignment"]
    assert "value_auroc" not in al and len(al["q_halt_auroc"]) == 3


def _tiny_arc(root) -> list[str]:
    """Two subsets of 1-row puzzles (a training one and a test one, with solutions)."""
    for sub, colours in (("train", (1, 2, 3)), ("test", (4, 5))):
        (root / sub).mkdir(parents=True)
        for c in colours:
            task = {"train": [{"input": [[c, 0]], "output": [[0, c]]}],
                    "test": [{"input": [[c, 7]], "output": [[7, c]]}]}  # fmt: skip
            (root / sub / f"{sub}{c}.json").write_text(json.dumps(task))
    return [f"task.subsets={root / 'train'},{root / 'test'}", f"task.test_subset={root / 'test'}"]


def test_arc_without_a_verifier_runs_value_weighted_smc_into_a_submission(tmp_path, capsys):
    sets = _tiny_arc(tmp_path / "data")
    run = tmp_path / "run"
    assert main(["train", "--preset", "arc-cpu", "--out", str(run), "--set", "train_steps=2",
                 "eval_every=0", "dim=16", "heads=2", "task.num_aug=2", "task.canvas=4",
                 "eval_batch_size=64", "threads=1", "progress=false", "value=true",
                 "noise=0.2", *sets]) == 0  # fmt: skip
    capsys.readouterr()
    out = tmp_path / "smc"
    assert main(["eval", "--checkpoint", str(run), "--no-progress", "--sup-steps", "2",
                 "--interpreter", "smc", "--weight", "value", "--particles", "3",
                 "--out", str(out)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "noise: the run's own training noise (sigma 0.2" in text
    payload = json.loads((out / "results.json").read_text())
    assert payload["particles"]["weight"] == "value" and payload["particles"]["noise"] == 0.2
    assert payload["reports"]["ema"] == [str(out / "submission.json")]
    sub = json.loads((out / "submission.json").read_text())
    assert sorted(sub) == ["test4", "test5"]
    decoders = {r["decoder"] for r in payload["results"]["ema"]}
    assert "best_value" in decoders and not decoders & {"verified", "first_verified"}


def test_best_value_equals_a_loop_over_steps_and_particles_on_random_recordings():
    """Oracle: max over (step, particle) of (value, step, q_halt), the first particle on a
    full tie; K = 1 and one step included, values drawn from few levels so ties happen."""
    g = torch.Generator().manual_seed(0)
    for trial in range(40):
        S, b, K = 1 + trial % 3, 1 + trial % 2, 1 + trial % 4
        answers = torch.randint(0, 4, (S, b, K, 2), generator=g)
        value = torch.randint(-1, 2, (S, b, K), generator=g).float()
        q = torch.randint(-1, 2, (S, b, K), generator=g).float()
        steps = Steps(answers, q, None, torch.full((S, b, K), 1 / K), torch.zeros(S, b, K), value)
        chosen, chosen_q = best_value(steps)
        for p in range(b):
            cells = [(t, k) for t in range(S) for k in range(K)]
            key = lambda c: (float(value[c[0], p, c[1]]), c[0], float(q[c[0], p, c[1]]))  # noqa: E731, B023
            t, k = max(cells, key=lambda c: (key(c), -c[1]))
            assert chosen[p].tolist() == answers[t, p, k].tolist(), (trial, p)
            assert float(chosen_q[p]) == float(q[t, p, k])
