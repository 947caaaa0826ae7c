"""Real 2D pose-graph datasets as experiment input: split into robots, attacked, replayed.

``load_dataset(graph, ground_truth)`` reads a g2o (``VERTEX_SE2``/``EDGE_SE2``) or TORO
(``VERTEX2``/``EDGE2``) file and its ground truth. ``run_dataset(spec)`` then

1. **splits** the trajectory by time (pose id) into ``spec.robots`` contiguous blocks: robot
   ``r`` owns poses ``[r n / R, (r + 1) n / R)``; its keyframe ``k`` is its ``k``-th pose, and
   the dataset's odometry edges inside a block are its odometry (the edges that join two
   blocks are dropped: each robot starts on its own);
2. turns every loop closure between two robots into a contract proposal of one of them, in
   the order of its later pose (when it could be measured): the robot of the later pose when
   the earlier pose's id is even, else the robot of the earlier one (either robot of a swarm
   may recognise the place first; so every pair of robots measures in both directions, as the
   contract's pairwise and triangle cycles through odometry need), with
   the scene ``cell:<i>:<j>`` of the receiver keyframe's true position in ``SCENE_CELL_M`` cells
   (a stand-in for place recognition). Loop closures inside one robot are its own front end's:
   they join its odometry in every map (known inliers of the GNC modes);
3. lets the last ``spec.byzantine`` robots **distort** their proposals with ``spec.attack``
   (any measurement attack of ``node.attacks``: ``constant``, ``random``, their ``-world``
   variants, ``collude``, ``swap``; the ledger attacks have no chain to act on here), each with
   its own seeded generator and its true starting pose (``AttackContext.start_pose``);
4. **replays** the proposals through the contract (``LoopClosureContract``, the code every node
   executes, with cycles through the committed odometry on and balances large enough for the
   whole stream) and optimises robot 0's map in every
   mode with ``node.runtime.local_map.select_loop_closures`` and ``node.mapping.pgo.optimise``,
   as a node does; the covariance bounds follow the dataset's own noise (its median odometry
   and loop-closure sigmas);
5. **scores** each map as an experiment run is scored (APE after one joint SE(2) alignment over
   the honest robots, coverage, loop-closure counts, harmful validated Byzantine closures).

City10000 ships with the gtsam wheel: ``graph = "city10000"`` is ``T1_city10000_04.txt``
(10,000 poses, 9,999 odometry edges, 10,688 loop closures; GTSAM's ``ISAM2_City10000`` example
format ``EDGE2 s _ t _ n x y theta ...``, ``n`` hypotheses of which the first is the measured
one) with its ground truth ``ISAM2_GT_city10000.txt`` (one ``x y theta`` line per pose). The
file carries no covariances; its noise, measured against that ground truth, is 0.0198 m,
0.0199 m and 0.0101 rad on odometry and loop closures alike, so every edge gets
``CITY10000_SIGMAS``. (``w10000.graph``, also in the wheel, is a different noisy City10000
whose ground truth is not shipped: it does not match ``ISAM2_GT_city10000.txt``.) Other
datasets (M3500, Intel, ...) are files: a ground truth is a text file of ``x y theta`` or
``id x y theta`` lines, or a g2o/TORO file whose vertices are the truth (e.g. an optimised
graph). Every malformed line raises ``DatasetError`` naming the file and the line.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from bftslam.experiment.single import RunOutcome
from bftslam.experiment.suite import RunSpec
from contracts import ContractParams, LoopClosureContract, LoopClosureProposal, Status
from contracts.odometry import MAX_COMMIT_ENTRIES, OdometryCommitment
from contracts.se2 import IDENTITY, Matrix3, Pose2, se2_between, se2_compose, se2_inverse
from node import crypto
from node.attacks import Attack, AttackContext, parse_attack
from node.genesis import make_dev_genesis
from node.ledger import Ledger
from node.mapping.pose_graph import LoopClosureEdge, PoseGraph
from runfiles.summary import ChainSummary, Coverage, LatencyStats, LoopClosureSummary, RunSummary

SCENE_CELL_M = 3.0
"""Side of the ground-truth cells that stand in for place recognition (scene descriptors)."""

SHIPPED = {"city10000": ("T1_city10000_04.txt", "ISAM2_GT_city10000.txt")}
"""Datasets in the gtsam wheel: name -> (graph, ground truth) in ``gtsam/Data``."""
CITY10000_SIGMAS = (0.02, 0.02, 0.01)
"""Standard deviations (m, m, rad) of City10000's edges (measured; see the module docstring)."""

