"""Sweeps beyond one machine: an experiment's runs on a Dask cluster (extra ``cluster``).

Each (condition, seed) run is one task (``ail.session.play_part``): a worker plays it in
a temporary folder of its own and returns the folder's files as bytes, so workers need
the project installed but no disk shared with the client. The client absorbs the parts
in the experiment's order, as ``--jobs`` does, so the results are byte-identical to a
run in one process, whatever the number of workers or the order they finish in.

Why Dask (``distributed``) rather than Ray: these tasks are coarse (seconds to minutes),
independent and pure Python; Dask's scheduler and workers are pip-installable Python
processes that start in a second, run anywhere a Python does, and its ``LocalCluster``
makes the test a real cluster of worker processes. Ray brings its own runtime (a
several-hundred-MB wheel, an object store, a dashboard) for features this does not use.

``ail sim EXPERIMENT --cluster tcp://scheduler:8786`` uses a running cluster
(``dask scheduler`` and ``dask worker tcp://scheduler:8786`` on each host);
``--cluster local:N`` starts N local worker processes for the sweep and stops them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from ail.config import ConfigError
from ail.session import OrderedMap, Part, Task


def dask_executor(address: str) -> OrderedMap:
    """Tasks on the Dask cluster at ``address`` (``local:N``: a local one of N workers,
    started for the sweep and closed after it)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError(
            "--cluster", "needs Dask: pip install 'active-imitation[cluster]'"
        ) from None
    workers = 0
    if address.startswith("local:"):
        text = address.removeprefix("local:")
        if not text.isdigit() or int(text) < 1:
            raise ConfigError("--cluster", f"expected local:N with N >= 1, got {address!r}")
        workers = int(text)
    else:
        _check_scheduler(address)  # before the results folder is touched

    def ordered_map(fn: Callable[[Task], Part], tasks: list[Task]) -> Iterator[Part]:
        cluster = None
        if workers:
            cluster = LocalCluster(  # type: ignore[no-untyped-call]  # distributed is untyped
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
            )
        try:
            target = cluster if cluster is not None else address
            with Client(target) as client:  # type: ignore[no-untyped-call]
                futures = client.map(fn, tasks, pure=False)
                try:
                    for future in futures:
                        yield future.result()
                finally:
                    client.cancel(futures)
        finally:
            if cluster is not None:
                cluster.close()

    return ordered_map


CONNECT_S = 10.0  # how long a scheduler is given to answer the first time


def _check_scheduler(address: str) -> None:
    """A precise error for a scheduler address that is malformed or does not answer."""
    from distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port

    form = "tcp://HOST:PORT (or local:N)"
    try:
        scheme, location = parse_address(address, strict=True)
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError:
        raise ConfigError("--cluster", f"expected {form}, got {address!r}") from None
    try:
        with Client(address, timeout=CONNECT_S):  # type: ignore[no-untyped-call]
            pass
    except (OSError, TimeoutError) as err:
        raise ConfigError(
            "--cluster", f"no Dask scheduler answers at {address} within {CONNECT_S:g} s ({err})"
        ) from None
