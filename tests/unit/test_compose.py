"""compose.yaml is a valid Compose file, wired the way the README says (no Docker engine here)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import yaml

REPO = Path(__file__).resolve().parents[2]
SCHEMA = REPO / "tests" / "schemas" / "compose-spec.json"


def _compose() -> dict:
    return yaml.safe_load((REPO / "compose.yaml").read_text())


def test_compose_validates_against_the_compose_spec_schema() -> None:
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft7Validator(schema).validate(_compose())


def test_services_connect_to_the_official_zenoh_router_and_ui_is_loopback_only() -> None:
    services = _compose()["services"]
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    for name in ("sim", "controller", "ui"):
        cmd = services[name]["command"]
        assert cmd[0] == name
        assert cmd[cmd.index("--connect") + 1] == "tcp/router:7447"
        assert services[name]["build"]["dockerfile"] == "Dockerfile"
    assert services["ui"]["ports"] == ["127.0.0.1:8080:8080"]
    for name, svc in services.items():
        if name != "ui":
            assert "ports" not in svc, f"{name} must not publish a port"
    assert (REPO / "Dockerfile").is_file()