MEASUREMENT_ATTACKS = ("constant", "constant-world", "random", "random-world", "collude", "swap")


class DatasetError(ValueError):
    """A dataset that cannot be used; one line naming the file (and line)."""


@dataclass(frozen=True)
class Edge:
    """``z = inv(P_i) * P_j`` with covariance ``covariance`` (row-major 3x3)."""

    i: int
    j: int
    z: Pose2
    covariance: Matrix3


@dataclass(frozen=True)
class Dataset:
    """A 2D pose graph: ``edges`` between pose ids ``0..n-1`` and the true pose of each id."""

    name: str
    edges: tuple[Edge, ...]
    ground_truth: tuple[Pose2, ...]

    @property
    def size(self) -> int:
        """Number of poses."""
        return len(self.ground_truth)


def shipped_paths(name: str) -> tuple[Path, Path]:
    """``(graph, ground truth)`` of a dataset shipped in the gtsam wheel's ``Data`` folder
    (what ``gtsam.findExampleDataFile`` searches; found without importing gtsam, which only
    ``node.mapping`` loads); ``DatasetError``."""
    import importlib.util

    spec = importlib.util.find_spec("gtsam")
    folders = list(spec.submodule_search_locations or []) if spec else []
    paths = [Path(folder) / "Data" / file for folder in folders[:1] for file in SHIPPED[name]]
    if len(paths) != 2 or not all(p.is_file() for p in paths):
        raise DatasetError(f"{name}: not found in the gtsam wheel ({', '.join(SHIPPED[name])})")
    return paths[0], paths[1]


def load_dataset(graph: str | Path, ground_truth: str | Path | None = None) -> Dataset:
    """Read a shipped dataset by name or a g2o/TORO file and its ground truth."""
    if isinstance(graph, str) and graph in SHIPPED:
        name = graph
        graph, default_truth = shipped_paths(graph)
        ground_truth = ground_truth or default_truth
    else:
        name = Path(graph).stem
    if ground_truth is None:
        raise DatasetError(f"{graph}: needs a ground truth (a pose file or a g2o/TORO file)")
    if name in SHIPPED:
        edges = read_city10000(Path(graph))
        vertices = dict.fromkeys(range(1 + max(max(e.i, e.j) for e in edges)), IDENTITY)
    else:
        vertices, edges = read_graph(Path(graph))
    truth = read_ground_truth(Path(ground_truth))
    n = len(truth)
    if n < 2:
        raise DatasetError(f"{ground_truth}: needs at least two poses")
    if sorted(vertices) != list(range(len(vertices))) or len(vertices) != n:
        raise DatasetError(
            f"{graph}: pose ids must be 0..n-1 with one ground-truth pose each "
            f"({len(vertices)} vertices, {n} ground-truth poses)"
        )
    for e in edges:
        if not (0 <= e.i < n and 0 <= e.j < n) or e.i == e.j:
            raise DatasetError(f"{graph}: edge {e.i} -> {e.j} outside the poses 0..{n - 1}")
    return Dataset(name, tuple(edges), tuple(truth))


