"""Deployment files: docker/Dockerfile, docker/compose.yaml (+ compose.auth.yaml, compose.host.yaml), docker/zenoh/.

These need no Docker engine: the Dockerfile and the compose files are checked against the CLI
that reads their variables, and the zenoh configs run in an in-process router with real twins and
clients. ``make docker-test`` (docker/docker_test.py) builds the image and runs the stack for real.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh

from server.cli import build_parser
from server.envflags import ENV_PREFIX, apply_environment, environment_of
from server.settings import ServiceSettings
from tests.service import ServiceProcess, free_port, interrupt

ROOT = Path(__file__).resolve().parent.parent
DOCKER = ROOT / "docker"
ZENOH_DIR = DOCKER / "zenoh"
RIGS = ("balls", "lamstf", "angstrom")


# --- the Dockerfile, parsed ---------------------------------------------------------------


def dockerfile_instructions(path: Path = DOCKER / "Dockerfile") -> list[tuple[str, str]]:
    """``[(INSTRUCTION, arguments)]`` of every stage: comments dropped, ``\\`` continuations joined."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if line.startswith("#") or (not line and not pending):
            continue  # Docker drops comment lines, also inside a continuation
        if line.endswith("\\"):
            pending += line[:-1].strip() + " "
            continue
        instruction, _, rest = (pending + line).partition(" ")
        out.append((instruction.upper(), rest.strip()))
        pending = ""
    assert not pending, "the Dockerfile ends inside a continuation"
    return out


def stages(instructions: list[tuple[str, str]]) -> list[list[tuple[str, str]]]:
    """The instructions per build stage, each starting at its ``FROM`` (``ARG`` before the first
    ``FROM`` left out: it only parameterizes the ``FROM`` lines)."""
    out: list[list[tuple[str, str]]] = []
    for instruction, rest in instructions:
        if instruction == "FROM":
            out.append([])
        if out:
            out[-1].append((instruction, rest))
    return out


def final_stage(path: Path = DOCKER / "Dockerfile") -> list[tuple[str, str]]:
    return stages(dockerfile_instructions(path))[-1]


def exec_form(text: str) -> list[str]:
    value = json.loads(text)
    assert isinstance(value, list) and all(isinstance(v, str) for v in value), text
    return value


def dockerfile_env(instructions: list[tuple[str, str]]) -> dict[str, str]:
    env: dict[str, str] = {}
    for instruction, rest in instructions:
        if instruction == "ENV":
            for item in shlex.split(rest):
                name, sep, value = item.partition("=")
                assert sep, f"ENV {rest!r}: use the NAME=value form"
                env[name] = value
    return env


def only(instructions: list[tuple[str, str]], name: str) -> str:
    found = [rest for instruction, rest in instructions if instruction == name]
    assert len(found) == 1, f"{name}: {found}"
    return found[0]


def healthcheck_command(instructions: list[tuple[str, str]]) -> tuple[dict[str, str], list[str]]:
    options, sep, command = only(instructions, "HEALTHCHECK").partition("CMD ")
    assert sep, "HEALTHCHECK needs a CMD"
    parsed = dict(option.lstrip("-").split("=", 1) for option in options.split())
    return parsed, exec_form(command)


# --- the compose files, parsed ---------------------------------------------------------------


def load_compose(*names: str) -> dict[str, Any]:
    """The compose files merged as ``docker compose -f A -f B`` merges them (for what these use:
    mappings by key, ``command`` replaced, other lists appended)."""

    def merge(base: Any, extra: Any, key: str = "") -> Any:
        if isinstance(base, dict) and isinstance(extra, dict):
            return {**base, **{k: merge(base[k], v, k) if k in base else v for k, v in extra.items()}}
        if isinstance(base, list) and isinstance(extra, list) and key not in ("command", "entrypoint"):
            return base + extra
        return extra

    merged: dict[str, Any] = {}
    for name in names:
        merged = merge(merged, yaml.safe_load((DOCKER / name).read_text()))
    return merged


def interpolate(value: Any) -> str:
    """Compose's ``${VAR:-default}`` / ``${VAR}`` with every variable unset (the defaults)."""
    return re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}", lambda m: m.group(2) or "", str(value))


