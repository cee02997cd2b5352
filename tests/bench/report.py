"""``make bench``: every benchmark once, then one table (terminal and ``tests/bench/REPORT.md``).

Each benchmark runs in its own process (``report.py --one MODULE OUT.json``: it imports
``tests/bench/MODULE.py``, calls its ``measure()``, which prints what it always printed, and
writes the returned dict as JSON), so that one's numba caches, threads and services never
touch the next one's timing. Then the table, per rig:

- batch: the twin's simulated seconds per wall second on one core (``Simulator.run_for``), and
  its speed-up over the same closed loop integrated by ``solve_ivp`` at equal accuracy
  (bench_balls: mode single; bench_lamstf: digital; bench_angstrom: position, its fastest
  solve_ivp variant);
- live loop (bench_live, quiet phase: the twin and one zenoh subscriber): the runtime's own lag
  p99 and the runtime thread's CPU as a share of one core;
- REST (bench_live, load phase): p50/p99 of 50 concurrent clients' requests, and the requests
  left unanswered or answered 5xx;
- zenoh (bench_live, quiet phase): due time of a message's oldest sample to its receipt by a
  subscriber process, p50/p99, and the samples that never arrived;
- dashboard (bench_dashboard): the service process's CPU with 1 headless browser minus with
  none, and each further browser's (3 minus 1, over 2), as a share of one core.

The machine (CPU, cores, RAM, Python, OS), the date, the commit and the machine's load from
other processes meanwhile head the report: the numbers are ratios and times measured in this
one run on this machine, not assertions. ``python tests/bench/report.py [--only bench_live ...]
[--out FILE]``; the numbers themselves go to FILE with the suffix .json (``--from-json`` renders
them again).
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
BENCHES = ("bench_balls", "bench_lamstf", "bench_angstrom", "bench_sweep", "bench_service", "bench_live", "bench_dashboard", "bench_external",
           "bench_history", "bench_fit")
RIGS = ("balls", "lamstf", "angstrom")
DEFAULT_OUT = HERE / "REPORT.md"


# ------------------------------------------------------------------------------ one benchmark
def _plain(value):
    """JSON for numpy scalars and arrays (the benchmarks return them in places)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def run_one(module: str, out: str) -> None:
    sys.path.insert(0, str(HERE))
    sys.path.insert(0, str(ROOT))
    result = importlib.import_module(module).measure()
    Path(out).write_text(json.dumps(result, default=_plain, allow_nan=True))


# ------------------------------------------------------------------------------------ machine
def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = float("nan")
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                ram = int(line.split()[1]) / 1024**2
    except OSError:
        pass
    os_name = platform.platform()
    try:
        pretty = next(line.split("=", 1)[1].strip().strip('"') for line in Path("/etc/os-release").read_text().splitlines() if line.startswith("PRETTY_NAME"))
        os_name = f"{pretty}, Linux {platform.release()}"
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count() or 1, "ram_gib": ram, "python": platform.python_version(), "os": os_name}


def git_state() -> str:
    try:
        head = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True).strip()
        dirty = subprocess.check_output(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, text=True).split("\n")
        changed = sorted(line[3:] for line in dirty if line.strip() and not line[3:].startswith("tests/bench/REPORT."))  # not our own output
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (f" with uncommitted changes in {', '.join(changed)}" if changed else "")


