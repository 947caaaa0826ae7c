"""Exceptions raised by the contract layer.

Hierarchy::

    ContractError                 base of everything the contract raises
    └── InvalidProposal           a proposal that is malformed (NaN, bad covariance, ...);
                                  raised by ``LoopClosureProposal.validated``, never by the
                                  state machine, which refuses well-formed-but-unacceptable
                                  proposals with a ``RefusalReason`` instead of raising.
"""


class ContractError(Exception):
    """Base class of contract exceptions."""


class InvalidProposal(ContractError):
    """A proposal whose fields are malformed."""
