"""bftslam: command line, swarm launcher, recorder, evaluation and experiments.

The layers it ties together live in ``contracts`` (the pure contract), ``node`` (ledger,
consensus and the robot node service), ``simulator`` and ``dashboard``. The public Python API
for integration tests is ``bftslam.api`` (``bftslam.Swarm``, ...; see its docstring), with the
pytest fixtures of ``bftslam.pytest_plugin``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from bftslam.api import Head, Swarm, SwarmError, SwarmOptionsError, SwarmRun

__all__ = ["Head", "Swarm", "SwarmError", "SwarmOptionsError", "SwarmRun", "__version__"]


def __getattr__(name: str) -> Any:
    """The public API (``bftslam.api``), imported on first use: ``import bftslam`` (and with it
    every ``bftslam`` command) stays light."""
    if name in __all__ and name != "__version__":
        from bftslam import api

        return getattr(api, name)
    raise AttributeError(f"module 'bftslam' has no attribute {name!r}")