def busy_cpu_s() -> float:
    """CPU seconds the whole machine has spent busy (user, nice, system, irq, softirq, steal)."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(x) for x in fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


# -------------------------------------------------------------------------------------- table
def fmt_x(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:,.0f}x" if x >= 10 else f"{x:.1f}x"


def fmt_ms(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x * 1e3:.1f}"


def fmt_pct(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x * 100:.1f} %"


def batch_row(rig: str, results: dict) -> tuple[float | None, float | None, str]:
    """(twin RTF, speed-up over solve_ivp, what was timed) of a rig's batch benchmark."""
    r = results.get(f"bench_{rig}")
    if not r:
        return None, None, "not run"
    if rig == "balls":
        m = r["modes"]["single"]
        return m["twin_rtf"], m["speedup"], "mode single (indirect: {}, {} solve_ivp)".format(
            fmt_x(r["modes"]["indirect"]["twin_rtf"]), fmt_x(r["modes"]["indirect"]["speedup"]))
    if rig == "lamstf":
        return r["twin_rtf"], r["speedup"], "digital, kernel RK4; solve_ivp RK45 at its fastest as accurate"
    return (r["twin_rtf"]["position"], r["speedup"],
            f"position, full 22.3 kHz chain (velocity: {fmt_x(r['twin_rtf']['velocity'])}); solve_ivp at its fastest as accurate")


HEADERS = ("rig", "batch RTF", "vs solve_ivp", "loop lag p99 ms", "loop CPU", "REST p50 / p99 ms", "REST unanswered / 5xx",
           "zenoh p50 / p99 ms", "zenoh loss", "dashboard CPU per client")


def table_rows(results: dict) -> list[tuple[str, ...]]:
    live = results.get("bench_live") or {}
    dash = results.get("bench_dashboard") or {}
    rows = []
    for rig in RIGS:
        rtf, speedup, _ = batch_row(rig, results)
        lv = live.get(rig)
        if lv and "quiet" in lv:
            q, lo = lv["quiet"], lv["load"]
            rest, z = lo["rest"], q["zenoh"]
            lag, cpu = fmt_ms(q["lag_p99_s"]), fmt_pct(q["loop_cpu_share"])
            rest_lat = f"{fmt_ms(rest['p50_s'])} / {fmt_ms(rest['p99_s'])}"
            rest_bad = f"{rest['unanswered']} / {rest['5xx']} of {rest['requests']:,}"
            zen = f"{fmt_ms(z['p50_s'])} / {fmt_ms(z['p99_s'])}"
            loss = f"{z['lost']} of {z['published']:,}"
        else:
            lag = cpu = rest_lat = rest_bad = zen = loss = "-"
        dash_cpu = "-"
        if dash and dash.get("rig") == rig:
            w = dash["windows"]
            dash_cpu = f"{fmt_pct(dash['first_client_cpu'])} first, {fmt_pct((w['3 browsers']['service_cpu'] - w['1 browser']['service_cpu']) / 2)} each more"
        rows.append((rig, fmt_x(rtf), fmt_x(speedup), lag, cpu, rest_lat, rest_bad, zen, loss, dash_cpu))
    return rows


LOAD_HEADERS = ("rig", "RTF", "loop lag p99 ms", "loop CPU", "service CPU", "REST answered/s", "zenoh p50 / p99 ms",
                "zenoh newest p50 / p99 ms", "zenoh loss")


def load_rows(results: dict) -> list[tuple[str, ...]]:
    rows = []
    for rig, lv in (results.get("bench_live") or {}).items():
        for phase in ("quiet", "load"):
            w = lv[phase]
            z = w["zenoh"]
            rate = f"{w['rest']['rate_per_s']:.0f}" if phase == "load" else "-"
            rows.append((f"{rig}, {phase}", f"{w['rtf']:.4f}", fmt_ms(w["lag_p99_s"]), fmt_pct(w["loop_cpu_share"]),
                         fmt_pct(w["process_cpu_share"]), rate, f"{fmt_ms(z['p50_s'])} / {fmt_ms(z['p99_s'])}",
                         f"{fmt_ms(z['newest_p50_s'])} / {fmt_ms(z['newest_p99_s'])}", f"{z['lost']} of {z['published']:,}"))
    return rows


