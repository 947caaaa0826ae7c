"""The rooms of docs/architecture.md keep their import rules: a pure deterministic core, Zenoh in
one adapter, GTSAM in the mapping back end only, and a node runtime that loads none of its
edges (store, optimiser, transport) even transitively."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("contracts", "node", "runfiles", "simulator", "dashboard", "bftslam")

# The rooms each room may import (docs/architecture.md, "Rooms"): every import points down.
MAY_IMPORT = {
    "contracts": {"contracts"},
    "node": {"contracts", "node"},
    "runfiles": {"contracts", "node", "runfiles"},
    "simulator": {"contracts", "node", "runfiles", "simulator"},
    "dashboard": {"contracts", "node", "runfiles", "dashboard"},
    "bftslam": set(PACKAGES),
}
# Outside the project's rooms, the bottom room holds files and numbers only.
RUNFILES_THIRD_PARTY = {"numpy", "mcap"}

# The pure core: no I/O, no clock, no threads (docs/architecture.md, "Rooms").
PURE = [
    *sorted((ROOT / "contracts").glob("*.py")),
    *(
        ROOT / "node" / f"{name}.py"
        for name in (
            "attacks", "block", "codec", "consensus", "crypto", "genesis", "ingress", "keys",
            "ledger", "messages", "sealed", "state", "transaction", "wire",
        )
    ),
    *sorted((ROOT / "node" / "runtime").glob("*.py")),
]  # fmt: skip
IMPURE_MODULES = {
    "asyncio", "datetime", "http", "multiprocessing", "os", "random", "selectors", "shutil",
    "socket", "sqlite3", "subprocess", "tempfile", "threading", "time", "urllib",
    "zenoh", "gtsam", "fastapi", "uvicorn", "pymunk",
}  # fmt: skip
ONLY_IN = {
    "zenoh": {"node/transport/zenoh_adapter.py"},
    "gtsam": {"node/mapping/pgo.py", "node/mapping/incremental.py"},
}


# The node runtime's edges: the drivers inject them (node.runtime.ports), the runtime never
# imports them.
RUNTIME_EDGES = (
    "node.store", "node.service", "node.transport", "node.mapping.pgo",
    "node.mapping.incremental", "simulator", "dashboard", "bftslam",
)  # fmt: skip
NEVER_LOADED_BY_THE_RUNTIME = ("gtsam", "sqlite3", "_sqlite3", "zenoh")


def imported_module_names(path: Path) -> set[str]:
    """Full dotted names of every module ``path`` imports (anywhere in the file)."""
    tree = ast.parse(path.read_text(), str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module ``path`` imports (anywhere in the file)."""
    return {name.split(".")[0] for name in imported_module_names(path)}


def sources() -> list[Path]:
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", PURE, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_pure_core_does_no_io_and_keeps_no_clock(path):
    assert path.exists()
    bad = imported_modules(path) & IMPURE_MODULES
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_contract_imports_only_the_standard_library_numpy_and_itself():
    allowed = set(sys.stdlib_module_names) | {"contracts", "numpy"}
    for path in sorted((ROOT / "contracts").glob("*.py")):
        extra = imported_modules(path) - allowed
        assert not extra, f"{path.relative_to(ROOT)} imports {sorted(extra)}"


@pytest.mark.parametrize("module", sorted(ONLY_IN))
def test_heavy_dependencies_stay_in_their_adapter(module):
    users = {str(p.relative_to(ROOT)) for p in sources() if module in imported_modules(p)}
    assert users == ONLY_IN[module]


def rooms_imported(path: Path) -> set[str]:
    """The project rooms ``path`` imports (absolute imports, anywhere in the file)."""
    return imported_modules(path) & set(PACKAGES)


@pytest.mark.parametrize("room", PACKAGES)
def test_every_import_between_rooms_points_down(room):
    upward = {
        str(path.relative_to(ROOT)): sorted(rooms_imported(path) - MAY_IMPORT[room])
        for path in sorted((ROOT / room).rglob("*.py"))
        if rooms_imported(path) - MAY_IMPORT[room]
    }
    assert upward == {}, f"{room}/ imports rooms above it: {upward}"


def test_the_bottom_room_imports_only_numpy_mcap_contracts_and_node():
    allowed = set(sys.stdlib_module_names) | RUNFILES_THIRD_PARTY | MAY_IMPORT["runfiles"]
    paths = sorted((ROOT / "runfiles").rglob("*.py"))
    assert len(paths) >= 6
    for path in paths:
        extra = imported_modules(path) - allowed
        assert not extra, f"{path.relative_to(ROOT)} imports {sorted(extra)}"


def test_the_room_checker_sees_an_upward_import(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("def f():\n    from bftslam.evaluation.run import evaluate\n")
    assert rooms_imported(sample) - MAY_IMPORT["dashboard"] == {"bftslam"}


def test_importing_the_dashboard_and_the_simulator_loads_no_bftslam():
    loaded = loaded_after("import dashboard.read_model, dashboard.map_view, simulator.calibrate")
    assert "runfiles.ape" in loaded
    assert not {m for m in loaded if m.split(".")[0] == "bftslam"}


def test_the_rule_checker_sees_imports_inside_functions(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("def f():\n    import time\n    from zenoh import Config\n")
    assert imported_modules(sample) == {"time", "zenoh"}


@pytest.mark.parametrize(
    "path",
    sorted((ROOT / "node" / "runtime").glob("*.py")),
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_the_runtime_package_imports_none_of_its_edges(path):
    names = imported_module_names(path)
    bad = sorted(
        n for n in names for edge in RUNTIME_EDGES if n == edge or n.startswith(edge + ".")
    )
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}: inject it (node.runtime.ports)"


def loaded_after(statement: str) -> set[str]:
    """Modules in ``sys.modules`` after running ``statement`` in a fresh interpreter."""
    code = f"{statement}; import json, sys; print(json.dumps(sorted(sys.modules)))"
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return set(json.loads(done.stdout))


def heavy(modules: set[str]) -> set[str]:
    return {m for m in modules if m.split(".")[0] in NEVER_LOADED_BY_THE_RUNTIME}


def test_importing_the_node_runtime_loads_no_gtsam_sqlite_nor_zenoh():
    loaded = loaded_after("import node.runtime")
    assert "node.runtime.router" in loaded
    assert not heavy(loaded), f"import node.runtime loads {sorted(heavy(loaded))}"


def test_a_node_process_loads_gtsam_only_when_it_first_optimises():
    loaded = loaded_after("import bftslam.commands.node")
    assert "node.service" in loaded and "gtsam" not in heavy(loaded)
    first_solve = (
        "import bftslam.commands.node as c; from node.mapping.pose_graph import PoseGraph; "
        "g = PoseGraph(); g.add_robot(0); "
        "g.add_keyframe(0, 1, (1.0, 0.0, 0.0), (0.01, 0, 0, 0, 0.01, 0, 0, 0, 0.001)); "
        "assert c.optimise(g, [], anchor_robot=0, robust='none').poses[0][1] == (1.0, 0.0, 0.0)"
    )
    assert "gtsam" in heavy(loaded_after(first_solve))


def test_the_import_check_sees_what_the_edges_load():
    """The check above can fail: the store and the optimiser do load SQLite and GTSAM."""
    loaded = loaded_after("import node.store, node.mapping.pgo")
    assert {"sqlite3", "gtsam"} <= heavy(loaded)
