"""``python -m stealthplan.cli``."""

import signal
import sys

# Until main() has its handlers in place (the imports), and after it returns (interpreter
# shutdown), Ctrl-C ends the process by the signal (the shell's 130), never with a traceback.
signal.signal(signal.SIGINT, signal.SIG_DFL)

from stealthplan.cli.main import main  # noqa: E402

sys.exit(main())