def markdown_table(headers, rows) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(headers, rows) -> str:
    widths = [max([len(h), *(len(r[i]) for r in rows)]) for i, h in enumerate(headers)]
    out = ["  ".join(h.ljust(w) for h, w in zip(headers, widths)), "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    return "\n".join(out)


def header_lines(info: dict) -> list[str]:
    m = info["machine"]
    return [
        f"Date: {info['date']}; the run took {info['wall_s'] / 60:.1f} min" + (f" ({', '.join(info['only'])} only)." if info.get("only") else "."),
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['ram_gib']:.0f} GiB RAM; Python {m['python']}; {m['os']}.",
        f"Code: {info['git']}." if info["git"] == info.get("git_start", info["git"])
        else f"Code: {info['git_start']} at the start, {info['git']} at the end (the tree changed meanwhile).",
        f"Other processes on the machine used {info['others_cores']:.2f} cores on average meanwhile "
        f"(load average {info['load'][0]:.1f} at the start, {info['load'][1]:.1f} at the end).",
    ]


def notes(results: dict) -> list[str]:
    out = []
    for rig in RIGS:
        rtf, speedup, what = batch_row(rig, results)
        out.append(f"- batch, {rig}: {what}.")
    live = results.get("bench_live") or {}
    for rig, lv in live.items():
        rest = lv["load"]["rest"]
        out.append(f"- REST, {rig}: {rest['clients']} clients, think time 0..{2 * rest['think_s']:g} s, {rest['answered']:,} answered "
                   f"({rest['rate_per_s']:.0f}/s) in {lv['load']['wall_s']:.0f} s, 4xx {rest['4xx']}; "
                   + ", ".join(f"{k} p50 {fmt_ms(v['p50_s'])} / p99 {fmt_ms(v['p99_s'])} ms (n {v['n']:,})" for k, v in rest["by_kind"].items())
                   + f"; writes: PATCH gains.{rest['gain']}.")
    if live:
        ka = {rig: lv.get("keep_alive") for rig, lv in live.items() if lv.get("keep_alive")}
        slow = [rig for rig, k in ka.items() if k["back_to_back_s"] > 0.03 and k["back_to_back_s"] > 5 * k["paused_s"]]
        out.append("- REST keep-alive check, `GET /api/health` on one connection, median back to back / 0.15 s apart: "
                   + ", ".join(f"{rig} {fmt_ms(k['back_to_back_s'])} / {fmt_ms(k['paused_s'])} ms" for rig, k in ka.items())
                   + (". Back to back ~40 ms is Nagle's algorithm waiting for the client's delayed ACK: the API's listening socket "
                      "lacks TCP_NODELAY, and every request that follows the previous answer within ~0.1 s on a connection pays it; "
                      "the REST p99 above carries it." if slow else "."))
    dash = results.get("bench_dashboard")
    if dash:
        w = dash["windows"]
        out.append(f"- dashboard ({dash['rig']}): service process CPU {fmt_pct(w['0 browsers']['service_cpu'])} with no browser, "
                   f"{fmt_pct(w['1 browser']['service_cpu'])} with 1, {fmt_pct(w['3 browsers']['service_cpu'])} with 3 "
                   f"(real-time factor then {w['3 browsers']['rtf']:.4f}); the first browser costs {fmt_pct(dash['first_client_cpu'])}.")
    sweep = results.get("bench_sweep")
    if sweep:
        out.append(f"- sweep (balls Fig. 7 map): {sweep['runs']:,} runs of 2 s end to end in {sweep['wall_s']:.1f} s on {sweep['cores']} cores "
                   f"({sweep['runs_per_s']:.0f} runs/s; one process {sweep['serial_runs_per_s']:.0f} runs/s).")
    ext = results.get("bench_external")
    if ext:
        lock, rt = ext["lockstep"], ext["realtime"]
        total = max(1, rt["accepted"] + rt["missed"])
        out.append(f"- external controller (balls, the example PD in its own process, zenoh on loopback): lock-step {lock['ticks_per_s']:.0f} ticks/s, "
                   f"round trip p50 {lock['rtt_p50_s'] * 1e6:.0f} / p99 {lock['rtt_p99_s'] * 1e6:.0f} us; real time at 1 kHz (deadline 0.8 ms): "
                   f"{rt['missed']} of {total} ticks missed ({rt['missed'] / total:.2%}), round trip p50 {rt['rtt_p50_s'] * 1e6:.0f} / "
                   f"p99 {rt['rtt_p99_s'] * 1e6:.0f} us (goal: p99 < 1 ms, no miss on a quiet machine).")
    for rig, h in (results.get("bench_history") or {}).items():
        worst = max(r["max_s"] for r in h["rebuild"].values())
        out.append(f"- history ({rig}, {h['sim_s']:.0f} s as the live loop records it): {h['bytes'] / 1e6:.1f} MB of {h['max_bytes'] / 1e6:.0f} MB "
                   f"(resident +{h['resident_mb']:.1f} MB), window {h['window_s']:.0f} s; worst rebuild {worst * 1e3:.1f} ms "
                   f"({h['rebuild_over_frame']:.2f} of a 20 ms frame), bit for bit: {'yes' if h['exact'] else 'NO'}.")
    fitted = results.get("bench_fit")
    if fitted:
        worst = max(abs(e) for e in fitted["errors"].values())
        out.append(f"- fit (maglev-twin fit, {fitted['recording_s']:.0f} s of an Angstrom recording, 3 params, {fitted['cores']} cores): "
                   f"{fitted['wall_s']:.1f} s ({fitted['wall_s'] / fitted['target_s']:.2f} of the {fitted['target_s']:.0f} s target), "
                   f"{fitted['evaluations']} runs of the model; every estimate within {worst:.1f} of its uncertainties of the truth.")
    svc = results.get("bench_service")
    if svc:
        subs = svc["subscribers"]
        out.append(f"- bench_service (balls, 60 s, 3 subscribers at once): lag p99 {fmt_ms(svc['lag_p99_s'])} ms, REST command-to-effect "
                   f"p50 {fmt_ms(svc['command_to_effect']['p50_s'])} / p99 {fmt_ms(svc['command_to_effect']['p99_s'])} ms, zenoh p99 "
                   + ", ".join(fmt_ms(s["p99"]) for s in subs) + " ms, lost " + ", ".join(str(s["lost"]) for s in subs)
                   + f"; GET /api/twin during a 100000-tick step p99 {fmt_ms(svc['step']['p99_s'])} ms"
                   + (f"; Ctrl-C to exit {svc['shutdown_s']:.2f} s (goal < 1 s)." if "shutdown_s" in svc else "."))
    failed = [name for name, r in results.items() if r is None]
    if failed:
        out.append(f"- FAILED (see the terminal): {', '.join(failed)}.")
    return out


