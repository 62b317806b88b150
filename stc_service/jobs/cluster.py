"""Connecting to Dask: an embedded ``LocalCluster`` or a scheduler at an address.

Dask logs every worker start, stop and loss at INFO and WARNING on stderr; the queue
reports those itself, so :func:`quiet_dask_logs` keeps only Dask's errors. Closing goes
client first, then the embedded cluster, so no socket or process is left behind.

The embedded cluster is private to the service: every scheduler, nanny and worker socket
binds to 127.0.0.1 and speaks TLS with a certificate generated for this run only
(``Security.temporary()``, kept in memory), so another local process, which cannot know
the key, cannot connect and run code in the workers or the API server. The dashboard (an
unauthenticated web server) is off unless asked for (``STC_DASK_DASHBOARD``), and then
listens on loopback only.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from distributed import Client, LocalCluster

DASK_LOGGERS = (
    "distributed",
    "distributed.scheduler",
    "distributed.worker",
    "distributed.nanny",
    "distributed.core",
    "distributed.comm",
    "distributed.client",
    "distributed.deploy",
    "distributed.batched",
    "distributed.http",
    "tornado",
    "tornado.application",
    "bokeh",
)


WORKER_SATURATION = 1.0
"""Tasks handed to a worker per thread. Frames are long: queueing a second one on a busy
worker gains nothing, and a worker that dies would take the queued frame's "allowed
failures" with it (a frame that crashes its worker could then fail an innocent one)."""


def single_threaded_kernels() -> dict[str, int | str]:
    """The environment every embedded worker process starts with: Dask's own (one BLAS and
    OpenMP thread) and one OpenCV thread. A worker runs one frame per core; OpenCV's own
    pool of one thread per core on top of it kept both cores' workers waiting on each
    other's threads (docs/performance.md: 10 % more CPU per frame with two OpenCV threads
    in one process, measured on the fast path).

    Dask's ``MALLOC_TRIM_THRESHOLD_`` is left out: setting it fixes glibc's thresholds, so
    every array over 128 kB is mapped and unmapped anew and each temporary pays for fresh
    zeroed pages. A full-resolution frame on the fast path cost a worker 8-10 CPU seconds
    with it and 3.5-3.9 without, as in a plain process (docs/performance.md).

    ``GLIBC_TUNABLES`` gains ``glibc.malloc.hugetlb=1``: glibc asks for transparent huge
    pages on the memory it takes from the kernel (numpy already does on its own arrays of
    4 MB and more; OpenCV's and open3d's buffers did not get them). A full-resolution frame
    then faults about 100 pages instead of 37-46 thousand and takes 2.5-4 % less CPU, at
    the same peak memory (docs/performance.md). Unlike the malloc thresholds, it leaves
    glibc's dynamic thresholds on."""
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    tunables = [t for t in str(environ.get("GLIBC_TUNABLES", "")).split(":") if t]
    tunables = [t for t in tunables if not t.startswith("glibc.malloc.hugetlb=")]
    return {
        **environ,
        "OPENCV_FOR_THREADS_NUM": 1,
        "GLIBC_TUNABLES": ":".join([*tunables, "glibc.malloc.hugetlb=1"]),
    }


QUIET_CHORES: dict[str, object] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.scheduler.work-stealing": False,
    "distributed.worker.memory.monitor-interval": "500ms",
}
"""Dask's periodic chores, slowed or off in the embedded cluster. The statistical profiler
(every worker's stack sampled each 10 ms), the event-loop tick (20 ms, in the scheduler,
every nanny and worker), the system monitor (500 ms), work stealing (100 ms) and the
workers' and nannies' memory monitors (100 ms) cost a two-worker cluster 34 CPU ms a
second in the main process and 46 in the workers while idle; with a frame on each core they
take from the frames, where one worker leaves them the other core (docs/performance.md).
Nothing is stolen anyway: with ``WORKER_SATURATION`` a frame waits on the scheduler until a
worker is free. A worker over its memory limit is still stopped, half a second later at
most. The profiler stays on with the dashboard, which shows it."""

