"""The rooms of docs/architecture.md keep their import rules: a pure deterministic core, Zenoh in
one adapter, GTSAM in the mapping back end only."""

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("contracts", "node", "simulator", "dashboard", "bftslam")

# The pure core: no I/O, no clock, no threads (docs/architecture.md, "Rooms").
PURE = [
    *sorted((ROOT / "contracts").glob("*.py")),
    *(
        ROOT / "node" / f"{name}.py"
        for name in (
            "attacks", "block", "codec", "consensus", "crypto", "genesis", "ingress", "keys",
            "ledger", "messages", "state", "transaction", "wire",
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


def imported_modules(path: Path) -> set[str]:
    """Top-level names of every module ``path`` imports (anywhere in the file)."""
    tree = ast.parse(path.read_text(), str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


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


def test_the_rule_checker_sees_imports_inside_functions(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("def f():\n    import time\n    from zenoh import Config\n")
    assert imported_modules(sample) == {"time", "zenoh"}
