"""
Memory stays bounded (hardening, item 8): ``simulate`` keeps what its outputs need.

A long run of the verb peaks no higher than a short one (each measured in a
fresh process by benchmarks/memory.py); the bounded record keeps the last
stretch exactly, an envelope of the run and the counts; an end time that
doubles cannot resolve to the tolerance is refused before anything runs.
"""

import importlib.util
import json
import os
from pathlib import Path
import sys

from friction_arm import cli
from friction_arm.analysis import response
from friction_arm.model.params import ModelError, ROW1_GAINS
from friction_arm.model.spec import ModelSpec
from friction_arm.sim.hybrid import concatenate, Recording, simulate, simulate_chunks, time_limit
import numpy as np
import pytest

XI0 = np.array([3.1, 0.0, 3.0, 0.0])
TOL = 1e-9
SHORT, LONG = 40.0, 4000.0      # s; the long run kept in full would need about 80 MB more
MARGIN = 10 * 2**20             # bytes the long run's peak may exceed the short one's by


def _benchmark():
    """Return the benchmark module (its peak_memory runs the verb in a fresh process)."""
    path = Path(__file__).resolve().parents[1] / 'benchmarks' / 'memory.py'
    spec = importlib.util.spec_from_file_location('benchmark_memory', path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_a_long_run_peaks_no_higher_than_a_short_one(tmp_path):
    bench = _benchmark()
    bench.warm_up()                 # a run that compiles the kernels peaks far higher
    short = bench.peak_memory(SHORT, '--json', str(tmp_path / 'short.json'))
    long = bench.peak_memory(LONG, '--json', str(tmp_path / 'long.json'))
    assert long <= short + MARGIN, (f'peak {long / 2**20:.1f} MB over {LONG:g} s against '
                                    f'{short / 2**20:.1f} MB over {SHORT:g} s')
    summary = json.loads((tmp_path / 'long.json').read_text())
    assert summary['measured_from'] == LONG - 200.0
    assert summary['limit_cycle']['amplitude'] == pytest.approx(0.2082, rel=5e-3)
    assert summary['limit_cycle']['period'] == pytest.approx(2.2292, rel=5e-3)
    assert summary['events'] > 100 * LONG / SHORT        # counted over the whole run
    assert summary['turning_points'] > 3000


@pytest.fixture(scope='module')
def chunks():
    """Return row 1 over 40 s in 1 s pieces and the Recording of them (10 s, 20 intervals)."""
    pieces = list(simulate_chunks(ModelSpec(gains=ROW1_GAINS), XI0, SHORT, TOL, chunk=1.0))
    record = Recording(0.0, SHORT, window=10.0, intervals=20)
    for piece in pieces:
        record.add(piece)
    return concatenate(pieces), record


def test_recording_keeps_the_counts_and_the_last_stretch_exactly(chunks):
    whole, record = chunks
    assert (record.n_steps, record.n_events, record.n_extrema) == (
        whole.n_steps, len(whole.events), whole.extrema_t.size)
    np.testing.assert_array_equal(record.final_state, whole.final_state)
    stretch = record.last_stretch()
    assert SHORT - 11.0 < stretch.t[0] <= SHORT - 10.0        # 10 s, at most one piece more
    tail = whole.t >= stretch.t[0]
    np.testing.assert_array_equal(stretch.t, whole.t[tail])
    np.testing.assert_array_equal(stretch.xi, whole.xi[tail])
    np.testing.assert_array_equal(stretch.events.t, whole.events.t[whole.events.t >= stretch.t[0]])
    start = SHORT - 10.0
    assert response.limit_cycle(stretch, start=start) == response.limit_cycle(whole, start=start)


def test_recording_overview_is_the_envelope_and_the_last_seconds_in_full(chunks):
    whole, record = chunks
    picture = record.overview(full=3.0)
    assert len(picture.events) == 0 and picture.extrema_t.size == 0     # nothing to measure
    last = whole.t >= SHORT - 3.0
    np.testing.assert_array_equal(picture.t[-last.sum():], whole.t[last])
    envelope = record.overview()
    for k in range(20):                                   # intervals of 2 s
        inside = (whole.t >= 2.0 * k) & (whole.t < 2.0 * (k + 1))
        kept = (envelope.t >= 2.0 * k) & (envelope.t < 2.0 * (k + 1))
        assert kept.sum() <= 10
        np.testing.assert_array_equal(envelope.xi[kept].min(axis=0), whole.xi[inside].min(axis=0))
        np.testing.assert_array_equal(envelope.xi[kept].max(axis=0), whole.xi[inside].max(axis=0))


def test_end_time_beyond_the_resolution_of_doubles_is_refused_up_front(tmp_path, capsys):
    assert time_limit(TOL) == 2.0 ** 23                   # spacing 2**-30 s below, 2**-29 above
    assert np.spacing(np.nextafter(2.0 ** 23, 0)) <= TOL < np.spacing(2.0 ** 23)
    with pytest.raises(ModelError, match='coarser than the tolerance'):
        simulate(ModelSpec(gains=ROW1_GAINS), XI0, 1e12, TOL)
    code = cli.main(['simulate', '--gains', *map(str, (*ROW1_GAINS.N, *ROW1_GAINS.L)),
                     '--t-end', '1e12', '--json', str(tmp_path / 'out.json')])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert '--t-end 1e+12 s' in lines[0] and 'must end before 8.38861e+06 s' in lines[0]
    assert os.listdir(tmp_path) == []
