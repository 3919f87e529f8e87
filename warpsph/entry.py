"""The first code the `warpsph` command runs (console script and `python -m warpsph`).

A signal that arrives while Python is still importing the command's modules (argparse, then Warp and
USD) must end the command the same way a later one does: one line, exit status 128 + the signal
number, no traceback. Until `cli.main` installs the real handlers (interrupts.py), a minimal one ends
the process at once: nothing has been written yet at that point.
"""
import os
import signal

SIGNAL_NAMES = ("SIGINT", "SIGTERM", "SIGHUP")


def _stop_at_once(signum, frame) -> None:
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    os.write(2, f"warpsph: interrupted by {name}\n".encode())
    os._exit(128 + signum)


def main(argv=None) -> int:
    """Install the start-up handlers, then run `warpsph.cli.main(argv)`."""
    for name in SIGNAL_NAMES:
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _stop_at_once)
    from .cli import main as cli_main

    return cli_main(argv)
