"""The ``maglev-twin`` command line. The long-running commands (serve, dashboard, log, router,
ls) also read each flag from an environment variable, ``MAGLEV_TWIN_<FLAG>`` (``server.envflags``)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from server.envflags import FlagParser, apply_environment, mirror_flags
from server.settings import ServiceSettings
from server.tools.batch import add_simulate_parser, add_sweep_parser, parse_assignments
from server.tools.logger import RecorderSettings, add_log_parser, run_log
from twin.errors import TwinError
from twin.rigs import DEFAULT_RIG, RIGS

SERVE = ServiceSettings()
"""``serve``'s defaults: its flags read them from the one settings object."""


def cmd_analyze(args: argparse.Namespace) -> int:
    from twin.analysis import analyze
    from twin.rigs import make_rig
    from twin.simulator import Simulator

    sim = Simulator(make_rig(args.rig), settings=parse_assignments(args.set or []))
    report = analyze(sim.rig, sim.settings)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{report['rig']} mode {report['mode']}, controller {report['controller_rate_hz']:g} Hz")
    mode = sim.info.mode(report["mode"])
    units = {g.name: g.unit for g in mode.gains}
    setpoint_units = {s.name: s.unit for s in mode.setpoints}
    print("setpoint:         " + ", ".join(f"{k} = {v:.6g} {setpoint_units[k]}" for k, v in report["setpoint"].items()))
    print("operating point:  " + ", ".join(f"{k} = {v:.6g}" for k, v in report["operating_point"].items()))
    print("gains:            " + ", ".join(f"{k} = {v:g} {units[k]}" for k, v in report["gains"].items()))
    for key in ("open_loop_poles", "closed_loop_poles", "sampled_closed_loop_poles"):
        poles = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in report[key])
        print(f"{key.replace('_', ' ') + ' (rad/s):':30s} {poles}")
    print(f"analytic vs finite-difference Jacobian: relative error {report['jacobian_relative_error']:.2e}")
    if "damping_matrix" in report:
        print("damping matrix at the operating point (N s/m, N s, N m s/rad by block):")
        for row in report["damping_matrix"]:
            print("  " + " ".join(f"{v:11.4g}" for v in row))
    for key, rows in report.items():  # Table 4 style: natural frequency and damping per pole pair
        if key.endswith("_frequency_damping"):
            print(f"{key.replace('_', ' ')} (rad/s, damping): " + ", ".join(f"{f:.2f}/{z:.3f}" for f, z in rows))
    if "eq3" in report:
        eq3 = report["eq3"]
        print(f"eq. (3) equilibria:  stable {eq3['stable_z1_m']:.6g} m, unstable {eq3['unstable_z1_m']:.6g} m")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from server.tools.reproduce import reproduce, summary_table

    items = reproduce(Path(args.out), args.rig, args.quick, args.jobs)
    print(summary_table(items))
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    from server.service import serve

    return serve(
        ServiceSettings(
            rig=args.rig, host=args.host, api_port=args.api_port, viser_port=args.viser_port,
            twin_id=args.twin_id, zenoh_listen=args.zenoh_listen or [], zenoh_connect=args.zenoh_connect or [],
            zenoh_config_file=args.zenoh_config, zenoh_mode=args.zenoh_mode, zenoh=not args.no_zenoh, dashboard=not args.no_dashboard,
            speed=args.speed, seed=args.seed, token=args.token, dashboard_host=args.dashboard_host,
            dashboard_origins=args.dashboard_origin or [], api_url=args.api_url, dashboard_url=args.dashboard_url, light_scene=args.light_scene,
            external_timing=args.external_timing, external_deadline=args.external_deadline, external_timeout_s=args.external_timeout,
            history_s=args.history_s, history_mb=args.history_mb, params_file=args.params,
        )
    )


DASHBOARD_FIND_S = 3.0
"""How long ``dashboard`` without ``--api`` looks for a twin before it starts without one."""


