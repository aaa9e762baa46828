"""
``analyzer``: the analyses of the gains the controller has now, as services.

Each service (``std_srvs/srv/Trigger``) reads the controller's parameters
(``N``, ``L``, ``model.*``, ``compensation``; node ``controller_node``) through
its parameter service and answers with JSON in ``message``; every answer
starts with the loop it is about:

    {"gains": {"N": [..], "L": [..]}, "controller_poles": [re, im],
     "observer_poles": [re, im], "compensation": "switch", "model": {...}, ...,
     "elapsed": s}

- ``~/analyze``: the limit cycle shooting finds from simulations
  (:func:`friction_arm.analysis.shooting.find_cycle`): ``"cycle": true``,
  ``"amplitude"`` rad, ``"period"`` s, ``"floquet_multipliers"``,
  ``"stable"``, ... or ``"cycle": false`` with ``"reason"``. Each answer is
  also published on ``/diagnostics`` (level WARN when a stable limit cycle
  exists, OK when none was found).
- ``~/verify``: whether these gains can limit-cycle at all
  (:func:`friction_arm.analysis.verify.verify`: many starts, shooting and
  continuation), the keys of ``friction-arm verify --json``.
- ``~/recommend``: the design chart of the controller's arm and the gains it
  recommends (:func:`friction_arm.analysis.design.design`), the keys of
  ``friction-arm design --json``, for the settings in the ``recommend.*``
  parameters (alpha range, allowed steady-state error, margin, uncertainty,
  samples, compensation; ``model`` is then the model designed for);
  its sweeps run on an embedded Dask cluster of ``recommend.workers``
  processes, or on the running scheduler ``recommend.scheduler``.

``success`` is false when the analysis could not be done (no controller,
settings it refuses, a loop it does not cover), with the reason in
``error``. The loop is the controller's: its gains, its model as the arm's,
and its compensation (switch law or none).

The computations run in a separate worker process, so a long analysis does
not hold the Python interpreter of this node: its other services (parameters,
further requests) keep answering, and the controller, a process of its own,
is never involved beyond one parameter read. Results are cached per service,
loop and settings.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
import json
import multiprocessing
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from std_srvs.srv import Trigger

from . import common
from ..bags import contract
from ..model.params import ArmParams, Gains
from ..model.spec import ModelSpec
from ..sim.warmup import warm_up_loop

READ = ['N', 'L', 'compensation'] + [f'model.{k}' for k in ArmParams().as_dict()]


def analyse(spec: ModelSpec, tol: float) -> dict:
    """Compute, in a worker, the shooting result for one loop (plain types, JSON-ready)."""
    from ..analysis.shooting import find_cycle, ShootingError

    t0 = time.perf_counter()
    try:
        cycle = find_cycle(spec, tol=tol)
    except ShootingError as err:
        return {'cycle': False, 'reason': str(err), 'elapsed': time.perf_counter() - t0}
    out = {'cycle': True, **cycle.as_dict()}
    out['elapsed'] = time.perf_counter() - t0
    return out


def verify_gains(spec: ModelSpec, tol: float) -> dict:
    """Compute, in a worker, :func:`friction_arm.analysis.verify.verify` as JSON-ready data."""
    from ..analysis.verify import verify

    return verify(spec, tol).as_dict()


def recommend_gains(spec: ModelSpec, tol: float, alpha_min: float, alpha_max: float,
                    max_error: float, margin: float, uncertainty: float, samples: int,
                    compensation: str, workers: int, scheduler: str) -> dict:
    """Compute, in a worker, :func:`friction_arm.analysis.design.design` as JSON-ready data."""
    from ..analysis.design import check_settings, design
    from ..parallel import Sweep

    check_settings(alpha_min, alpha_max, max_error, margin, uncertainty, compensation)
    with Sweep(scheduler or None, workers, kernels=warm_up_loop) as sweep:
        return design(spec, alpha_min, alpha_max, max_error, sweep, uncertainty=uncertainty,
                      margin=margin, samples=samples, compensation=compensation, tol=tol)[1]


SERVICES = {'analyze': analyse, 'verify': verify_gains,       # service: worker function
            'recommend': recommend_gains}
RECOMMEND = ('alpha_min', 'alpha_max', 'max_steady_state_error', 'margin',   # recommend.*
             'uncertainty', 'samples', 'compensation', 'workers', 'scheduler')  # in arg order


class AnalyzerNode(Node):
    def __init__(self, stop):
        super().__init__('analyzer')
        self.stop = stop
        d = common.descriptor
        self.declare_parameter('controller_node', 'controller', d('node whose gains to analyse'))
        self.declare_parameter('timeout', 5.0, d("s to wait for the controller's parameters"))
        self.declare_parameter('tol', 1e-9, d('integration tolerance of the shooting method'))
        for name, default, text in [
                ('alpha_min', 0.8, 'smallest observer/controller pole radius ratio'),
                ('alpha_max', 3.0, 'largest observer/controller pole radius ratio'),
                ('max_steady_state_error', 1e-5, 'allowed steady-state error bound [rad]'),
                ('margin', 1.0, 'distance past the fold, in the pole radius [1/s]'),
                ('uncertainty', 0.0, 'relative uncertainty of Fs, Fc, vs and D (0.1: +-10 %)'),
                ('samples', 8, 'arms sampled under uncertainty'),
                ('compensation', 'nominal', 'compensate the nominal friction, or (lower) Fs, '
                                            'Fc, vs at (1 - uncertainty) times it'),
                ('workers', 1, 'worker processes of the embedded Dask cluster'),
                ('scheduler', '', 'address of a running Dask scheduler (empty: embedded)')]:
            self.declare_parameter(f'recommend.{name}', default, d(f'~/recommend: {text}'))
        common.refuse_unknown_parameters(self)
        self.pool = ProcessPoolExecutor(max_workers=1,
                                        mp_context=multiprocessing.get_context('spawn'))
        self.pool.submit(warm_up_loop)
        self.cache = {}
        self.lock = threading.Lock()
        self.clients_ = {}
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        group = ReentrantCallbackGroup()
        self.services_ = [
            self.create_service(Trigger, f'~/{name}',
                                lambda request, response, name=name:
                                self._answer(name, response), callback_group=group)
            for name in SERVICES]
        from rclpy.executors import MultiThreadedExecutor

        self.executor_ = MultiThreadedExecutor(num_threads=4)
        self.executor_.add_node(self)
        names = ', '.join(f'/{self.get_name()}/{name}' for name in SERVICES)
        self.get_logger().info(f'ready: {names} analyse the gains of '
                               f"/{self.get_parameter('controller_node').value}")

    def _client(self, name: str) -> AsyncParameterClient:
        if name not in self.clients_:
            self.clients_[name] = AsyncParameterClient(self, name)
        return self.clients_[name]

    def read_controller(self) -> dict:
        name = self.get_parameter('controller_node').value
        timeout = float(self.get_parameter('timeout').value)
        client = self._client(name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise RuntimeError(f'controller node /{name} does not answer parameter requests')
        done = threading.Event()
        future = client.get_parameters(READ, callback=lambda _f: done.set())
        if not done.wait(timeout):
            raise RuntimeError(f'no answer from /{name} within {timeout:g} s')
        values = future.result().values
        from rclpy.parameter import parameter_value_to_python

        got = dict(zip(READ, (parameter_value_to_python(v) for v in values)))
        return {'N': [float(v) for v in got['N']], 'L': [float(v) for v in got['L']],
                'compensation': got['compensation'],
                'model': {k.split('.', 1)[1]: float(got[k])
                          for k in READ if k.startswith('model.')}}

    def _answer(self, service: str, response):
        t0 = time.perf_counter()
        try:
            live = self.read_controller()
        except Exception as err:  # noqa: BLE001 - answer with the reason
            response.success = False
            response.message = json.dumps({'error': str(err)})
            return response
        spec = ModelSpec(arm=ArmParams.from_mapping(live['model']),
                         gains=Gains(N=live['N'], L=live['L']),
                         compensation=live['compensation'])
        result = {'gains': {'N': live['N'], 'L': live['L']},
                  'controller_poles': list(spec.controller_poles),
                  'observer_poles': list(spec.observer_poles),
                  'compensation': live['compensation'], 'model': live['model']}
        settings = self.settings(service)
        with self.lock:
            cached = self.cache.get((service, spec, settings))
        if cached is None:
            try:
                cached = self.pool.submit(SERVICES[service], spec, *settings).result()
            except Exception as err:  # noqa: BLE001
                response.success = False
                result['error'] = f'analysis failed: {err}'
                response.message = json.dumps(result)
                return response
            with self.lock:
                self.cache[(service, spec, settings)] = cached
        result.update(cached)
        result['elapsed'] = time.perf_counter() - t0
        response.success = True
        response.message = json.dumps(result)
        if service == 'analyze':
            self.publish_diagnostics(result)
        return response

    def settings(self, service: str) -> tuple:
        """Return the arguments of ``service``'s worker after the loop: tol, then its own."""
        tol = float(self.get_parameter('tol').value)
        if service != 'recommend':
            return (tol,)
        return (tol, *(self.get_parameter(f'recommend.{name}').value for name in RECOMMEND))

    def publish_diagnostics(self, result: dict) -> None:
        if result.get('cycle'):
            level = DiagnosticStatus.WARN if result.get('stable') else DiagnosticStatus.OK
            message = (f"{'stable' if result.get('stable') else 'unstable'} limit cycle: "
                       f"peak {result['amplitude']:.4g} rad, period {result['period']:.4g} s")
        else:
            level, message = DiagnosticStatus.OK, 'no limit cycle found'
        keys = ('amplitude', 'period', 'stable', 'symmetric', 'stick_phases', 'reason')
        values = {'N': json.dumps(result['gains']['N']), 'L': json.dumps(result['gains']['L']),
                  **{k: result[k] for k in keys if k in result}}
        self.diag_pub.publish(common.diagnostic(self, 'friction_arm: limit cycle', level, message,
                                                values))

    def run(self) -> int:
        while not self.stop:
            self.executor_.spin_once(timeout_sec=common.SPIN_TIMEOUT)
        return 0

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.executor_.shutdown(timeout_sec=1.0)


def main(args=None) -> int:
    return common.run(AnalyzerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
