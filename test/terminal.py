"""Start a child as a terminal's foreground process would be started, for Ctrl-C tests."""
from __future__ import annotations

import signal


def sigint_default() -> None:
    """preexec_fn: SIGINT back to its default handler. A non-interactive parent (`cmd &` in a
    script, nohup) starts its children with SIGINT ignored, and Python then installs no
    KeyboardInterrupt handler: a Ctrl-C test would send a signal its subject never sees."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