def cmd_dashboard(args: argparse.Namespace) -> int:
    """``maglev-twin dashboard``: a dashboard for a twin elsewhere, with a picker of the twins
    seen on the zenoh network. With ``--api`` it shows that twin; without, the first twin found
    by id (or ``--twin``). Nothing found in ``DASHBOARD_FIND_S``: it says so and starts anyway,
    showing "no twin found" until one appears (a lab starts its twins and dashboards in any
    order). An endpoint that cannot be reached is an error (exit 2)."""
    import threading

    import zenoh

    from server.settings import TOKEN_ENV, resolve_token
    from server.wire.discovery import discover
    from server.wire.session import zenoh_message
    from server.wire.threads import exit_now, stop_on_signals
    from web.dashboard import Dashboard
    from web.link import RemoteLink

    # The dashboard's own token, by serve's rule: --token (or the environment) if given, else
    # none on loopback, else a fresh one; the twin's write endpoints get --token as before (a
    # twin picked from the network gets it when its announcement says it requires a token).
    token = resolve_token(args.token, [args.host])
    stop = threading.Event()
    with stop_on_signals(stop):  # from the start: a Ctrl-C during start-up still closes zenoh
        try:
            link = RemoteLink(args.api, args.connect, token=args.token or os.environ.get(TOKEN_ENV))
        except zenoh.ZError as error:
            print(f"maglev-twin: error: --connect: cannot reach {', '.join(args.connect)}: {zenoh_message(error)}", file=sys.stderr)
            return 2
        except OSError as error:  # --api does not answer
            print(f"maglev-twin: error: --api: {args.api} does not answer: {getattr(error, 'reason', error)}", file=sys.stderr)
            return 2
        except TwinError as error:  # --api answers, but not as a twin (HTTP 404: not a twin's API)
            print(f"maglev-twin: error: --api: {args.api}: {error.message}", file=sys.stderr)
            return 2
        try:
            if args.api is not None and args.twin is not None and args.twin != link.twin_id:
                print(f"maglev-twin: error: --twin: the twin at --api {args.api} is {link.twin_id!r}, not {args.twin!r}", file=sys.stderr)
                link.close()
                return 2
            deadline = time.monotonic() + DASHBOARD_FIND_S
            while not link.targeted and not stop.is_set():
                seen = [t for t in discover(link.session, 1.0) if t.get("answered") and t.get("api_url")]
                entry = next((t for t in seen if args.twin in (None, t["twin_id"])), None)
                if entry is not None:
                    try:
                        link.target(entry["api_url"], token_required=entry.get("token_required"))
                        break
                    except OSError:  # announced but its API does not answer (yet): the picker retries
                        pass
                if time.monotonic() >= deadline:
                    what = f"twin {args.twin!r} not found" if args.twin else "no twin found"
                    print(f"maglev-twin dashboard: {what} on {', '.join(args.connect)} within {DASHBOARD_FIND_S:g} s: "
                          "waiting, the Twin picker lists each twin as it appears", file=sys.stderr)
                    break
                stop.wait(0.3)
            dashboard = Dashboard(
                link, host=args.host, port=args.viser_port, allowed_origins=args.dashboard_origin or [], token=token,
                picker=True, want=args.twin, light_scene=args.light_scene,
            )
        except BaseException:
            link.close()
            raise
        try:
            shown = f"for twin {link.twin_id!r} at {link.api}" if link.targeted else "(no twin yet)"
            print(f"maglev-twin dashboard {shown}\n  dashboard   {dashboard.url}\n  Ctrl-C stops", file=sys.stderr)
            while not stop.wait(0.5):  # a plain wait() would not wake for the signal handler
                pass
        finally:
            dashboard.close()  # closes the link too
    exit_now(0)  # all closed: skip the native runtimes' slow teardown, as serve does


def cmd_router(args: argparse.Namespace) -> int:
    from server.tools.network import cmd_router

    return cmd_router(args)


def cmd_ls(args: argparse.Namespace) -> int:
    from server.tools.network import cmd_ls

    return cmd_ls(args)


