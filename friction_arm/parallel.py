"""
The package's one parallel map, on Dask: every sweep runs through it.

Sweeps over gains, fold curves over many alpha values, uncertainty samples
and candidate fits are independent tasks. :class:`Sweep` maps a function
over them on a Dask cluster: by default an embedded ``LocalCluster`` of
worker processes (one thread each: the kernels hold the GIL), or a running
scheduler given by its address. Every worker loads the compiled kernels
once, when it joins (``kernels``: a warm-up of :mod:`friction_arm.sim.warmup`,
by default all of them), from the cache this process filled before the
cluster started, so no task compiles.

    with Sweep(workers=2) as sweep:
        cycles = sweep.run(find_cycle_at, radii, progress='fold curve')

Results come back in the order of the items; a task that raises ends the
sweep with that exception (the other tasks are cancelled). :func:`run_on`
maps on a Sweep when a caller has one, and here, in turn, when it has none.
"""

from __future__ import annotations

import logging
import os

from .sim.warmup import warm_up

CONNECT_TIMEOUT = 10.0      # s to reach a running scheduler


def run_on(sweep, function, items, progress: str | None = None) -> list:
    """Return ``[function(item) for item in items]``: on ``sweep`` (a Sweep), or here if None."""
    if sweep is None:
        return [function(item) for item in items]
    return sweep.run(function, items, progress=progress)


def add_options(parser) -> None:
    """Add --scheduler and --workers to a command's argument parser."""
    group = parser.add_argument_group('parallel sweep (Dask)')
    group.add_argument('--scheduler', metavar='ADDRESS',
                       help='address of a running Dask scheduler (default: an embedded local '
                            'cluster of worker processes)')
    group.add_argument('--workers', type=int, metavar='N',
                       help='worker processes of the embedded cluster (default: one per core)')


def _warm_up_plugin(kernels):
    """Return a Dask worker plugin that runs the warm-up ``kernels`` when a worker starts."""
    from dask.distributed import WorkerPlugin

    class WarmUp(WorkerPlugin):
        name = 'friction_arm-warm-up'

        def setup(self, worker) -> None:
            kernels()

    return WarmUp()


class Sweep:
    """
    A Dask client for mapping tasks (a context manager).

    scheduler: address of a running scheduler (``tcp://host:8786``), or None
    for an embedded LocalCluster with ``workers`` processes (default: the
    number of cores). The embedded cluster listens on this machine only and
    is closed with the sweep. timeout: s to reach a running scheduler.
    kernels: the warm-up (:mod:`friction_arm.sim.warmup`) of the kernels the
    tasks run, run here first and then on every worker.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None,
                 timeout: float = CONNECT_TIMEOUT, kernels=warm_up):
        from dask.distributed import Client, LocalCluster

        if workers is not None and workers < 1:
            raise ValueError(f'--workers must be at least 1, got {workers}')
        logging.getLogger('distributed').setLevel(logging.WARNING)     # no INFO chatter
        kernels()                  # fill the cache here, so that workers only load from it
        self.cluster = None
        if scheduler is None:
            # silence_logs: the workers' own log lines (such as a heartbeat that meets a
            # scheduler already closing) are not for the user; a task's error comes back
            # through its future
            self.cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                        threads_per_worker=1, processes=True,
                                        host='127.0.0.1', dashboard_address=None,
                                        silence_logs=logging.CRITICAL)
            scheduler = self.cluster
        try:
            self.client = Client(scheduler, timeout=timeout)
        except OSError as error:
            self._close_cluster()
            raise ValueError(f'cannot reach the Dask scheduler at {scheduler}: {error}') from None
        self.client.register_plugin(_warm_up_plugin(kernels))

    @property
    def workers(self) -> int:
        """Return the number of workers the scheduler has now."""
        return len(self.client.scheduler_info()['workers'])

    def run(self, function, items, progress: str | None = None) -> list:
        """
        Return ``[function(item) for item in items]``, computed on the workers.

        ``function`` and the items must be picklable (a module-level function,
        a ModelSpec, numbers). ``progress``: the label of a progress bar
        (shown on a terminal only).
        """
        from dask.distributed import as_completed
        from tqdm import tqdm

        items = list(items)
        futures = self.client.map(function, items, pure=False)
        with tqdm(total=len(futures), desc=progress, leave=False,
                  disable=None if progress else True) as bar:
            try:
                for future in as_completed(futures):
                    future.result()                    # raises the task's exception
                    bar.update()
            except BaseException:
                self.client.cancel(futures)
                raise
        return self.client.gather(futures)

    def submit(self, function, item):
        """
        Start ``function(item)`` on a worker and return its future at once.

        ``future.result()`` waits for it (and raises its exception): one task
        beside what :meth:`run` maps meanwhile.
        """
        return self.client.submit(function, item, pure=False)

    def _close_cluster(self) -> None:
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    def close(self) -> None:
        """Close the client and the embedded cluster (a running scheduler stays)."""
        self.client.close()
        self._close_cluster()

    def __enter__(self) -> 'Sweep':
        return self

    def __exit__(self, *exc) -> None:
        self.close()
