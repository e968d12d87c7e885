"""The layers hold: imports point down only, and the services that need no simulator
import none (each checked in a fresh interpreter, where sys.modules says what was loaded)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIMULATOR = ("pybullet", "gymnasium")


def loaded(*modules: str) -> set[str]:
    """The top-level modules a fresh interpreter holds after importing `modules`."""
    code = (
        "import json, sys\n"
        + "".join(f"import {m}\n" for m in modules)
        + "print(json.dumps(sorted({name.split('.')[0] for name in sys.modules})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.splitlines()[-1]))


@pytest.mark.parametrize("service", ["services.assist", "services.goal_learner"])
def test_the_services_without_a_simulator_import_none(service):
    assert not loaded(service) & set(SIMULATOR)


def test_a_simulated_user_over_zenoh_needs_no_simulator():
    assert not loaded("clients.simulated", "clients.keyboard") & set(SIMULATOR)


def _imports(package: str) -> dict[str, set[str]]:
    """Every module of a package and the top-level names it imports (at any depth)."""
    out = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        tree = ast.parse(path.read_text())
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names.add(node.module.split(".")[0])
        out[str(path.relative_to(ROOT))] = names
    return out


@pytest.mark.parametrize(
    "package, forbidden",
    [
        ("protocols", {"learners", "sim", "services", "clients", "cli", "bench", "zenoh"}),
        ("learners", {"sim", "services", "clients", "cli", "bench", "zenoh", "pybullet"}),
        ("sim", {"services", "clients", "cli", "bench", "zenoh"}),
        ("clients", {"cli", "bench"}),
        ("services", {"clients", "cli", "bench"}),
        ("ui", {"cli", "bench", "learners", "sim"}),
        ("study", {"cli", "bench"}),
    ],
)
def test_imports_point_down_only(package, forbidden):
    bad = {path: names & forbidden for path, names in _imports(package).items()}
    assert not {path: names for path, names in bad.items() if names}


def test_learners_and_protocols_do_no_io():
    for package in ("learners", "protocols"):
        for path, names in _imports(package).items():
            assert not names & {"sqlite3", "sqlite_utils", "socket", "subprocess"}, path
    assert not loaded("learners.assist.assistance", "learners.costs.goal_learning") & {
        "zenoh",
        "sqlite3",
        *SIMULATOR,
    }


# learners/'s avenues and what each may import of the others: base under everything, then
# intent and motion, legibility on motion, assistance on all three, cost learning on top
AVENUES = {
    "base": set(),
    "intent": {"base"},
    "motion": {"base"},
    "legibility": {"base", "motion"},
    "assist": {"base", "intent", "motion", "legibility"},
    "costs": {"base", "intent", "assist"},
    "training": {"base", "intent"},
}


def test_learners_avenues_import_only_those_below_them():
    found = {path.name for path in (ROOT / "learners").iterdir() if path.is_dir()}
    assert found - {"__pycache__"} == AVENUES.keys()
    for avenue, allowed in AVENUES.items():
        for path in (ROOT / "learners" / avenue).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("learners."):
                    used = node.module.split(".")[1]
                    assert used == avenue or used in allowed, f"{path.name} imports {node.module}"
    assert not [p.name for p in (ROOT / "learners").glob("*.py") if p.name != "__init__.py"]
