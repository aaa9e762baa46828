"""The one parallel map (friction_arm.parallel) on a real Dask cluster of two worker processes."""

import os

from friction_arm import ModelSpec, simulate
from friction_arm.parallel import add_options, Sweep
import pytest

STARTS = [[3.1, 0.0, 3.0, 0.0], [0.3, 0.0, 0.0, 0.0], [-0.2, 0.5, 0.0, 0.0], [0.05, 0.0, 0.0, 0.0]]


def final_state(xi0):
    """Simulate 2 s of row 1 from xi0; return the pid, the end state and numba's compile counts."""
    from friction_arm.sim import integrator

    x = simulate(ModelSpec(), xi0, 2.0).final_state
    stats = integrator._integrate_loop.stats
    return os.getpid(), x.tolist(), sum(stats.cache_hits.values()), \
        sum(stats.cache_misses.values())


def fails(x):
    """Raise for the item 2, return it otherwise."""
    if x == 2:
        raise ValueError('item 2 is bad')
    return x


@pytest.fixture(scope='module')
def sweep():
    """Return an embedded cluster of two worker processes, for the module's tests."""
    with Sweep(workers=2) as sweep:
        yield sweep


def test_a_sweep_maps_in_order_on_two_processes_that_load_the_kernels(sweep):
    """Results equal the serial ones, in order; two worker pids; no worker compiled a kernel."""
    assert sweep.workers == 2
    results = sweep.run(final_state, STARTS * 2)
    for (pid, x, hits, misses), xi0 in zip(results, STARTS * 2):
        assert pid != os.getpid()
        assert x == simulate(ModelSpec(), xi0, 2.0).final_state.tolist()
        assert hits >= 1 and misses == 0            # loaded from the cache, never compiled
    assert len({pid for pid, *_ in results}) == 2


def test_a_failing_task_raises_its_own_error(sweep):
    """The task's exception comes back as itself; the sweep stays usable."""
    with pytest.raises(ValueError, match='item 2 is bad'):
        sweep.run(fails, range(5))
    assert sweep.run(fails, [0, 1, 3]) == [0, 1, 3]


def test_a_running_scheduler_is_used_and_left_running(sweep):
    """--scheduler ADDRESS: the sweep joins that cluster and closing it leaves it up."""
    address = sweep.client.scheduler.address
    with Sweep(scheduler=address) as other:
        assert other.cluster is None and other.workers == 2
        assert other.run(fails, [1, 3]) == [1, 3]
    assert sweep.run(fails, [4]) == [4]


def test_bad_settings_are_one_line_errors():
    """No scheduler at the address, or fewer than one worker."""
    with pytest.raises(ValueError, match='cannot reach the Dask scheduler at tcp://127.0.0.1:9'):
        Sweep(scheduler='tcp://127.0.0.1:9', timeout=1.0)
    with pytest.raises(ValueError, match='--workers must be at least 1, got 0'):
        Sweep(workers=0)


def test_options_parse():
    """--scheduler and --workers, unset by default."""
    import argparse

    parser = argparse.ArgumentParser()
    add_options(parser)
    assert vars(parser.parse_args([])) == {'scheduler': None, 'workers': None}
    args = parser.parse_args(['--scheduler', 'tcp://h:8786', '--workers', '3'])
    assert (args.scheduler, args.workers) == ('tcp://h:8786', 3)
