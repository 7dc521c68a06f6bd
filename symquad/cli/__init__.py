"""The ``symquad`` command line.

Modules
-------
cascade_options
    The options of the cascaded flight controller: ``--controller``, its gains, the reference, disturbances.
commands
    The subcommands and ``main``.
entry
    ``launch``: the executable's entry point, with Ctrl-C handled while the commands import.
support
    One-line errors, staged outputs, SIGINT exit 130, closed pipes.
"""

from .._lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {"main": "commands", "build_parser": "commands", "launch": "entry"})