def _add_view_flags(parser: Any) -> None:
    """The dashboard's own flags, the same for ``serve`` and ``dashboard``."""
    from server.wire.origins import normalize_origin

    def origin(text: str) -> str:
        try:
            return normalize_origin(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parser.add_argument("--dashboard-origin", action="append", type=origin, metavar="URL",
                        help="another browser origin allowed to open the dashboard's websocket, e.g. https://proxy.example (repeatable)")
    parser.add_argument("--light-scene", action="store_true", help="light the 3D scene plainly (no shadows, no environment map): 4-5x less CPU "
                        "per frame where the browser renders WebGL in software (no GPU: viser says \"Software WebGL rendering detected\")")


def _add_serve(sub: Any) -> None:
    serve = sub.add_parser("serve", help="the live twin: REST API, zenoh telemetry, dashboard")
    serve.add_argument("--rig", choices=sorted(RIGS), default=SERVE.rig)
    serve.add_argument("--host", default=SERVE.host, help="bind address (non-loopback requires a token for writes)")
    serve.add_argument("--api-port", type=int, default=SERVE.api_port)
    serve.add_argument("--viser-port", type=int, default=SERVE.viser_port)
    serve.add_argument("--twin-id", default=SERVE.twin_id, help="zenoh key segment: maglev/<twin-id>/...")
    serve.add_argument("--zenoh-listen", action="append", metavar="EP", help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    serve.add_argument("--zenoh-connect", action="append", metavar="EP", help="router/peer endpoint to join")
    serve.add_argument("--zenoh-mode", choices=("peer", "client"), help="zenoh session mode (default: client when it only connects, else peer)")
    serve.add_argument("--zenoh-config", metavar="FILE", help="full zenoh JSON5 config (auth, TLS)")
    serve.add_argument("--no-zenoh", action="store_true", help="do not publish over zenoh")
    serve.add_argument("--no-dashboard", action="store_true", help="do not start the viser dashboard")
    serve.add_argument("--dashboard-host", help="bind address of the dashboard (default: --host on loopback, else 127.0.0.1; off loopback it needs the token)")
    _add_view_flags(serve)
    serve.add_argument("--speed", type=float, default=SERVE.speed, help="speed factor 0.1..100")
    serve.add_argument("--seed", type=int, default=SERVE.seed)
    serve.add_argument("--token", help="bearer token for write endpoints")
    serve.add_argument("--api-url", metavar="URL", help="the API's URL announced on the network (default http://<host>:<api-port>/api; "
                                                        "set it behind NAT, a container or a proxy)")
    serve.add_argument("--dashboard-url", metavar="URL", help="the dashboard's URL announced on the network (likewise)")
    serve.add_argument("--external-timing", choices=("realtime", "lockstep"), default=SERVE.external_timing,
                       help="mode external: realtime (each tick at its time, a reply deadline; late: the output held) or lockstep (wait for every reply)")
    serve.add_argument("--external-deadline", type=float, default=SERVE.external_deadline, metavar="F",
                       help=f"realtime: a reply's deadline as a fraction of the tick period (default {SERVE.external_deadline:g})")
    serve.add_argument("--external-timeout", type=float, default=None, metavar="S",
                       help="no reply accepted for S s: controller lost, the rig's own controller takes over (default: the rig's, balls 0.02 s)")
    serve.add_argument("--history", type=float, default=SERVE.history_s, metavar="S", dest="history_s",
                       help=f"simulated seconds of the past kept for rewinds and branches (default {SERVE.history_s:g})")
    serve.add_argument("--params", metavar="FILE", help="start the rig as built: its calibrated params from this JSON "
                                                       "(maglev-twin fit's --out, or {\"m4_wb\": ...}); again at each switch back to the rig")
    serve.add_argument("--history-mb", type=float, default=SERVE.history_mb, metavar="MB",
                       help=f"most memory for that past, MB; the window shrinks first (default {SERVE.history_mb:g})")
    serve.set_defaults(func=cmd_serve)
    mirror_flags(serve)

def _add_dashboard(sub: Any) -> None:
    dashboard = sub.add_parser("dashboard", help="the browser dashboard for a twin running elsewhere")
    dashboard.add_argument("--connect", action="append", required=True, metavar="EP", help="a zenoh endpoint of the network: a router or a twin (repeatable)")
    dashboard.add_argument("--api", help="the REST API of the twin to show, e.g. http://127.0.0.1:8000 (default: the twins on the network are discovered, "
                                         "the first by id is shown; the Twin picker lists them all)")
    dashboard.add_argument("--twin", metavar="ID", help="the twin to show first, by id (default: the first by id)")
    dashboard.add_argument("--host", default="127.0.0.1")
    dashboard.add_argument("--viser-port", type=int, default=8081)
    dashboard.add_argument("--token", help="bearer token for the twin's write endpoints (or $MAGLEV_TWIN_TOKEN); the dashboard then needs it too")
    _add_view_flags(dashboard)
    dashboard.set_defaults(func=cmd_dashboard)
    mirror_flags(dashboard)

def cmd_replay(args: argparse.Namespace) -> int:
    from server.tools.replay import cmd_replay

    return cmd_replay(args)


def _add_replay(sub: Any) -> None:
    replay = sub.add_parser("replay", help="a recording (MCAP from log, CSV from log or simulate) in the dashboard, read-only")
    replay.add_argument("recording", metavar="FILE", help="run.mcap or run.csv")
    replay.add_argument("--twin", metavar="ID", help="the twin to show, for a recording of several")
    replay.add_argument("--resimulate", action="store_true", help="simulate the recorded run again (an MCAP of log from the twin's start, "
                                                                  "this model version): its samples compared, and branches from it")
    replay.add_argument("--host", default="127.0.0.1")
    replay.add_argument("--viser-port", type=int, default=8082)
    replay.add_argument("--light-scene", action="store_true", help="light the 3D scene plainly (software WebGL)")
    replay.set_defaults(func=cmd_replay)


def _add_analyze(sub: Any) -> None:
    analyze = sub.add_parser("analyze", help="linearization, open- and closed-loop poles")
    analyze.add_argument("--rig", choices=sorted(RIGS), default=DEFAULT_RIG)
    analyze.add_argument("--set", action="append", metavar="NAME=VALUE", help="setting, e.g. mode=indirect")
    analyze.add_argument("--json", action="store_true", help="machine-readable output")
    analyze.set_defaults(func=cmd_analyze)

def _jobs(text: str) -> int:
    """``--jobs``: a whole number >= 1."""
    from server.tools.reproduce.jobs import check_jobs

    try:
        return check_jobs(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None


def _add_reproduce(sub: Any) -> None:
    reproduce = sub.add_parser("reproduce", help="the papers' tables and figures rebuilt by the twin, beside the papers' (a Markdown report)")
    reproduce.add_argument("--rig", action="append", choices=sorted(RIGS), help="only this rig (repeatable; default all)")
    reproduce.add_argument("--out", default="reproduce", help="report directory (default ./reproduce)")
    reproduce.add_argument("--quick", action="store_true", help="short runs, for CI")
    reproduce.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                           help="worker processes (default: every core; the report does not depend on it)")
    reproduce.set_defaults(func=cmd_reproduce)

def cmd_fit(args: argparse.Namespace) -> int:
    from server.tools.fit import cmd_fit

    return cmd_fit(args)


def _add_fit(sub: Any) -> None:
    fit = sub.add_parser("fit", help="calibrate the twin from a recording of its rig: the params that make it match, with their standard errors")
    fit.add_argument("recording", metavar="FILE", help="run.mcap (maglev-twin log, from the twin's start), or a CSV of simulate or of an experiment")
    fit.add_argument("--rig", choices=sorted(RIGS), required=True, help="the rig the recording is of")
    fit.add_argument("--params", required=True, metavar="NAME,...",
                     help="the calibrated params to estimate, e.g. m4_wb,m5_wb (GET /api/rigs: those with calibrated true)")
    fit.add_argument("--out", required=True, help="the fit as JSON (serve --params FILE starts the twin as built)")
    fit.add_argument("--twin", metavar="ID", help="the twin, for a recording of several")
    fit.add_argument("--workers", type=_jobs, default=None, metavar="N", help="processes for the model's runs (default: every core)")
    fit.add_argument("--overwrite", action="store_true", help="replace --out if it exists (default: refuse)")
    fit.set_defaults(func=cmd_fit)


def _add_log(sub: Any) -> None:
    log = add_log_parser(sub)
    log.set_defaults(func=lambda args: run_log(RecorderSettings.from_args(args)))  # after apply_environment
    mirror_flags(log)


def _add_router(sub: Any) -> None:
    router = sub.add_parser("router", help="a zenoh router in this process, joining twins, loggers and dashboards across machines")
    router.add_argument("--listen", action="append", metavar="EP", help="endpoint to listen on (default tcp/0.0.0.0:7447; repeatable)")
    router.add_argument("--config", metavar="FILE", help="zenoh JSON5 router config: user/password, access control, TLS (docker/zenoh/)")
    router.set_defaults(func=cmd_router)
    mirror_flags(router)

def _add_ls(sub: Any) -> None:
    ls = sub.add_parser("ls", help="the twins on the zenoh network: rig, sim time, real-time factor, URLs")
    ls.add_argument("--connect", action="append", metavar="EP", help="a router or twin of the network (default tcp/127.0.0.1:7447; repeatable)")
    ls.add_argument("--zenoh-config", metavar="FILE", help="zenoh JSON5 client config (user/password, TLS)")
    ls.add_argument("--timeout", type=float, default=1.0, metavar="S", help="wait at most S seconds for answers (default 1)")
    ls.add_argument("--json", action="store_true", help="machine-readable output")
    ls.set_defaults(func=cmd_ls)
    mirror_flags(ls)


def build_parser() -> argparse.ArgumentParser:
    parser = FlagParser(prog="maglev-twin", description="Digital twin of magnetic-levitation lab rigs.")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_serve, _add_dashboard, _add_replay, add_simulate_parser, _add_analyze, add_sweep_parser, _add_reproduce, _add_fit,
                _add_log, _add_router, _add_ls):
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    apply_environment(args, sys.argv[1:] if argv is None else argv, os.environ)
    try:
        return int(args.func(args) or 0)
    except TwinError as error:
        print(f"maglev-twin: error: {error.field}: {error.message}", file=sys.stderr)
        return 2
    except (OSError, json.JSONDecodeError) as error:
        print(f"maglev-twin: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
