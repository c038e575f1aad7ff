"""Worker processes that do not outlive the benchmark that started them."""

from __future__ import annotations

import os
import threading
import time


def exit_with_parent(parent: int, every_s: float = 2.0) -> None:
    """Pool initializer: end this worker when the process that started it is gone.

    A benchmark stopped by SIGTERM or SIGKILL does not run its pool's shutdown, and its workers
    would train on for the rest of their run (an hour of a shared core, for a record nobody
    stores, and with ``--keep`` a kept folder that makes the next resume refuse to start).
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()
