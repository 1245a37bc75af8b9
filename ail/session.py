"""Running an experiment: the same sequence for every transport.

For each condition and seed: seat the agents, welcome them with their public model,
derived seed and settings, play the games through the world's loop, write rows per
game. ``ail sim`` passes an in-process hub (brains called directly, or every message as
bytes through the codec with ``wire = True``); ``ail run`` a Zenoh hub whose agents are
other processes. Nothing else differs, which is why their results are identical byte
for byte.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import multiprocessing
import multiprocessing.forkserver
import multiprocessing.util
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from agent.brain import build_agent
from agent.endpoint import AgentEndpoint
from ail.config import (
    AgentConfig,
    ConditionConfig,
    ExperimentConfig,
    dump_experiment,
    resolve,
    to_table,
)
from ail.lifetime import (
    WorkerLostError,
    scratch,
    signals_deferred,
    signals_ignored,
    worker_of_parent,
)
from ail.progress import Progress
from ail.results import Mode, ResultsWriter
from mdp.domain import Domain
from protocol.messages import Event, RunStart, Welcome, WorldEvent
from world_server.game import EventSink, Seat, World
from world_server.join import derive_seed, public_model
from world_server.ledger import Entry, Ledger
from world_server.ports import AgentHub, InProcessHub, RunStoppedError
from world_server.wire import LoopbackHub

HubFactory = Callable[[ExperimentConfig, ConditionConfig, int, tuple[AgentConfig, ...]], AgentHub]


@dataclass(frozen=True, slots=True)
class RunInfo:
    """What an invocation produced."""

    out: Path
    summary: dict[str, Any]
    seconds: float


def run_id(cfg: ExperimentConfig, condition: str, seed: int) -> str:
    """A run's name carries its experiment, condition and seed (cleanrl's habit)."""
    return f"{cfg.name}__{condition}__seed{seed}"


def in_process_hub(
    cfg: ExperimentConfig, cond: ConditionConfig, seed: int, agents: tuple[AgentConfig, ...]
) -> AgentHub:
    """Brains called directly: the fastest way to run an experiment."""
    return InProcessHub({a.name: build_agent(a) for a in agents})


def loopback_hub(
    cfg: ExperimentConfig, cond: ConditionConfig, seed: int, agents: tuple[AgentConfig, ...]
) -> AgentHub:
    """Every message as bytes through the codec to each agent's own protocol endpoint."""
    return LoopbackHub({a.name: AgentEndpoint(a.name, a.kind, build_agent) for a in agents})


PARALLEL_HUBS: dict[HubFactory, str] = {in_process_hub: "direct", loopback_hub: "wire"}
PARTS = ".parts"  # under the results folder: one folder per run being absorbed
Task = tuple[ExperimentConfig, str, int, str]  # the experiment, condition, seed, hub
Part = dict[str, bytes]  # a finished run's results folder: file name -> contents


def play_part(task: Task) -> Part:
    """In a worker (a process of the pool, or of a cluster): one (condition, seed) run
    in a folder of its own, returned as bytes (a cluster's worker shares no disk)."""
    cfg, cond_name, seed, hub = task
    [cond] = [c for c in cfg.conditions if c.name == cond_name]
    one = msgspec.structs.replace(cfg, conditions=(cond,), seeds=(seed,))
    factory = next(f for f, name in PARALLEL_HUBS.items() if name == hub)
    with tempfile.TemporaryDirectory(prefix="ail-part-", dir=scratch()) as tmp:
        folder = Path(tmp) / "run"
        run_experiment(one, folder, hub_factory=factory, show_progress=False, mode="force",
                       durable=False)  # fmt: skip
        return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


OrderedMap = Callable[[Callable[[Task], Part], list[Task]], Iterator[Part]]
"""Runs tasks somewhere, yielding their results in the tasks' order (``--jobs``: a local
pool; ``--cluster``: ``ail.cluster``)."""


