"""Errors of the ``bftslam`` package and the exit codes of the command line.

Exit codes of ``bftslam`` (``bftslam.cli.main``):

- 0: success.
- 1: a runtime failure, ``RunFailure``: the input was fine but the work failed (a run or a
  swarm child that dies, a timeout, a router that does not answer, a ledger that does not
  verify, an experiment run that fails).
- 2: a usage error, ``CliError``: argparse's own errors, a bad flag or value, an input file
  named on the command line that cannot be read or is invalid, an output path that cannot be
  written.
- 130: interrupted (SIGINT).

``main`` prints a ``CliError`` (or ``RunFailure``) as one line ``bftslam: error: ...`` and exits
with its ``exit_code``. Library modules never raise them: they raise their own hierarchies
(``contracts.errors``, ``node.errors``, ``simulator.errors``, ``SwarmError`` below), which the
commands translate.

Hierarchy::

    CliError                the command line; exit code 2
        RunFailure          exit code 1
    SwarmError              bftslam.swarm (the process swarm) failed while running
        SwarmOptionsError   options or input files that no swarm can run with
"""


class CliError(Exception):
    """A one-line usage error for the user: a flag, value or named file is wrong; exit code 2."""

    exit_code = 2


class RunFailure(CliError):
    """A one-line error for the user: the input was fine but the work failed; exit code 1."""

    exit_code = 1


class SwarmError(Exception):
    """``bftslam.swarm`` failed while running: a child died, a wait timed out, the evaluation
    of the recording failed. One line naming what and where (``see logs/...``)."""


class SwarmOptionsError(SwarmError):
    """``SwarmOptions`` (or a scenario or fault file they name) that no swarm can run with;
    raised before any process starts. One line naming the flag or file."""
