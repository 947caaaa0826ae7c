"""``bftslam swarm``: a whole swarm on this machine, one process per service, over Zenoh.

Start order: a Zenoh router on a free loopback port; the recorder; one node per robot (all
Zenoh clients of the router, explicit endpoints, no multicast scouting); once every node has
announced itself, the run metadata and then the simulator. The supervisor watches every child:
one that dies before its time is reported and stops the run with a non-zero exit. At the end of
``--duration`` (or on Ctrl-C) the nodes are told to finish, and once each has published its
final map and status they are stopped, then the recorder and the router; the recording is
evaluated and the headline printed.

The flags (``SwarmOptions``) describe the run as a ``RunConfig`` (``SwarmOptions.run_config``),
which yields the genesis and each node's command line (``RunConfig.node_args``): the same
``NodeConfig`` an in-process run of that config gives each node.

Faults (``--faults FILE`` or the scenario's ``[[fault]]``): see ``bftslam.swarm_faults``. A
scheduled kill is an expected exit; a node still down at the end is not waited for; the run
metadata lists the schedule and, before the finish, what was injected.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from bftslam.credentials import SIMULATOR_KEY_FILE, finish_command, run_sealer, verifier_of
from bftslam.errors import SwarmError, SwarmOptionsError
from bftslam.run_config import RunConfig, last_ids
from bftslam.swarm_faults import FaultRunner, load_fault_schedule
from bftslam.swarm_signals import (
    INTERRUPT_FINAL_S,
    INTERRUPT_SIM_S,
    PARENT_ENV,
    RunSignals,
    stop_processes,
)
from bftslam.zenoh_access import SIMULATOR, robot_user, write_access
from node import crypto
from node.attacks import AttackError
from node.documents import NodeStatus, RunInfo
from node.errors import NodeError
from node.genesis import load_genesis, save_genesis, with_overrides
from node.keys import Keys
from node.messages import ClockTick, decode_message
from node.runtime.config import ROBUST_MODES
from node.sealed import SealVerifier
from node.transport.zenoh_adapter import TransportError, ZenohSettings, ZenohTransport
from simulator.errors import ScenarioError
from simulator.scenario import Scenario, load_scenario
from simulator.tiling import laid_out

console = Console(stderr=True)


RUN_INFO_PERIOD_S = 5.0
"""Wall seconds between re-publications of the run metadata."""
FINISH_RESEND_S = 2.0
"""Wall seconds between re-publications of the ``finish`` command until every node is done."""


@dataclass(frozen=True)
class SwarmOptions:
    """Flags of ``bftslam swarm``."""

    robots: int = 8
    byzantine: int = 2
    attack: str = "constant:9"
    mode: str = "secured"
    duration: float = 2400.0
    speed: float = 20.0
    seed: int = 1
    out: Path = Path("runs/latest")
    swarm: str = "swarm"
    scenario: str = "demo"
    """Shipped name or file; ``demo`` is the thesis scenario with every robot starting in one
    row at a scene, so that validated loop closures appear within the first simulated minute
    (``thesis``: the thesis's starting poses)."""
    layout: str = "tiled"
    """How ``--robots`` are placed: ``simulator.tiling.laid_out``."""
    signer_limit: int | None = None
    pgo_interval: float | None = None
    no_proximity_filter: bool = False
    dashboard_port: int | None = 8000
    startup_timeout_s: float = 60.0
    finish_timeout_s: float = 600.0
    faults: str | None = None
    """A ``[[fault]]`` TOML file (default: the scenario's own ``[[fault]]`` array, if any)."""

    def pgo_interval_s(self) -> float:
        """Simulated seconds between map optimisations: GNC (``secured``, ``gnc``) is ~50x
        dearer than plain LM."""
        if self.pgo_interval is not None:
            return self.pgo_interval
        return 600.0 if self.mode in ROBUST_MODES else 60.0

    def finish_timeout(self) -> float:
        """Wall seconds to wait for every node's final map (a GNC solve can take a minute)."""
        if self.mode in ROBUST_MODES:
            return max(self.finish_timeout_s, 900.0)
        return self.finish_timeout_s

    def byzantine_ids(self) -> tuple[int, ...]:
        """The last ``byzantine`` robot ids (thesis convention)."""
        return last_ids(self.robots, self.byzantine)

    def run_config(self, scenario: Scenario | None = None) -> RunConfig:
        """The run these flags describe (``scenario``: the laid-out scenario, when already
        loaded, ``laid_out_scenario``); ``SwarmOptionsError`` for a scenario or fault file that
        cannot be used."""
        if scenario is None:
            scenario, _ = laid_out_scenario(self)
        return RunConfig(
            scenario=scenario,
            byzantine=self.byzantine_ids(),
            attack=self.attack,
            mode=self.mode,  # type: ignore[arg-type]
            seed=self.seed,
            duration_s=self.duration,
            swarm=self.swarm,
            signer_limit=self.signer_limit,
            proximity_filter=not self.no_proximity_filter,
            node_overrides={"pgo_interval_s": self.pgo_interval_s()},
            faults=load_fault_schedule(
                self.faults, self.scenario, self.robots, not self.no_proximity_filter
            ),
        )

    def run_metadata(self, wall_start: float) -> RunInfo:
        """The ``run`` document the recorder, dashboard and ``evaluate`` read."""
        byzantine = self.byzantine_ids()
        return RunInfo(
            swarm=self.swarm,
            robots=self.robots,
            byzantine=byzantine,
            attack=self.attack if byzantine else None,
            mode=self.mode,
            duration_s=self.duration,
            seed=self.seed,
            speed=self.speed,
            wall_start=wall_start,
        )


def port_free(port: int) -> bool:
    """True when ``port`` can be bound on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Child:
    """A supervised child process."""

    name: str
    process: subprocess.Popen[bytes]
    log: IO[bytes]
    expected_exit: bool = False


@dataclass
class Supervisor:
    """Starts children with their logs in ``log_dir``; reports any that die unexpectedly."""

    log_dir: Path
    children: dict[str, Child] = field(default_factory=dict)

    def start(self, name: str, argv: list[str], append: bool = False) -> Child:
        """Start ``python -m bftslam ARGV`` in its own session, logging to ``NAME.log``
        (``append``: after the log of an earlier run of ``name``, for a restart)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_dir / f"{name}.log", "ab" if append else "wb")  # noqa: SIM115
        process = subprocess.Popen(
            [sys.executable, "-m", "bftslam", *argv],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, PARENT_ENV: str(os.getpid())},  # it dies with us (SIGKILL too)
        )
        child = Child(name, process, log)
        self.children[name] = child
        return child

    def dead(self) -> list[Child]:
        """Children that exited while they were expected to run."""
        return [
            c
            for c in self.children.values()
            if not c.expected_exit and c.process.poll() is not None
        ]

    def stop(self, name: str, signal_name: str = "SIGTERM", timeout_s: float = 20.0) -> int | None:
        """Signal a child and wait; kill it after ``timeout_s``. Returns its exit code."""
        child = self.children.get(name)
        if child is None:
            return None
        child.expected_exit = True
        if child.process.poll() is None:
            child.process.send_signal(getattr(__import__("signal"), signal_name))
            try:
                child.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait()
        child.log.close()
        return child.process.returncode

    def kill(self, name: str) -> None:
        """SIGKILL a child on purpose (a scheduled fault, not a failure) and reap it."""
        child = self.children.get(name)
        if child is None:
            return
        child.expected_exit = True
        if child.process.poll() is None:
            child.process.kill()
            child.process.wait()
        child.log.close()

    def stop_all(self) -> None:
        """Stop every child still running."""
        for name in list(self.children):
            self.stop(name)

    def stop_group(
        self,
        names: list[tuple[str, str]],
        grace_s: float,
        abort: threading.Event | None = None,
    ) -> None:
        """Signal the children ``(name, signal name)`` all at once, SIGKILL those still up
        after ``grace_s`` (``swarm_signals.stop_processes``), close their logs."""
        group = [self.children[n] for n, _ in names if n in self.children]
        for child in group:
            child.expected_exit = True
        signums = {n: getattr(signal, sig) for n, sig in names}
        stop_processes([(c.process, signums[c.name]) for c in group], grace_s, abort)
        for child in group:
            child.log.close()

    def shutdown(self, robots: int, signals: RunSignals, interrupted: bool) -> None:
        """Stop every child in order (nodes, simulator and dashboard; then the recorder, which
        records their last words; then the router), within ``STOP_BUDGET_S`` of a signal."""
        deadline = signals.deadline()

        def grace(normal_s: float, share: float) -> float:
            if deadline is None:
                return normal_s
            return max(0.2, min(normal_s, share * (deadline - time.monotonic())))

        first = [(f"node{r}", "SIGTERM") for r in range(robots)]
        first += [("simulator", "SIGINT"), ("dashboard", "SIGINT")]
        self.stop_group(first, grace(20.0, 0.5), signals.abort)
        self.stop_group([("recorder", "SIGINT")], grace(60.0, 0.8), signals.abort)
        self.stop_group(list((n, "SIGTERM") for n in self.children), grace(20.0, 0.9))

    def tail(self, name: str, lines: int = 5) -> str:
        """Last lines of a child's log (for error reports)."""
        path = self.log_dir / f"{name}.log"
        try:
            text = path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class SwarmWatcher:
    """The launcher's own Zenoh client: watches clock and node statuses."""

    def __init__(
        self, transport: ZenohTransport, keys: Keys, verifier: SealVerifier | None = None
    ) -> None:
        self.transport = transport
        self.keys = keys
        self.verifier = verifier  # the clock is read only when sealed by the simulator
        self.sim_t = 0.0
        self.statuses: dict[int, NodeStatus] = {}
        self.final: set[int] = set()
        self.changed = threading.Event()
        self._lock = threading.Lock()
        transport.subscribe(keys.swarm_topic("clock"), self._on_clock)
        transport.subscribe(keys.all_robots("status"), self._on_status)

    def _on_clock(self, key: str, payload: bytes) -> None:
        try:
            if self.verifier is not None:
                tick = self.verifier.open(key, payload)  # only the simulator's sealed clock
            else:
                tick = decode_message(payload)
        except NodeError:
            return
        if isinstance(tick, ClockTick) and tick.t >= self.sim_t:
            self.sim_t = tick.t

    def _on_status(self, key: str, payload: bytes) -> None:
        parsed = self.keys.parse(key)
        try:
            status = NodeStatus.from_json(json.loads(payload))
        except (ValueError, RecursionError, NodeError):
            return
        if parsed is None or parsed[0] is None:
            return
        with self._lock:
            self.statuses[parsed[0]] = status
            if status.final:
                self.final.add(parsed[0])
        self.changed.set()

    def heads_agree(self) -> bool:
        """True when every node's latest status names the same head."""
        with self._lock:
            heads = {s.head.hash for s in self.statuses.values()}
        return len(heads) == 1

    def seen(self) -> set[int]:
        """Robots that published a status."""
        with self._lock:
            return set(self.statuses)