def _play_parallel(
    cfg: ExperimentConfig,
    todo: list[tuple[ConditionConfig, int]],
    hub_factory: HubFactory,
    writer: ResultsWriter,
    progress: Progress,
    ordered_map: OrderedMap,
) -> None:
    """Every run of ``todo`` played by ``ordered_map``'s workers, each absorbed into
    ``writer`` in ``todo``'s order (``run_experiment`` removed any earlier part)."""
    parts = writer.out / PARTS
    hub = PARALLEL_HUBS[hub_factory]
    tasks: list[Task] = [(cfg, c.name, s, hub) for c, s in todo]
    try:
        for (cond, seed), part in zip(todo, ordered_map(play_part, tasks), strict=True):
            folder = parts / f"{cond.name}__seed{seed}"
            folder.mkdir(parents=True)
            for name, data in part.items():
                (folder / name).write_bytes(data)
            writer.absorb(folder)
            shutil.rmtree(folder)
            progress.advance(cfg.games, status=f"{cond.name} seed {seed}")
            writer.write_summary()
    finally:
        shutil.rmtree(parts, ignore_errors=True)


def local_pool(jobs: int) -> OrderedMap:
    """``jobs`` worker processes on this machine (:func:`pool_context`), which die with
    their parent. A worker that dies (killed, out of memory)
    breaks the pool: the run ends with an error at once (``BrokenProcessPool``) rather
    than waiting for a result that will never come."""

    def ordered_map(fn: Callable[[Task], Part], tasks: list[Task]) -> Iterator[Part]:
        root = tempfile.mkdtemp(prefix="ail-pool-")  # the workers' folders, even a killed one's
        ctx = pool_context()
        server = ctx.get_start_method() == "forkserver"
        if server:  # started ignoring SIGINT: a Ctrl-C in its import is no traceback
            with signals_ignored(signal.SIGINT):
                multiprocessing.forkserver.ensure_running()
        pool = concurrent.futures.ProcessPoolExecutor(
            min(jobs, len(tasks)), mp_context=ctx, initializer=worker_of_parent,
            initargs=(root, os.getpid(), multiprocessing.util.get_temp_dir() if server else None),
        )  # fmt: skip
        finished = False
        lost = WorkerLostError(
            "a worker process of --jobs died (killed, or out of memory): the run stopped; "
            "--resume finishes it"
        )
        try:
            try:  # the fork server lost while it starts the workers: EOF on its socket
                futures = [pool.submit(fn, t) for t in tasks]
            except (concurrent.futures.process.BrokenProcessPool, EOFError, ConnectionError):
                raise lost from None
            for f in futures:
                try:  # a task's own error is raised as it is
                    yield f.result()
                except concurrent.futures.process.BrokenProcessPool:
                    raise lost from None
            finished = True
        finally:
            if not finished:  # abandon the work: its workers are stopped, not waited for
                workers = list(getattr(pool, "_processes", {}).values())
                pool.shutdown(wait=False, cancel_futures=True)
                for w in workers:
                    w.terminate()  # SIGTERM: each removes its scratch folder (worker_of_parent)
                for w in workers:
                    w.join(STOP_WORKER_S)
                    if w.is_alive():  # stopped (SIGSTOP), or stuck: a stopped one ignores
                        w.kill()  # SIGTERM until continued, and its join never returned
                        w.join(STOP_WORKER_S)
            pool.shutdown(wait=True)
            shutil.rmtree(root, ignore_errors=True)

    return ordered_map


def pool_context(tempdir: str | None = None) -> multiprocessing.context.BaseContext:
    """Workers forked from a fork server that imported this module once: a pool's
    start costs no import (a spawned worker imports numpy, scipy and the project again,
    ~1.3 s of CPU each), and no worker inherits a thread of its parent, which a plain
    fork would (Python 3.14's default for the same reason). The server is started on the
    first pool and lives as long as this process; it ends at its end, and its workers
    with it (:func:`ail.lifetime.worker_of_parent`). Its socket is a file in
    multiprocessing's folder (``tempdir``: this process's, ``pymp-*`` under ``TMPDIR``, its
    length known before it is made): where that path is too long for a Unix socket, the
    workers are spawned instead."""
    tempdir = os.path.join(tempfile.gettempdir(), "pymp-12345678") if tempdir is None else tempdir
    if len(os.fsencode(tempdir)) + len(SOCKET_NAME) > UNIX_PATH_MAX:
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([__name__])
    return ctx


