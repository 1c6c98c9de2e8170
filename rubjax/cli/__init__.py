"""The `rubjax` command line (`rubjax = "rubjax.cli:main"`).

* what the subcommands share, one module a concern: `_errors` (`CLIError`, a
  user error: one line on stderr, exit status 2; the line for failed grid
  points), `_arguments` (declaring options with the default of the library
  function they set, read from its source by `_library_source` without
  importing it; checks run before a handler; the arguments several
  subcommands take),
  `_physics_options` (the model and its parameters), `_method_options` (the
  integration method), `_long_run_options` (checkpoints, a Dask cluster),
  `_files` (input and output locations checked before any computing; writers
  that never lose a result) and `_folder_commands` (commands that write
  NAME.npz and NAME.png into a folder). Every option used by more than one
  subcommand is declared once, in one of them.
* `simulate`, `sweep`, `figures`, `identify`, `analyse`, `runup`, and the
  folder commands `basins`, `bifset`, `branches`, `waterfall`
  (`_folder_commands.folder_command`):
  one module per subcommand (or family), each with `register(subparsers)`,
  which adds its parsers and sets `func` to a handler `handler(args) -> int`;
  `identify` registers `design` (`design.py`: which speeds to measure next)
  beside itself, and the two share their fit options through
  `_identify_options`.
* `_main`: `main`, which builds the parser from those modules and dispatches.
  Errors in arguments (and any `ValueError`/`TypeError`/`OSError` from the
  library's checks and writers) print one line and exit with status 2, never
  a traceback. Building the parser and the checks that need no JAX import
  none (the names and ranges come from `rubjax._names`): a bad argument is
  answered before JAX starts.
"""

from ._errors import CLIError
from ._main import build_parser, main

__all__ = ["CLIError", "build_parser", "main"]
