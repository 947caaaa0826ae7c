"""The sensor's keyframe log: every keyframe a robot's front end published, served on
``robot/<id>/keyframes`` so that a node restarted after a crash asks for the keyframes it missed
instead of guessing them (a real robot's front end keeps its keyframes; the node is a separate
process). The node falls back to bridging the gap when nobody answers (``NodeRuntime``).

Request: ``{"from": K}`` (UTF-8 JSON, ``node.messages.encode_keyframe_request``). Replies: the
robot's ``KeyframeMsg``s from keyframe ``K`` on, in order, at most ``MAX_REPLY_KEYFRAMES`` per
request and none stamped after ``now``, each sealed with the simulator's key for the queried
key (``node.sealed``): a node takes its own odometry from nobody else.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Protocol

from node.errors import DecodeError
from node.keys import Keys
from node.messages import KeyframeMsg, decode_keyframe_request, encode_message
from node.sealed import Sealer
from node.transport.base import IncomingQuery, Transport

log = logging.getLogger("bftslam.simulator")

MAX_REPLY_KEYFRAMES = 1000


def answer(keyframes: Sequence[KeyframeMsg], first: int, now: float) -> list[bytes]:
    """Encoded keyframes ``first..`` of one robot's log (keyframe ``k`` at ``keyframes[k]``)."""
    out = []
    for msg in keyframes[first : first + MAX_REPLY_KEYFRAMES]:
        if msg.t > now:
            break
        out.append(encode_message(msg))
    return out


class HasKeyframeLog(Protocol):
    """What ``serve_keyframe_log`` reads of a ``Simulation``."""

    @property
    def keyframe_log(self) -> dict[int, list[KeyframeMsg]]:
        """``robot -> every KeyframeMsg published``."""
        ...


def serve_keyframe_log(
    transport: Transport,
    keys: Keys,
    sim: HasKeyframeLog,
    now: Callable[[], float],
    sealer: Sealer,
) -> None:
    """Answer ``robot/<id>/keyframes`` from ``sim.keyframe_log`` (``simulator.keyframe_log``):
    a restarted node fetches the keyframes its sensor published while it was down."""

    def on_query(query: IncomingQuery) -> None:
        try:
            parsed = keys.parse(query.key)
            if parsed is None or parsed[0] is None or parsed[1] != "keyframes":
                return
            first = decode_keyframe_request(query.payload)
            key = keys.robot(parsed[0], "keyframes")
            for payload in answer(sim.keyframe_log.get(parsed[0], ()), first, now()):
                query.reply(sealer.seal_body(key, payload))
        except DecodeError as exc:
            log.warning("keyframe request on %s refused: %s", query.key, exc)
        finally:
            query.finish()

    transport.serve(keys.all_robots("keyframes"), on_query)
