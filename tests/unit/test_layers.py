"""Every import points down the tree: the cores (`sim/`, `control/`, `robot/`) and the wire
contract (`protocol/`) never import the process shells, the UI, the user tools or the
benchmarks; and the control core opens no socket, starts no thread and reads no clock.

Imports are read from the source (top-level and inside functions), so a lazy import that would
only fail at run time is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

# room -> the rooms it may import from (besides itself, the standard library and third parties)
ALLOWED: dict[str, set[str]] = {
    "cfg": set(),  # the settings mechanism, below both cores and the services
    "robot": set(),
    "protocol": set(),
    "sim": {"robot", "cfg"},
    "control": {"robot", "protocol", "cfg"},  # the shared names (protocol.vocabulary) and message types
}
ROOMS = {"cfg", "protocol", "sim", "control", "robot", "services", "web_ui", "tools", "benchmarks"}
# the control core is pure: (state, input, dt) in, new values out
CONTROL_FORBIDDEN = {"zenoh", "viser", "threading", "socket", "asyncio", "subprocess", "time"}


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, top-level module name) of every import in a source file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, alias.name.split(".")[0]) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
    return out


@pytest.mark.parametrize("room", sorted(ALLOWED))
def test_cores_and_protocol_import_only_downwards(room: str) -> None:
    wrong = []
    for path in sorted((REPO / room).rglob("*.py")):
        for line, module in imports_of(path):
            if module in ROOMS and module != room and module not in ALLOWED[room]:
                wrong.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not wrong, "imports pointing up the tree:\n" + "\n".join(wrong)


def test_control_core_opens_no_socket_starts_no_thread_reads_no_clock() -> None:
    wrong = []
    for path in sorted((REPO / "control").rglob("*.py")):
        for line, module in imports_of(path):
            if module in CONTROL_FORBIDDEN:
                wrong.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_a_violation(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from services.runtime import Service\n")
    assert imports_of(bad) == [(2, "services")]