def read_graph(path: Path) -> tuple[dict[int, Pose2], list[Edge]]:
    """Vertices and edges of a g2o (``VERTEX_SE2``, ``EDGE_SE2``: information upper triangle
    ``I11 I12 I13 I22 I23 I33``) or TORO (``VERTEX2``, ``EDGE2``: ``I11 I12 I22 I33 I13 I23``)
    file; other tags (e.g. ``FIX``) are skipped."""
    vertices: dict[int, Pose2] = {}
    edges: list[Edge] = []
    for number, fields in _lines(path):
        tag = fields[0]
        where = f"{path}:{number}"
        if tag in ("VERTEX_SE2", "VERTEX2"):
            values = _numbers(fields[1:], 4, where)
            vertices[_id(values[0], where)] = (values[1], values[2], values[3])
        elif tag in ("EDGE_SE2", "EDGE2"):
            values = _numbers(fields[1:], 11, where)
            i, j = _id(values[0], where), _id(values[1], where)
            info = values[5:]
            if tag == "EDGE_SE2":
                i11, i12, i13, i22, i23, i33 = info
            else:
                i11, i12, i22, i33, i13, i23 = info
            information = np.array([[i11, i12, i13], [i12, i22, i23], [i13, i23, i33]])
            try:
                covariance = np.linalg.inv(information)
            except np.linalg.LinAlgError:
                raise DatasetError(f"{where}: singular information matrix") from None
            if np.any(np.linalg.eigvalsh(information) <= 0):
                raise DatasetError(f"{where}: information matrix is not positive definite")
            edges.append(
                Edge(
                    i,
                    j,
                    (values[2], values[3], values[4]),
                    cast(Matrix3, tuple(float(v) for v in covariance.reshape(9))),
                )
            )
    if not edges:
        raise DatasetError(f"{path}: no EDGE_SE2 / EDGE2 lines (a 2D pose graph in g2o or TORO)")
    return vertices, edges


def read_city10000(path: Path) -> list[Edge]:
    """Edges of GTSAM's City10000 example format (``EDGE2 s _ t _ n`` then ``n`` hypotheses
    ``x y theta``; the first is the measurement), each with ``CITY10000_SIGMAS``."""
    sx, sy, st = CITY10000_SIGMAS
    covariance: Matrix3 = (sx * sx, 0.0, 0.0, 0.0, sy * sy, 0.0, 0.0, 0.0, st * st)
    edges = []
    for number, fields in _lines(path):
        where = f"{path}:{number}"
        if fields[0] != "EDGE2":
            continue
        head = _numbers(fields[1:], 5, where)
        i, j, n = _id(head[0], where), _id(head[2], where), _id(head[4], where)
        if n < 1:
            raise DatasetError(f"{where}: no measurement")
        x, y, theta = _numbers(fields[6:], 3, where)
        edges.append(Edge(i, j, (x, y, theta), covariance))
    if not edges:
        raise DatasetError(f"{path}: no EDGE2 lines")
    return edges


def read_ground_truth(path: Path) -> list[Pose2]:
    """True poses by id: ``x y theta`` lines (id = line order), ``id x y theta`` lines, or the
    vertices of a g2o/TORO file."""
    rows: dict[int, Pose2] = {}
    for number, fields in _lines(path):
        where = f"{path}:{number}"
        if fields[0] in ("VERTEX_SE2", "VERTEX2"):
            values = _numbers(fields[1:], 4, where)
            rows[_id(values[0], where)] = (values[1], values[2], values[3])
        elif fields[0][0].isalpha():
            continue
        elif len(fields) == 3:
            x, y, theta = _numbers(fields, 3, where)
            rows[len(rows)] = (x, y, theta)
        else:
            values = _numbers(fields, 4, where)
            rows[_id(values[0], where)] = (values[1], values[2], values[3])
    if sorted(rows) != list(range(len(rows))):
        raise DatasetError(f"{path}: ground-truth ids must be 0..n-1")
    return [rows[i] for i in range(len(rows))]


def _lines(path: Path) -> list[tuple[int, list[str]]]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read: {exc}") from None
    return [
        (n, line.split())
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]


def _numbers(fields: list[str], count: int, where: str) -> list[float]:
    if len(fields) < count:
        raise DatasetError(f"{where}: expected {count} numbers, got {len(fields)}")
    try:
        values = [float(v) for v in fields[:count]]
    except ValueError:
        raise DatasetError(f"{where}: not a number in {' '.join(fields[:count])!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise DatasetError(f"{where}: not finite")
    return values


def _id(value: float, where: str) -> int:
    if value != int(value) or value < 0:
        raise DatasetError(f"{where}: pose id {value} is not an integer >= 0")
    return int(value)


# -- the split -----------------------------------------------------------------------------------


def se2_adjoint(pose: Pose2) -> np.ndarray:
    """Adjoint of ``pose`` (x, y, theta ordering): ``xi_a = Ad(T) xi_b`` for ``a = T b``."""
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, y], [s, c, -x], [0.0, 0.0, 1.0]])


