"""A reader that stops early (``rimppl presets tiny | head``) ends a command quietly: exit
status 141 (128 + SIGPIPE, as ``yes | head`` reports it), nothing on stderr, no traceback.

The pipe is shrunk to one page so that the writer is still writing when the reader closes
(its output does not fit): the broken pipe is certain, not a race."""

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = 4096  # the smallest pipe Linux makes


def _run_into_closing_reader(argv, lines_read, buffered):
    """Run ``python -m rimppl ARGV`` into a one-page pipe; read ``lines_read`` lines, close it;
    return (exit status, the lines read, stderr). ``buffered``: stdout block-buffered (what a
    pipe gets), so the text may meet the closed pipe only at the flush at exit; else each
    print writes at once (PYTHONUNBUFFERED=1)."""
    read_end, write_end = os.pipe()
    fcntl.fcntl(write_end, fcntl.F_SETPIPE_SZ, PAGE)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env.update({} if buffered else {"PYTHONUNBUFFERED": "1"})
    proc = subprocess.Popen([sys.executable, "-m", "rimppl", *argv], cwd=ROOT, env=env,
                            stdout=write_end, stderr=subprocess.PIPE)  # fmt: skip
    os.close(write_end)
    got = b""
    while got.count(b"\n") < lines_read:  # byte by byte: take no more than the lines asked for
        byte = os.read(read_end, 1)
        if not byte:
            break
        got += byte
    os.close(read_end)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, got.decode(), err.decode()


def test_a_reader_closing_after_one_line_ends_the_command_quietly():
    # train --help is ~8 kB, so its flush is still blocked on the full one-page pipe.
    # (Unbuffered, its one write would end short without an error: nothing to handle.)
    code, got, err = _run_into_closing_reader(["train", "--help"], 1, buffered=True)
    assert got.startswith("usage: rimppl train")
    assert err == "" and code == 141, (code, err)


@pytest.mark.parametrize("buffered", [True, False])
def test_output_to_a_pipe_closed_before_it_is_written_is_quiet(buffered):
    # presets tiny (~2 kB) fits the pipe: its first write already meets the closed pipe
    # (buffered: the flush at exit, after the command's run returned)
    code, got, err = _run_into_closing_reader(["presets", "tiny"], 0, buffered)
    assert got == "" and err == "" and code == 141, (code, err)