UNIX_PATH_MAX = 103  # a socket's path, in bytes, without its NUL (macOS's sun_path: 104)
SOCKET_NAME = b"/listener-12345678"  # multiprocessing's name for the fork server's socket


STOP_WORKER_S = 10.0  # a worker abandoned with SIGTERM has this long to end


def max_steps_of(cfg: ExperimentConfig, domain: Domain) -> int:
    """The experiment's step limit, else the map's own ``max_steps:``."""
    return domain.max_steps if cfg.max_steps is None else cfg.max_steps


def welcomes(
    cfg: ExperimentConfig, domain: Domain, agents: tuple[AgentConfig, ...], rid: str, seed: int
) -> dict[str, Welcome]:
    """Each agent's Welcome: its public model, its derived seed and its settings."""
    return {
        a.name: Welcome(
            rid,
            a.name,
            derive_seed(seed, a.name),
            public_model(
                domain,
                a.domain_role,
                gamma=cfg.gamma,
                max_steps=max_steps_of(cfg, domain),
                start_role=a.start_role,
            ),
            cfg.games,
            {b.name: b.kind for b in agents if b.name != a.name},
            to_table(a),
        )
        for a in agents
    }


def run_start(cfg: ExperimentConfig, domain: Domain, cond: ConditionConfig, seed: int) -> RunStart:
    """What monitors are told when a (condition, seed) begins."""
    agents = cfg.agents_for(cond)
    return RunStart(
        run_id(cfg, cond.name, seed), cfg.name, cond.name, seed, domain.name, domain.to_text(),
        {a.name: a.kind for a in agents}, {a.name: a.domain_role for a in agents}, cfg.games,
    )  # fmt: skip


def seat_of(a: AgentConfig) -> Seat:
    """An agent's seat in the world: its role and kind, and the settings the world
    enforces whoever wrote the agent (docs/PROTOCOL.md §4.2)."""
    return Seat(a.name, a.domain_role, a.kind, a.start_role, a.observer.target,
                offers=a.observer.offers, ask_only=tuple(a.observer.ask_only),
                responds=a.mentor.responds)  # fmt: skip


def open_run(
    cfg: ExperimentConfig,
    domain: Domain,
    cond: ConditionConfig,
    seed: int,
    hub: AgentHub,
    *,
    on_event: EventSink | None = None,
    on_entry: Callable[[Entry], None] | None = None,
) -> World:
    """A (condition, seed) ready to play: its world (generator, seats, ledger) and its
    agents welcomed through ``hub``. ``play_run`` and ``ail.env`` both start here."""
    agents = cfg.agents_for(cond)
    rid = run_id(cfg, cond.name, seed)
    world = World(
        domain,
        [seat_of(a) for a in agents],
        hub,
        np.random.default_rng(derive_seed(seed, "world")),
        run_id=rid,
        gamma=cfg.gamma,
        max_steps=max_steps_of(cfg, domain),
        ledger=Ledger([a.name for a in agents], sink=on_entry),
        endowment=cfg.endowment,
        on_event=on_event,
    )
    hub.welcome(run_start(cfg, domain, cond, seed), welcomes(cfg, domain, agents, rid, seed))
    return world


def play_run(
    cfg: ExperimentConfig,
    domain: Domain,
    cond: ConditionConfig,
    seed: int,
    hub: AgentHub,
    writer: ResultsWriter,
    progress: Progress,
) -> None:
    """One (condition, seed): every game through the world's loop, rows written per game."""
    rid = run_id(cfg, cond.name, seed)

    def on_event(game: int, event: Event) -> None:
        writer.event(cond.name, seed, game, event)
        hub.monitor(WorldEvent(rid, game, event))

    try:  # the hub closed even if the Welcomes fail
        world = open_run(cfg, domain, cond, seed, hub, on_event=on_event,
                         on_entry=lambda e: writer.ledger_entry(cond.name, seed, e))  # fmt: skip
        for g in range(cfg.games):
            records = world.play(g, record=cfg.records(g))
            writer.games(cond.name, seed, g, records)
            progress.advance(status=f"{cond.name} seed {seed}")
    finally:
        hub.close()
    writer.end_run(cond.name, seed, rid, departures=[d for d in hub.departures if d.run_id == rid],
                   world={**dataclasses.asdict(world.stats),
                          "ledger_total": world.ledger.total()})  # fmt: skip


