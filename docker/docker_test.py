"""``make docker-test``: the image and the compose stack built from the working tree, run for real
and checked as an operator would check them, with the figures printed at the end.

    python docker/docker_test.py [--base IMAGE] [--ca-bundle FILE] [--keep]

1. The base: ``python:3.11-slim`` when it is here or can be pulled; otherwise a stand-in built from
   Debian's own packages (``debootstrap --variant=minbase bookworm`` with python3, python3-venv
   and ca-certificates, then ``docker import``: needs root and debootstrap), kept as
   ``maglev-twin-base:bookworm`` for the next run.
2. The image, with the classic builder (no BuildKit needed). A CA bundle (``--ca-bundle``, else
   ``PIP_CERT``, ``SSL_CERT_FILE`` or ``REQUESTS_CA_BUNDLE``) is copied to ``docker/ca/`` for the
   build's pip and removed afterwards; the final image is checked not to hold it. Non-root.
3. One twin: start to healthy with the image's numba cache and with an empty one, REST writes
   need the token, ``docker stop`` time and exit code, and nothing left in its ``/dev/shm``.
4. The stack (``compose.host.yaml``: compose.yaml's, with every service on the host's network on
   loopback ports of its own, no bridge traffic): every twin healthy; ``maglev-twin ls`` lists the
   three with URLs that answer; each dashboard loads in chromium; a twin's process is killed and
   the restart policy brings it back; the logger's MCAP, copied out of its volume, holds every
   twin's samples without a gap, and the killed twin's restart as a second run.
5. The auth override (``compose.auth.yaml``): the twins' and the viewer's zenoh credentials; a
   viewer can read (``ls``, the logger records) and cannot write.

Exits 0 when every check passed, 1 on a failed check, 2 when there is no Docker engine.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from tests.service import START_S, free_port, wait_until  # noqa: E402

OFFICIAL_BASE = "python:3.11-slim"
STANDIN_BASE = "maglev-twin-base:bookworm"
IMAGE = "maglev-twin:latest"
PROJECT = "maglevtwintest"
RIGS = ("balls", "lamstf", "angstrom")
TOKEN = "docker-test-token"
COMPOSE = ROOT / "docker"
ARTIFACTS = ROOT / "test-artifacts" / "docker-test"
STOP_WITHIN_S = 2.0
"""What ``docker stop`` of a twin may take: the service handles SIGTERM as PID 1 (Docker's own
timeout, 10 s, then SIGKILL, would mean it did not)."""

figures: dict[str, Any] = {}


class CheckFailed(AssertionError):
    pass


def check(condition: Any, message: str) -> None:
    if not condition:
        raise CheckFailed(message)


def say(text: str) -> None:
    print(f"docker-test: {text}", flush=True)


def run(cmd: Sequence[str], *, check_rc: bool = True, timeout: float | None = 600, env: dict[str, str] | None = None,
        log: Path | None = None, stdin: Any = None) -> subprocess.CompletedProcess[str]:
    """``cmd``, its output captured (or written to ``log``); a non-zero exit fails with its tail."""
    if log is not None:
        with open(log, "w") as out:
            proc = subprocess.run(list(cmd), stdout=out, stderr=subprocess.STDOUT, text=True, timeout=timeout, env=env, stdin=stdin)
        output = log.read_text()
        proc = subprocess.CompletedProcess(proc.args, proc.returncode, output, "")
    else:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout, env=env, stdin=stdin)
    if check_rc and proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-25:])
        raise CheckFailed(f"`{' '.join(cmd)}` exited {proc.returncode}:\n{tail}")
    return proc


@contextlib.contextmanager
def timed(name: str) -> Iterator[None]:
    started = time.monotonic()
    say(f"{name} ...")
    yield
    say(f"{name}: done in {time.monotonic() - started:.1f} s")


def http(method: str, url: str, body: Any = None, token: str | None = None, timeout: float = 10.0) -> tuple[int, Any]:
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            raw = response.read()
            status = response.status
    except urllib.error.HTTPError as error:
        raw, status = error.read(), error.code
    try:
        return status, json.loads(raw)
    except ValueError:
        return status, raw.decode(errors="replace")


def ready(api: str) -> bool:
    """``/api/health`` says the twin's loop runs."""
    try:
        return http("GET", f"{api}/health", timeout=2)[1].get("ready") is True
    except (OSError, AttributeError):
        return False


