"""A bftslam swarm across Linux network namespaces: a stand-in for separate machines.

    sudo .venv/bin/python deploy/netns_swarm.py [--groups 2] [--duration 600] [--speed 20] ...
    sudo .venv/bin/python deploy/netns_swarm.py down --prefix bft1234   # remove leftovers

Topology (one namespace per "machine", joined by veth pairs; no IP forwarding anywhere, so
every message between groups goes through the Zenoh router, as between real hosts)::

    host namespace (control station)     <prefix>-hub            <prefix>-g1 .. -gN
    simulator, recorder, dashboard  ---- router :7447 ---------- robot nodes 0..3
    10.213.H.1/24                        10.213.H.2, 10.213.k.1  10.213.k.2/24 (group k)

Every process is a Zenoh client with an explicit endpoint (deploy/zenoh/node-client.json5,
multicast scouting off) of the router's address on its own link. The run is `bftslam swarm`'s:
genesis and dev keys in --out, one node per robot, the run metadata, the simulator for
--duration, a finish message, final maps, the recorder's MCAP and its evaluation. --out also
gets ``netns.json`` (which robot ran in which namespace, at which address). Needs root.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bftslam.credentials import SIMULATOR_KEY_FILE, finish_command, run_sealer, verifier_of
from bftslam.errors import CliError, RunFailure, SwarmError, SwarmOptionsError
from bftslam.swarm import Child, Supervisor, SwarmOptions, SwarmWatcher, node_argvs, prepare
from bftslam.zenoh_access import SIMULATOR, AccessFiles, write_access
from node.keys import Keys
from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport

DEPLOY = Path(__file__).resolve().parent
CLIENT_CONFIG = DEPLOY / "zenoh" / "node-client.json5"
PORT = 7447
SUBNET = "10.213"


def say(message: str) -> None:
    """A progress line on stderr (stdout is for --json)."""
    print(f"netns_swarm: {message}", file=sys.stderr, flush=True)


def ip(*args: str, check: bool = True) -> str:
    """Run ``ip ARGS``; ``RunFailure`` with ip's own message when it fails."""
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if check and proc.returncode != 0:
        raise RunFailure(f"ip {' '.join(args)}: {proc.stderr.strip() or proc.returncode}")
    return proc.stdout


def netns_available() -> str | None:
    """``None`` when namespaces can be made here, else why not (one line)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    proc = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return f"ip netns does not work here: {proc.stderr.strip()}"
    return None


@dataclass
class Topology:
    """The namespaces, links and addresses of one run (``netns.json``)."""

    prefix: str
    groups: int
    robots: int
    host_subnet: int
    made: list[str] = field(default_factory=list)

    @property
    def hub(self) -> str:
        """The router's namespace."""
        return f"{self.prefix}-hub"

    def group(self, k: int) -> str:
        """Namespace of node group ``k`` (1-based)."""
        return f"{self.prefix}-g{k}"

    def group_of(self, robot: int) -> int:
        """Robots are split into contiguous groups: 0..3 in g1, 4..7 in g2 for 8 and 2."""
        return robot * self.groups // self.robots + 1

    def router_for_host(self) -> str:
        """The router's endpoint as the host namespace reaches it."""
        return f"tcp/{SUBNET}.{self.host_subnet}.2:{PORT}"

    def router_for_group(self, k: int) -> str:
        """The router's endpoint as group ``k`` reaches it (its own link)."""
        return f"tcp/{SUBNET}.{k}.1:{PORT}"

    def describe(self) -> dict[str, Any]:
        """What ``netns.json`` records."""
        return {
            "prefix": self.prefix,
            "router": {"namespace": self.hub, "host_endpoint": self.router_for_host()},
            "groups": {
                self.group(k): {
                    "robots": [r for r in range(self.robots) if self.group_of(r) == k],
                    "router_endpoint": self.router_for_group(k),
                    "address": f"{SUBNET}.{k}.2",
                }
                for k in range(1, self.groups + 1)
            },
        }

    def create(self) -> None:
        """Make the namespaces and veth links (``delete`` undoes whatever was made)."""
        for ns in (self.hub, *(self.group(k) for k in range(1, self.groups + 1))):
            ip("netns", "add", ns)
            self.made.append(ns)
            ip("-n", ns, "link", "set", "lo", "up")
        # host <-> hub: the control station's link to the router's machine.
        h = self.host_subnet
        self._link(f"{self.prefix}h0", None, f"{SUBNET}.{h}.1/24", f"{self.prefix}h1", self.hub)
        ip("-n", self.hub, "addr", "add", f"{SUBNET}.{h}.2/24", "dev", f"{self.prefix}h1")
        ip("-n", self.hub, "link", "set", f"{self.prefix}h1", "up")
        for k in range(1, self.groups + 1):
            hub_end, group_end = f"{self.prefix}g{k}a", f"{self.prefix}g{k}b"
            self._link(hub_end, self.hub, f"{SUBNET}.{k}.1/24", group_end, self.group(k))
            ip("-n", self.group(k), "addr", "add", f"{SUBNET}.{k}.2/24", "dev", group_end)
            ip("-n", self.group(k), "link", "set", group_end, "up")

    def _link(self, name: str, ns: str | None, address: str, peer: str, peer_ns: str) -> None:
        """A veth pair ``name`` (in ``ns``, ``None``: host) <-> ``peer`` (moved to ``peer_ns``)."""
        where = ["-n", ns] if ns is not None else []
        ip(*where, "link", "add", name, "type", "veth", "peer", "name", peer)
        ip(*where, "link", "set", peer, "netns", peer_ns)
        ip(*where, "addr", "add", address, "dev", name)
        ip(*where, "link", "set", name, "up")

    def delete(self) -> None:
        """Delete the namespaces (their veth ends, and so the host's, go with them)."""
        for ns in reversed(self.made):
            ip("netns", "delete", ns, check=False)
        ip("link", "delete", f"{self.prefix}h0", check=False)
        self.made.clear()


