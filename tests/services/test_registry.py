"""One entry per service: the commands, the default endpoints and the deploy files follow."""

from __future__ import annotations

import importlib
import inspect
import re
import subprocess
import sys
from pathlib import Path

from services.bus import DEFAULT_CONNECT, DEFAULT_ENDPOINTS
from services.registry import SERVICE_NAMES, SERVICES, SESSION_SERVICES

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"


def test_every_entry_names_a_module_that_serves_with_its_flags():
    assert len(set(SERVICE_NAMES)) == len(SERVICES)
    assert len({s.port for s in SERVICES}) == len(SERVICES)
    assert set(SESSION_SERVICES) <= set(SERVICE_NAMES)
    for spec in SERVICES:
        serve = importlib.import_module(spec.module).serve
        parameters = inspect.signature(serve).parameters
        assert "stop" in parameters, spec.name
        assert {flag.dest for flag in spec.flags} <= set(parameters), spec.name


def test_the_default_endpoints_are_the_registry_s():
    assert list(DEFAULT_ENDPOINTS) == list(SERVICE_NAMES)
    assert tuple(f"tcp/127.0.0.1:{s.port}" for s in SERVICES) == DEFAULT_CONNECT


def test_the_deploy_units_and_procfile_run_every_service_and_only_those():
    units = {p.stem.removeprefix("assist-") for p in (DEPLOY / "systemd").glob("*.service")}
    assert units == {*SERVICE_NAMES, "router"}
    procfile = (DEPLOY / "Procfile").read_text()
    listed = set(re.findall(r"^([\w-]+): assist ", procfile, flags=re.M))
    assert listed == {*SERVICE_NAMES, "router"}
    for spec in SERVICES:
        unit = (DEPLOY / "systemd" / f"assist-{spec.name}.service").read_text()
        (start,) = re.findall(r"^ExecStart=(.*)$", unit, flags=re.M)
        line = next(x for x in procfile.splitlines() if x.startswith(f"{spec.name}:"))
        for command in (start, line):
            assert f" serve {spec.name} " in f"{command} ", (spec.name, command)
            named = set(re.findall(r"(--[\w-]+)", command)) - {"--cfg"}
            assert named <= {f.name for f in spec.flags}, (spec.name, named)


def test_assist_serve_offers_every_service_with_its_own_flags():
    result = subprocess.run(
        [sys.executable, "-m", "cli", "serve", "--help"], capture_output=True, text=True, cwd=ROOT
    )
    assert result.returncode == 0 and all(name in result.stdout for name in SERVICE_NAMES)
    for spec in SERVICES:
        help_text = subprocess.run(
            [sys.executable, "-m", "cli", "serve", spec.name, "--help"],
            capture_output=True,
            text=True,
            cwd=ROOT,
        ).stdout
        assert all(flag.name in help_text for flag in spec.flags), spec.name
