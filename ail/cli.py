"""The ``ail`` command (docs/DESIGN.md §4).

``ail sim EXPERIMENT`` runs an experiment in this process; ``ail demo`` is the README's
main job; ``ail list`` shows what the registry holds. Every failure a user can cause
(a bad file, an unknown name, a bad flag) ends with one precise line and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ail.config import (
    MAX_GAMES,
    ConfigError,
    ExperimentConfig,
    load_experiment,
    parse_seeds,
)
from ail.entry import EXIT_INTERRUPTED, EXIT_USAGE
from ail.lifetime import Terminated, WorkerLostError, raising_on_signals
from ail.results import Mode, check_own, mark_own, out_folder
from mdp.domain import MapError
from mdp.registry import REGISTRY, UnknownNameError
from protocol.acl import COMBINED
from protocol.errors import InvalidValueError
from protocol.zconfig import endpoint_arg
from world_server.wire import Deadlines

EXIT_FAILED = 1
DEADLINES = Deadlines()


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {n}")
    return n


MAX_SECONDS = 1e6  # a timeout of 11.6 days: a larger one overflowed Zenoh's clock


def _seconds(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and 0 < x <= MAX_SECONDS):
        raise argparse.ArgumentTypeError(
            f"expected a number of seconds in (0, {MAX_SECONDS:g}], got {text!r}"
        )
    return x


def _add_loss_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--on-agent-lost",
        choices=("continue", "stop"),
        default="continue",
        help="an agent process lost during the run: play on without it (a process that "
        "joins its seat again plays from the next game) and end degraded (exit 3), or stop "
        "before the next game (exit 4); default continue",
    )


def _add_packing_flag(p: argparse.ArgumentParser) -> None:
    from ail.launcher import AUTO_PER_PROCESS, PACK_ABOVE

    p.add_argument(
        "--agents-per-process",
        type=positive_int,
        default=None,
        metavar="K",
        help="host up to K agents of the same process kind in one process (ail mentor|observer "
        "--name A --name B ...), each with its own seat, secret and login (a secure run logs "
        f"in the host, allowed just its agents' keys); default 1 up to {PACK_ABOVE} agents, "
        f"{AUTO_PER_PROCESS} above; results are the same",
    )


def games_arg(text: str) -> int:
    n = positive_int(text)
    if n > MAX_GAMES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_GAMES} games, got {n}")
    return n


def seeds_arg(text: str) -> tuple[int, ...]:
    try:
        return parse_seeds(text)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(err.message) from None


def _add_run_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "experiment",
        help="a shipped experiment (see `ail list`) or a TOML file path; NAME@ABLATION runs "
        "one of its named ablations",
    )
    p.add_argument(
        "--seeds",
        type=seeds_arg,
        default=None,
        help="N (seeds 1..N), a,b,c or a-b; default: the experiment's seeds",
    )
    p.add_argument(
        "--games",
        type=games_arg,
        default=None,
        help="games per condition and seed; default: the experiment's",
    )
    p.add_argument(
        "--out",
        type=out_folder,
        default=None,
        help="results folder (default: results/<experiment>)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run in --out: keep its finished (condition, seed) runs, "
        "play the others (the folder ends as an uninterrupted run's)",
    )
    g.add_argument("--force", action="store_true", help="replace the results already in --out")


def _mode(args: argparse.Namespace) -> Mode:
    return "resume" if args.resume else "force" if args.force else "new"


def _add_node_flags(p: argparse.ArgumentParser) -> None:
    from protocol.zconfig import add_zenoh_args

    p.add_argument("--run", required=True,
                   help="the run's key name (ail/RUN/..., not a run_id)")  # fmt: skip
    add_zenoh_args(p)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ail", description="Active imitation learning (Shon, Verma & Rao 2007) over Zenoh."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("sim", help="run an experiment in this process")
    _add_run_flags(p)
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=os.cpu_count() or 1,
        help="play the (condition, seed) runs in this many worker processes, with results "
        "byte-identical to --jobs 1 (default: the machine's cores, %(default)s)",
    )
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="play the runs on a Dask cluster instead (tcp://scheduler:8786, or local:N for "
        "N local workers; extra 'cluster'), with the same results",
    )
    p.add_argument(
        "--wire",
        action="store_true",
        help="pass every message through the codec as bytes to each agent's own protocol "
        "endpoint, as over the network (slower; the same results)",
    )
    p = sub.add_parser("run", help="an experiment with every agent its own process over Zenoh")
    _add_run_flags(p)
    p.add_argument(
        "--listen",
        type=endpoint_arg(listen=True),
        default=None,
        metavar="ENDPOINT",
        help="where the world listens (default: a free loopback TCP port)",
    )
    p.add_argument(
        "--secure",
        action="store_true",
        help="the world is the run's router: every process logs in with its own password "
        "and the world's access control drops messages sent in another's name",
    )
    p.add_argument(
        "--tls",
        action="store_true",
        help="with --secure: TLS links with the run's own CA and a certificate per process "
        "(needs the 'tls' extra)",
    )
    _add_loss_flag(p)
    _add_packing_flag(p)
    p = sub.add_parser(
        "acl", help="write one run's passwords and Zenoh configs (router with access control)"
    )
    p.add_argument("experiment", help="a shipped experiment's name or a TOML file")
    p.add_argument("--run", required=True,
                   help="the run's key name every process will use (ail/RUN/...)")  # fmt: skip
    p.add_argument(
        "--listen", required=True, metavar="ENDPOINT", help="where the world (router) listens"
    )
    p.add_argument("--out", type=out_folder, required=True, help="folder for the files (created)")
    p.add_argument("--force", action="store_true", help="replace a deployment already there "
                   "(new passwords: processes started with the old files can no longer log "
                   "in)")  # fmt: skip
    p.add_argument(
        "--tls",
        action="store_true",
        help="for cross-host runs: a tls/HOST:PORT endpoint, a fresh CA for the run, a server "
        "certificate for HOST and a client certificate per process (needs the 'tls' extra)",
    )
    p.add_argument(
        "--router",
        action="store_true",
        help="a router process of its own (ail router -c router.json5, or eclipse/zenoh) holds "
        "the passwords and the access policy; the world is a client like the agents",
    )
    p.add_argument(
        "--mounted-at",
        default=None,
        metavar="PATH",
        help="the folder as the processes will see it (e.g. a container's mount point): the "
        "configs name their files there",
    )
    _add_packing_flag(p)
    p = sub.add_parser("router", help="a Zenoh router (JSON5 config, e.g. from ail acl --router)")
    from protocol.zconfig import add_zenoh_args

    add_zenoh_args(p)
    p = sub.add_parser("world", help="the world process of a distributed run")
    _add_run_flags(p)
    _add_node_flags(p)
    _add_loss_flag(p)
    p.add_argument(
        "--join-timeout",
        type=_seconds,
        default=DEADLINES.join,
        help=f"seconds to wait for every agent to join (default {DEADLINES.join:g})",
    )
    p.add_argument(
        "--step-timeout",
        type=_seconds,
        default=DEADLINES.step,
        help=f"per-step deadline in seconds; a late action is a no-op (default {DEADLINES.step:g})",
    )
    p.add_argument(
        "--phase-timeout",
        type=_seconds,
        default=DEADLINES.phase,
        help="deadline of each control exchange (a Welcome, a game's start, a negotiation "
        f"round, its end) in seconds (default {DEADLINES.phase:g})",
    )
    p.add_argument(
        "--game-timeout",
        type=_seconds,
        default=DEADLINES.game,
        help="all the control exchanges of one game together, in seconds: once spent, the "
        f"game's negotiation ends (default {DEADLINES.game:g})",
    )
    for kind in ("observer", "mentor"):
        p = sub.add_parser(kind, help=f"one {kind} agent process of a distributed run (or "
                           "a host of several)")  # fmt: skip
        p.add_argument(
            "--name",
            required=True,
            action="append",
            metavar="NAME",
            help="the agent's name in the experiment; repeat it and one process hosts every "
            "agent named, each with its own seat, secret and brain (docs/PROTOCOL.md §6)",
        )
        p.add_argument(
            "--count",
            type=positive_int,
            default=None,
            metavar="K",
            help="with one --name P: host the K agents P1 .. PK (experiments number their "
            "agents from 1: --name m --count 16 is m1 .. m16)",
        )
        _add_node_flags(p)
        p.add_argument(
            "--join-timeout",
            type=_seconds,
            default=DEADLINES.join,
            help=f"seconds to keep trying to join the world (default {DEADLINES.join:g})",
        )
        p.add_argument(
            "--plugin",
            action="append",
            default=[],
            metavar="NAME",
            help="a plugin (module:Name, or file.py:Name, relative to this folder) the world's "
            "Welcome may name as a brain or strategy; repeatable. No other is loaded: a message "
            "never makes an agent import a module or run a file (ail run passes its "
            "experiment's; docs/PROTOCOL.md §4.3)",
        )
        p.add_argument(
            "--stats",
            type=Path,
            default=None,
            metavar="FILE",
            help="at exit, write the agent's counters here as JSON (requests refused, state "
            "publications dropped or ignored, steps answered; docs/PROTOCOL.md §10); for "
            "several agents, an object of them keyed by name",
        )
    p = sub.add_parser("demo", help="a short fig2b run, then a summary table")
    p.add_argument("--out", type=out_folder, default=Path("results/demo"), help="results folder")
    p.add_argument("--games", type=positive_int, default=60, help="games per condition")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="replace results there that an "
                   "earlier ail demo did not write (its own it replaces anyway)")  # fmt: skip
    from ail.claims import add_claims_parser
    from ail.plot import add_plot_parser
    from ail.watch import add_watch_parser

    add_plot_parser(sub)
    add_claims_parser(sub)
    add_watch_parser(sub)
    from ail.tournament import add_parser as add_tournament_parser

    add_tournament_parser(sub)
    p = sub.add_parser("list", help="list registered domains, experiments and strategies")
    p.add_argument("kind", nargs="?", default=None, choices=LIST_KINDS,
                   help=f"{' | '.join(LIST_KINDS)} (default: all)")  # fmt: skip
    for action in sub._choices_actions:  # every subcommand's --help opens with its summary
        command = sub.choices[action.dest]
        if command.description is None:
            command.description = action.help
        command.set_defaults(parser=command)  # its own usage for a flag it does not take
    return parser


LIST_KINDS = ("domain", "experiment", "honesty", "trust", "brain")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("active-imitation")
    except PackageNotFoundError:  # a source tree that was never installed
        return "(not installed)"


def _load(args: argparse.Namespace) -> ExperimentConfig:
    """The experiment of the command line, validated against its map before any game."""
    from ail.config import resolve

    cfg = load_experiment(args.experiment).with_overrides(seeds=args.seeds, games=args.games)
    resolve(cfg)
    if late := cfg.unreached_records():  # a shortened run: said now, not found missing later
        print(f"ail: warning: --games {cfg.games} ends before recorded game(s) {late}: "
              "states.csv will not have them", file=sys.stderr)  # fmt: skip
    return cfg


def summary_table(summary: dict[str, Any]) -> str:
    """Final cumulative net reward (mean ± s.d. over seeds) per condition and agent."""
    one_seed = len(summary.get("seeds", ())) == 1  # no spread to show: not "± 0.00"
    net = "cum. net reward" if one_seed else "cum. net reward (mean ± s.d. over seeds)"
    rows = [("condition", "agent", "kind", net, "offers", "accepted", "honored", "cheated",
             "expired")]  # fmt: skip
    for cond, block in summary.get("conditions", {}).items():
        for agent, s in block.items():
            if agent == COMBINED:
                continue
            rows.append(
                (
                    cond,
                    agent,
                    s["kind"],
                    f"{s['cum_net_mean']:9.2f} (1 seed)"
                    if one_seed
                    else f"{s['cum_net_mean']:9.2f} ± {s['cum_net_sd']:.2f}",
                    str(s["offers"]),
                    str(s["accepted"]),
                    str(s["honored"]),
                    str(s.get("cheated", "-")),
                    # accepted, never owed: the mentor did not pass the cell (Settled expired)
                    str(s["accepted"] - s["honored"] - s["cheated"]) if "cheated" in s else "-",
                )
            )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    worlds = summary.get("world", {}).values()
    offers, answers = (sum(int(w.get(k, 0)) for w in worlds) for k in ("bad_offers", "bad_replies"))
    if offers or answers:  # an agent broke a rule of the protocol: the run says so
        lines.append(
            f"\nthe world answered {offers} offers invalid and replaced {answers} mentor "
            "answers by timeout (why: the BadMessage events in events.jsonl)"
        )
    if insolvent := sum(int(w.get("insolvent", 0)) for w in worlds):
        lines.append(
            f"\n{insolvent} contracts count as cheated because the payer's balance could not "
            "cover the payment it sent (the TransferReceipt events: insufficient_balance)"
        )
    status = summary.get("status", "complete")
    if status != "complete":
        from ail.results import describe_departures

        lost = describe_departures(summary.get("departures", []))
        lines.append(f"\nrun {status.upper()}" + (f": {lost}" if lost else ""))
    return "\n".join(lines)


def cmd_sim(args: argparse.Namespace) -> int:
    from ail.session import in_process_hub, loopback_hub, run_experiment

    cfg = _load(args)
    out = args.out or Path("results") / cfg.label
    hub = loopback_hub if args.wire else in_process_hub
    transport = "in-process (wire)" if args.wire else "in-process"
    executor = None
    if args.cluster:
        from ail.cluster import dask_executor

        executor = dask_executor(args.cluster)
    with raising_on_signals(signal.SIGTERM, signal.SIGHUP):  # the folder says interrupted
        info = run_experiment(
            cfg, out, hub_factory=hub, transport=transport, show_progress=not args.quiet,
            mode=_mode(args), jobs=args.jobs, executor=executor,
        )  # fmt: skip
    print(summary_table(info.summary))
    print(f"\n{cfg.label}: {info.seconds:.1f} s; results in {out}")
    return 0


def _out_of(args: argparse.Namespace, cfg: ExperimentConfig) -> Path:
    return Path(args.out) if args.out else Path("results") / cfg.label


def _distributed(
    command: str, experiment: str, cfg: ExperimentConfig, out: Path, *,
    listen: str | None, quiet: bool, secure: bool = False, tls: bool = False,
    mode: Mode = "new", on_agent_lost: str = "continue", agents_per_process: int | None = None,
) -> tuple[int, dict[str, Any] | None]:  # fmt: skip
    """Run ``cfg`` with every agent its own process: the exit code (the world's: 0, or
    3 degraded, 4 stopped; 1 if a process failed) and the summary, if one was written."""
    import json

    from ail.config import dump_experiment
    from ail.launcher import LaunchError, launch
    from ail.results import check_out, describe_departures
    from world_server.main import EXIT_DEGRADED, EXIT_STOPPED

    check_out(out, dump_experiment(cfg), mode)  # before any process starts
    try:
        code = launch(experiment, cfg, out, listen=listen, seeds=cfg.seeds, games=cfg.games,
                      quiet=quiet, secure=secure, tls=tls, mode=mode,
                      on_agent_lost=on_agent_lost,
                      agents_per_process=agents_per_process)  # fmt: skip
    except LaunchError as err:
        print(f"ail {command}: error: {err}", file=sys.stderr)
        return 1, None
    if code not in (0, EXIT_DEGRADED, EXIT_STOPPED):
        print(f"ail {command}: the world exited with code {code}", file=sys.stderr)
        # 1 whatever the world's code (named above): 130 or 143 are this process's own
        # exits when a signal ends it, so a world stopped by one must not pass them on
        return EXIT_FAILED, None
    summary: dict[str, Any] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    print(summary_table(summary))
    if code != 0:
        lost = describe_departures(summary.get("departures", []))
        print(f"ail {command}: run {summary['status']}: {lost}", file=sys.stderr)
    return code, summary


def cmd_run(args: argparse.Namespace) -> int:
    if args.tls and (err := _tls_problem(args)):
        print(f"ail run: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    cfg = _load(args)
    out = _out_of(args, cfg)
    t0 = time.perf_counter()
    experiment = _experiment_arg(args.experiment)
    code, summary = _distributed(
        "run", experiment, cfg, out, listen=args.listen, quiet=args.quiet, secure=args.secure,
        tls=args.tls, mode=_mode(args), on_agent_lost=args.on_agent_lost,
        agents_per_process=args.agents_per_process,
    )  # fmt: skip
    if summary is not None:
        took = time.perf_counter() - t0
        print(f"\n{cfg.label}: {took:.1f} s over Zenoh; results in {out} ({summary['status']})")
    return code


def _tls_problem(args: argparse.Namespace) -> str:
    """Why ``ail run --tls`` cannot start, said before any process starts ("" if it can)."""
    from protocol.acl import TLSUnavailableError, check_tls_available, tls_endpoint
    from protocol.errors import InvalidValueError

    if not args.secure:
        return "--tls needs --secure (the certificates go with the run's logins)"
    try:
        check_tls_available()
        if args.listen is not None:
            tls_endpoint(args.listen)
    except (InvalidValueError, TLSUnavailableError) as err:
        return str(err)
    return ""


def _experiment_arg(text: str) -> str:
    """A path stays a path for the child processes (made absolute); a name stays a name."""
    p = Path(text)
    return str(p.resolve()) if p.suffix == ".toml" or p.exists() else text


def cmd_world(args: argparse.Namespace) -> int:
    from world_server.main import world_main

    cfg = _load(args)
    return world_main(args, cfg, _out_of(args, cfg), _mode(args))


def cmd_router(args: argparse.Namespace) -> int:
    from router.main import router_main

    return router_main(args)


def _agent(args: argparse.Namespace, kind: str) -> int:
    """``ail observer`` / ``ail mentor``: its agents' names checked before any session."""
    from agent.host import hosted_names
    from agent.main import agent_main
    from protocol.errors import InvalidValueError
    from protocol.messages import Kind

    try:
        hosted_names(args.name, args.count)
    except InvalidValueError as err:
        print(f"ail {kind}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    return agent_main(args, Kind(kind))


def cmd_observer(args: argparse.Namespace) -> int:
    return _agent(args, "observer")


def cmd_mentor(args: argparse.Namespace) -> int:
    return _agent(args, "mentor")


def cmd_demo(args: argparse.Namespace) -> int:
    """The README's main job: a short fig2b, every agent its own process over Zenoh."""
    cfg = load_experiment("fig2b").with_overrides(seeds=(1,), games=args.games)
    print(f"ail demo: fig2b on {cfg.domain}, {args.games} games per condition, seed 1;")
    print("  one world and two agent processes over Zenoh (loopback, peer to peer)")
    t0 = time.perf_counter()
    check_own(args.out, "ail-demo", force=args.force)
    if (args.out / "summary.json").exists():
        print(f"  (replacing the results in {args.out})")
    code, summary = _distributed(
        "demo", "fig2b", cfg, args.out, listen=None, quiet=args.quiet, mode="force"
    )
    if code != 0 or summary is None:
        return code or 1
    mark_own(args.out, "ail-demo")
    blocks = summary["conditions"]
    gain = (
        blocks["side_payments"]["observer"]["cum_net_mean"]
        - blocks["control"]["observer"]["cum_net_mean"]
    )
    print(
        f"\ncumulative net reward, paid observer minus control: {gain:+.2f} (payments subtracted)"
    )
    full = load_experiment("fig2b").games
    if args.games < full:  # a first result that looks like a failed reproduction, unless said
        print(f"  (after {args.games} games: the observer pays for its demonstrations early and "
              f"earns them back later; the paper's claim is about {full} games over 10 seeds, "
              "README \"Results\", and `ail sim fig2b` plays it)")  # fmt: skip
    from ail.plot import PlotDependencyError, plot_results

    try:
        for path in plot_results(args.out):
            print(f"figure: {path}")
    except PlotDependencyError as err:
        print(f"(no figures: {err})")
    print(f"{time.perf_counter() - t0:.1f} s; results in {args.out}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from ail.plot import cmd_plot as plot

    return plot(args)


def cmd_claims(args: argparse.Namespace) -> int:
    from ail.claims import cmd_claims as claims

    return claims(args)


def cmd_watch(args: argparse.Namespace) -> int:
    from ail.watch import cmd_watch as watch

    return watch(args)


def cmd_tournament(args: argparse.Namespace) -> int:
    from ail.tournament import cmd_tournament as tournament

    return tournament(args)


def cmd_acl(args: argparse.Namespace) -> int:
    from ail.launcher import processes
    from protocol.acl import TLSUnavailableError, write_deployment
    from protocol.errors import InvalidValueError

    cfg = load_experiment(args.experiment)
    if (args.out / "users.txt").exists() and not args.force:  # a live deployment's passwords
        raise ConfigError("--out", f"{args.out} holds a deployment (users.txt): its "
                          "passwords would be replaced; another folder, or --force")  # fmt: skip
    try:
        seats = cfg.seats
        plan = processes(cfg, args.agents_per_process)
        hosts = {label: p.agents for label, p in plan.items() if p.agents != (label,)}
        files = write_deployment(args.run, seats, args.listen, args.out, tls=args.tls,
                                 router=args.router, mounted_at=args.mounted_at,
                                 hosts=hosts)  # fmt: skip
    except (InvalidValueError, TLSUnavailableError) as err:
        print(f"ail acl: error: {err}", file=sys.stderr)
        return 2
    holder = "the router's" if args.router else "the world's"
    print(f"wrote {args.out / 'users.txt'} ({holder} user dictionary) and one config each:")
    for name, path in files.items():
        host = plan.get(name)
        served = " ".join(f"--name {a}" for a in host.agents) if host else ""
        also = f"   (ail {host.command} {served})" if host and len(host.agents) > 1 else ""
        print(f"  {name:<12} --config {path}{also}")
    if args.tls:
        ca = args.out / "ca.crt"
        print(f"and the run's CA certificate {ca} (its key was not kept), NAME.crt and NAME.key")
        print("each: a host needs ca.crt and the files of the processes it runs")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    """What the registry holds, one table per kind (experiments with domain, agents and
    conditions; domains with size and roles)."""
    from rich.console import Console
    from rich.table import Table

    console = Console(width=max(160, Console().width))
    for kind in [args.kind] if args.kind else LIST_KINDS:
        table = Table(title=kind, title_justify="left", show_lines=False)
        if kind == "experiment":
            for col in ("name", "domain", "agents", "conditions", "ablations", "description"):
                table.add_column(col, overflow="fold")
            for e in REGISTRY.entries(kind):
                cfg = load_experiment(e.name)
                agents = ", ".join(f"{a.name} ({a.kind})" for a in cfg.agents)
                conds = ", ".join(c.name for c in cfg.conditions)
                abls = ", ".join(f"@{a.name}" for a in cfg.ablations)
                table.add_row(e.name, Path(cfg.domain).stem, agents, conds, abls, e.description)
        elif kind == "domain":
            from mdp.domain import load_domain

            for col in ("name", "size", "roles", "description"):
                table.add_column(col, overflow="fold")
            for e in REGISTRY.entries(kind):
                d = load_domain(e.name)
                size = "x".join(str(n) for n in d.shape)
                table.add_row(e.name, size, ", ".join(d.roles), e.description)
        else:
            entries = list(REGISTRY.entries(kind))
            params = [e.parameters() for e in entries]
            table.add_column("name")
            if any(params):  # a strategy's *_params keys, their types and defaults
                table.add_column("parameters", overflow="fold")
            table.add_column("description", overflow="fold")
            for e, p in zip(entries, params, strict=True):
                table.add_row(e.name, *([p] if any(params) else []), e.description)
        console.print(table)
        if kind in ("honesty", "trust"):  # not rows: ~240 more, from an optional package
            also = (f"also axelrod:<Strategy> as {kind}: any of the axelrod package's "
                    "strategies that does not read its opponent's code (pip install "
                    "'active-imitation[axelrod]'; e.g. axelrod:TitForTat), and module:Class "
                    "or file.py:Class of your own (README)")  # fmt: skip
            console.print(also, markup=False)
    return 0


COMMANDS = {
    "sim": cmd_sim, "run": cmd_run, "world": cmd_world, "observer": cmd_observer,
    "mentor": cmd_mentor, "demo": cmd_demo, "list": cmd_list, "plot": cmd_plot,
    "claims": cmd_claims, "watch": cmd_watch, "acl": cmd_acl, "tournament": cmd_tournament,
    "router": cmd_router,
}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    try:  # the parser imports what each command's flags need: a Ctrl-C may come here too
        args, extra = build_parser().parse_known_args(argv)
        if extra:  # said by the subcommand ("ail run: error: ..."), with its usage
            args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except KeyboardInterrupt:
        print("ail: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    try:
        return COMMANDS[args.command](args)
    except (ConfigError, MapError, UnknownNameError, InvalidValueError) as err:
        print(f"ail {args.command}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"ail {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Terminated as sig:  # ail sim's SIGTERM / SIGHUP, ail run's: the folder says interrupted
        print(f"ail {args.command}: stopped by {sig}: every process it started is stopped",
              file=sys.stderr)  # fmt: skip
        return sig.exit_code
    except WorkerLostError as err:
        print(f"ail {args.command}: {err}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as err:  # a results folder on a read-only or full disk, say: one line
        out = getattr(args, "out", None)
        where = f": {err.filename}" if err.filename else f" (writing to {out})" if out else ""
        print(f"ail {args.command}: error: {err.strerror or err}{where}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