def free_host_subnet() -> int:
    """A ``10.213.X.0/24`` (X >= 100) that no route of the host namespace uses."""
    used = set(re.findall(rf"{re.escape(SUBNET)}\.(\d+)\.", ip("-4", "route", "show")))
    for x in range(100 + os.getpid() % 100, 255):
        if str(x) not in used:
            return x
    raise RunFailure(f"no free {SUBNET}.X.0/24 subnet on this host")


class NamespaceSupervisor(Supervisor):
    """``bftslam.swarm.Supervisor`` whose children run in a network namespace."""

    def start_in(self, ns: str | None, name: str, argv: list[str]) -> None:
        """Start ``python -m bftslam ARGV`` in ``ns`` (``None``: this namespace)."""
        prefix = ["ip", "netns", "exec", ns] if ns is not None else []
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 - closed in stop()
        # `ip netns exec` execs the command: the child's pid is bftslam's, signals reach it.
        process = subprocess.Popen(
            [*prefix, sys.executable, "-m", "bftslam", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.children[name] = Child(name, process, log)

    def check(self) -> None:
        """``RunFailure`` naming a child that died before its time."""
        dead = self.dead()
        if dead:
            child = dead[0]
            tail = self.tail(child.name, 1)
            raise RunFailure(f"{child.name} exited with code {child.process.returncode}: {tail}")


def wait(what: str, condition: Any, timeout_s: float, supervisor: NamespaceSupervisor) -> None:
    """Poll ``condition()`` until true; ``RunFailure`` on timeout or when a child died."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        supervisor.check()
        if time.monotonic() > deadline:
            raise RunFailure(f"timed out after {timeout_s:.0f} s waiting for {what} (see logs/)")
        time.sleep(0.2)


def open_client(
    endpoint: str, supervisor: NamespaceSupervisor, config: Path | None = None
) -> ZenohTransport:
    """The script's own Zenoh client (as ``config``'s identity), once the router answers."""
    deadline = time.monotonic() + 20.0
    file = None if config is None else str(config)
    while True:
        try:
            return ZenohTransport(
                ZenohSettings(mode="client", connect=(endpoint,), config_file=file)
            )
        except TransportError:
            supervisor.check()
            if time.monotonic() > deadline:
                raise RunFailure(f"no Zenoh router answered on {endpoint}") from None
            time.sleep(0.2)


def zenoh_flags(endpoint: str, config: Path = CLIENT_CONFIG) -> list[str]:
    """An explicit endpoint over a client configuration (multicast scouting off; the run's
    identity and password from ``bftslam.zenoh_access``)."""
    return ["--zenoh-config", str(config), "--connect", endpoint]


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the swarm across namespaces; return the evaluation summary."""
    reason = netns_available()
    if reason is not None:
        raise RunFailure(reason)
    if not 1 <= args.groups <= min(args.robots, 50):
        raise CliError("--groups must be between 1 and the robot count (at most 50)")
    opts = SwarmOptions(
        robots=args.robots,
        byzantine=args.byzantine,
        attack=args.attack,
        mode=args.mode,
        duration=args.duration,
        speed=args.speed,
        seed=args.seed,
        out=Path(args.out),
        scenario=args.scenario,
    )
    config = opts.run_config()
    genesis_path, keys_dir = prepare(opts.out, config)
    argvs = node_argvs(config, opts.out, genesis_path, keys_dir)
    # Fresh credentials and the router's access control, as `bftslam swarm` (docs/security.md).
    access = write_access(
        opts.out / "zenoh", opts.swarm, opts.robots, [f"tcp/0.0.0.0:{PORT}"], [f"tcp/router:{PORT}"]
    )
    prefix = args.prefix or f"bft{os.getpid() % 10000}"
    topo = Topology(prefix, args.groups, args.robots, free_host_subnet())
    supervisor = NamespaceSupervisor(opts.out / "logs")
    transport: ZenohTransport | None = None
    try:
        topo.create()
        (opts.out / "netns.json").write_text(json.dumps(topo.describe(), indent=2) + "\n")
        host_ep = topo.router_for_host()
        say(f"router in {topo.hub} ({host_ep}), {args.groups} node groups, output {opts.out}")
        # The router listens on all of its namespace's addresses, with access control.
        router = ["router", "--config", str(access.router_config)]
        supervisor.start_in(topo.hub, "router", router)
        transport = open_client(host_ep, supervisor, access.client_config(SIMULATOR))
        sealer = run_sealer(genesis_path, keys_dir)
        watcher = SwarmWatcher(transport, Keys(opts.swarm), verifier_of(sealer))
        record = ["record", "--out", str(opts.out / "run.mcap"), "--swarm", opts.swarm]
        recorder = zenoh_flags(host_ep, access.client_config("recorder"))
        supervisor.start_in(None, "recorder", [*record, "--force", *recorder])
        if args.port:
            dash = ["dashboard", "--swarm", opts.swarm, "--port", str(args.port)]
            dash += zenoh_flags(host_ep, access.client_config("dashboard"))
            supervisor.start_in(None, "dashboard", dash)
        for robot in range(opts.robots):
            k = topo.group_of(robot)
            argv = [
                *argvs[robot],
                *zenoh_flags(topo.router_for_group(k), access.robot_config(robot)),
            ]
            supervisor.start_in(topo.group(k), f"node{robot}", argv)
        wait("every node's status", lambda: len(watcher.seen()) == opts.robots, 90, supervisor)
        simulate(opts, transport, watcher, supervisor, host_ep, genesis_path, keys_dir, access)
    finally:
        for robot in range(opts.robots):
            supervisor.stop(f"node{robot}")
        supervisor.stop("simulator", "SIGINT")
        supervisor.stop("recorder", "SIGINT", timeout_s=60.0)
        supervisor.stop("dashboard", "SIGINT")
        if transport is not None:
            transport.close()
        supervisor.stop("router")
        if not args.keep:
            topo.delete()
    from bftslam.evaluation.run import RunDataError, evaluate_run, headline

    try:
        summary = evaluate_run(opts.out / "run.mcap", opts.out / "evaluation").summary
    except RunDataError as exc:
        raise RunFailure(f"evaluation failed: {exc}") from exc
    say(headline(summary))
    return summary.to_json()


def simulate(
    opts: SwarmOptions,
    transport: ZenohTransport,
    watcher: SwarmWatcher,
    supervisor: NamespaceSupervisor,
    endpoint: str,
    genesis_path: Path,
    keys_dir: Path,
    access: AccessFiles,
) -> None:
    """Publish the run metadata, run the simulator, finish the nodes (as ``bftslam swarm``)."""
    keys = watcher.keys
    run_key = keys.swarm_topic("run")
    if not transport.wait_for_subscribers(run_key, 15.0):
        raise RunFailure("the recorder did not subscribe in time (see logs/recorder.log)")
    meta = opts.run_metadata(time.time())
    transport.publish(run_key, json.dumps(meta.to_json()).encode())
    argv = [
        "simulate",
        f"--swarm={opts.swarm}",
        f"--genesis={genesis_path}",
        f"--key={keys_dir / SIMULATOR_KEY_FILE}",
        f"--scenario={opts.scenario}",
        f"--seed={opts.seed}",
        f"--robots={opts.robots}",
        f"--duration={opts.duration}",
        f"--speed={opts.speed}",
        *zenoh_flags(endpoint, access.client_config(SIMULATOR)),
    ]
    supervisor.start_in(None, "simulator", argv)
    sim = supervisor.children["simulator"]
    wall0 = time.monotonic()
    timeout = opts.duration / opts.speed * 3 + 60
    wait("the simulator", lambda: sim.process.poll() is not None, timeout, supervisor)
    sim.expected_exit = True
    if sim.process.returncode != 0:
        tail = supervisor.tail("simulator", 1)
        raise RunFailure(f"simulator exited {sim.process.returncode}: {tail}")
    sealer = run_sealer(genesis_path, keys_dir)
    finish = finish_command(keys, sealer, watcher.sim_t, time.monotonic() - wall0)
    last = [0.0]

    def all_final() -> bool:  # finish again every 2 s: a re-opened session may have missed it
        if time.monotonic() - last[0] >= 2.0:
            last[0] = time.monotonic()
            transport.publish(*finish)
        return watcher.final >= set(range(opts.robots))

    wait("every final map", all_final, 300, supervisor)
    # Late blocks may still land after a final status (the node then publishes it again).
    settle = time.monotonic() + 5.0
    while time.monotonic() < settle and not watcher.heads_agree():
        time.sleep(0.2)


def down(prefix: str) -> None:
    """Delete namespaces and host links left by a run with ``prefix`` (e.g. after kill -9)."""
    for line in ip("netns", "list").splitlines():
        name = line.split()[0] if line.strip() else ""
        if name.startswith(f"{prefix}-"):
            ip("netns", "delete", name, check=False)
            say(f"deleted namespace {name}")
    ip("link", "delete", f"{prefix}h0", check=False)


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    d = SwarmOptions()
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("action", nargs="?", choices=("run", "down"), default="run")
    p.add_argument("--prefix", help="namespace prefix (default bft<pid>)")
    p.add_argument("--groups", type=int, default=2, help="node namespaces (default 2)")
    p.add_argument("--robots", type=int, default=d.robots)
    p.add_argument("--byzantine", type=int, default=d.byzantine)
    p.add_argument("--attack", default=d.attack)
    p.add_argument("--mode", default=d.mode)
    p.add_argument("--duration", type=float, default=600.0, help="simulated seconds")
    p.add_argument("--speed", type=float, default=d.speed)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--scenario", default=d.scenario)
    p.add_argument("--out", default=None, help="output folder (default runs/netns-<time>)")
    p.add_argument("--port", type=int, default=0, help="also serve the dashboard on this port")
    p.add_argument("--keep", action="store_true", help="leave the namespaces (then: down)")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    args = p.parse_args(argv)
    try:
        if args.action == "down":
            if not args.prefix:
                raise CliError("down needs --prefix (the namespaces are <prefix>-hub, ...)")
            down(args.prefix)
            return 0
        args.out = args.out or f"runs/netns-{time.strftime('%Y%m%d-%H%M%S')}"
        summary = run(args)
    except SwarmOptionsError as exc:
        print(f"netns_swarm: error: {exc}", file=sys.stderr)
        return 2
    except SwarmError as exc:
        print(f"netns_swarm: error: {exc}", file=sys.stderr)
        return 1
    except CliError as exc:  # exit codes as bftslam's (bftslam.errors)
        print(f"netns_swarm: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("netns_swarm: interrupted", file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
