"""docker/: the files parse, and every path, command and option they name exists here.

No Docker engine runs in CI, so this is what can be checked without one: the compose
file's structure, that each ``spar`` command and option a service runs is one the CLI
has, that the Dockerfile copies paths that exist and probes a route the server serves,
and that no credential is written into the files.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from server.cli.main import _register_commands, app

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
COMPOSE = DOCKER / "compose.yaml"
DOCKERFILE = DOCKER / "Dockerfile"
ENV_EXAMPLE = DOCKER / "env.example"
SPAR_IMAGE = "spar:latest"
runner = CliRunner()


def compose() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE.read_text())


def dockerfile_instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with line continuations joined and comments dropped."""
    lines: list[str] = []
    buf = ""
    for raw in DOCKERFILE.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        lines.append(buf + line)
        buf = ""
    out = []
    for line in lines:
        op, _, args = line.partition(" ")
        out.append((op.upper(), args.strip()))
    return out


def spar_services() -> dict[str, dict[str, Any]]:
    return {n: s for n, s in compose()["services"].items() if s.get("image") == SPAR_IMAGE}


def test_compose_has_the_server_worker_database_and_optional_px4_sitl():
    services = compose()["services"]
    assert {"postgres", "migrate", "server", "worker", "px4-sitl"} <= set(services)
    assert services["px4-sitl"]["profiles"] == ["sitl"]  # optional: not started by default
    assert set(spar_services()) >= {"migrate", "server", "worker"}
    assert (
        services["server"]["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
    )


def test_the_build_context_and_dockerfile_exist():
    for name, service in spar_services().items():
        build = service["build"]
        context = (COMPOSE.parent / build["context"]).resolve()
        assert context == ROOT, name
        assert (context / build["dockerfile"]).resolve() == DOCKERFILE


@pytest.fixture(scope="module")
def spar_help() -> dict[str, str]:
    """The help text of each spar command a service runs."""
    _register_commands()
    texts = {}
    for service in spar_services().values():
        cmd = service["command"][0]
        result = runner.invoke(app, [cmd, "--help"], terminal_width=200)
        assert result.exit_code == 0, f"`spar {cmd}` does not exist: {result.output}"
        texts[cmd] = result.output
    return texts


def test_every_spar_command_and_option_a_service_runs_exists(spar_help):
    for name, service in spar_services().items():
        cmd, *args = service["command"]
        for arg in args:
            if arg.startswith("--"):
                assert arg in spar_help[cmd], f"{name}: `spar {cmd}` has no option {arg}"


def test_published_ports_are_loopback_only_and_match_the_served_ones():
    server = compose()["services"]["server"]
    command = server["command"]
    port = command[command.index("--port") + 1]
    published = {p.split(":")[1].split("/")[0]: p for p in server["ports"]}
    # A range (8000-8003) lets `--scale server=N` give each replica its own host port.
    first = {key.split("-")[0] for key in published}
    assert port in first
    assert all(p.startswith("127.0.0.1:") for p in server["ports"])


def test_servers_and_workers_scale_as_shipped():
    services = compose()["services"]
    server, worker = services["server"], services["worker"]
    for name, service in (("server", server), ("worker", worker)):
        # A fixed container name or a single host port would make a second replica fail.
        assert "container_name" not in service, name
    for mapping in server["ports"]:
        host = mapping.split(":")[1].split("/")[0]
        low, _, high = host.partition("-")
        assert high and int(high) - int(low) >= 1, f"{mapping}: one host port, no second replica"
    assert worker.get("volumes") == []  # a worker needs only the database URL


def test_the_map_port_is_neither_published_nor_exposed():
    """One origin (issue 20): the map is served at /map/ through the console's port;
    viser's own port (8080 unless --map-port says otherwise) stays inside the container."""
    server = compose()["services"]["server"]
    command = server["command"]
    map_port = command[command.index("--map-port") + 1] if "--map-port" in command else "8080"
    published = {p.split(":")[1].split("/")[0] for p in server["ports"]}
    assert map_port not in published
    assert map_port not in dict(dockerfile_instructions())["EXPOSE"].split()
    assert "SPAR_MAP_HOST" not in (server.get("environment") or {})  # loopback, the default


def test_no_credential_is_written_into_the_compose_file():
    text = COMPOSE.read_text()
    for name, service in compose()["services"].items():
        for key, value in (service.get("environment") or {}).items():
            if re.search(r"PASSWORD|SECRET|TOKEN", key):
                assert str(value).startswith("${"), f"{name}: {key} is written in the file"
            for secret in re.findall(r"://[^:/@\s]+:([^@\s]+)@", str(value)):
                assert secret.startswith("${"), f"{name}: {key} has a password in its URL"
    example = {
        line.split("=", 1)[0]
        for line in ENV_EXAMPLE.read_text().splitlines()
        if line and not line.startswith("#")
    }
    used = set(re.findall(r"\$\{(\w+)", text))
    assert used and used <= example, f"variables without an example: {used - example}"
    env_files = {f for s in compose()["services"].values() for f in s.get("env_file", [])}
    assert env_files == {".env"}
    assert "docker/.env" in (ROOT / ".gitignore").read_text().splitlines()


def test_the_dockerfile_copies_paths_that_exist_and_runs_the_spar_entry_point():
    instructions = dockerfile_instructions()
    ops = [op for op, _ in instructions]
    assert ops[0] == "FROM" and "python:3.11" in instructions[0][1]
    for op, args in instructions:
        if op == "COPY":
            *sources, _dest = shlex.split(args)
            for src in sources:
                assert (ROOT / src).exists(), f"COPY {src}: no such path"
    entry = dict(instructions)["ENTRYPOINT"]
    assert entry == '["spar"]'
    scripts = (ROOT / "pyproject.toml").read_text()
    assert 'spar = "server.cli.main:run"' in scripts


def test_every_pip_install_in_the_image_goes_through_the_lock():
    """The image installs requirements.lock hash-checked, and nothing else resolves."""
    installs = [
        args for op, args in dockerfile_instructions() if op == "RUN" and "pip install" in args
    ]
    assert installs, "the Dockerfile installs nothing"
    for args in installs:
        assert "--no-deps" in args, args  # nothing resolved beside the lock
        assert "-r requirements.lock" in args or "-e ." in args, args
    assert any("--require-hashes" in a and "-r requirements.lock" in a for a in installs)
    copies = [shlex.split(a)[0] for op, a in dockerfile_instructions() if op == "COPY"]
    assert "requirements.lock" in copies


def test_the_healthcheck_probes_a_route_the_server_serves():
    check = dict(dockerfile_instructions())["HEALTHCHECK"]
    path = re.search(r"http://127\.0\.0\.1:8000(/[\w/]+)", check)
    assert path is not None
    from server.api.routes import health

    routes = {"/api" + str(getattr(r, "path", "")) for r in health.router.routes}
    assert path.group(1) in routes
    exposed = dict(dockerfile_instructions())["EXPOSE"].split()
    assert "8000" in exposed