def _wait(
    condition: Any,
    timeout_s: float,
    supervisor: Supervisor,
    watcher: SwarmWatcher | None = None,
    what: str = "the swarm to start",
    signals: RunSignals | None = None,
) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if signals is not None and signals.finish.is_set():
            raise SwarmInterrupted(what)
        _check_children(supervisor)
        if time.monotonic() > deadline:
            raise SwarmError(f"timed out after {timeout_s:.0f} s waiting for {what} (see the logs)")
        if watcher is not None:
            watcher.changed.wait(0.2)
            watcher.changed.clear()
        else:
            time.sleep(0.1)


class SwarmInterrupted(Exception):
    """A signal arrived while the launcher waited for ``what`` (not a failure of the swarm)."""


def _check_children(supervisor: Supervisor) -> None:
    dead = supervisor.dead()
    if dead:
        child = dead[0]
        tail = supervisor.tail(child.name)
        raise SwarmError(
            f"{child.name} exited with code {child.process.returncode}"
            + (f": {tail.splitlines()[-1]}" if tail else "")
        )


def _open_client(
    endpoint: str, timeout_s: float, supervisor: Supervisor, config: Path | None = None
) -> ZenohTransport:
    deadline = time.monotonic() + timeout_s
    settings = ZenohSettings(
        mode="client", connect=(endpoint,), config_file=None if config is None else str(config)
    )
    while True:
        try:
            return ZenohTransport(settings)
        except TransportError:
            _check_children(supervisor)
            if time.monotonic() > deadline:
                raise SwarmError(f"no Zenoh router answered on {endpoint}") from None
            time.sleep(0.1)


