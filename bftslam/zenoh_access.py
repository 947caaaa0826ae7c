"""Zenoh access control of a swarm: who may publish, serve and query what, enforced by the
router with the middleware's own mechanism (``transport/auth/usrpwd`` identifies every client,
``access_control`` with ``default_permission = "deny"`` filters what each may send).

Identities (Zenoh user names) and what each may do on ``bftslam/<swarm>/**``:

==============  ============================================================================
everyone        subscribe and query anything; receive publications, replies and declarations
``robot<i>``    publish ``robot/<i>/{tx,block,head,posegraph,estimate,status}``; serve and
                answer ``robot/<i>/{chain,state}``
``simulator``   publish ``clock``, ``proximity``, ``control``, ``groundtruth``, ``run`` and every
                ``robot/<i>/sensor``; serve and answer ``robot/<i>/keyframes``. The launcher, which
                holds the simulator's signing key too (``bftslam.credentials``), logs in as it
``recorder``,   nothing more: they only subscribe and query
``dashboard``
==============  ============================================================================

A client without credentials, or with a wrong password, cannot open a session at all; an
authenticated client's put outside its rules is dropped by the router (silently for the
publisher). ``write_access`` writes a run's files (mode 0600): ``users.txt`` (the router's
``dictionary_file``), ``router.json5`` and one ``<identity>.json5`` client config each, with a
fresh random password per identity. ``bftslam swarm``, ``bftslam zenoh-access`` (docker
compose's genesis service) and ``deploy/netns_swarm.py`` all use it; ``deploy/zenoh/acl-example
.json5`` is its output for a 3-robot swarm (held equal by a test).
"""

from __future__ import annotations

import json
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROBOT_PUBLISHES = ("tx", "block", "head", "posegraph", "estimate", "status")
ROBOT_SERVES = ("chain", "state")
SIMULATOR_PUBLISHES = ("clock", "proximity", "control", "groundtruth", "run")
OBSERVERS = ("recorder", "dashboard")
SIMULATOR = "simulator"
ROUTER_USER = "router"


def robot_user(robot: int) -> str:
    """The Zenoh user name of robot ``robot``'s node."""
    return f"robot{robot}"


def identities(robots: int) -> tuple[str, ...]:
    """Every client identity of a swarm of ``robots`` robots."""
    return (SIMULATOR, *OBSERVERS, *(robot_user(r) for r in range(robots)))


def _rule(rule_id: str, flows: list[str], messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": flows,
        "messages": messages,
        "key_exprs": keys,
    }


