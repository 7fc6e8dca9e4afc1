"""The ``warp-kelvin`` console script: a launcher with no imports of its own.

The command line lives in ``warp_kelvin.apps.cli``; importing it loads Warp and NumPy, which takes
a few tenths of a second. A Ctrl-C (or SIGTERM) in that time would print Python's traceback, so
this launcher handles both signals from its first line and exits 130 (143) with one line, as the
command line itself does once it runs.
"""

import signal
import sys


def main() -> int:
    """Import the command line under a signal handler, then run it (it installs its own)."""
    received = []

    def during_import(signum: int, frame: object) -> None:
        received.append(signum)
        raise KeyboardInterrupt

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, during_import)
    try:
        from warp_kelvin.apps.cli import main as cli_main
    except KeyboardInterrupt:
        signum = received[0] if received else signal.SIGINT
        print(f"warp-kelvin: interrupted ({signal.Signals(signum).name}) while starting; nothing was written",
              file=sys.stderr)
        return 128 + signum
    # The handler stays until the command line installs its own (no moment without one).
    try:
        code = cli_main()
    except KeyboardInterrupt:  # a signal in the instant before cli_main's handlers are in place
        signum = received[-1] if received else signal.SIGINT
        print(f"warp-kelvin: interrupted ({signal.Signals(signum).name}) while starting; nothing was written",
              file=sys.stderr)
        return 128 + signum
    return _finished(code)


def _finished(code: int) -> int:
    """The command is done (its output, if any, in place, its status decided): a signal during the
    interpreter's shutdown must not turn that status into 130 or 143, so both are ignored from here."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    return code


if __name__ == "__main__":
    sys.exit(main())
