"""``bftslam contract replay FILE.jsonl``: run the contract offline over recorded proposals."""

from __future__ import annotations

import argparse
import gc
import sys
from dataclasses import fields
from typing import Any

import numpy as np

from bftslam.commands.replay_io import read_proposals, write_outcome
from bftslam.errors import CliError
from contracts import (
    ContractError,
    ContractParams,
    LoopClosureContract,
    LoopClosureProposal,
    RefusalReason,
    Status,
)
from contracts.batch import StreamOutcome, evaluate_stream

CONTRACT_PARAM_HELP = {
    "security_threshold": "security level at which a loop closure is validated",
    "translation_tolerance": "metres: largest translation of a triangle's cycle residual",
    "rotation_tolerance": "radians: largest wrapped rotation of a triangle's cycle residual",
    "chi2_threshold": "chi-square gate when covariances are given; 0 disables",
    "initial_balance": "tokens every robot starts with",
    "stake": "tokens a proposal costs its sender, given back when it is validated",
    "reward": "tokens a sender earns on top of its stake when its proposal is validated",
    "sensor_sigma_translation": "metres: the loop-closure sensor's nominal translation std",
    "sensor_sigma_rotation": "radians: the loop-closure sensor's nominal rotation std",
    "covariance_ratio": "a covariance's stds must lie within nominal / R .. nominal * R; 0 off",
    "max_condition": "largest condition number of a covariance's correlation matrix",
    "negative_evidence": "1: failed cycles are evidence (disputes, refutations, flags); "
    "0: the thesis's rules",
    "dispute_min_failures": "failed mutual pairs before two robots dispute each other",
    "flag_min_accusers": "credible robots disputing a sender before it is flagged",
    "refute_witnesses": "distinct third parties of conclusive failed triangles that refute",
    "strike_limit": "refuted proposals that flag their sender",
    "odometry_cycles": "1: also close cycles through the robots' signed odometry; 0: off",
    "max_odometry_span": "keyframes a cycle may run along one robot's odometry",
    "cycle_sigma_max": "metres: largest translation std of an odometry cycle that decides",
    "max_cycle_candidates": "nearest odometry-cycle candidates examined per third robot",
    "odometry_variance_floor": "smallest variance of a committed odometry increment",
    "odometry_variance_ceiling": "largest variance of a committed odometry increment",
    "odometry_max_condition": "largest condition number of an odometry covariance's correlation",
}
"""Help of each ``ContractParams`` field's flag (``contract replay``, ``genesis``)."""


def contract_param_type(name: str) -> type:
    """The command-line type of ``ContractParams`` field ``name`` (booleans as 0 / 1)."""
    value = getattr(ContractParams(), name)
    return int if isinstance(value, (bool, int)) else float


def add_contract_param_flags(parser: argparse.ArgumentParser) -> None:
    """Add one flag per contract parameter, defaulting to ``ContractParams()``."""
    d = ContractParams()
    for f in fields(ContractParams):
        default = getattr(d, f.name)
        parser.add_argument(
            "--" + f.name.replace("_", "-"),
            type=contract_param_type(f.name),
            default=int(default) if isinstance(default, bool) else default,
            help=CONTRACT_PARAM_HELP[f.name] + f" (default {default:g})",
        )


def contract_params_from_args(args: argparse.Namespace) -> ContractParams:
    """Build ``ContractParams`` from the flags of ``add_contract_param_flags``."""
    return contract_params_from_values(
        {f.name: getattr(args, f.name) for f in fields(ContractParams)}
    )


def contract_params_from_values(values: dict[str, Any]) -> ContractParams:
    """``ContractParams(**values)`` with booleans given as 0 / 1; ``CliError`` if invalid."""
    values = dict(values)
    for name in ("negative_evidence", "odometry_cycles"):
        flag = values.get(name)
        if flag is not None:
            if flag not in (0, 1):
                raise CliError(f"invalid contract parameter: {name} must be 0 or 1")
            values[name] = bool(flag)
    try:
        return ContractParams(**values)
    except ContractError as exc:
        raise CliError(f"invalid contract parameter: {exc}") from exc


