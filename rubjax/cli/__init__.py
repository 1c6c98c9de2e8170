"""The `rubjax` command line (`rubjax = "rubjax.cli:main"`).

* `_common`: what the subcommands share: `CLIError` (a user error: one line
  on stderr, exit status 2), every option used by more than one subcommand
  (declared once there, with the default of the library function it sets),
  output checks, writers that never lose a result, and status lines.
* `simulate`, `sweep`, `figures`, `identify`, `analyse`, `runup`, and the
  folder commands `basins`, `branches`, `waterfall` (`_common.folder_command`):
  one module per subcommand (or family), each with `register(subparsers)`,
  which adds its parsers and sets `func` to a handler `handler(args) -> int`;
  `identify` registers `design` (`design.py`: which speeds to measure next)
  beside itself, and the two share their fit options through
  `_identify_options`.
* `_main`: `main`, which builds the parser from those modules and dispatches.
  Errors in arguments (and any `ValueError`/`TypeError`/`OSError` from the
  library's checks and writers) print one line and exit with status 2, never
  a traceback.
"""

from ._common import CLIError
from ._main import build_parser, main

__all__ = ["CLIError", "build_parser", "main"]
