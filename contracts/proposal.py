"""The loop-closure proposal: thesis Table 3.1 plus what SE(2) needs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from contracts.errors import InvalidProposal
from contracts.se2 import Matrix3, Pose2

Vertex = tuple[int, int]
"""A pose-graph vertex: ``(robot id, keyframe id)``."""

MAX_SCENE_LENGTH = 64
MAX_DESCRIPTOR_LENGTH = 128
MAX_ROBOT_ID = 0xFFFF
MAX_KEYFRAME_ID = 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class LoopClosureProposal:
    """An inter-robot loop closure measured by ``sender``.

    ``transform`` is the pose of the receiver's keyframe in the sender keyframe's frame,
    ``T = inv(P_sender) * P_receiver``, as ``(dx, dy, dtheta)``. ``covariance`` is its 3x3
    body-frame covariance (row-major, 9 floats) or ``None``. ``sender_pose`` and
    ``receiver_pose`` are the keyframe poses in each robot's own odometry frame, when known.
    ``descriptor`` is the place-recognition descriptor (opaque text) bound to the scene.
    """

    scene: str
    sender: int
    sender_keyframe: int
    receiver: int
    receiver_keyframe: int
    transform: Pose2
    covariance: Matrix3 | None = None
    sender_pose: Pose2 | None = None
    receiver_pose: Pose2 | None = None
    descriptor: str | None = None

    @property
    def tail(self) -> Vertex:
        """The sender's vertex."""
        return (self.sender, self.sender_keyframe)

    @property
    def head(self) -> Vertex:
        """The receiver's vertex."""
        return (self.receiver, self.receiver_keyframe)

    @property
    def edge_key(self) -> tuple[str, int, int, int, int]:
        """Identity of the measured edge; a second proposal of it is a duplicate."""
        return (
            self.scene,
            self.sender,
            self.sender_keyframe,
            self.receiver,
            self.receiver_keyframe,
        )

    def validated(self) -> LoopClosureProposal:
        """Return ``self`` after checking every field; raise ``InvalidProposal`` otherwise."""
        if not isinstance(self.scene, str) or not 0 < len(self.scene) <= MAX_SCENE_LENGTH:
            raise InvalidProposal(f"scene must be a string of 1..{MAX_SCENE_LENGTH} characters")
        for name in ("sender", "receiver"):
            value = getattr(self, name)
            if not _is_int(value) or not 0 <= value <= MAX_ROBOT_ID:
                raise InvalidProposal(f"{name} must be an integer in 0..{MAX_ROBOT_ID}")
        for name in ("sender_keyframe", "receiver_keyframe"):
            value = getattr(self, name)
            if not _is_int(value) or not 0 <= value <= MAX_KEYFRAME_ID:
                raise InvalidProposal(f"{name} must be an integer in 0..{MAX_KEYFRAME_ID}")
        _check_floats("transform", self.transform, 3)
        if self.sender_pose is not None:
            _check_floats("sender_pose", self.sender_pose, 3)
        if self.receiver_pose is not None:
            _check_floats("receiver_pose", self.receiver_pose, 3)
        if self.covariance is not None:
            _check_floats("covariance", self.covariance, 9)
            cov = self.covariance
            if any(
                abs(cov[3 * r + c] - cov[3 * c + r]) > 1e-9 * (1 + abs(cov[3 * r + c]))
                for r in range(3)
                for c in range(r + 1, 3)
            ):
                raise InvalidProposal("covariance must be symmetric")
            if cov[0] <= 0 or cov[4] <= 0 or cov[8] <= 0:
                raise InvalidProposal("covariance must have a positive diagonal")
        if self.descriptor is not None and (
            not isinstance(self.descriptor, str) or len(self.descriptor) > MAX_DESCRIPTOR_LENGTH
        ):
            raise InvalidProposal(f"descriptor must be a string of at most {MAX_DESCRIPTOR_LENGTH}")
        return self

    def to_dict(self) -> dict[str, Any]:
        """Return the JSON form used by ``bftslam contract replay``; optional fields omitted."""
        out: dict[str, Any] = {
            "scene": self.scene,
            "sender": self.sender,
            "sender_keyframe": self.sender_keyframe,
            "receiver": self.receiver,
            "receiver_keyframe": self.receiver_keyframe,
            "transform": list(self.transform),
        }
        if self.covariance is not None:
            out["covariance"] = [list(self.covariance[r * 3 : r * 3 + 3]) for r in range(3)]
        if self.sender_pose is not None:
            out["sender_pose"] = list(self.sender_pose)
        if self.receiver_pose is not None:
            out["receiver_pose"] = list(self.receiver_pose)
        if self.descriptor is not None:
            out["descriptor"] = self.descriptor
        return out

    @classmethod
    def from_dict(cls, data: Any) -> LoopClosureProposal:
        """Parse the JSON form; raise ``InvalidProposal`` with a one-line reason."""
        if not isinstance(data, dict):
            raise InvalidProposal("a proposal must be a JSON object")
        if not data.keys() <= _FIELDS:
            unknown = sorted(repr(k)[:40] for k in data.keys() - _FIELDS)
            raise InvalidProposal(f"unknown field(s): {', '.join(unknown[:5])}")
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise InvalidProposal(f"missing field(s): {', '.join(missing)}")
        covariance = data.get("covariance")
        if covariance is not None:
            if (
                not isinstance(covariance, list)
                or len(covariance) != 3
                or not all(isinstance(row, list) and len(row) == 3 for row in covariance)
            ):
                raise InvalidProposal("covariance must be a 3x3 list of lists")
            covariance = _as_tuple(
                "covariance", [*covariance[0], *covariance[1], *covariance[2]], 9
            )
        sender_pose = data.get("sender_pose")
        receiver_pose = data.get("receiver_pose")
        proposal = cls(
            data["scene"],
            data["sender"],
            data["sender_keyframe"],
            data["receiver"],
            data["receiver_keyframe"],
            _as_tuple("transform", data["transform"], 3),  # type: ignore[arg-type]
            covariance,  # type: ignore[arg-type]
            None if sender_pose is None else _as_tuple("sender_pose", sender_pose, 3),  # type: ignore[arg-type]
            None if receiver_pose is None else _as_tuple("receiver_pose", receiver_pose, 3),  # type: ignore[arg-type]
            data.get("descriptor"),
        )
        return proposal.validated()


_REQUIRED = ("scene", "sender", "sender_keyframe", "receiver", "receiver_keyframe", "transform")
_FIELDS = frozenset((*_REQUIRED, "covariance", "sender_pose", "receiver_pose", "descriptor"))


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _as_tuple(name: str, value: Any, length: int) -> tuple[float, ...]:
    if type(value) is list and len(value) == length:
        for v in value:
            if type(v) is not float:
                break
        else:  # the common case: JSON floats only
            return tuple(value)
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise InvalidProposal(f"{name} must be a list of {length} numbers")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InvalidProposal(f"{name} must be a list of {length} numbers")
        try:
            out.append(float(v))
        except OverflowError:  # an integer beyond the float range
            raise InvalidProposal(f"{name} must hold {length} finite numbers") from None
    return tuple(out)


def _check_floats(name: str, value: Any, length: int) -> None:
    if not isinstance(value, tuple) or len(value) != length:
        raise InvalidProposal(f"{name} must be a tuple of {length} floats")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InvalidProposal(f"{name} must hold {length} finite numbers")