def service_env(service: dict[str, Any]) -> dict[str, str]:
    env = service.get("environment") or {}
    if isinstance(env, list):
        env = dict(item.split("=", 1) for item in env)
    return {k: interpolate(v) for k, v in env.items()}


def subparser(command: str) -> argparse.ArgumentParser:
    return build_parser().commands[command]


def cli_args(argv: list[str], env: dict[str, str]) -> argparse.Namespace:
    args = build_parser().parse_args(argv)
    apply_environment(args, argv, env)
    return args


def service_settings(args: argparse.Namespace) -> ServiceSettings:
    """``serve``'s settings as cmd_serve builds them (validated)."""
    settings = ServiceSettings(
        rig=args.rig, host=args.host, api_port=args.api_port, viser_port=args.viser_port, twin_id=args.twin_id,
        zenoh_listen=args.zenoh_listen or [], zenoh_connect=args.zenoh_connect or [], zenoh_config_file=args.zenoh_config,
        zenoh_mode=args.zenoh_mode, zenoh=not args.no_zenoh, dashboard=not args.no_dashboard, speed=args.speed,
        seed=args.seed, token=args.token, dashboard_host=args.dashboard_host, api_url=args.api_url, dashboard_url=args.dashboard_url,
    )
    settings.validate()
    return settings


def published(service: dict[str, Any]) -> dict[int, int]:
    """``{container port: host port}``, asserting every port is published on 127.0.0.1 only."""
    out = {}
    for spec in service.get("ports") or []:
        assert isinstance(spec, str), f"{spec!r}: write ports as '127.0.0.1:HOST:CONTAINER'"
        host_ip, host_port, container_port = spec.split(":")
        assert host_ip == "127.0.0.1", f"{spec!r} is published beyond loopback"
        out[int(container_port.split("/")[0])] = int(host_port)
    return out


def mounts(service: dict[str, Any]) -> dict[str, str]:
    """``{target in the container: source}`` of a service's volumes (short syntax)."""
    out = {}
    for spec in service.get("volumes") or []:
        source, target, *_ = spec.split(":")
        out[target] = source
    return out


CLI_IMAGE_SERVICES = ("router", "twin-balls", "twin-lamstf", "twin-angstrom", "logger")
COMPOSE_SETS = {
    "plain": ("compose.yaml",),
    "auth": ("compose.yaml", "compose.auth.yaml"),
    "host": ("compose.host.yaml",),
    "host-auth": ("compose.host.yaml", "compose.auth.yaml"),
}
LOOPBACK_VARIABLES = {f"MAGLEV_TWIN_{name}" for name in ("HOST", "DASHBOARD_HOST", "API_PORT", "VISER_PORT", "ZENOH_CONNECT", "CONNECT", "LISTEN")}
"""What compose.host.yaml sets differently from compose.yaml: where each service listens and where
the router is."""


def test_the_host_network_stack_is_compose_yaml_on_loopback_ports():
    """compose.host.yaml is a file of its own (an override could not drop compose.yaml's ports);
    besides the network, its ports and the router's address, its services are compose.yaml's."""
    plain, host = load_compose("compose.yaml")["services"], load_compose("compose.host.yaml")["services"]
    assert set(plain) == set(host)
    for name in plain:
        assert {k: v for k, v in plain[name].items() if k not in ("ports", "environment")} == (
            {k: v for k, v in host[name].items() if k not in ("network_mode", "environment")}), name
        unchanged = [{k: v for k, v in service_env(stack[name]).items() if k not in LOOPBACK_VARIABLES} for stack in (plain, host)]
        assert unchanged[0] == unchanged[1], name
        assert host[name]["network_mode"] == "host" and "ports" not in host[name]


