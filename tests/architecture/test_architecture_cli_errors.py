"""The command line's errors stay in the command line: library modules raise their own
exceptions (``SwarmError``, ``node.errors``, ...), and only ``bftslam/commands/`` (with
``bftslam/cli.py``, which prints them) turns them into ``CliError`` / ``RunFailure``."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CLI_ERRORS = {"CliError", "RunFailure"}
ALLOWED = {ROOT / "bftslam" / "cli.py", ROOT / "bftslam" / "errors.py"}


def names_used(path: Path) -> set[str]:
    """Every identifier and imported name of ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            names |= {alias.name for alias in node.names}
    return names


def test_no_library_module_uses_the_cli_errors():
    library = [
        path
        for package in ("contracts", "node", "simulator", "dashboard", "bftslam")
        for path in sorted((ROOT / package).rglob("*.py"))
        if path not in ALLOWED and (ROOT / "bftslam" / "commands") not in path.parents
    ]
    assert len(library) > 50
    offenders = {
        str(path.relative_to(ROOT)): sorted(names_used(path) & CLI_ERRORS)
        for path in library
        if names_used(path) & CLI_ERRORS
    }
    assert offenders == {}