def image_exists(name: str) -> bool:
    return run(["docker", "image", "inspect", name], check_rc=False).returncode == 0


# --- 1. the base --------------------------------------------------------------------------


def base_image(requested: str | None, mirror: str) -> str:
    if requested:
        return requested
    if image_exists(OFFICIAL_BASE):
        return OFFICIAL_BASE
    pulled = run(["docker", "pull", OFFICIAL_BASE], check_rc=False, timeout=300)
    if pulled.returncode == 0:
        return OFFICIAL_BASE
    why = (pulled.stdout + pulled.stderr).strip().splitlines()[-1:] or ["no reason given"]
    say(f"cannot pull {OFFICIAL_BASE} ({why[0]}): using a stand-in base from Debian's packages, {STANDIN_BASE}")
    if image_exists(STANDIN_BASE):
        figures["base"] = f"{STANDIN_BASE} (built by an earlier run)"
        return STANDIN_BASE
    check(shutil.which("debootstrap"), "the stand-in base needs debootstrap (apt-get install debootstrap)")
    check(os.geteuid() == 0, "the stand-in base needs root (debootstrap makes device files and chroots)")
    started = time.monotonic()
    with timed(f"debootstrap bookworm from {mirror}"), tempfile.TemporaryDirectory(dir="/var/tmp") as tmp:
        rootfs = Path(tmp) / "rootfs"
        run(["debootstrap", "--variant=minbase", "--include=python3,python3-venv,ca-certificates", "bookworm", str(rootfs), mirror],
            timeout=1800, log=ARTIFACTS / "debootstrap.log")
        for junk in ("var/cache/apt/archives", "var/lib/apt/lists", "usr/share/doc", "usr/share/man", "usr/share/locale"):
            for path in (rootfs / junk).glob("*"):
                shutil.rmtree(path) if path.is_dir() and not path.is_symlink() else path.unlink()
        tar = subprocess.Popen(["tar", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
        run(["docker", "import", "--change", 'CMD ["python3"]', "-", STANDIN_BASE], stdin=tar.stdout)
        check(tar.wait() == 0, "tar of the stand-in's root failed")
    figures["base"] = f"{STANDIN_BASE}, built in {time.monotonic() - started:.0f} s"
    return STANDIN_BASE


# --- 2. the image ---------------------------------------------------------------------------


def ca_bundle(requested: str | None) -> Path | None:
    for candidate in (requested, os.environ.get("PIP_CERT"), os.environ.get("SSL_CERT_FILE"), os.environ.get("REQUESTS_CA_BUNDLE")):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    check(requested is None, f"--ca-bundle {requested}: no such file")
    return None


def pem_blocks(text: str) -> set[str]:
    """The certificates of a PEM bundle, each as its base64 body on one line."""
    blocks, current = set(), None
    for line in text.splitlines():
        if line.startswith("-----BEGIN CERTIFICATE"):
            current = []
        elif line.startswith("-----END CERTIFICATE") and current is not None:
            blocks.add("".join(current))
            current = None
        elif current is not None:
            current.append(line.strip())
    return blocks


def build_image(base: str, bundle: Path | None) -> None:
    staged = COMPOSE / "ca" / "docker-test.pem"
    if bundle is not None:
        shutil.copyfile(bundle, staged)
    try:
        started = time.monotonic()
        with timed(f"docker build from {base}" + (f", pip trusting {bundle}" if bundle else "")):
            run(["docker", "build", "--network", "host", "--build-arg", f"BASE_IMAGE={base}", "-f", "docker/Dockerfile", "-t", IMAGE, "."],
                env={**os.environ, "DOCKER_BUILDKIT": "0"}, timeout=1800, log=ARTIFACTS / "build.log")
        figures["build_s"] = round(time.monotonic() - started, 1)
    finally:
        staged.unlink(missing_ok=True)
    size = int(run(["docker", "image", "inspect", "-f", "{{.Size}}", IMAGE]).stdout)
    figures["image_mb"] = round(size / 1e6)
    check(run(["docker", "image", "inspect", "-f", "{{.Config.User}}", IMAGE]).stdout.strip() == "twin", "the image runs as root")
    uid = run(["docker", "run", "--rm", "--network", "none", IMAGE, "id", "-u"]).stdout.strip()
    check(uid == "10001", f"the image's user has uid {uid}, not 10001")
    if bundle is not None:
        check_no_ca_in_image(bundle)


def check_no_ca_in_image(bundle: Path) -> None:
    """Not one certificate that only the build's bundle holds (the intercepting proxy's CA) is in
    any layer of the final image (its own trust stores, certifi's and Debian's, may hold the rest)."""
    own = run(["docker", "run", "--rm", "--network", "none", IMAGE, "sh", "-c",
               "cat \"$(python -c 'import pip._vendor.certifi as c; print(c.where())')\" /etc/ssl/certs/ca-certificates.crt 2>/dev/null; "
               "cat \"$(python -c 'import certifi; print(certifi.where())' 2>/dev/null)\" 2>/dev/null; true"]).stdout
    extra = pem_blocks(bundle.read_text()) - pem_blocks(own)
    figures["ca_certificates_checked"] = len(extra)
    if not extra:
        return
    needles = [block[64:128].encode() for block in extra]  # 64 characters from inside each body: one PEM line
    save = subprocess.Popen(["docker", "save", IMAGE], stdout=subprocess.PIPE)
    tail, found = b"", set()
    assert save.stdout is not None
    while chunk := save.stdout.read(8 << 20):
        window = tail + chunk
        found |= {n for n in needles if n in window}
        tail = window[-200:]
    save.wait()
    check(not found, f"the image's layers hold {len(found)} certificate(s) of the build's CA bundle")


# --- 3. one twin ------------------------------------------------------------------------------


def twin_env(rig: str, api_port: int, viser_port: int) -> list[str]:
    env = {"MAGLEV_TWIN_RIG": rig, "MAGLEV_TWIN_HOST": "127.0.0.1", "MAGLEV_TWIN_DASHBOARD_HOST": "127.0.0.1",
           "MAGLEV_TWIN_API_PORT": str(api_port), "MAGLEV_TWIN_VISER_PORT": str(viser_port),
           "MAGLEV_TWIN_ZENOH_LISTEN": f"tcp/127.0.0.1:{free_port()}", "MAGLEV_TWIN_TOKEN": TOKEN}
    return [arg for name, value in env.items() for arg in ("-e", f"{name}={value}")]


def one_twin(rig: str = "lamstf") -> None:
    for cache in ("warm", "cold"):
        api_port, viser_port = free_port(), free_port()
        api = f"http://127.0.0.1:{api_port}/api"
        name = f"{PROJECT}-{cache}"
        shm = Path(tempfile.mkdtemp(prefix="maglev-shm-"))
        shm.chmod(0o1777)
        extra = ["-e", "NUMBA_CACHE_DIR=/tmp/numba-empty"] if cache == "cold" else []
        try:
            started = time.monotonic()
            run(["docker", "run", "-d", "--name", name, "--network", "host", "--mount", f"type=bind,src={shm},dst=/dev/shm",
                 *twin_env(rig, api_port, viser_port), *extra, IMAGE])
            wait_until(lambda api=api: ready(api), START_S, f"the {cache}-cache {rig} container's /api/health ready", poll_s=0.1)
            figures[f"healthy_{cache}_s"] = round(time.monotonic() - started, 1)
            if cache == "warm":
                status, body = http("PUT", f"{api}/twin/setpoint", {}, token=None)
                check(status == 401, f"a REST write without the token answered {status}: {body}")
                check(http("GET", f"{api}/twin")[0] == 200, "a read needs no token")
                status, body = http("POST", f"{api}/experiments", {"rig": rig, "duration_s": 0.5}, token=TOKEN)
                check(status in (200, 201, 202), f"an experiment with the token answered {status}: {body}")
                inspect = ["docker", "inspect", "-f", "{{.State.Health.Status}}", name]
                wait_until(lambda inspect=inspect: run(inspect).stdout.strip() == "healthy", START_S, "docker's health check healthy", poll_s=0.5)
                figures["docker_healthy_s"] = round(time.monotonic() - started, 1)
                compiled = [line for line in run(["docker", "diff", name]).stdout.splitlines() if "/cache/numba/" in line]
                check(not compiled, f"serve compiled kernels the build did not warm: {compiled[:5]}")
            stopped = time.monotonic()
            run(["docker", "stop", name], timeout=60)
            stop_s = time.monotonic() - stopped
            exit_code = run(["docker", "inspect", "-f", "{{.State.ExitCode}}", name]).stdout.strip()
            figures[f"stop_{cache}_s"] = round(stop_s, 2)
            check(exit_code == "0", f"`docker stop` ended the {cache} twin with exit code {exit_code} (143 or 137: SIGTERM not handled)")
            check(stop_s < STOP_WITHIN_S, f"`docker stop` took {stop_s:.1f} s (at most {STOP_WITHIN_S} s)")
            # zenoh's shared-memory pool (``<n>.zenoh``) outlives its process by design until a later
            # zenoh process sweeps it (server/wire/session.py says why the transport stays on);
            # anything else left there (the pools' semaphores, ``sem.mp-*``) is a leak of ours.
            left = sorted(p.name for p in shm.iterdir())
            figures[f"zenoh_shm_left_{cache}"] = len([name for name in left if name.endswith(".zenoh")])
            check(not [name for name in left if not name.endswith(".zenoh")], f"the {cache} twin left {left} in its /dev/shm")
        finally:
            run(["docker", "logs", name], check_rc=False, log=ARTIFACTS / f"{name}.log")
            run(["docker", "rm", "-f", name], check_rc=False)
            shutil.rmtree(shm, ignore_errors=True)


# --- 4. the stack -----------------------------------------------------------------------------


class Stack:
    """The compose project, on the host's network at free loopback ports."""

    def __init__(self, compose: list[str]) -> None:
        self.compose = compose
        self.ports = {"ROUTER_PORT": free_port()}
        for rig in RIGS:
            self.ports[f"{rig.upper()}_API_PORT"] = free_port()
            self.ports[f"{rig.upper()}_VISER_PORT"] = free_port()
        self.env = {**os.environ, **{k: str(v) for k, v in self.ports.items()}, "MAGLEV_TWIN_TOKEN": TOKEN}
        self.files = ["compose.host.yaml"]
        self.router = f"tcp/127.0.0.1:{self.ports['ROUTER_PORT']}"

    def api(self, rig: str) -> str:
        return f"http://127.0.0.1:{self.ports[f'{rig.upper()}_API_PORT']}/api"

    def run(self, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
        files = [arg for name in self.files for arg in ("-f", str(COMPOSE / name))]
        return run([*self.compose, "-p", PROJECT, *files, *args], env=self.env, timeout=timeout)

    def container(self, service: str) -> str:
        ids = self.run("ps", "-q", service).stdout.split()
        check(len(ids) == 1, f"compose has {len(ids)} containers for {service}")
        return ids[0]

    def inspect(self, service: str, template: str) -> str:
        return run(["docker", "inspect", "-f", template, self.container(service)]).stdout.strip()

    def healthy(self, services: Sequence[str]) -> bool:
        return all(self.inspect(s, "{{.State.Health.Status}}") == "healthy" for s in services)

    def ls(self, zenoh_config: str | None = None) -> list[dict[str, Any]]:
        cmd = [sys.executable, "-m", "server", "ls", "--connect", self.router, "--json", "--timeout", "3"]
        if zenoh_config:
            cmd += ["--zenoh-config", zenoh_config]
        return json.loads(run(cmd, timeout=60).stdout)

    def down(self) -> None:
        with contextlib.suppress(CheckFailed, subprocess.TimeoutExpired):
            self.run("down", "-v", "--remove-orphans", "--timeout", "10", timeout=300)


def twins_listed(stack: Stack, zenoh_config: str | None = None) -> dict[str, dict[str, Any]] | None:
    twins = {t["twin_id"]: t for t in stack.ls(zenoh_config) if t.get("answered")}
    return twins if set(twins) == set(RIGS) else None


def check_listing(stack: Stack, zenoh_config: str | None = None) -> dict[str, dict[str, Any]]:
    twins = wait_until(lambda: twins_listed(stack, zenoh_config), START_S, "`maglev-twin ls` listing the three twins", poll_s=1)
    for rig, entry in twins.items():
        api, dashboard = entry.get("api_url"), entry.get("dashboard_url")
        check(api == stack.api(rig), f"ls lists {rig} with API {api}, not {stack.api(rig)}")
        check(http("GET", f"{api}/twin")[0] == 200, f"{rig}: GET {api}/twin did not answer 200")
        browser_like = urllib.request.build_opener(urllib.request.HTTPCookieProcessor())  # the token's redirect sets a cookie
        check(dashboard and browser_like.open(f"{dashboard}?token={TOKEN}", timeout=10).status == 200, f"{rig}: dashboard {dashboard} did not answer")
    return twins


def check_dashboards(twins: dict[str, dict[str, Any]]) -> None:
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            for rig, entry in twins.items():
                page = browser.new_context(viewport={"width": 1200, "height": 800}).new_page()
                page.goto(f"{entry['dashboard_url']}?token={TOKEN}")
                expect(page.get_by_text("Connected", exact=True)).to_be_visible(timeout=START_S * 1000)
                page.screenshot(path=str(ARTIFACTS / f"dashboard-{rig}.png"))
                page.context.close()
        finally:
            browser.close()


def kill_and_restart(stack: Stack, service: str) -> float:
    """SIGKILL of the twin's process (a crash, as the kernel's OOM killer would do it): the restart
    policy brings it back. ``docker kill`` is no test of that: the engine counts it as a manual
    stop, and ``restart: unless-stopped`` (or ``always``) then leaves the container down."""
    pid = stack.inspect(service, "{{.State.Pid}}")
    before = int(stack.inspect(service, "{{.RestartCount}}"))
    killed = time.monotonic()
    run(["kill", "-KILL", pid])
    wait_until(lambda: int(stack.inspect(service, "{{.RestartCount}}")) > before, START_S, f"{service} restarted by its policy", poll_s=0.2)
    api = stack.api(service.removeprefix("twin-"))
    wait_until(lambda: ready(api), START_S, f"{service} ready again", poll_s=0.2)
    return time.monotonic() - killed


Recording = dict[str, dict[str, list[tuple[int, int]]]]
"""{twin: {run: [(seq, log_time_ns), ...]}}: each state message of the logger's MCAP is one sample."""


def read_recording(folder: Path) -> tuple[Recording, list[list[Any]]]:
    """The samples of every MCAP file in ``folder``, and the gaps the logger reported in them
    (its ``maglev-twin log`` metadata: ``[twin, run, first, last]``)."""
    from mcap.reader import make_reader

    samples: Recording = {}
    reported: list[list[Any]] = []
    for path in sorted(folder.glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle)
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.topic.endswith("/state"):
                    data, twin = json.loads(message.data), channel.metadata.get("twin") or channel.topic.split("/")[2]
                    samples.setdefault(twin, {}).setdefault(str(data["run"]), []).append((int(data["seq"]), message.log_time))
            for record in reader.iter_metadata():
                if record.name == "maglev-twin log":
                    reported += json.loads(record.metadata["gaps"])
    return samples, reported


def missing_ranges(seqs: Sequence[int]) -> list[tuple[int, int]]:
    """The seq ranges ``(first, last)`` missing between a run's first and last recorded sample."""
    ordered = sorted(set(seqs))
    return [(a + 1, b - 1) for a, b in zip(ordered, ordered[1:]) if b > a + 1]


def check_recording(recording: Recording, reported: list[list[Any]], killed: str, quiet_from: dict[str, int]) -> None:
    """Every twin recorded; the killed one as two runs (its restart), the others as one; the gaps
    the logger reported are exactly the samples missing from its file; and none is missing after
    ``quiet_from`` (each twin's seq once the browsers had closed: three dashboards rendering WebGL
    in software take both cores of this machine, and samples the twins' DROP publishers lose then
    are a figure, not a failure)."""
    check(set(recording) == set(RIGS), f"the recording has twins {sorted(recording)}")
    found = []
    for twin, runs in recording.items():
        check(len(runs) == (2 if twin == killed else 1), f"twin {twin}: {len(runs)} run(s) recorded")
        gaps = {run: missing_ranges([seq for seq, _ in frames]) for run, frames in runs.items()}
        found += [[twin, run, first, last] for run, ranges in gaps.items() for first, last in ranges]
        lost = sum(last - first + 1 for ranges in gaps.values() for first, last in ranges)
        first_run = min(runs, key=lambda run: min(t for _, t in runs[run]))
        late = [(first, last) for run, ranges in gaps.items() for first, last in ranges if run != first_run or last >= quiet_from[twin]]
        figures[f"logged_{twin}"] = f"{sum(map(len, runs.values()))} samples, {len(runs)} run(s), {sum(map(len, gaps.values()))} gap(s) ({lost} samples)"
        check(not late, f"twin {twin}: samples missing after the browsers closed: {late}")
    check(sorted(found) == sorted(reported), f"the logger reported gaps {sorted(reported)}, its file misses {sorted(found)}")
    first, second = sorted(recording[killed].values(), key=lambda frames: min(t for _, t in frames))
    figures["restart_gap_s"] = round((min(t for _, t in second) - max(t for _, t in first)) / 1e9, 1)


def check_auth(stack: Stack) -> None:
    """The auth override: the twins and the logger log in; a viewer reads and cannot write."""
    import zenoh

    from server.wire.session import client_config

    stack.files = ["compose.host.yaml", "compose.auth.yaml"]
    stack.run("up", "-d", "--no-build")
    wait_until(lambda: stack.healthy([f"twin-{r}" for r in RIGS]), START_S, "the twins healthy behind the authenticating router", poll_s=1)
    check_listing(stack, str(COMPOSE / "zenoh" / "viewer.json5"))
    viewer = zenoh.open(client_config([stack.router], str(COMPOSE / "zenoh" / "viewer.json5")))
    twin = zenoh.open(client_config([stack.router], str(COMPOSE / "zenoh" / "twin.json5")))
    try:
        states, probes = [], []
        viewer.declare_subscriber("maglev/lamstf/state", lambda sample: states.append(1))
        twin.declare_subscriber("maglev/docker-test/probe", lambda sample: probes.append(bytes(sample.payload)))
        wait_until(lambda: len(states) >= 5, 60, "a viewer receiving lamstf's state")
        time.sleep(0.5)  # both subscriptions declared at the router (zenoh gives no acknowledgement)
        viewer.put("maglev/docker-test/probe", b"from the viewer")
        twin.put("maglev/docker-test/probe", b"from a twin")
        wait_until(lambda: b"from a twin" in probes, 30, "a twin's put to reach a twin")
        check(b"from the viewer" not in probes, "the router let the viewer's put through")
    finally:
        viewer.close()
        twin.close()


def stack_checks(compose: list[str]) -> None:
    stack = Stack(compose)
    try:
        started = time.monotonic()
        stack.run("up", "-d", "--no-build")
        services = [f"twin-{r}" for r in RIGS]
        wait_until(lambda: stack.healthy(services), START_S, "every twin healthy", poll_s=1)
        figures["stack_healthy_s"] = round(time.monotonic() - started, 1)
        twins = check_listing(stack)
        for rig in RIGS:
            status, _ = http("PUT", f"{stack.api(rig)}/twin/setpoint", {})
            check(status == 401, f"{rig}: a REST write without the token answered {status}")
            status, body = http("POST", f"{stack.api(rig)}/twin/reset", {}, token=TOKEN)
            check(status == 200, f"{rig}: a reset with the token answered {status}: {body}")
        check_dashboards(twins)
        quiet_from = {rig: http("GET", f"{stack.api(rig)}/twin")[1]["seq"] for rig in RIGS}
        figures["restart_s"] = round(kill_and_restart(stack, "twin-balls"), 1)
        wait_until(lambda: (twins_listed(stack) or {}).get("balls"), START_S, "ls listing balls again", poll_s=1)
        time.sleep(2)  # a little of the restarted run in the recording
        stopped = time.monotonic()
        stack.run("stop", "-t", "30", "logger")
        figures["logger_stop_s"] = round(time.monotonic() - stopped, 1)
        recording = ARTIFACTS / "recording"
        shutil.rmtree(recording, ignore_errors=True)
        run(["docker", "cp", f"{stack.container('logger')}:/data", str(recording)])
        check_recording(*read_recording(recording), "balls", quiet_from)
        stopped = time.monotonic()
        stack.run("stop", "-t", "10", "twin-lamstf")
        figures["stack_stop_s"] = round(time.monotonic() - stopped, 1)
        check(stack.inspect("twin-lamstf", "{{.State.ExitCode}}") == "0", "lamstf did not exit cleanly on docker stop")
        check_auth(stack)
    finally:
        with contextlib.suppress(CheckFailed):
            (ARTIFACTS / "stack.log").write_text(stack.run("logs", "--no-color", timeout=120).stdout)
        stack.down()


def compose_command() -> list[str]:
    if run(["docker", "compose", "version"], check_rc=False).returncode == 0:
        return ["docker", "compose"]
    check(shutil.which("docker-compose"), "neither `docker compose` nor docker-compose is installed")
    return ["docker-compose"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", help=f"base image (default {OFFICIAL_BASE}, else the stand-in {STANDIN_BASE})")
    parser.add_argument("--ca-bundle", help="a CA bundle for pip inside the build (default PIP_CERT, SSL_CERT_FILE or REQUESTS_CA_BUNDLE)")
    parser.add_argument("--mirror", default="http://deb.debian.org/debian", help="Debian mirror for the stand-in base")
    args = parser.parse_args(argv)
    info = run(["docker", "info", "-f", "{{.ServerVersion}}"], check_rc=False)
    if info.returncode != 0:
        print(f"docker-test: no Docker engine answers: {(info.stdout + info.stderr).strip().splitlines()[-1:]}", file=sys.stderr)
        return 2
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    try:
        base = base_image(args.base, args.mirror)
        build_image(base, ca_bundle(args.ca_bundle))
        with timed("one twin, warm and cold cache"):
            one_twin()
        with timed("the compose stack"):
            stack_checks(compose_command())
    except (CheckFailed, subprocess.TimeoutExpired, OSError) as error:
        say(f"FAILED: {error}")
        say(f"logs in {ARTIFACTS}")
        return 1
    finally:
        figures["total_s"] = round(time.monotonic() - started)
        (ARTIFACTS / "figures.json").write_text(json.dumps(figures, indent=1))
        width = max(map(len, figures), default=0)
        print("docker-test figures:\n" + "\n".join(f"  {k:<{width}}  {v}" for k, v in figures.items()), flush=True)
    say("passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
