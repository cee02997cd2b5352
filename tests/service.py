"""Test helpers: free ports and a real ``maglev-twin serve`` subprocess."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any, Self

import orjson

REPO = Path(__file__).resolve().parents[1]
START_S = 180.0
"""How long a process may take to start (serve up, a logger subscribed, a twin ready): minutes
only on a machine far busier than two CPU hogs make it (at load 24 on 2 cores serve took > 60 s),
a bound for a hang, not a speed."""


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) per thread name of process ``pid``, from /proc (the
    benchmarks tell the runtime's and the dashboard's threads apart by their OS names)."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as comm, open(f"/proc/{pid}/task/{tid}/stat") as stat:
                name = comm.read().strip()
                fields = stat.read().rsplit(")", 1)[1].split()
            out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
        except OSError:  # the thread ended meanwhile
            pass
    return out


def wait_until(predicate: Any, timeout: float = 60.0, what: Any = "the condition", poll_s: float = 0.05) -> Any:
    """Wait for the state a test needs (a file with rows, a count reached), not for a fixed time:
    return ``predicate()``'s first true value; fail after ``timeout`` s (generous: a loaded
    machine is slow, not wrong), naming ``what`` (a string, or a callable giving one then)."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what() if callable(what) else what}")
        time.sleep(poll_s)


MAX_LAG_S = 1.0
"""The runtime's ``max_catch_up_s``: a twin further behind its clock than this re-anchors, drops
the time it cannot make up and counts a slip."""


class TwinClock:
    """``GET /api/twin`` with the wall times (``time.monotonic``, s) it was sent and answered."""

    def __init__(self, get: Any) -> None:
        self.sent = time.monotonic()
        self.status: dict[str, Any] = get("/twin")
        self.answered = time.monotonic()


def assert_kept_time(before: TwinClock, after: TwinClock, speed: float = 1.0) -> float:
    """The twin kept time from ``before`` to ``after``: it never slipped (fell more than
    ``MAX_LAG_S`` behind and dropped time), so simulated time advanced by the wall time between,
    less at most that lag, and never ran ahead of it. That is the design's promise on a busy
    machine; how close to 1.000 the real-time factor stays is measured by ``tests/bench``.
    Returns the simulated s advanced."""
    advanced = after.status["sim_time_s"] - before.status["sim_time_s"]
    assert after.status["slips"] == before.status["slips"], f"the twin slipped: {before.status} -> {after.status}"
    shortest, longest = after.sent - before.answered, after.answered - before.sent
    assert shortest * speed - MAX_LAG_S - 0.1 <= advanced <= longest * speed + 0.1, (advanced, shortest, longest)
    return advanced


def last_csv_seq(path: Path) -> int:
    """The seq of the last complete row of a CSV being written by ``maglev-twin log`` (-1 before
    the first)."""
    with open(path, "rb") as handle:
        handle.seek(max(0, path.stat().st_size - 8192))
        lines = handle.read().split(b"\n")[:-1]
    return int(lines[-1].split(b",")[0]) if lines and lines[-1][:1].isdigit() else -1


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def port_is_free(port: int) -> bool:
    """Nobody listens on ``port`` any more (a connection is refused)."""
    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) != 0


class ServiceProcess:
    """``maglev-twin serve`` on free loopback ports, as a user starts it.

    Attributes:
        api: base URL of the REST API (``http://127.0.0.1:<port>/api``).
        zenoh_endpoint: where its embedded zenoh peer listens.
        viser_url: the dashboard URL.
    """

    def __init__(self, *args: str, twin_id: str = "test", dashboard: bool = False, env: dict[str, str] | None = None,
                 connect: str | None = None, full_scene: bool = False) -> None:
        self.twin_id = twin_id
        self.api_port, self.viser_port, self.zenoh_port = free_port(), free_port(), free_port()
        self.api = f"http://127.0.0.1:{self.api_port}/api"
        self.viser_url = f"http://127.0.0.1:{self.viser_port}/"
        self.zenoh_endpoint = connect or f"tcp/127.0.0.1:{self.zenoh_port}"
        # connect: a zenoh client of that router (or peer), as a twin of a network is started
        zenoh_flags = ["--zenoh-connect", connect] if connect else ["--zenoh-listen", self.zenoh_endpoint]
        self.args = [
            sys.executable, "-m", "server", "serve", "--api-port", str(self.api_port),
            "--viser-port", str(self.viser_port), *zenoh_flags, "--twin-id", twin_id, *args,
        ]
        if not dashboard:
            self.args.append("--no-dashboard")
        elif not full_scene:
            # Headless chromium renders WebGL in software: a frame of the default lighting (three
            # shadow cascades, the environment map) takes 120-500 ms of CPU and keeps the page's
            # main thread busy, so every click, evaluation and screenshot waits seconds behind it.
            # The tests light the scene plainly; the scene tests ask for the full one.
            self.args.append("--light-scene")
        self.env = {**os.environ, **(env or {})}
        self.process: subprocess.Popen | None = None
        # Its stderr goes to a file, not a pipe: a pipe nobody reads fills at 64 kB, and a service
        # that logs more (tracebacks of a fuzzed API) then blocks on its next line.
        self._stderr_file = tempfile.NamedTemporaryFile(mode="a", prefix="serve-stderr-")  # noqa: SIM115 (kept open: the service's)

    @property
    def stderr(self) -> str:
        """What the service has printed on stderr so far."""
        with open(self._stderr_file.name, errors="replace") as printed:
            return printed.read()

    def __enter__(self) -> ServiceProcess:
        self.process = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, stderr=self._stderr_file, text=True, env=self.env)
        deadline = time.time() + START_S
        while time.time() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"serve exited: {self.stderr}")
            try:
                self.get("/health")
                return self
            except (urllib.error.URLError, ConnectionError, OSError):
                time.sleep(0.1)
        self.stop(timeout=5.0)  # __exit__ is not called when __enter__ raises: leave nothing running
        raise RuntimeError(f"serve did not come up in {START_S:g} s: {self.stderr[-2000:]}")

    def stop(self, timeout: float = 10.0, sig: int = signal.SIGINT) -> float:
        """Ctrl-C (or ``sig``) the service; return how long it took to exit, s."""
        assert self.process is not None
        started = time.perf_counter()
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        return time.perf_counter() - started

    def __exit__(self, *exc: object) -> None:
        if self.process is not None and self.process.poll() is None:
            self.stop()

    def request(self, method: str, path: str, body: Any = None, *, raw: bytes | None = None, headers: dict[str, str] | None = None,
                timeout: float = 60.0) -> tuple[int, Any]:
        """(status, parsed JSON or text) of one HTTP request to the API (``timeout``: generous,
        as a loaded machine needs: the first experiment started its worker, importing the twin,
        and answered after more than 10 s beside two CPU hogs at load 13-20)."""
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
        request = urllib.request.Request(self.api + path, data=data, method=method)
        request.add_header("Content-Type", "application/json")
        for key, value in (headers or {}).items():
            request.add_header(key, value)
        try:
            with urllib.request.urlopen(request, timeout=timeout) as response:
                return response.status, _parse(response.read(), response.headers.get("content-type", ""))
        except urllib.error.HTTPError as error:
            return error.code, _parse(error.read(), error.headers.get("content-type", ""))

    def wait_ready(self, timeout: float = START_S) -> ServiceProcess:
        """Wait until the twin's kernels are compiled and its loop runs (``/health`` ``ready``)."""
        deadline = time.time() + timeout
        while not self.get("/health")["ready"]:
            if time.time() > deadline:
                raise RuntimeError(f"the twin was not ready within {timeout:g} s")
            time.sleep(0.1)
        return self

    def get(self, path: str) -> Any:
        status, body = self.request("GET", path)
        assert status == 200, (status, body)
        return body