def test_the_dockerfile_builds_without_buildkit_or_a_registry_and_keeps_the_ca_out_of_the_final_stage():
    """What ``make docker-test`` relies on, checked without an engine: the base is a build
    argument (default the official image), the extra CA certificates (docker/ca/) reach only the
    build stage, and the final stage takes nothing from it but the installed venv."""
    instructions = dockerfile_instructions()
    build, final = stages(instructions)
    assert instructions[0] == ("ARG", "BASE_IMAGE=python:3.11-slim")
    assert build[0] == ("FROM", "${BASE_IMAGE} AS build") and final[0] == ("FROM", "${BASE_IMAGE}")
    assert ("COPY", "docker/ca/ /tmp/ca/") in build
    assert (ROOT / "docker" / "ca").is_dir(), "the build's COPY needs the folder, even empty of certificates"
    assert "docker/ca/*.pem" in (ROOT / ".gitignore").read_text().splitlines(), "a CA copied there stays out of git"
    copies = [rest for instruction, rest in final if instruction == "COPY"]
    assert copies == ["--from=build /opt/venv /opt/venv"], copies
    assert not any("/tmp/ca" in rest for _, rest in final)
    assert not any(rest.startswith("--mount") for instruction, rest in instructions if instruction == "RUN"), "BuildKit only"
    users = [rest for instruction, rest in final if instruction == "USER"]
    assert users and users[-1] not in ("root", "0"), "the image runs as a non-root user"
    exposed = {int(p) for rest in (r for i, r in final if i == "EXPOSE") for p in rest.split()}
    assert exposed == {8000, 8080, 7447}
    image_env = dockerfile_env(final)
    assert image_env["MAGLEV_TWIN_API_PORT"] == "8000" and image_env["MAGLEV_TWIN_VISER_PORT"] == "8080"
    assert image_env["MAGLEV_TWIN_ZENOH_LISTEN"].endswith(":7447")
    assert image_env["PATH"].startswith("/opt/venv/bin:"), "python and maglev-twin are the venv's"
    options, health = healthcheck_command(final)
    assert "start-period" in options and "interval" in options and health[0] == "python"
    warm = [rest for instruction, rest in final if instruction == "RUN" and "warm_up()" in rest]
    assert len(warm) == 1 and all(rig in warm[0] for rig in RIGS) and "design_stability" in warm[0], "the build warms numba's cache for every rig"


