"""The ``heactv`` console script's first module: SIGINT, SIGTERM and SIGHUP are noted from its
first lines on, before the CLI and its imports load (:mod:`heactv.system.cli` and what it
imports take tens of milliseconds, during which Python's default handlers would print a
``KeyboardInterrupt`` traceback or end the process without a word).  A signal in that window
ends the command as a signal before any run does: the one-line message and exit 128 + N.
"""
import signal

#: signals received before :func:`heactv.system.cli.main` installed its handlers
_EARLY: list = []


def _note(signum, frame):
    _EARLY.append(signum)


for _name in ("SIGINT", "SIGTERM", "SIGHUP"):
    if hasattr(signal, _name):
        signal.signal(getattr(signal, _name), _note)


def console_main() -> None:  # pragma: no cover - the process exit itself
    """The console script: :func:`heactv.system.cli.console_main` with the early signals."""
    from .cli import console_main as cli_console_main
    cli_console_main(early_signals=_EARLY)