def inverse_edge(edge: Edge) -> Edge:
    """The same measurement from ``j`` to ``i``: ``inv(z)``, covariance ``Ad(z) S Ad(z)^T``
    (right perturbations: ``inv(z exp(xi)) = exp(-xi) inv(z)``, moved to the right by
    ``Ad(z)``)."""
    ad = se2_adjoint(edge.z)
    cov = ad @ np.asarray(edge.covariance).reshape(3, 3) @ ad.T
    cov = 0.5 * (cov + cov.T)
    return Edge(
        edge.j,
        edge.i,
        se2_inverse(edge.z),
        cast(Matrix3, tuple(float(v) for v in cov.reshape(9))),
    )


@dataclass(frozen=True)
class Split:
    """A dataset split into robots.

    ``vertex[pose id] = (robot, keyframe)``; ``graph`` holds every robot's odometry;
    ``inter`` the loop closures between robots (oriented from the sender, sorted by their later
    pose), ``intra`` those inside one robot; ``truth[robot][kf]`` the true poses;
    ``start[robot]`` the true pose of its keyframe 0.
    """

    vertex: dict[int, tuple[int, int]]
    graph: PoseGraph
    inter: list[Edge]
    intra: list[LoopClosureEdge]
    truth: dict[int, dict[int, Pose2]]
    start: dict[int, Pose2]