def access_control(swarm: str, robots: int) -> dict[str, Any]:
    """The router's ``access_control`` section for ``swarm`` with robots ``0..robots-1``."""
    p = f"bftslam/{swarm}"
    rules = [
        # Everyone: subscribe and query; receive data, replies and the declarations that make
        # matching listeners (wait_for_subscribers / wait_for_queryables) work.
        _rule("observe-in", ["ingress"], ["declare_subscriber", "query"], [f"{p}/**"]),
        _rule(
            "observe-out",
            ["egress"],
            ["put", "reply", "declare_subscriber", "declare_queryable"],
            [f"{p}/**"],
        ),
        _rule(
            "simulator-publish",
            ["ingress"],
            ["put"],
            [*(f"{p}/{t}" for t in SIMULATOR_PUBLISHES), f"{p}/robot/*/sensor"],
        ),
        _rule(
            "simulator-serve-in",
            ["ingress"],
            ["declare_queryable", "reply"],
            [f"{p}/robot/*/keyframes"],
        ),
        _rule("simulator-serve-out", ["egress"], ["query"], [f"{p}/robot/*/keyframes"]),
    ]
    subjects: list[dict[str, Any]] = [{"id": SIMULATOR, "usernames": [SIMULATOR]}]
    subjects += [{"id": name, "usernames": [name]} for name in OBSERVERS]
    policies: list[dict[str, Any]] = [
        {"id": "simulator", "subjects": [SIMULATOR], "rules": ["observe-in", "observe-out",
         "simulator-publish", "simulator-serve-in", "simulator-serve-out"]},
        {"id": "observers", "subjects": list(OBSERVERS), "rules": ["observe-in", "observe-out"]},
    ]  # fmt: skip
    for robot in range(robots):
        name, r = robot_user(robot), f"{p}/robot/{robot}"
        rules += [
            _rule(f"{name}-publish", ["ingress"], ["put"], [f"{r}/{t}" for t in ROBOT_PUBLISHES]),
            _rule(
                f"{name}-serve-in",
                ["ingress"],
                ["declare_queryable", "reply"],
                [f"{r}/{t}" for t in ROBOT_SERVES],
            ),
            _rule(f"{name}-serve-out", ["egress"], ["query"], [f"{r}/{t}" for t in ROBOT_SERVES]),
        ]
        subjects.append({"id": name, "usernames": [name]})
        policies.append(
            {
                "id": name,
                "subjects": [name],
                "rules": [
                    "observe-in",
                    "observe-out",
                    f"{name}-publish",
                    f"{name}-serve-in",
                    f"{name}-serve-out",
                ],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


@dataclass(frozen=True)
class AccessFiles:
    """Where ``write_access`` put a run's Zenoh credentials and configs."""

    directory: Path

    @property
    def router_config(self) -> Path:
        """The router's config (listen endpoints, the user dictionary, the ACL)."""
        return self.directory / "router.json5"

    def client_config(self, identity: str) -> Path:
        """The client config of ``identity`` (``robot<i>``, ``simulator``, ``recorder``, ...)."""
        return self.directory / f"{identity}.json5"

    def robot_config(self, robot: int) -> Path:
        """The client config of robot ``robot``'s node."""
        return self.client_config(robot_user(robot))


def _write_secret(path: Path, text: str) -> None:
    path.touch(mode=0o600)
    path.chmod(0o600)
    path.write_text(text, encoding="utf-8")


def client_config(user: str, password: str, connect: list[str]) -> dict[str, Any]:
    """A client session of ``user`` to the router at ``connect`` (multicast scouting off)."""
    return {
        "mode": "client",
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}},
    }


def router_config(
    swarm: str, robots: int, listen: list[str], dictionary: Path, password: str
) -> dict[str, Any]:
    """The router's config: ``listen``, the user dictionary, ``access_control``."""
    return {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "auth": {
                "usrpwd": {
                    "user": ROUTER_USER,
                    "password": password,
                    "dictionary_file": str(dictionary),
                }
            }
        },
        "access_control": access_control(swarm, robots),
    }


def write_access(
    directory: Path,
    swarm: str,
    robots: int,
    listen: list[str],
    connect: list[str],
    dictionary_path: Path | None = None,
) -> AccessFiles:
    """Write fresh credentials and every config of a swarm into ``directory`` (mode 0700, files
    0600). ``listen``: the router's endpoints; ``connect``: the endpoint clients dial (a
    ``--connect`` flag replaces it); ``dictionary_path``: where the router will read
    ``users.txt`` (default: where it is written)."""
    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    passwords = {name: secrets.token_urlsafe(24) for name in (ROUTER_USER, *identities(robots))}
    users = directory / "users.txt"
    _write_secret(users, "".join(f"{n}:{pw}\n" for n, pw in passwords.items() if n != ROUTER_USER))
    files = AccessFiles(directory)
    router = router_config(
        swarm, robots, listen, dictionary_path or users.resolve(), passwords[ROUTER_USER]
    )
    _write_secret(files.router_config, json.dumps(router, indent=2) + "\n")
    for name in identities(robots):
        config = client_config(name, passwords[name], connect)
        _write_secret(files.client_config(name), json.dumps(config, indent=2) + "\n")
    return files