DEFINITIONS = """\
- **batch RTF**: simulated seconds per wall-clock second of `Simulator.run_for` on one core; **vs solve_ivp**:
  that over the same closed loop with the plant under `scipy.integrate.solve_ivp` at equal accuracy against a
  tight reference (bench_balls, bench_lamstf, bench_angstrom).
- **loop lag p99**: the runtime's own measure (`GET /api/twin` `lag_p99_s`): how late each frame's last tick was
  done against its due wall time, over its last 5000 frames (here the service's whole life up to the end of the
  phase, start-up included: the runtime offers no window of its own); **loop CPU**: the runtime thread's CPU time
  (`/proc/<pid>/task/*`, thread `maglev-runtime-*`) over wall time, share of one core. Both from bench_live's quiet
  phase (the service, one zenoh subscriber, no REST traffic).
- **REST**: bench_live's load phase: 50 clients at once on their own keep-alive connections, each a closed loop
  (request, answer, a think time of 0..0.2 s), 70 % `GET /api/twin/state`, 10 % `GET /api/twin`, 20 %
  `PATCH /api/twin/gains`; request sent to answer read. Unanswered: no answer within 5 s or a broken connection.
- **zenoh**: a subscriber process (client mode, loopback endpoint, multicast scouting off) on
  `maglev/<id>/state`: receipt minus the due time of each message's oldest sample (`wall_t0`; includes the
  20 ms framing); **newest**: the same for its newest sample (the loop's lag plus encoding and transport); loss:
  samples published during the phase (by `seq`) that never arrived. The main table: the quiet phase.
- **dashboard CPU per client**: the service process's CPU (share of one core) with 1 headless chromium browser on
  the dashboard minus with none (first), and with 3 minus with 1, over 2 (each more) (bench_dashboard, balls only:
  one rig keeps `make bench` within ~10 minutes).
- The load generator, the browsers and the subscriber share the machine's cores with the service."""