def interrupt(process: subprocess.Popen, timeout: float = 10.0) -> None:
    """Ctrl-C a process and wait for it; kill it if it has not exited within ``timeout``."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


class CliProcess:
    """``python -m server <command> ...`` (``log``, ``router``, ...) with its stderr in a file
    (so it can never block on a pipe)."""

    command = ""

    def __init__(self, tmp_path: Path, *args: str, name: str | None = None) -> None:
        self.args = [sys.executable, "-m", "server", self.command, *args]
        self.err_path = tmp_path / f"{name or self.command}.stderr"
        self.process: subprocess.Popen | None = None

    def __enter__(self) -> Self:
        with open(self.err_path, "w") as err:
            self.process = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, stderr=err, cwd=REPO)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_for(self, text: str, timeout: float = START_S) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.stderr:
            assert self.process is not None
            if self.process.poll() is not None and text not in self.stderr:
                raise AssertionError(f"{self.command} exited ({self.process.returncode}) before {text!r}:\n{self.stderr}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.command} did not print {text!r} within {timeout} s:\n{self.stderr}")
            time.sleep(0.05)

    def stop(self, timeout: float = 10.0) -> tuple[int, float]:
        """Ctrl-C; (exit code, seconds until it exited)."""
        assert self.process is not None
        started = time.perf_counter()
        self.process.send_signal(signal.SIGINT)
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            raise AssertionError(f"{self.command} did not exit within {timeout} s of Ctrl-C:\n{self.stderr}") from None
        return code, time.perf_counter() - started


class LoggerProcess(CliProcess):
    command = "log"


class RouterProcess(CliProcess):
    command = "router"


def _parse(data: bytes, content_type: str) -> Any:
    return json.loads(data) if "json" in content_type else data.decode()


class StateRecorder:
    """A zenoh client in this (separate) process recording a twin's state messages and events."""

    def __init__(self, endpoint: str, twin_id: str) -> None:
        import zenoh

        from server.wire.session import zenoh_config

        self.session = zenoh.open(zenoh_config(mode="client", connect=[endpoint]))
        self.messages: list[dict] = []
        self.events: list[dict] = []
        self.lock = threading.Lock()
        self._subs = [
            self.session.declare_subscriber(f"maglev/{twin_id}/state", self._on_state),
            self.session.declare_subscriber(f"maglev/{twin_id}/events", self._on_event),
        ]

    def _on_state(self, sample: Any) -> None:
        with self.lock:
            self.messages.append(orjson.loads(sample.payload.to_bytes()))

    def _on_event(self, sample: Any) -> None:
        with self.lock:
            self.events.append(orjson.loads(sample.payload.to_bytes()))

    def samples(self, channel: str) -> dict[int, float]:
        with self.lock:
            return {m["seq"] + i: v for m in self.messages for i, v in enumerate(m["channels"][channel])}

    def by_tick(self, run: str, rate_hz: float) -> dict[int, dict[str, float]]:
        """Run ``run``'s samples, each {channel: value}, by tick (from their simulated time)."""
        with self.lock:
            messages = [m for m in self.messages if m["run"] == run]
        return {round(t * rate_hz): {name: values[i] for name, values in m["channels"].items()}
                for m in messages for i, t in enumerate(m["t"])}

    def close(self) -> None:
        self.session.close()
