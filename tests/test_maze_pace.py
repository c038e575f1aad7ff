"""The pace of the maze sampler: the acceptance-rate bound against the exact Poisson limit, the
stop decision against simulated samplers of known speed, the timed redraw of the bar, and a
hopeless request stopped in a second or two by a fake clock."""

import io
import itertools
import time

import numpy as np
import pytest
from scipy import stats
from tqdm import tqdm

from rimppl.tasks.maze import generate as gen
from rimppl.tasks.maze.pace import CONFIDENCE, Pace, Ticker, TooSlow, duration, poisson_upper


@pytest.mark.parametrize("k", [*range(30), 100, 1000, 100_000])
def test_the_rate_bound_is_the_exact_poisson_limit_or_a_little_above(k):
    exact = stats.chi2.ppf(CONFIDENCE, 2 * k + 2) / 2  # P(Poisson(exact) <= k) = 1 - CONFIDENCE
    assert exact * (1 - 1e-12) <= poisson_upper(k) <= exact * 1.02


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def simulate(p, speed, chunk, wanted, bound, seed):
    """A sampler keeping each candidate with probability p at ``speed`` candidates per
    second; the chunk at which the pace stops it (None: it finished)."""
    rng = np.random.default_rng(seed)
    clock = Clock()
    pace = Pace(wanted, bound, "things", clock=clock)
    for i in itertools.count():
        clock.now += chunk / speed
        kept = int(rng.binomial(chunk, p))
        try:
            pace.record(chunk, kept)
        except TooSlow:
            return i
        if pace.kept >= wanted:
            return None


# 100 results at p = 1e-3 and 1e4 candidates per second: 10 s expected; chunks of 0.05 s


def test_a_request_that_fits_the_bound_is_hardly_ever_stopped():
    stopped = [simulate(1e-3, 1e4, 500, 100, 15.0, seed) for seed in range(200)]
    assert sum(s is not None for s in stopped) <= 2


def test_a_request_twice_over_the_bound_is_stopped_before_the_bound_is_spent():
    stopped = [simulate(1e-3, 1e4, 500, 100, 5.0, seed) for seed in range(200)]
    assert all(s is not None and s * 0.05 < 5.0 for s in stopped)


def test_none_kept_stops_right_after_the_warmup_when_even_the_bound_rate_is_too_slow():
    clock = Clock()
    pace = Pace(2000, 60.0, "mazes", clock=clock)
    for _ in range(2):  # the first chunk and one of the warm-up: no decision yet
        clock.now += 1.0
        pace.record(10_000, 0)
    clock.now += 1.0
    with pytest.raises(TooSlow) as err:  # 2000 / (6.9 / 30000 * 10000 per s) = 870 s
        pace.record(10_000, 0)
    assert "no mazes kept among 30,000 candidates (10,000 per second)" in str(err.value)
    assert "at least 14.5 minutes, over the bound of 60 seconds" in err.value.problem


def test_no_bound_or_nothing_left_never_stops():
    clock = Clock()
    unbounded, done = Pace(10**9, None, "x", clock=clock), Pace(5, 1.0, "x", clock=clock)
    for _ in range(50):
        clock.now += 10.0
        unbounded.record(10, 0)
        done.record(10, 5)  # all 5 found: no estimate needed


def test_durations_read_in_the_largest_fitting_unit():
    assert [duration(s) for s in (59, 600, 3 * 3600, 5 * 86400, 1e9)] == [
        "59 seconds",
        "10 minutes",
        "3 hours",
        "5 days",
        "31.7 years",
    ]


def test_the_ticker_redraws_the_bar_while_nothing_is_accepted():
    out = io.StringIO()
    bar = tqdm(total=1, file=out, mininterval=0, disable=False)
    bar.set_postfix_str("candidates=12,345", refresh=False)
    ticker = Ticker(bar, interval=0.02)
    deadline = time.monotonic() + 5
    while "candidates=12,345" not in out.getvalue() and time.monotonic() < deadline:
        time.sleep(0.01)
    ticker.close()
    assert "candidates=12,345" in out.getvalue()  # drawn with no update() call
    drawn = out.getvalue()
    time.sleep(0.1)
    assert out.getvalue() == drawn  # closed: no more redraws
    bar.close()


@pytest.mark.parametrize("size, min_path", [(10, 68), (6, 23)])
def test_a_hopeless_split_stops_after_the_warmup(size, min_path):
    ticks = itertools.count()  # one second per clock reading: 8192 candidates a second
    pace = Pace(1000, 60.0, "mazes", clock=lambda: float(next(ticks)))
    with pytest.raises(TooSlow, match="no mazes kept among 24,576 candidates"):
        gen.generate_split(size, min_path, 1000, split="test", pace=pace)
    assert pace.chunks == 3 and pace.kept == 0  # at once after the warm-up: 437 s at least


def test_generate_dataset_checks_its_bound():
    with pytest.raises(gen.TaskError, match="max_minutes: must be a finite number >= 0"):
        gen.generate_dataset(5, 7, 1, 1, max_minutes=-1)


def test_a_maze_task_with_a_hopeless_min_path_stops_in_its_time_bound():
    # 6x6 mazes have no shortest path longer than 23 moves: with no bound this would run forever
    from rimppl.tasks.maze.task import MazeTask

    task = MazeTask(size=6, min_path=23, train_size=50, test_size=5, cache=False, max_minutes=0.01)
    with pytest.raises(TooSlow, match="max_minutes"):
        task.test_split()


def test_a_test_split_of_another_size_does_not_draw_the_training_mazes(tmp_path, monkeypatch):
    from rimppl.tasks.maze import task as maze_task

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    options = dict(size=5, min_path=7, train_size=40, test_size=6)
    both = maze_task.MazeTask(**options, cache=False)
    expected = both._data[1]  # the test split generated beside the training mazes
    assert both.test_split().inputs.shape[0] == 6

    def no_training_mazes(*args, **kwargs):
        raise AssertionError("the training mazes were generated for a test split")

    monkeypatch.setattr(maze_task, "generate_dataset", no_training_mazes)
    for cache in (True, True, False):  # generated and cached, read back, generated again
        alone = maze_task.MazeTask(**options, cache=cache).test_split()
        assert (alone.inputs.numpy() == expected.inputs).all()
        assert (alone.labels.numpy() == expected.labels).all()
    assert (tmp_path / "rimppl" / "maze").exists()
