"""A progress line for one long call that has nothing to count.

Compiling and running one program (a fit's warm-up, its first Newton solve at
every dwell, a design's solve at every candidate speed) can take minutes on a
loaded machine and reports nothing while it runs. `waiting` shows that it is
alive: its line, with the time since `t0` rewritten in place every second
(with a carriage return, as the sweeps' `Progress` line is), and ended with a
newline when the call returns. Where the work can be counted (the profile
re-fits), `rubjax._sweep.Progress` itself is used.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

__all__ = ["waiting"]


@contextlib.contextmanager
def waiting(message: str, enabled: bool, t0: float, every: float = 1.0, stream=None):
    """Show `message` and the seconds since `t0` while the block runs.

    Args:
        message: what is being done, e.g. "identify: warm-up ...".
        enabled: print anything at all (False: the block just runs).
        t0: `time.perf_counter()` that the times count from, s.
        every: seconds between rewrites of the line.
        stream: where to print (default `sys.stderr`, read when called).
    """
    if not enabled:
        yield
        return
    stream = sys.stderr if stream is None else stream
    lock = threading.Lock()

    def show(end: str = "") -> None:
        with lock:
            elapsed = time.perf_counter() - t0
            print(f"\r{message} {elapsed:.1f}s", end=end, file=stream, flush=True)

    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(every):
            show()

    show()
    # A daemon thread: the computation releases the GIL while it compiles and
    # runs, and an interrupt of the main thread does not wait for this one.
    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        show("\n")