@pytest.mark.parametrize("files", list(COMPOSE_SETS.values()), ids=list(COMPOSE_SETS))
def test_compose_services_are_sane_and_their_variables_are_the_cli_s(files: tuple[str, ...]):
    compose = load_compose(*files)
    services = compose["services"]
    assert set(services) == set(CLI_IMAGE_SERVICES)
    final = final_stage()
    image_env = dockerfile_env(final)
    image_cmd = exec_form(only(final, "CMD"))
    assert image_cmd[0] == "maglev-twin"
    on_host = "compose.host.yaml" in files  # a stack of its own, not an override of compose.yaml
    with_auth = "compose.auth.yaml" in files
    router_endpoint = "tcp/127.0.0.1:7447" if on_host else "tcp/router:7447"

    # The Dockerfile's own variables are serve's (its CMD).
    serve_vars = environment_of(subparser(image_cmd[1]))
    for name in image_env:
        if name.startswith(ENV_PREFIX):
            assert name in serve_vars, f"Dockerfile ENV {name} is not read by `maglev-twin {image_cmd[1]}`"

    twin_ids, host_ports = set(), []
    for name in CLI_IMAGE_SERVICES:
        service = services[name]
        build = service["build"]
        assert service["image"] == "maglev-twin:latest", "one image for every service"
        assert (DOCKER / build["context"]).resolve() == ROOT
        assert (ROOT / build["dockerfile"]).resolve() == DOCKER / "Dockerfile"
        assert service["restart"] == "unless-stopped"
        command = service.get("command") or image_cmd
        assert command[0] == "maglev-twin"
        argv = command[1:]
        env = service_env(service)
        readable = environment_of(subparser(argv[0]))
        for variable in env:
            if variable.startswith(ENV_PREFIX):
                assert variable in readable, f"{name}: {variable} is not read by `maglev-twin {argv[0]}`"
        args = cli_args(argv, {**image_env, **env})  # the container's environment: image ENV, then compose's
        ports = published(service)
        volume_of = mounts(service)
        for source in volume_of.values():
            if source.startswith("."):
                assert (DOCKER / source).exists(), f"{name}: {source} is mounted but does not exist"
        config_file = getattr(args, "zenoh_config", None) or getattr(args, "config", None)
        if config_file is not None:
            assert config_file in volume_of, f"{name}: {config_file} is not mounted"
            zenoh.Config.from_file(str(DOCKER / volume_of[config_file]))
        if on_host:
            assert service["network_mode"] == "host"
        else:
            assert "network_mode" not in service
        if name != "router":
            assert service["depends_on"] == {"router": {"condition": "service_healthy"}}
        if argv[0] == "serve":
            settings = service_settings(args)
            rig = name.removeprefix("twin-")
            assert (args.rig, args.twin_id) == (rig, rig)
            twin_ids.add(args.twin_id)
            assert args.zenoh_connect == [router_endpoint]
            assert settings.effective_zenoh_mode == "client", "the twins join the router as clients"
            if on_host:  # their own loopback ports on the host, the URLs they announce those
                assert args.host == "127.0.0.1" and settings.effective_dashboard_host == "127.0.0.1"
                host_ports += [args.api_port, args.viser_port]
                api_port, viser_port = args.api_port, args.viser_port
            else:
                assert args.host == "0.0.0.0" and settings.effective_dashboard_host == "0.0.0.0"
                assert set(ports) == {args.api_port, args.viser_port}
                host_ports += ports.values()
                api_port, viser_port = ports[args.api_port], ports[args.viser_port]
            assert args.api_url == f"http://127.0.0.1:{api_port}/api"
            assert args.dashboard_url == f"http://127.0.0.1:{viser_port}/"
            assert args.token in ("", None)  # unset: each twin makes its own and prints it
            if with_auth:
                assert Path(volume_of[args.zenoh_config]).name == "twin.json5"
        elif argv[0] == "router":
            assert args.listen == ["tcp/127.0.0.1:7447" if on_host else "tcp/0.0.0.0:7447"]
            assert published(service) == ({} if on_host else {7447: 7447})
            host_ports.append(7447)
            assert service["healthcheck"]["test"][:2] == ["CMD", "python"], "its own check: the image's asks serve's API"
            if with_auth:
                assert args.config == "/zenoh/router.json5" and volume_of[args.config] == "./zenoh/router.json5"
                config = zenoh.Config.from_file(str(DOCKER / volume_of[args.config]))
                dictionary = json.loads(config.get_json("transport/auth/usrpwd/dictionary_file"))
                assert volume_of[dictionary] == "./zenoh/credentials.txt"
            else:
                assert args.config is None
        else:
            assert argv == ["log"]
            assert args.connect == [router_endpoint]
            assert args.resume is True and args.out.endswith(".mcap")
            assert Path(args.out).parent.as_posix() in volume_of, "the recording is on a volume"
            assert volume_of[Path(args.out).parent.as_posix()] in compose["volumes"], "a named volume"
            assert ports == {}
            assert service.get("healthcheck", {}).get("disable") is True, "the image's check asks serve's API"
            if with_auth:
                assert Path(volume_of[args.zenoh_config]).name == "viewer.json5", "the logger only watches"
    assert twin_ids == set(RIGS)
    assert len(host_ports) == len(set(host_ports)), "a host port is used twice"


# --- zenoh authentication and access control -------------------------------------------------


def credentials() -> dict[str, str]:
    return dict(line.split(":", 1) for line in (ZENOH_DIR / "credentials.txt").read_text().splitlines() if line.strip())


def client_config(name: str, endpoint: str, **changes: str) -> zenoh.Config:
    config = zenoh.Config.from_file(str(ZENOH_DIR / name))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    for key, value in changes.items():
        config.insert_json5(key, value)
    return config


def open_within(config: zenoh.Config, timeout: float = 10.0) -> zenoh.Session | Exception:
    """``zenoh.open``, or the error it raised (a hung open fails the test)."""
    result: list[Any] = []

    def target() -> None:
        try:
            result.append(zenoh.open(config))
        except Exception as error:  # noqa: BLE001 - the error is the result
            result.append(error)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout)
    assert result, f"zenoh.open did not return in {timeout} s"
    return result[0]


def received(session: zenoh.Session, key: str, seconds: float, until: Any = None) -> list[bytes]:
    """Payloads on ``key`` for ``seconds`` (or until ``until(payloads)``)."""
    payloads: list[bytes] = []
    subscriber = session.declare_subscriber(key, lambda sample: payloads.append(sample.payload.to_bytes()))
    deadline = time.time() + seconds
    while time.time() < deadline and not (until and until(payloads)):
        time.sleep(0.05)
    subscriber.undeclare()
    return payloads