def render(results: dict, info: dict) -> tuple[str, str]:
    rows, lrows = table_rows(results), load_rows(results)
    head = header_lines(info)
    text = "\n".join([*head, "", text_table(HEADERS, rows), "", "Quiet and under the 50-client REST load:", text_table(LOAD_HEADERS, lrows),
                      "", *notes(results)])
    md = "\n".join([
        "# Benchmark report", "", "Written by `make bench` (`tests/bench/report.py`); every number is from this one run.", "",
        *(f"{line}  " for line in head), "", markdown_table(HEADERS, rows), "",
        "### The live service quiet and under the 50-client REST load", "", markdown_table(LOAD_HEADERS, lrows), "",
        "### Notes", "", *notes(results), "", "### What the numbers are", "", DEFINITIONS, "",
    ])
    return text, md


# ---------------------------------------------------------------------------------------- all
def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--one", nargs=2, metavar=("MODULE", "OUT"), help=argparse.SUPPRESS)
    parser.add_argument("--only", nargs="+", choices=BENCHES, help="run only these benchmarks")
    parser.add_argument("--from-json", type=Path, metavar="FILE", help="only render the report of a run's saved numbers (REPORT.json)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"the Markdown report (default {DEFAULT_OUT.relative_to(ROOT)})")
    args = parser.parse_args()
    if args.one:
        run_one(*args.one)
        return 0

    if args.from_json:
        saved = json.loads(args.from_json.read_text())
        text, md = render(saved["results"], saved["info"])
        print(text)
        args.out.write_text(md)
        print(f"\nwritten to {args.out}")
        return 0
    started, load0, git_start = time.time(), os.getloadavg()[0], git_state()
    busy0, own0 = busy_cpu_s(), children_cpu_s()
    results: dict[str, dict | None] = {}
    out_dir = Path(os.environ.get("TMPDIR", "/tmp"))
    for name in args.only or BENCHES:
        print(f"== tests/bench/{name}.py", flush=True)
        out = out_dir / f"maglev-bench-{os.getpid()}-{name}.json"
        t0 = time.time()
        code = subprocess.call([sys.executable, str(Path(__file__).resolve()), "--one", name, str(out)], cwd=ROOT)
        if code == 0 and out.exists():
            results[name] = json.loads(out.read_text())
            out.unlink()
        else:
            results[name] = None
            print(f"== {name} FAILED (exit {code})", flush=True)
        print(f"== {name}: {time.time() - t0:.0f} s", flush=True)
    wall = time.time() - started
    info = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"), "wall_s": wall, "machine": machine(), "git": git_state(),
        "git_start": git_start, "only": args.only, "others_cores": max(0.0, (busy_cpu_s() - busy0) - (children_cpu_s() - own0)) / wall,
        "load": (load0, os.getloadavg()[0]),
    }
    args.out.with_suffix(".json").write_text(json.dumps({"info": info, "results": results}, indent=1, allow_nan=True))
    text, md = render(results, info)
    print("\n" + text)
    args.out.write_text(md)
    print(f"\nwritten to {args.out} (and the numbers to {args.out.with_suffix('.json').name})")
    return 0 if all(r is not None for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
