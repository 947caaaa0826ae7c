"""Exceptions raised by the simulator.

Hierarchy::

    SimulatorError     base of everything the simulator raises
    └── ScenarioError  a scenario file or value that is invalid (one-line message naming the
                       file and the key)
"""


class SimulatorError(Exception):
    """Base class of simulator exceptions."""


class ScenarioError(SimulatorError):
    """An invalid scenario: unknown key, wrong type or out-of-range value."""