NO_HTTP_ROUTES: dict[str, list[str]] = {
    "distributed.scheduler.http.routes": [],
    "distributed.worker.http.routes": [],
}


class ClusterUnavailableError(RuntimeError):
    """The Dask scheduler cannot be reached, or the embedded cluster does not start."""


@dataclass(frozen=True)
class ClusterConfig:
    """Where the work runs.

    scheduler : ``tcp://host:port`` of a running Dask scheduler; "" = start an embedded
        ``LocalCluster`` (processes, one thread per worker).
    workers : number of embedded workers (ignored with a scheduler address).
    allowed_failures : how many workers a task may take down with it before it is given
        up (embedded cluster; a remote scheduler has its own setting, see docker/compose.yaml).
    connect_timeout_s : how long to wait for the scheduler.
    log_level : level of Dask's own loggers while the queue is open.
    dashboard : start the embedded cluster's dashboard, on 127.0.0.1 (a free port).
    quiet_chores : run the embedded cluster with Dask's periodic chores slowed
        (``QUIET_CHORES``); False = Dask's own settings (benchmarks measure what they cost).
    pin_workers : give each embedded worker process a core of its own (``pinning.py``)
        when there are at least as many usable cores as workers; False = they float.
    """

    scheduler: str = ""
    workers: int = 2
    allowed_failures: int = 3
    connect_timeout_s: float = 30.0
    log_level: int = logging.ERROR
    dashboard: bool = False
    quiet_chores: bool = True
    pin_workers: bool = True

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.scheduler and "://" not in self.scheduler:
            raise ValueError(
                f"scheduler {self.scheduler!r} must be an address like tcp://host:8786"
            )


def quiet_dask_logs(level: int = logging.ERROR) -> None:
    """Keep only Dask's (and its web stack's) messages at ``level`` and above."""
    for name in DASK_LOGGERS:
        logging.getLogger(name).setLevel(level)


def open_client(config: ClusterConfig) -> tuple[Client, LocalCluster | None]:
    """Start or connect; returns ``(client, cluster)``, cluster None for a remote scheduler."""
    import dask
    from distributed import Client, LocalCluster
    from distributed.security import Security

    from stc_service.jobs.pinning import core_per_worker

    quiet_dask_logs(config.log_level)
    if config.scheduler:
        try:
            client = Client(
                config.scheduler, timeout=config.connect_timeout_s, set_as_default=False
            )
        except (OSError, TimeoutError) as exc:
            raise ClusterUnavailableError(
                f"cannot reach the Dask scheduler at {config.scheduler} ({exc}); start it "
                "(dask scheduler) or unset STC_DASK_SCHEDULER to use the embedded cluster"
            ) from None
        return client, None
    with dask.config.set(
        {
            "distributed.scheduler.allowed-failures": config.allowed_failures,
            "distributed.scheduler.worker-saturation": WORKER_SATURATION,
            "distributed.nanny.pre-spawn-environ": single_threaded_kernels(),
            **(QUIET_CHORES if config.quiet_chores else {}),
            **({"distributed.worker.profile.enabled": True} if config.dashboard else {}),
            # Dask's HTTP server always listens; with no dashboard it serves nothing
            **({} if config.dashboard else NO_HTTP_ROUTES),
        }
    ):
        try:
            security = Security.temporary()
            cluster = LocalCluster(
                n_workers=config.workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                protocol="tls://",
                security=security,
                # the HTTP server always starts: on loopback, on a free port (a fixed one
                # may be taken), serving the dashboard only when asked for
                dashboard_address="127.0.0.1:0",
                scheduler_kwargs={"dashboard": config.dashboard},
                silence_logs=config.log_level,
            )
        except (OSError, RuntimeError, TimeoutError, ImportError) as exc:
            raise ClusterUnavailableError(
                f"the embedded Dask cluster did not start: {exc}"
            ) from None
    client = Client(cluster, security=security, set_as_default=False)
    pinning = core_per_worker(config.workers) if config.pin_workers else None
    if pinning is not None:
        client.register_plugin(pinning)
    return client, cluster


def close_client(client: Client, cluster: LocalCluster | None) -> None:
    """Close the client, then the embedded cluster (if any); safe to call twice."""
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()
