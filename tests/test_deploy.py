"""Deployment files: docker/Dockerfile, docker/compose.yaml (+ compose.auth.yaml), docker/zenoh/.

No Docker engine is needed: the compose files are checked against the CLI that reads their
variables, the zenoh configs run in an in-process router with real twins and clients, and the
Dockerfile's install and start steps run in a fresh venv (``test_dockerfile_installs_and_starts_in_a_fresh_venv``).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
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
    """``[(INSTRUCTION, arguments)]``: comments dropped, ``\\`` continuations joined."""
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


CLI_IMAGE_SERVICES = ("twin-balls", "twin-lamstf", "twin-angstrom", "logger")


@pytest.mark.parametrize("files", [("compose.yaml",), ("compose.yaml", "compose.auth.yaml")], ids=["plain", "auth"])
def test_compose_services_are_sane_and_their_variables_are_the_cli_s(files: tuple[str, ...]):
    compose = load_compose(*files)
    services = compose["services"]
    assert set(services) == {"router", *CLI_IMAGE_SERVICES}
    instructions = dockerfile_instructions()
    image_env = dockerfile_env(instructions)
    image_cmd = exec_form(only(instructions, "CMD"))
    assert image_cmd[0] == "maglev-twin"

    # The Dockerfile's own variables are serve's (its CMD).
    serve_vars = environment_of(subparser(image_cmd[1]))
    for name in image_env:
        if name.startswith(ENV_PREFIX):
            assert name in serve_vars, f"Dockerfile ENV {name} is not read by `maglev-twin {image_cmd[1]}`"

    router = services["router"]
    assert router["image"] == f"eclipse/zenoh:{importlib.metadata.version('eclipse-zenoh')}"
    assert "build" not in router
    assert published(router) == {7447: 7447}

    twin_ids, host_ports = set(), []
    for name in CLI_IMAGE_SERVICES:
        service = services[name]
        build = service["build"]
        assert (DOCKER / build["context"]).resolve() == ROOT
        assert (ROOT / build["dockerfile"]).resolve() == DOCKER / "Dockerfile"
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
        host_ports += ports.values()
        volume_of = mounts(service)
        for source in volume_of.values():
            if source.startswith("."):
                assert (DOCKER / source).exists(), f"{name}: {source} is mounted but does not exist"
        if args.zenoh_config is not None:
            assert args.zenoh_config in volume_of, f"{name}: {args.zenoh_config} is not mounted"
            zenoh.Config.from_file(str(DOCKER / volume_of[args.zenoh_config]))
        if argv[0] == "serve":
            settings = service_settings(args)
            rig = name.removeprefix("twin-")
            assert (args.rig, args.twin_id) == (rig, rig)
            twin_ids.add(args.twin_id)
            assert args.zenoh_connect == ["tcp/router:7447"]
            assert settings.effective_zenoh_mode == "client", "the twins join the router as clients"
            assert args.host == "0.0.0.0" and settings.effective_dashboard_host == "0.0.0.0"
            assert set(ports) == {args.api_port, args.viser_port}
            assert args.api_url == f"http://127.0.0.1:{ports[args.api_port]}/api"
            assert args.dashboard_url == f"http://127.0.0.1:{ports[args.viser_port]}/"
            assert args.token in ("", None)  # unset: each twin makes its own and prints it
            if "compose.auth.yaml" in files:
                assert Path(volume_of[args.zenoh_config]).name == "twin.json5"
        else:
            assert argv == ["log"]
            assert args.connect == ["tcp/router:7447"]
            assert args.resume is True and args.out.endswith(".mcap")
            assert Path(args.out).parent.as_posix() in volume_of, "the recording is on a volume"
            assert volume_of[Path(args.out).parent.as_posix()] in compose["volumes"], "a named volume"
            assert ports == {}
            assert service.get("healthcheck", {}).get("disable") is True, "the image's check asks serve's API"
            if "compose.auth.yaml" in files:
                assert Path(volume_of[args.zenoh_config]).name == "viewer.json5", "the logger only watches"
    assert twin_ids == set(RIGS)
    assert len(host_ports) == len(set(host_ports)), "a host port is published twice"

    if "compose.auth.yaml" in files:
        command, volume_of = router["command"], mounts(router)
        config_file = command[command.index("--config") + 1]
        assert volume_of[config_file] == "./zenoh/router.json5"
        config = zenoh.Config.from_file(str(DOCKER / volume_of[config_file]))
        dictionary = json.loads(config.get_json("transport/auth/usrpwd/dictionary_file"))
        assert volume_of[dictionary] == "./zenoh/credentials.txt"
        assert "0.0.0.0:7447" in config.get_json("listen/endpoints")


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


# --- the Dockerfile's steps, without Docker ---------------------------------------------------

NEEDS_ROOT = ("useradd", "groupadd", "adduser", "chown", "chmod")
"""RUN steps skipped outside the container: they create the runtime user and hand it its
directories (the test runs as whoever runs pytest, in directories it owns)."""


@pytest.fixture
def scratch(tmp_path: Path):
    """``tmp_path``, emptied afterwards: the venv is ~1 GB and pytest keeps three runs' temp dirs."""
    yield tmp_path
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_dockerfile_installs_and_starts_in_a_fresh_venv(scratch: Path):
    """The Dockerfile's COPY, RUN, ENV, CMD and HEALTHCHECK, run in a temp dir and a fresh venv.

    Its ``pip install .`` builds and installs the package itself, not editable, as the image does
    (a file the wheel leaves out fails here), but with ``--no-deps``: the dependencies come from
    the suite's own environment (the same pyproject.toml, installed by ``make test``) through a
    ``.pth`` file. Installing them again took 39 s of this test's 67 s; a real ``docker build``
    installs them too. ``--no-cache-dir`` (right in an image layer) is dropped.
    """
    tmp_path = scratch
    started = time.perf_counter()
    instructions = dockerfile_instructions()
    assert only(instructions, "FROM") == "python:3.11-slim"
    workdir = only(instructions, "WORKDIR")
    users = [rest for instruction, rest in instructions if instruction == "USER"]
    assert users and users[-1] not in ("root", "0"), "the image runs as a non-root user"
    exposed = {int(p) for rest in (r for i, r in instructions if i == "EXPOSE") for p in rest.split()}
    assert exposed == {8000, 8080, 7447}
    image_env = dockerfile_env(instructions)
    assert image_env["MAGLEV_TWIN_API_PORT"] == "8000" and image_env["MAGLEV_TWIN_VISER_PORT"] == "8080"
    assert image_env["MAGLEV_TWIN_ZENOH_LISTEN"].endswith(":7447")
    options, health = healthcheck_command(instructions)
    assert "start-period" in options and "interval" in options

    # Container paths -> temp dirs: the WORKDIR, the directories a RUN step makes, absolute ENV values.
    roots = {workdir}
    for instruction, rest in instructions:
        if instruction == "RUN":
            for part in rest.split("&&"):
                words = shlex.split(part)
                if words[:1] == ["mkdir"]:
                    roots.update(w for w in words[1:] if w.startswith("/"))
        if instruction == "ENV":
            roots.update(v for v in dockerfile_env([(instruction, rest)]).values() if v.startswith("/"))
    mapped = {root: tmp_path / "root" / root.lstrip("/") for root in roots}

    def host_path(text: str) -> str:
        for root in sorted(mapped, key=len, reverse=True):
            text = re.sub(rf"(?<![\w./]){re.escape(root)}(?=[/\s\"':]|$)", str(mapped[root]), text)
        return text

    for directory in mapped.values():
        directory.mkdir(parents=True, exist_ok=True)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    fresh_site = subprocess.run([venv / "bin" / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                capture_output=True, text=True, check=True).stdout.strip()
    (Path(fresh_site) / "suite_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")  # after the venv's own
    base_env = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX) and k not in ("VIRTUAL_ENV", "PYTHONPATH", "NUMBA_CACHE_DIR")}
    env = {**base_env, "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ['PATH']}"}
    cwd = mapped[workdir]
    steps: dict[str, float] = {}
    for instruction, rest in instructions:
        if instruction == "COPY":
            *sources, dest = shlex.split(rest)
            assert not any(s.startswith("--") for s in sources), "COPY options are not exercised here"
            target = cwd / dest
            for source in sources:
                assert not Path(source).is_absolute() and ".." not in Path(source).parts, source
                if (ROOT / source).is_dir():
                    shutil.copytree(ROOT / source, target if len(sources) == 1 and not dest.endswith("/") else target / source,
                                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
                elif dest.endswith("/"):
                    target.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(ROOT / source, target / source)
                else:
                    shutil.copy2(ROOT / source, target)
        elif instruction == "ENV":
            env.update({k: host_path(v) for k, v in dockerfile_env([(instruction, rest)]).items()})
        elif instruction == "RUN":
            parts = [p.strip() for p in rest.split("&&")]
            kept = [host_path(p) for p in parts if shlex.split(p)[0] not in NEEDS_ROOT]
            kept = [re.sub(r"\s--no-cache-dir\b", "", p) for p in kept]
            kept = [re.sub(r"^pip install\b", "pip install --no-deps", p) for p in kept]  # see the docstring
            kept = [p for p in kept if shlex.split(p)[0] != "mkdir"]  # made above, as temp dirs
            if kept:
                step = time.perf_counter()
                result = subprocess.run(" && ".join(kept), shell=True, cwd=cwd, env=env, capture_output=True, text=True)
                assert result.returncode == 0, f"RUN {rest}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
                steps[kept[0][:40]] = time.perf_counter() - step
    installed = time.perf_counter() - started
    assert (venv / "bin" / "maglev-twin").exists(), "the install put maglev-twin in the venv"
    imported = subprocess.run([venv / "bin" / "python", "-P", "-c", "import twin, server, web; print(twin.__file__, server.__file__, web.__file__)"],
                              cwd=cwd, env=env, capture_output=True, text=True, check=True).stdout.split()
    assert all(path.startswith(fresh_site) for path in imported), imported  # the venv's own install, not the suite's sources
    cache = Path(env["NUMBA_CACHE_DIR"])
    assert str(cache).startswith(str(tmp_path)), "the numba cache is a temp dir"
    warmed = {p.relative_to(cache) for p in cache.rglob("*") if p.is_file()}
    assert any(p.suffix == ".nbc" for p in warmed), "the build step warmed numba's cache"

    # The CMD with the image's ENV, on free loopback ports: nothing binds beyond 127.0.0.1.
    api_port, viser_port, zenoh_port = free_port(), free_port(), free_port()
    run_env = {
        **env, "MAGLEV_TWIN_HOST": "127.0.0.1", "MAGLEV_TWIN_DASHBOARD_HOST": "127.0.0.1",
        "MAGLEV_TWIN_API_PORT": str(api_port), "MAGLEV_TWIN_VISER_PORT": str(viser_port),
        "MAGLEV_TWIN_ZENOH_LISTEN": f"tcp/127.0.0.1:{zenoh_port}",
    }
    assert not [k for k, v in run_env.items() if k.startswith(ENV_PREFIX) and ("0.0.0.0" in v or "[::]" in v)]
    assert subprocess.run(health, cwd=cwd, env=run_env, capture_output=True).returncode != 0, "healthy before start"
    command = exec_form(only(instructions, "CMD"))
    launched = time.perf_counter()
    service = subprocess.Popen(command, cwd=cwd, env=run_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while subprocess.run(health, cwd=cwd, env=run_env, capture_output=True).returncode != 0:
            assert service.poll() is None, f"{command} exited: {service.communicate()[1][-3000:]}"
            assert time.time() < deadline, "the HEALTHCHECK did not pass within 60 s"
            time.sleep(0.5)
        ready_s = time.perf_counter() - launched
        after = {p.relative_to(cache) for p in cache.rglob("*") if p.is_file()}
        assert after == warmed, f"serve compiled kernels the build did not warm: {sorted(map(str, after - warmed))}"
    finally:
        interrupt(service, 20)
    assert service.returncode in (0, -signal.SIGINT, 130), service.communicate()[1][-3000:]
    timings = ", ".join(f"{name!r} {seconds:.1f} s" for name, seconds in steps.items())
    print(f"\nDockerfile in a fresh venv: {time.perf_counter() - started:.1f} s (install and RUN steps {installed:.1f} s: "
          f"{timings}; CMD healthy after {ready_s:.1f} s)")
