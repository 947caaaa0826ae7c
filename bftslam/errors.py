"""User-facing errors of the command line.

``CliError`` carries a one-line message naming the file or flag and the problem; ``main``
prints it and exits with code 2. Lower layers raise their own hierarchies
(``contracts.errors``, ``node.errors``); commands translate them into ``CliError``.
"""


class CliError(Exception):
    """A one-line error for the user; exit code 2."""
