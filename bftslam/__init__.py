"""bftslam: command line, swarm launcher, recorder, evaluation and experiments.

The layers it ties together live in ``contracts`` (the pure contract), ``node`` (ledger,
consensus and the robot node service), ``simulator`` and ``dashboard``.
"""

__version__ = "0.1.0"