def prepare(out: Path, config: RunConfig) -> tuple[Path, Path]:
    """Write the genesis and dev keys of ``config`` into ``out``; return their paths."""
    try:
        (out / "keys").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SwarmOptionsError(f"{out}: cannot create output directory: {exc.strerror}") from exc
    # The simulator's key is fresh for every run (the robots' dev keys are derivable by anyone;
    # this one is what nodes trust for their clock, sensors and control: node.sealed).
    simulator_seed = crypto.random_seed()
    crypto.save_simulator_key_file(out / "keys" / SIMULATOR_KEY_FILE, simulator_seed)
    genesis = with_overrides(config.genesis(), simulator_key=crypto.public_key(simulator_seed))
    genesis_path = out / "genesis.json"
    save_genesis(genesis_path, genesis)
    for robot in range(config.robots):
        key = crypto.make_key_file(robot, crypto.dev_key(robot), insecure_dev_key=True)
        crypto.save_key_file(out / "keys" / f"robot{robot}.json", key)
    return genesis_path, out / "keys"


def laid_out_scenario(opts: SwarmOptions) -> tuple[Scenario, str]:
    """Load and lay out the scenario as the simulator will (before any process starts); return
    it and the layout line (``simulator.tiling.laid_out``); ``SwarmOptionsError``."""
    try:
        scenario = load_scenario(opts.scenario)
    except ScenarioError as exc:
        raise SwarmOptionsError(str(exc)) from exc
    try:
        scenario, layout = laid_out(scenario, opts.robots, opts.layout)
        scenario = scenario.with_overrides(duration_s=opts.duration)
    except ScenarioError as exc:
        raise SwarmOptionsError(f"{opts.scenario} with --robots {opts.robots}: {exc}") from exc
    return scenario, layout


