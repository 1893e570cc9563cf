"""Writing to a child that may die: EPIPE must be an error we handle, never a silent death.

The command-line entry points set SIGPIPE to its default (``cli.common``), so that
``generate ... | head`` ends quietly.  With that default, a write into a pipe whose reader has
died kills the whole process at once, with no message and no clean-up.  That happens whenever
we talk to children that can die under us: the process pool of ``generate --jobs``, and
ORB-SLAM3, which aborts in about one run in four.  One ORB-SLAM3 abort during the first frames
silently ended a 36-sequence sweep twice in this way.  Inside this context SIGPIPE is ignored,
so the write raises ``BrokenPipeError`` and the caller reports the child's death.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator


@contextlib.contextmanager
def pipe_errors_not_fatal() -> Iterator[None]:
    """Ignore SIGPIPE for the duration, then restore the caller's disposition.

    Signal dispositions can only be changed from the main thread. Elsewhere this does nothing;
    a node that talks to a child from a worker thread ignores SIGPIPE for its whole life instead.
    """
    if not hasattr(signal, 'SIGPIPE') or threading.current_thread() is not \
            threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGPIPE, previous)
