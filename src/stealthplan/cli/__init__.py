"""The ``stealthplan`` command line: a thin layer turning library calls into files, messages
and exit codes (SPEC section 4).

``main`` holds the parser and the error-to-exit-code mapping; one module per command group
(``plan`` and ``sweep``; ``upload`` and ``download``; ``fake-vehicle``), each registering its
subcommands with :func:`.args.add_command`; ``console`` the messages and progress;
``interrupts`` Ctrl-C and SIGTERM; ``events`` the moments a test harness can act on.
"""

from .main import main

__all__ = ["main"]