def node_argvs(config: RunConfig, out: Path, genesis: Path, keys: Path) -> dict[int, list[str]]:
    """Every node's ``bftslam node`` argv (without the Zenoh flags); ``SwarmOptionsError``."""
    try:
        return {
            robot: config.node_args(
                robot, genesis, keys / f"robot{robot}.json", out / f"node{robot}"
            ).to_argv()
            for robot in range(config.robots)
        }
    except AttackError as exc:
        raise SwarmOptionsError(f"--attack: {exc}") from exc
    except (NodeError, ValueError) as exc:
        raise SwarmOptionsError(str(exc)) from exc


def check_options(opts: SwarmOptions) -> None:
    """``SwarmOptionsError`` for numbers no swarm can run with (files are checked later)."""
    if not 3 <= opts.robots <= 64:
        raise SwarmOptionsError("--robots must be between 3 and 64")
    if not 0 <= opts.byzantine < opts.robots:
        raise SwarmOptionsError("--byzantine must be between 0 and robots - 1")
    if opts.speed <= 0 or opts.duration <= 0:
        raise SwarmOptionsError("--speed and --duration must be positive")
    if opts.seed < 0:
        raise SwarmOptionsError("--seed must be >= 0")


def run_swarm(opts: SwarmOptions) -> dict[str, Any]:
    """Run the swarm and evaluate it; return ``summary.json``'s content."""
    check_options(opts)
    scenario, layout = laid_out_scenario(opts)
    config = opts.run_config(scenario)
    schedule = config.faults
    node_argvs(config, opts.out, Path("genesis.json"), Path("keys"))  # flags check, nothing run
    if opts.dashboard_port is not None and not port_free(opts.dashboard_port):
        raise SwarmOptionsError(
            f"port {opts.dashboard_port} is in use: pick another with --port or use --no-dashboard"
        )
    genesis_path, keys_dir = prepare(opts.out, config)
    sealer = run_sealer(genesis_path, keys_dir)
    keys = Keys(opts.swarm)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # Fresh Zenoh credentials and the router's access control for this run (mode 0600).
    access = write_access(opts.out / "zenoh", opts.swarm, opts.robots, [endpoint], [endpoint])

    def zenoh(identity: str) -> list[str]:
        return ["--zenoh-config", str(access.client_config(identity))]

    supervisor = Supervisor(opts.out / "logs")
    byzantine = opts.byzantine_ids()
    wall_start = time.time()
    interrupted = False
    transport: ZenohTransport | None = None
    client = ["--zenoh-mode", "client", "--connect", endpoint]
    argvs = {
        robot: [*argv, *client, *zenoh(robot_user(robot))]
        for robot, argv in node_argvs(config, opts.out, genesis_path, keys_dir).items()
    }
    faults = (
        FaultRunner(
            schedule,
            supervisor,
            argvs.__getitem__,
            lambda robot: opts.out / f"node{robot}",
            load_genesis(genesis_path),
        )
        if schedule is not None
        else None
    )
    signals = RunSignals()
    signals.install()
    try:
        supervisor.start("router", ["router", "--config", str(access.router_config)])
        # The launcher holds the simulator's key, and logs in as the simulator.
        transport = _open_client(endpoint, 15.0, supervisor, access.client_config(SIMULATOR))
        watcher = SwarmWatcher(transport, keys, verifier_of(sealer))
        supervisor.start(
            "recorder",
            [
                "record",
                "--out",
                str(opts.out / "run.mcap"),
                "--swarm",
                opts.swarm,
                "--connect",
                endpoint,
                "--mode",
                "client",
                "--force",
                *zenoh("recorder"),
            ],
        )
        if opts.dashboard_port is not None:
            supervisor.start(
                "dashboard",
                [
                    "dashboard",
                    "--swarm",
                    opts.swarm,
                    "--connect",
                    endpoint,
                    "--port",
                    str(opts.dashboard_port),
                    "--genesis",
                    str(genesis_path),
                    *zenoh("dashboard"),
                ],
            )
        for robot, argv in argvs.items():
            supervisor.start(f"node{robot}", argv)
        console.print(
            f"[bold]bftslam swarm[/]: {opts.robots} robots ({len(byzantine)} Byzantine "
            f"{opts.attack if byzantine else ''}), mode {opts.mode}, router {endpoint}, "
            f"output {opts.out}"
        )
        console.print(f"layout {layout}")
        _wait(
            lambda: len(watcher.seen()) == opts.robots,
            opts.startup_timeout_s,
            supervisor,
            watcher,
            signals=signals,
        )
        run_key = keys.swarm_topic("run")
        if not transport.wait_for_subscribers(run_key, 15.0):
            raise SwarmError("the recorder did not subscribe in time (see logs/recorder.log)")
        run_meta = opts.run_metadata(wall_start)
        if schedule is not None:
            run_meta = replace(run_meta, faults={"schedule": schedule.describe(), "injected": []})
        transport.publish(run_key, json.dumps(run_meta.to_json()).encode())
        sim = supervisor.start(
            "simulator",
            [
                "simulate",
                "--swarm",
                opts.swarm,
                "--genesis",
                str(genesis_path),
                "--key",
                str(keys_dir / SIMULATOR_KEY_FILE),
                "--scenario",
                opts.scenario,
                "--seed",
                str(opts.seed),
                "--robots",
                str(opts.robots),
                "--layout",
                opts.layout,
                "--duration",
                str(opts.duration),
                "--speed",
                str(opts.speed),
                "--zenoh-mode",
                "client",
                "--connect",
                endpoint,
                *zenoh(SIMULATOR),
                *(["--faults", opts.faults] if opts.faults is not None else []),
            ],
        )
        sim_wall_start = time.monotonic()
        # The simulation, until it ends or a signal finishes it (bftslam.swarm_signals).
        with Progress(
            TextColumn("[bold]simulated[/] {task.completed:.0f}/{task.total:.0f} s"),
            BarColumn(),
            TextColumn("{task.fields[heads]}"),
            TimeElapsedColumn(),
            console=console,
            transient=False,
        ) as progress:
            task = progress.add_task("run", total=opts.duration, heads="")
            next_run_info = time.monotonic() + RUN_INFO_PERIOD_S
            while sim.process.poll() is None and not signals.finish.is_set():
                if faults is not None:
                    faults.step(watcher.sim_t, time.monotonic() - sim_wall_start)
                _check_children(supervisor)
                if time.monotonic() >= next_run_info:
                    # Late joiners (a dashboard opened mid-run) learn the run this way;
                    # readers keep the last copy.
                    next_run_info = time.monotonic() + RUN_INFO_PERIOD_S
                    transport.publish(run_key, json.dumps(run_meta.to_json()).encode())
                heights = [s.head.height for s in watcher.statuses.values()]
                progress.update(
                    task,
                    completed=min(watcher.sim_t, opts.duration),
                    heads=f"heights {min(heights, default=0)}-{max(heights, default=0)}",
                )
                time.sleep(faults.sleep_s(watcher.sim_t, opts.speed) if faults else 0.25)
            if not signals.finish.is_set():
                progress.update(task, completed=opts.duration)
        if signals.finish.is_set():
            interrupted = True
            console.print("[yellow]interrupted: finishing the run (again to abort)[/]")
            supervisor.stop("simulator", "SIGINT", timeout_s=INTERRUPT_SIM_S)
        else:
            sim.expected_exit = True
            if sim.process.returncode != 0:
                raise SwarmError(
                    f"simulator exited with code {sim.process.returncode}: "
                    f"{supervisor.tail('simulator', 1)}"
                )
        sim_wall = time.monotonic() - sim_wall_start
        if faults is not None and schedule is not None:
            run_meta = replace(
                run_meta, faults={"schedule": schedule.describe(), "injected": faults.injected}
            )
            transport.publish(run_key, json.dumps(run_meta.to_json()).encode())
        if not signals.abort.is_set():
            finish = finish_command(keys, sealer, watcher.sim_t, sim_wall)
            transport.publish(*finish)
            interrupted = _wait_for_finals(
                opts, supervisor, watcher, signals, faults, interrupted, finish
            )
    except SwarmInterrupted:
        if not signals.abort.is_set():
            signals.abort.set()  # interrupted before there was a run to finish
            console.print("[yellow]interrupted before the simulation ran: stopping[/]")
    finally:
        if transport is not None:
            transport.close()
        supervisor.shutdown(opts.robots, signals, interrupted)
        signals.restore()
    if signals.abort.is_set():
        raise SwarmError(
            f"aborted ({', '.join(signals.names)}): every process stopped, the run not evaluated"
        )
    summary = _evaluate(opts, interrupted)
    if faults is not None:
        from runfiles.export import write_json

        faults.patch_summary(summary)
        write_json(opts.out / "evaluation" / "summary.json", summary)
    return summary