def split(dataset: Dataset, robots: int) -> Split:
    """Split ``dataset`` by time into ``robots`` contiguous blocks (see the module docstring)."""
    n = dataset.size
    if not 2 <= robots <= n // 2:
        raise DatasetError(f"{dataset.name}: cannot split {n} poses into {robots} robots")
    bounds = [r * n // robots for r in range(robots + 1)]
    vertex: dict[int, tuple[int, int]] = {}
    for r in range(robots):
        for k, pid in enumerate(range(bounds[r], bounds[r + 1])):
            vertex[pid] = (r, k)
    graph = PoseGraph()
    truth: dict[int, dict[int, Pose2]] = {r: {} for r in range(robots)}
    for pid, (r, k) in vertex.items():
        truth[r][k] = dataset.ground_truth[pid]
        graph.add_robot(r)
    odometry: dict[int, Edge] = {}
    inter: list[Edge] = []
    intra: list[LoopClosureEdge] = []
    for edge in dataset.edges:
        oriented = edge if edge.i < edge.j else inverse_edge(edge)  # from the earlier pose
        (ri, ki), (rj, kj) = vertex[oriented.i], vertex[oriented.j]
        if ri == rj and kj == ki + 1 and oriented.j not in odometry:
            odometry[oriented.j] = oriented
        elif ri != rj and oriented.j == oriented.i + 1 and kj == 0:
            continue  # the odometry that joins two robots' blocks: each starts on its own
        elif ri == rj:
            intra.append(LoopClosureEdge(ri, ki, rj, kj, oriented.z, oriented.covariance))
        elif oriented.i % 2 == 0:  # the robot of the later pose measures
            inter.append(inverse_edge(oriented))
        else:  # the robot of the earlier pose measures
            inter.append(oriented)
    for pid in sorted(odometry):
        edge = odometry[pid]
        r, k = vertex[pid]
        graph.add_keyframe(r, k, edge.z, edge.covariance)
    for r in range(robots):
        missing = [k for k in range(1, len(truth[r])) if not graph.has_vertex(r, k)]
        if missing:
            raise DatasetError(
                f"{dataset.name}: robot {r} has no odometry edge to its keyframe {missing[0]}"
            )
    inter.sort(key=lambda e: (max(e.i, e.j), min(e.i, e.j)))  # when the later pose was made
    start = {r: truth[r][0] for r in range(robots)}
    return Split(vertex, graph, inter, intra, truth, start)


def scene_of(pose: Pose2) -> str:
    """The ground-truth cell of ``pose`` (the place-recognition stand-in)."""
    return f"cell:{math.floor(pose[0] / SCENE_CELL_M)}:{math.floor(pose[1] / SCENE_CELL_M)}"


def median_sigmas(covariances: list[Matrix3]) -> tuple[float, float, float]:
    """Median standard deviations (x, y, theta) of ``covariances`` (the dataset's noise)."""
    diag = np.array([[c[0], c[4], c[8]] for c in covariances], dtype=float)
    sig = np.sqrt(np.median(diag, axis=0))
    return (float(sig[0]), float(sig[1]), float(sig[2]))


def _proposal(split_: Split, edge: Edge) -> LoopClosureProposal:
    sender, skf = split_.vertex[edge.i]
    receiver, rkf = split_.vertex[edge.j]
    return LoopClosureProposal(
        scene_of(split_.truth[receiver][rkf]),
        sender,
        skf,
        receiver,
        rkf,
        edge.z,
        edge.covariance,
        split_.graph.dead_reckoning_pose(sender, skf),
        split_.graph.dead_reckoning_pose(receiver, rkf),
    )


def run_dataset(spec: RunSpec) -> RunOutcome:
    """Replay ``spec.dataset`` split into ``spec.robots`` robots (see the module docstring) and
    score robot 0's map in every mode of ``spec.modes``."""
    from node.mapping.covariance import CovarianceBounds
    from node.mapping.pgo import optimise
    from node.runtime.config import ROBUST_MODES
    from node.runtime.local_map import flagged_senders, select_loop_closures

    start_wall, cpu_start = time.perf_counter(), time.process_time()
    source = spec.dataset
    if source is None:
        raise DatasetError(f"{spec.run_id}: not a dataset run")
    dataset = load_dataset(source.graph, source.ground_truth)
    parts = split(dataset, spec.robots)
    byzantine = set(spec.byzantine_ids)
    attack = _attack(spec)
    proposals = [_proposal(parts, e) for e in parts.inter]
    if attack is not None:
        proposals = _distort(proposals, attack, spec, parts)
    # Cycles through the committed odometry: a real front end's loop closures share no keyframe,
    # so the scene triangles alone never close (0 of City10000's closures validate without).
    params = ContractParams(
        security_threshold=spec.security_threshold,
        initial_balance=len(proposals) + 100,
        odometry_cycles=True,
    )
    contract = LoopClosureContract(params, range(spec.robots))
    odometry_refused = feed_odometry(contract, parts)
    for p in proposals:
        contract.propose(p)
    replay_wall = time.perf_counter() - start_wall
    odometry_sigmas = median_sigmas(
        [e.covariance for r in parts.graph.robots() for e in parts.graph.odometry_edges(r)]
    )
    lc_sigmas = median_sigmas([e.covariance for e in parts.inter])
    odometry_bounds = CovarianceBounds(odometry_sigmas)
    loop_closure_bounds = CovarianceBounds(lc_sigmas)
    lcs, lc_extra = _loop_closure_summary(contract, parts, byzantine)
    truth = parts.truth
    summaries: dict[str, RunSummary] = {}
    maps: dict[str, dict[str, list[list[float]]]] = {}
    flagged = flagged_senders(contract)
    for mode in spec.modes:
        if mode == "deadreckoning":
            poses = {
                r: {
                    k: se2_compose(parts.start[r], p)
                    for k, p in parts.graph.dead_reckoning(r).items()
                }
                for r in parts.graph.robots()
            }
            pgo: dict[str, Any] = {}
        else:
            chosen, inliers = select_loop_closures(contract, mode, (), flagged)  # type: ignore[arg-type]
            edges = [LoopClosureEdge.from_proposal(p) for p in chosen]
            own = range(len(edges), len(edges) + len(parts.intra))
            edges.extend(parts.intra)
            estimate = optimise(
                parts.graph,
                edges,
                anchor_robot=0,
                robust="gnc" if mode in ROBUST_MODES else "none",
                known_inliers={*inliers, *own},
                odometry_bounds=odometry_bounds,
                loop_closure_bounds=loop_closure_bounds,
            )
            poses = estimate.poses
            weights = estimate.inlier_weights
            pgo = {
                "converged": estimate.converged,
                "rejected_loop_closures": len(estimate.rejected_loop_closures),
                "covariance_adjustments": estimate.covariance_adjustments,
                "inter_robot_loop_closures": len(chosen),
                "byzantine_inliers": sum(
                    1
                    for i, p in enumerate(chosen)
                    if p.sender in byzantine
                    and weights.get(i, 1.0) >= 0.5
                    and i in estimate.used_loop_closures
                ),
            }
        figures = {
            "source": source.describe(),
            **lc_extra,
            "odometry_commitments_refused": odometry_refused,
            "pgo": pgo,
        }
        summaries[mode] = _score(mode, poses, truth, byzantine, spec, lcs, contract, figures)
        maps[mode] = {
            str(r): [[k, *p] for k, p in sorted(kfs.items())] for r, kfs in sorted(poses.items())
        }
    ground_truth = {
        str(r): [[k, *p] for k, p in sorted(kfs.items())] for r, kfs in sorted(truth.items())
    }
    return RunOutcome(
        spec,
        summaries,
        maps,
        ground_truth,
        replay_wall,
        time.perf_counter() - start_wall,
        time.process_time() - cpu_start,
    )


def feed_odometry(contract: LoopClosureContract, parts: Split) -> dict[str, int]:
    """Commit every robot's odometry to the contract (``LoopClosureContract.commit_odometry``,
    what ``TxKind.COMMIT_ODOMETRY`` transactions execute into), in commitments of at most
    ``MAX_COMMIT_ENTRIES`` increments, before any proposal: cycles through odometry then
    validate loop closures that share no keyframe, as a real front end's never do. Returns the
    refusals by reason (none for a sane dataset)."""
    refused: Counter[str] = Counter()
    for robot in parts.graph.robots():
        entries = [(e.odometry, e.covariance) for e in parts.graph.odometry_edges(robot)]
        for first in range(0, len(entries), MAX_COMMIT_ENTRIES):
            chunk = tuple(entries[first : first + MAX_COMMIT_ENTRIES])
            problem = contract.commit_odometry(OdometryCommitment(robot, first + 1, chunk))
            if problem is not None:
                refused[problem] += 1
                break
    return dict(sorted(refused.items()))


def _attack(spec: RunSpec) -> Attack | None:
    if spec.attack == "none" or not spec.byzantine:
        return None
    attack = parse_attack(spec.attack, group=spec.byzantine_ids)
    if attack is None or attack.kind not in MEASUREMENT_ATTACKS:
        raise DatasetError(
            f"attack {spec.attack!r}: a dataset replay has no chain; measurement attacks only "
            f"({', '.join(MEASUREMENT_ATTACKS)})"
        )
    return attack


def _distort(
    proposals: list[LoopClosureProposal], attack: Attack, spec: RunSpec, parts: Split
) -> list[LoopClosureProposal]:
    """Each Byzantine sender's proposals through ``attack.distort``, as its node would."""
    genesis = make_dev_genesis(spec.robots, swarm=f"dataset{spec.seed}")
    ledger = Ledger(genesis)
    contexts = {
        r: AttackContext(
            r,
            genesis,
            crypto.dev_key(r),
            ledger,
            np.random.default_rng([spec.seed, r]),
            0.0,
            0,
            {},
            Counter(),
            parts.start[r],
        )
        for r in spec.byzantine_ids
    }
    return [attack.distort(p, contexts[p.sender]) if p.sender in contexts else p for p in proposals]


def _harmful(p: LoopClosureProposal, parts: Split, params: ContractParams) -> bool:
    ex, ey, eth = se2_between(
        se2_between(
            parts.truth[p.sender][p.sender_keyframe], parts.truth[p.receiver][p.receiver_keyframe]
        ),
        p.transform,
    )
    return math.hypot(ex, ey) > params.translation_tolerance or abs(eth) > params.rotation_tolerance


def _loop_closure_summary(
    contract: LoopClosureContract, parts: Split, byzantine: set[int]
) -> tuple[LoopClosureSummary, dict[str, Any]]:
    """The contract's counts as an experiment reports them, and the dataset's own figures."""
    records = contract.records
    validated = [r for r in records if r.status is Status.VALIDATED]
    refused = [r for r in records if r.status is Status.REFUSED]
    byz = [r for r in records if r.proposal.sender in byzantine]
    byz_validated = [r for r in byz if r.status is Status.VALIDATED]
    honest = [r for r in records if r.proposal.sender not in byzantine]
    honest_validated = sum(1 for r in honest if r.status is Status.VALIDATED)
    harmful = [r for r in byz_validated if _harmful(r.proposal, parts, contract.params)]

    def chance(r: Any) -> bool:
        return bool(r.robot_sets) and all(len(s & byzantine) >= 2 for s in r.robot_sets)

    summary = LoopClosureSummary(
        proposed=len(records),
        validated=len(validated),
        refused=len(refused),
        pending=len(records) - len(validated) - len(refused),
        approved_share=len(validated) / len(records) if records else None,
        byzantine_proposed=len(byz),
        byzantine_validated=len(byz_validated),
        byzantine_validated_multi=sum(1 for r in byz_validated if chance(r)),
        latency_s=LatencyStats(median=None, mean=None, max=None, count=0),
        byzantine_validated_harmful=len(harmful),
        byzantine_validated_harmful_not_chance=sum(1 for r in harmful if not chance(r)),
    )
    between_honest = [r for r in honest if r.proposal.receiver not in byzantine]
    honest_pairs = sum(1 for r in between_honest if r.status is Status.VALIDATED)
    extra = {
        "between_honest_proposed": len(between_honest),
        "between_honest_validated_share": (
            honest_pairs / len(between_honest) if between_honest else None
        ),
        "honest_proposed": len(honest),
        "honest_validated": honest_validated,
        "honest_validated_share": honest_validated / len(honest) if honest else None,
        "refused_reasons": dict(sorted(Counter(str(r.reason) for r in refused).items())),
    }
    return summary, extra


def _score(
    mode: str,
    poses: dict[int, dict[int, Pose2]],
    truth: dict[int, dict[int, Pose2]],
    byzantine: set[int],
    spec: RunSpec,
    lcs: LoopClosureSummary,
    contract: LoopClosureContract,
    dataset: dict[str, Any],
) -> RunSummary:
    from bftslam.evaluation.run import _ape_summary
    from runfiles.ape import ape

    honest_est = {r: p for r, p in poses.items() if r not in byzantine}
    honest_gt = {r: p for r, p in truth.items() if r not in byzantine}
    result = ape(poses, truth)
    honest = ape(honest_est, honest_gt)
    total = sum(len(p) for p in honest_gt.values())
    in_map = sum(1 for r, kfs in honest_gt.items() for k in kfs if k in poses.get(r, {}))
    levels = Counter(r.security_level for r in contract.records if r.status is Status.VALIDATED)
    return RunSummary(
        swarm=f"dataset:{spec.dataset.name if spec.dataset else ''}",
        mode=mode,
        robots=spec.robots,
        byzantine=tuple(sorted(byzantine)),
        attack=spec.attack,
        duration_s=None,
        seed=spec.seed,
        node=0,
        estimate_t=None,
        estimate_mode=mode,
        ape=_ape_summary(result.stats),
        ape_honest=_ape_summary(honest.stats),
        per_robot={r: _ape_summary(s) for r, s in sorted(result.per_robot.items())},
        coverage=Coverage(
            honest_keyframes_in_map=in_map / total if total else None,
            honest_keyframes=total,
            in_map=in_map,
        ),
        excluded_robots=tuple(sorted(r for r in truth if r not in poses)),
        loop_closures=lcs,
        security_levels=dict(sorted(levels.items())),
        reputation=dict(sorted(contract.reputation.items())),
        balances=dict(sorted(contract.balances.items())),
        chain=ChainSummary(
            height=None, head=None, heads_agree=None, state_roots_agree=None, nodes=0, heights={}
        ),
        dropped={},
        dropped_total=0,
        dataset=dataset,
    )
