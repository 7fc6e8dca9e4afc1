import signal
import sys

from .apps.cli import main

code = main()
for s in (signal.SIGINT, signal.SIGTERM):  # done: a signal during shutdown must not change the status
    signal.signal(s, signal.SIG_IGN)
sys.exit(code)