def _wait_for_finals(
    opts: SwarmOptions,
    supervisor: Supervisor,
    watcher: SwarmWatcher,
    signals: RunSignals,
    faults: FaultRunner | None,
    interrupted: bool,
    finish: tuple[str, bytes],
) -> bool:
    """Wait for every running node's final map after ``finish``; return ``interrupted`` (a
    SIGINT meanwhile cuts the wait short and counts as one). Interrupted, the nodes get
    ``INTERRUPT_FINAL_S`` (the run is evaluated with what they published by then). ``finish``
    goes out again every ``FINISH_RESEND_S`` until then: a node whose session was re-opened
    while it went out once would otherwise never finish (a finished node ignores it)."""
    expected = set(range(opts.robots)) - (faults.down if faults else set())
    last = [time.monotonic()]

    def all_final() -> bool:
        if time.monotonic() - last[0] >= FINISH_RESEND_S:
            last[0] = time.monotonic()
            watcher.transport.publish(*finish)
        return watcher.final >= expected

    if not interrupted:
        try:
            _wait(
                all_final,
                opts.finish_timeout(),
                supervisor,
                watcher,
                what="every node's final map",
                signals=signals,
            )
        except SwarmInterrupted:
            interrupted = True
            console.print("[yellow]interrupted: finishing the run (again to abort)[/]")
        else:
            # Blocks still in flight when the run ended may land after a node's final status;
            # the node then publishes it again. Give the heads a moment to agree.
            settle = time.monotonic() + 5.0
            while (
                time.monotonic() < settle
                and not watcher.heads_agree()
                and not signals.finish.is_set()
            ):
                watcher.changed.wait(0.2)
                watcher.changed.clear()
            return interrupted
    deadline = time.monotonic() + INTERRUPT_FINAL_S
    while not all_final() and not signals.abort.is_set():
        if time.monotonic() > deadline:
            missing = sorted(expected - watcher.final)
            console.print(f"[yellow]no final map from robots {missing}: evaluating without[/]")
            break
        watcher.changed.wait(0.1)
        watcher.changed.clear()
    return interrupted


def _evaluate(opts: SwarmOptions, interrupted: bool) -> dict[str, Any]:
    from bftslam.evaluation.run import RunDataError, evaluate_run, headline

    try:
        evaluation = evaluate_run(opts.out / "run.mcap", opts.out / "evaluation")
    except RunDataError as exc:
        raise SwarmError(f"evaluation failed: {exc}") from exc
    summary = evaluation.summary
    console.print(("[yellow]interrupted run[/] " if interrupted else "") + headline(summary))
    console.print(f"results in {opts.out / 'evaluation'} (summary.json, tum/, graph.g2o, PNGs)")
    return summary.to_json()