def run_experiment(
    cfg: ExperimentConfig,
    out: Path,
    *,
    hub_factory: HubFactory = in_process_hub,
    transport: str = "in-process",
    show_progress: bool = True,
    extra: Callable[[], dict[str, Any]] | None = None,
    mode: Mode = "new",
    jobs: int = 1,
    executor: OrderedMap | None = None,
    durable: bool = True,
) -> RunInfo:
    """Run every condition × seed of ``cfg`` and write the results folder ``out``.

    ``mode`` (``ail.results.ResultsWriter``): ``new`` refuses a folder with results,
    ``force`` replaces them, ``resume`` keeps the runs an interrupted invocation finished
    and plays the others. ``jobs`` > 1 plays the (condition, seed) runs in that many
    worker processes (in-process hubs only): every run is independent (its generators
    derive from its seed alone), and each is appended in this order as it completes in
    it, so the folder is byte-identical to ``jobs = 1``'s. ``executor`` plays them
    elsewhere instead (``ail.cluster``: a Dask cluster), absorbed the same way.
    ``durable = False``: no ``fsync`` (``ResultsWriter``), for a folder thrown away once read.
    """
    if (jobs > 1 or executor is not None) and hub_factory not in PARALLEL_HUBS:
        raise ValueError("workers play in process: in_process_hub or loopback_hub only")
    t0 = time.perf_counter()
    domain = resolve(cfg)  # everything validated before the results folder is touched
    meta = {
        "experiment": cfg.name,
        "ablation": cfg.ablation,  # "" for the paper's method
        "domain": domain.name,
        "transport": transport,
        "games": cfg.games,
        "seeds": list(cfg.seeds),
    }
    writer = ResultsWriter(out, dump_experiment(cfg), meta, mode=mode, durable=durable)
    for note in writer.notes:
        print(f"resume: {note}", file=sys.stderr)
    writer.cells = tuple((int(r), int(c)) for r, c in domain.cells)
    writer.record_agent = cfg.record_agent
    writer.write_summary()  # status "running" from the first moment
    progress = Progress(
        cfg.games * len(cfg.seeds) * len(cfg.conditions), cfg.name, enabled=show_progress
    )
    todo = [(c, s) for c in cfg.conditions for s in cfg.seeds if (c.name, s) not in writer.done]
    # a --jobs run killed while it absorbed a run left its part: whichever way this one plays
    shutil.rmtree(writer.out / PARTS, ignore_errors=True)
    if writer.done:
        progress.advance(cfg.games * len(writer.done), status="finished runs kept")
    try:
        if executor is not None or (jobs > 1 and len(todo) > 1):
            where = executor if executor is not None else local_pool(jobs)
            _play_parallel(cfg, todo, hub_factory, writer, progress, where)
        else:
            for cond, seed in todo:
                hub = hub_factory(cfg, cond, seed, cfg.agents_for(cond))
                try:
                    play_run(cfg, domain, cond, seed, hub, writer, progress)
                except RunStoppedError:
                    rid = run_id(cfg, cond.name, seed)
                    writer.stopped(cond.name, seed, [d for d in hub.departures if d.run_id == rid])
                    raise
                writer.write_summary()
        writer.status = "complete"
    except BaseException:
        if writer.status == "running":  # a crash or a signal: the folder says so
            writer.status = "interrupted"
        raise
    finally:  # a second signal waits until the summary says what the first one did
        with signals_deferred(signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            progress.close()
            if extra is not None:
                writer.extra.update(extra())
            summary = writer.write_summary()
            writer.close()
    return RunInfo(out, summary, time.perf_counter() - t0)