def test_zenoh_configs_parse_and_the_router_admits_twins_and_viewers_only(tmp_path: Path):
    started = time.perf_counter()
    for name in ("router.json5", "twin.json5", "viewer.json5"):
        zenoh.Config.from_file(str(ZENOH_DIR / name))
    users = credentials()
    assert set(users) == {"twin", "viewer"}
    assert all("change-me" in password for password in users.values()), "the example passwords say to change them"
    for name, user in (("twin.json5", "twin"), ("viewer.json5", "viewer")):
        auth = json.loads(zenoh.Config.from_file(str(ZENOH_DIR / name)).get_json("transport/auth/usrpwd"))
        assert (auth["user"], auth["password"]) == (user, users[user]), f"{name} matches credentials.txt"

    # The router config as shipped, on a free loopback port, reading the real dictionary file.
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    config.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(ZENOH_DIR / "credentials.txt")))
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router_file = tmp_path / "router.json5"
    router_file.write_text(str(config))  # the whole config as JSON, which is JSON5
    router = subprocess.Popen([sys.executable, "-m", "server", "router", "--config", str(router_file), "--listen", endpoint],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sessions: list[zenoh.Session] = []
    try:
        deadline = time.time() + 20
        while socket.socket().connect_ex(("127.0.0.1", port)) != 0:
            assert router.poll() is None, router.communicate()[1]
            assert time.time() < deadline, "the router did not listen in 20 s"
            time.sleep(0.1)

        twin = ServiceProcess("--zenoh-config", str(ZENOH_DIR / "twin.json5"), "--zenoh-connect", endpoint, twin_id="x")
        at = twin.args.index("--zenoh-listen")  # a client, as in compose: connect only
        del twin.args[at:at + 2]
        with twin:
            viewer = open_within(client_config("viewer.json5", endpoint))
            assert isinstance(viewer, zenoh.Session), f"the viewer was refused: {viewer}"
            sessions.append(viewer)
            states = received(viewer, "maglev/x/state", 10, until=len)
            assert states and json.loads(states[0])["twin"] == "x", "the viewer receives the twin's state"
            listed = subprocess.run([sys.executable, "-m", "server", "ls", "--connect", endpoint, "--json", "--timeout", "2",
                                     "--zenoh-config", str(ZENOH_DIR / "viewer.json5")], capture_output=True, text=True, timeout=60)
            assert listed.returncode == 0, listed.stderr
            twins = json.loads(listed.stdout)
            assert [(t["twin_id"], t["answered"]) for t in twins] == [("x", True)], f"`maglev-twin ls` as the viewer: {twins}"

            # Wrong password, no credentials: refused at open, or at least given nothing.
            for label, changes in (("wrong password", {"transport/auth/usrpwd/password": '"not-the-password"'}),
                                   ("no credentials", {"transport/auth/usrpwd": "{}"})):
                intruder = open_within(client_config("viewer.json5", endpoint, **changes))
                if isinstance(intruder, zenoh.Session):
                    sessions.append(intruder)
                    assert received(intruder, "maglev/**", 3) == [], f"{label}: a client received telemetry"
                else:
                    assert "Unable to connect" in str(intruder) or "auth" in str(intruder).lower(), (label, intruder)

            # The viewer's put is dropped by the router's access control; a twin's goes through.
            writer = open_within(client_config("viewer.json5", endpoint))
            assert isinstance(writer, zenoh.Session), writer
            sessions.append(writer)
            other_twin = open_within(client_config("twin.json5", endpoint))
            assert isinstance(other_twin, zenoh.Session), other_twin
            sessions.append(other_twin)
            got: list[bytes] = []
            subscriber = viewer.declare_subscriber("maglev/x/state", lambda sample: got.append(sample.payload.to_bytes()))
            time.sleep(0.5)  # the subscription reaches the router
            deadline = time.time() + 5
            while time.time() < deadline and b"from-a-twin" not in got:
                writer.put("maglev/x/state", b"from-a-viewer")
                other_twin.put("maglev/x/state", b"from-a-twin")
                time.sleep(0.2)
            time.sleep(0.5)
            subscriber.undeclare()
            assert b"from-a-twin" in got, "control: a twin's put is delivered"
            assert b"from-a-viewer" not in got, "a viewer's put was delivered"
            assert twin.get("/health")["status"] == "ok"
    finally:
        for session in sessions:
            session.close()
        interrupt(router)
    print(f"\nzenoh auth/ACL test: {time.perf_counter() - started:.1f} s")