def register(subparsers: Any) -> None:
    """Add ``contract replay``."""
    contract = subparsers.add_parser(
        "contract",
        help="run the loop-closure contract offline",
        description="Run the loop-closure contract offline, as every node runs it.",
    )
    sub = contract.add_subparsers(dest="contract_command", required=True, metavar="ACTION")
    replay = sub.add_parser(
        "replay",
        help="replay proposals from a JSON-lines file and print the outcome as JSON",
        description="Each line is one proposal: {scene, sender, sender_keyframe, receiver, "
        "receiver_keyframe, transform: [dx, dy, dtheta]} and optionally covariance (3x3), "
        "sender_pose, receiver_pose, descriptor. Accounts are the robots named in the file.",
    )
    replay.add_argument("file", help="JSON-lines file, '-' for standard input")
    add_contract_param_flags(replay)
    replay.add_argument(
        "--engine",
        choices=ENGINES,
        default="auto",
        help="batch: whole-stream evaluation (same outcome, faster on large logs); "
        "sequential: one proposal at a time, as a node; auto (default): batch when the "
        "stream allows it",
    )
    replay.set_defaults(func=run_replay)


ENGINES = ("auto", "batch", "sequential")


def replay(
    proposals: list[LoopClosureProposal], params: ContractParams, engine: str = "auto"
) -> dict[str, Any]:
    """Run the contract over ``proposals`` and return the JSON-ready outcome.

    ``engine``: ``sequential`` applies ``LoopClosureContract.propose`` one proposal at a time,
    as a node does; ``batch`` evaluates the whole stream with ``contracts.batch`` (same
    outcome, several times faster on large logs) and ``auto`` uses it unless the stream needs
    the sequential contract. The result carries no word of which engine ran.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}")
    accounts = sorted({p.sender for p in proposals} | {p.receiver for p in proposals})
    # The contract allocates many small containers but no reference cycles: pausing the cyclic
    # collector saves its repeated full scans of the growing state (about 20 % of the time,
    # and more while the result is built).
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        outcome = None
        if engine != "sequential":
            outcome = evaluate_stream(proposals, params, accounts)
        if outcome is None:
            if engine == "batch":
                raise CliError("this stream needs the sequential engine (see contracts/batch.py)")
            outcome = _propose_all(proposals, params, accounts)
        return {
            "loop_closures": [
                {
                    "index": i,
                    "status": _STATUS_TEXT[status],
                    "security_level": level,
                    "reason": None if reason is None else _REASON_TEXT[reason],
                }
                for i, (status, level, reason) in enumerate(
                    zip(outcome.statuses, outcome.levels, outcome.reasons, strict=True)
                )
            ],
            "triangles": outcome.triangles.tolist(),
            "reputation": {str(k): v for k, v in outcome.reputation.items()},
            "balances": {str(k): v for k, v in outcome.balances.items()},
        }
    finally:
        if was_enabled:
            gc.enable()


_STATUS_TEXT = {status: status.value for status in Status}
_REASON_TEXT = {reason: reason.value for reason in RefusalReason}


def _propose_all(
    proposals: list[LoopClosureProposal], params: ContractParams, accounts: list[int]
) -> StreamOutcome:
    """The sequential engine: ``propose`` one by one, as a node does."""
    contract = LoopClosureContract(params, accounts)
    for proposal in proposals:
        contract.propose(proposal)
    records = contract.records
    return StreamOutcome(
        [r.status for r in records],
        [r.security_level for r in records],
        [r.reason for r in records],
        np.asarray(contract.triangles, dtype=np.int64).reshape(-1, 3),
        contract.reputation,
        contract.balances,
    )


def run_replay(args: argparse.Namespace) -> int:
    """Handler of ``contract replay``."""
    params = contract_params_from_args(args)
    result = replay(read_proposals(args.file), params, args.engine)
    sys.stdout.flush()
    write_outcome(result, sys.stdout.buffer)
    sys.stdout.buffer.flush()
    return 0
