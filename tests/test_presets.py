"""What the CPU presets promise beyond their values: the reasons they were chosen."""

from rimppl.training.presets import PRESETS


def test_maze_cpu_keeps_its_hardness_filter_and_has_mazes_enough_not_to_memorise():
    # Issue 16: on 2000 mazes (48 passes in 1500 steps) TRM reached 2.5% held-out exact; the
    # preset now trains on 30,000 (about 6 passes in 3000 steps), among other changes.
    config = PRESETS.build("maze-cpu")
    options = config.task_options
    assert (options["size"], options["min_path"]) == (8, 18)  # paths > 18 moves: kept
    passes = config.train_steps * config.batch_size / options["train_size"]
    assert passes <= 20, f"each training maze is seen {passes:.0f} times"
    assert options["test_size"] >= 500  # differences of a few % must not be one maze's worth
