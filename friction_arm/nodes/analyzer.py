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

The watch (``watch``, true by default): the node also takes the plant's
encoder samples (``/arm/joint_states``, best effort, taken every TAKE_PERIOD
s) into a :class:`~friction_arm.analysis.watch.Watch` of ``watch.window`` s
and checks it every ``watch.check_period`` s of sample time. It takes the
controller's commands too (``/arm/joint_command``, best effort), for the
reference each regulated to (:func:`friction_arm.nodes.wire.read_reference`): a
sample is watched about the set point in force at it (the last command's), the window starts
anew where the reference changes, and nothing is watched while it moves (a
commanded ramp or step is no limit cycle). While a sustained oscillation
lasts (at least two periods with peak and period within
``watch.tolerance``), the status "friction_arm: limit cycle watch" on
``/diagnostics`` is WARN with the measured peak (about the set point),
period and how long it has lasted, and whether the model predicts it
(:func:`~friction_arm.analysis.watch.predicted` for the controller's loop at
that set point: "predicted by the model", or "not predicted by the model",
naming ``friction-arm explain-gap`` on the recorded bag as the next step);
OK otherwise.

The cure: ``~/cure`` (Trigger), or by itself once per gains when
``auto_cure`` is true, takes the gains ``~/recommend`` gives (``design``
for the controller's model and the ``recommend.*`` settings; verified
cycle-free by ``verify``, or there are none), sets their poles on the
controller through its parameter service, and watches: the arm at rest over
a period of the cycle is cured; still moving ``cure.periods`` periods of
the measured cycle after the change, the previous gains are set back. It is
refused, with the reason, when no oscillation is being watched, a cure is
in progress, the controller does not answer, no gains meet the constraints,
or the controller rejects them. Every step is an event on ``/arm/events``
(std_msgs/String, one JSON object: ``event`` one of EVENTS, ``stamp`` the
sample time [s] and the step's details), which the recorder writes into
the bag.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
import json
import multiprocessing
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from . import common, wire
from ..analysis import watch
from ..bags import contract
from ..model.params import ArmParams, ENCODER_RESOLUTION, Gains
from ..model.spec import ModelSpec
from ..sim.warmup import warm_up_loop

READ = ['N', 'L', 'compensation'] + [f'model.{k}' for k in ArmParams().as_dict()]
TAKE_PERIOD = 0.05       # s (wall) between takes of the encoder samples
# The watch's tap: best effort (it must never slow the loop), deep enough for TAKE_PERIOD
# at 5 kHz many times over.
WATCH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                       reliability=ReliabilityPolicy.BEST_EFFORT)
EVENTS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE)
EVENTS = ('detected', 'predicted', 'not-predicted', 'gains-chosen', 'gains-set', 'cured',
          'reverted', 'cure-refused')
WATCH_STATUS = 'friction_arm: limit cycle watch'


class Refused(RuntimeError):
    """A cure that cannot be done; the message is the reason."""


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
POLES = ('controller_poles', 'observer_poles')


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
        self.declare_parameter('watch', True, d('watch the encoder for limit cycles', True))
        for name, default, text in [
                ('window', watch.WINDOW, 's of encoder samples kept'),
                ('rate', watch.RATE, 'encoder samples kept per second'),
                ('resolution', ENCODER_RESOLUTION, "the encoder's count [rad]"),
                ('tolerance', watch.TOLERANCE, 'share of peak and period a sustained '
                                               'oscillation spreads by at most'),
                ('check_period', 1.0, 's of sample time between checks')]:
            self.declare_parameter(f'watch.{name}', default, d(f'watch: {text}', True))
        self.declare_parameter('auto_cure', False, d('cure a limit cycle the watch sees (once '
                                                     'per gains)'))
        self.declare_parameter('cure.periods', 5.0, d('periods of the cycle the arm has to come '
                                                      'to rest after a cure, else it is undone'))
        self.declare_parameter('hold_plant', False, d('lockstep: hold the plant while asking the '
                                                      'model and curing (no simulated time '
                                                      'passes meanwhile)'))
        self.declare_parameter('plant_node', 'plant', d('node to hold (hold_plant)'))
        self.declare_parameter('nice', 10, d('scheduling niceness of this process and its '
                                             'workers (0-19): the loop goes first', True))
        common.refuse_unknown_parameters(self)
        os.nice(max(0, min(19, int(self.get_parameter('nice').value))))
        self.pool = ProcessPoolExecutor(max_workers=1,
                                        mp_context=multiprocessing.get_context('spawn'))
        self.pool.submit(warm_up_loop)
        self.cache = {}
        self.lock = threading.Lock()
        self.clients_ = {}
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.events_pub = self.create_publisher(String, contract.EVENTS, EVENTS_QOS)
        group = ReentrantCallbackGroup()
        self.services_ = [
            self.create_service(Trigger, f'~/{name}',
                                lambda request, response, name=name:
                                self._answer(name, response), callback_group=group)
            for name in SERVICES]
        self.services_.append(self.create_service(
            Trigger, '~/cure', lambda request, response: self._cure_answer(response),
            callback_group=group))
        self.watch = None
        self.sample_time = None      # s: the time of the last sample taken (None: none yet)
        self.cure = None             # the cure in progress: {"t_set", "deadline", "previous"}
        self.cured_gains = set()     # gains auto_cure has cured (or tried to) already
        self.prediction = None       # predicted()'s answer for the oscillation watched
        if self.get_parameter('watch').value:
            self._start_watch()
        if self.get_parameter('auto_cure').value:
            threading.Thread(target=self._prepare_cure, daemon=True).start()
        from rclpy.executors import MultiThreadedExecutor

        self.executor_ = MultiThreadedExecutor(num_threads=4)
        self.executor_.add_node(self)
        names = ', '.join(f'/{self.get_name()}/{name}' for name in (*SERVICES, 'cure'))
        self.get_logger().info(f'ready: {names} analyse the gains of '
                               f"/{self.get_parameter('controller_node').value}"
                               + (f'; watching {contract.JOINT_STATES}' if self.watch else ''))

    # ------------------------------------------------------------ the watch
    def _start_watch(self) -> None:
        value = {name: float(self.get_parameter(f'watch.{name}').value)
                 for name in ('window', 'rate', 'resolution', 'tolerance', 'check_period')}
        if not value['check_period'] > 0:
            raise ValueError(f"watch.check_period must be positive, got {value['check_period']}")
        self.watch = watch.Watch(value['window'], value['rate'], value['resolution'],
                                 value['tolerance'])
        self.check_period = value['check_period']
        self.next_check = -np.inf
        self.tap = common.tap_node(self, 'watch')
        self.samples = self.tap.create_subscription(JointState, contract.JOINT_STATES,
                                                    common.never, WATCH_QOS, raw=True)
        self.commands = self.tap.create_subscription(JointState, contract.COMMAND,
                                                     common.never, WATCH_QOS, raw=True)
        self.reference_t = np.zeros(0)              # s: the stamps of the commands kept
        self.reference = np.zeros((0, 2))           # their [y_d, dy_d/dt]
        self.create_timer(TAKE_PERIOD, self._take, callback_group=MutuallyExclusiveCallbackGroup())

    def _take(self) -> None:
        """Take the samples waiting, add them to the watch, and check it when it is time."""
        t, x1 = [], []
        while (item := common.take(self.samples)) is not None:
            try:
                stamp, position = wire.read_sample(item[0])
            except ValueError:
                continue
            t.append(stamp * 1e-9)
            x1.append(position)
        self._take_commands()
        if not t:
            return
        order = np.argsort(t, kind='stable')
        t, x1 = np.asarray(t)[order], np.asarray(x1)[order]
        if self.watch.add(t, x1, self._reference_at(t)):
            self.next_check = -np.inf               # a new run or set point: started anew
        now = self.sample_time = float(t[-1])
        if now >= self.next_check:
            self.next_check = now + self.check_period
            self._check(now)

    def _take_commands(self) -> None:
        """Take the commands waiting and keep their references, in stamp order."""
        got = []
        while (item := common.take(self.commands)) is not None:
            try:
                got.append(wire.read_reference(item[0]))
            except ValueError:
                continue
        if got:
            stamps, y_d, v_d = np.array(got, dtype=float).T
            t = np.concatenate((self.reference_t, stamps * 1e-9))
            order = np.argsort(t, kind='stable')
            self.reference_t = t[order]
            self.reference = np.concatenate((self.reference, np.c_[y_d, v_d]))[order]

    def _reference_at(self, t) -> np.ndarray:
        """
        Return the reference (n, 2) in force at the samples t (n,) [s]: the last command's.

        The commands before the last one at or before t[-1] are let go; before
        any command, the origin.
        """
        if self.reference_t.size == 0:
            return np.zeros((t.size, 2))
        last = np.searchsorted(self.reference_t, t, side='right') - 1
        out = np.where((last >= 0)[:, None], self.reference[np.clip(last, 0, None)], 0.0)
        keep = max(0, int(last[-1]))
        self.reference_t, self.reference = self.reference_t[keep:], self.reference[keep:]
        return out

    def _check(self, now: float) -> None:
        osc, new = self.watch.check()
        if new:
            self.prediction = None
            self.publish_event('detected', now, **osc.as_dict())
            self.hold(True)
            threading.Thread(target=self._predict, args=(osc,), daemon=True).start()
        if self.cure is not None:
            self._follow_cure(now, osc)
        self.publish_watch(osc)

    def _predict(self, osc: watch.Oscillation) -> None:
        """Ask the model about ``osc`` (in a thread: the controller read and the worker wait)."""
        try:
            spec = self.live_spec(self.read_controller())
            answer = self.pool.submit(watch.predicted, spec, osc, self.watch.tolerance,
                                      float(self.get_parameter('tol').value)).result()
        except Exception as err:  # noqa: BLE001 - said in the event
            answer = {'predicted': False, 'model_cycle': None, 'reason': str(err)}
        self.prediction = answer
        self.publish_event('predicted' if answer['predicted'] else 'not-predicted',
                           self.sample_time, measured=osc.as_dict(), **answer)
        self.publish_watch(osc)
        try:
            if self.get_parameter('auto_cure').value:
                self._auto_cure()
        finally:
            self.hold(False)

    def hold(self, on: bool) -> None:
        """
        Hold (or release) the lockstep plant, if ``hold_plant``: decisions take no sample time.

        A plant that does not answer within ``timeout`` is logged and left
        alone: the watch goes on without holding it.
        """
        if not self.get_parameter('hold_plant').value:
            return
        name = self.get_parameter('plant_node').value
        answer = self._ask(name, lambda client, done: client.set_parameters(
            [Parameter('held', value=on)], callback=done))
        if answer is None or not answer.results[0].successful:
            self.get_logger().warning(f'/{name} did not take held={on}: hold_plant is for a '
                                      f'lockstep plant')

    def _auto_cure(self) -> None:
        """Cure the oscillation watched unless a cure is on, or these gains had one already."""
        if self.cure is not None:
            return                      # the cure on watches the arm and undoes itself
        try:
            live = self.read_controller()
        except RuntimeError as err:
            self.publish_event('cure-refused', self.sample_time, reason=str(err))
            return
        key = (tuple(live['N']), tuple(live['L']))
        if key in self.cured_gains:
            return
        self.cured_gains.add(key)
        self.start_cure(live)

    def _prepare_cure(self) -> None:
        """Compute the design for the controller's model ahead, so that a cure waits for none."""
        while not self.stop:
            try:
                live = self.read_controller()
            except RuntimeError:
                continue
            self.compute('recommend', self.live_spec(live))
            return

    def publish_watch(self, osc: watch.Oscillation | None) -> None:
        """Publish the watch's status on /diagnostics (WARN while an oscillation lasts)."""
        if osc is None:
            level, message, values = DiagnosticStatus.OK, 'no sustained oscillation', {}
            if self.watch.setpoint is None:
                message = 'the reference moves: not watched'
        else:
            level = DiagnosticStatus.WARN
            p = self.prediction
            message = (f'limit cycle on the encoder: peak {osc.peak:.4g} rad about the set '
                       f'point {osc.setpoint:.4g} rad, period {osc.period:.4g} s, for '
                       f'{osc.lasted:.3g} s; ')
            if p is None:
                message += 'the model is being asked'
            elif p['predicted']:
                message += (f"predicted by the model (peak {p['model_cycle']['amplitude']:.4g} "
                            f"rad, period {p['model_cycle']['period']:.4g} s)")
            else:
                message += ('not predicted by the model: run friction-arm explain-gap on the '
                            'recorded bag')
            values = {**osc.as_dict(), 'predicted': None if p is None else p['predicted']}
        if self.cure is not None:
            values['cure'] = 'in progress'
        self.publish_status(WATCH_STATUS, level, message, values)

    def publish_status(self, name: str, level: bytes, message: str, values: dict) -> None:
        """
        Publish one status on /diagnostics, stamped with the last sample's time if any.

        The recorder logs a stamped message at its stamp, so in a lockstep bag
        the analyzer's status must carry simulated time, which the watch has
        from the samples; without samples, the node's clock.
        """
        msg = common.diagnostic(self, name, level, message, values)
        if self.sample_time is not None:
            msg.header.stamp = common.ns_to_stamp(round(self.sample_time * 1e9))
        self.diag_pub.publish(msg)

    def publish_event(self, event: str, stamp: float, **details) -> dict:
        """Publish one event (one of EVENTS) on /arm/events and return its document."""
        if event not in EVENTS:
            raise ValueError(f'no such event: {event}')
        doc = {'event': event, 'stamp': stamp, **details}
        self.events_pub.publish(String(data=json.dumps(doc)))
        self.get_logger().info(f'{event}: {json.dumps(details)}')
        return doc

    # ------------------------------------------------------------- the cure
    def _cure_answer(self, response):
        self.hold(True)
        try:
            response.message = json.dumps(self.start_cure())
            response.success = True
        except Refused as err:
            response.success = False
            response.message = json.dumps({'event': 'cure-refused', 'reason': str(err)})
        finally:
            self.hold(False)
        return response

    def start_cure(self, live: dict | None = None) -> dict:
        """
        Set verified gains on the controller for the oscillation watched; the gains-set event.

        ``live``: the controller's parameters (:meth:`read_controller`) if read
        already. Raises Refused (after publishing a cure-refused event) with the reason.
        """
        stamp = 0.0 if self.sample_time is None else self.sample_time
        try:
            with self.lock:
                if self.cure is not None:
                    t_set = self.cure['t_set']
                    raise Refused('a cure is in progress (' + (
                        'choosing the gains' if t_set is None else
                        f'gains set at {t_set:.4g} s, watched until '
                        f"{self.cure['deadline']:.4g} s") + ')')
                self.cure = {'t_set': None}
            try:
                return self._cure(live)
            except BaseException:
                self.cure = None
                raise
        except Refused as err:
            self.publish_event('cure-refused', stamp, reason=str(err))
            raise

    def _cure(self, live: dict | None) -> dict:
        osc = self.watch.last if self.watch is not None else None
        if osc is None:
            raise Refused('no sustained oscillation on the encoder to cure')
        try:
            live = live or self.read_controller()
        except RuntimeError as err:
            raise Refused(str(err)) from None
        design = self.compute('recommend', self.live_spec(live))
        if 'error' in design:
            raise Refused(f"no gains meet the constraints: {design['error']}")
        chosen = design['recommended']
        if chosen is None:
            why = ('verify found a cycle for the gains recommended' if design['rejected']
                   else 'no pole ratio in the range keeps every arm cycle-free')
            raise Refused(f'no gains meet the constraints ({why}; recommend.* settings '
                          f"{json.dumps(design['settings'])})")
        now = self.sample_time
        self.publish_event('gains-chosen', now, r=chosen['r'], alpha=chosen['alpha'],
                           **{k: chosen[k] for k in POLES},
                           steady_state_error_bound=chosen['steady_state_error_bound'],
                           verified=design['verified']['verdict'])
        previous = self.poles_of(live)
        self.set_poles({k: chosen[k] for k in POLES}, 'the gains chosen')
        now = self.sample_time
        periods = float(self.get_parameter('cure.periods').value)
        self.cure = {'t_set': now, 'deadline': now + periods * osc.period, 'period': osc.period,
                     'previous': previous}
        return self.publish_event('gains-set', now, **{k: chosen[k] for k in POLES},
                                  previous=previous, watch_until=self.cure['deadline'])

    def _follow_cure(self, now: float, osc: watch.Oscillation | None) -> None:
        """Say cured when the arm rests over a period; undo the change at the deadline."""
        cure = self.cure
        if cure['t_set'] is None or now <= cure['t_set']:
            return
        if now - cure['t_set'] >= cure['period'] and self.watch.resting(cure['period']):
            self.cure = None
            self.publish_event('cured', now, after=now - cure['t_set'])
        elif now >= cure['deadline']:
            self.cure = None
            self.hold(True)
            try:
                self.set_poles(cure['previous'], 'the previous gains')
            except Refused as err:
                self.publish_event('cure-refused', now, reason=f'cannot undo the cure: {err}')
                return
            finally:
                self.hold(False)
            self.publish_event('reverted', now, **cure['previous'],
                               reason=f"the arm still moves {now - cure['t_set']:.3g} s after "
                                      f"the change ({osc.as_dict() if osc else 'no cycle'})")

    def poles_of(self, live: dict) -> dict:
        spec = self.live_spec(live)
        return {'controller_poles': [float(v) for v in spec.controller_poles],
                'observer_poles': [float(v) for v in spec.observer_poles]}

    def set_poles(self, poles: dict, what: str) -> None:
        """Set controller_poles and observer_poles atomically; Refused with the reason."""
        name = self.get_parameter('controller_node').value
        change = [Parameter(k, value=[float(v) for v in poles[k]]) for k in POLES]
        answer = self._ask(name, lambda client, done: client.set_parameters_atomically(
            change, callback=done))
        if answer is None:
            raise Refused(f'no answer from /{name} to setting {what} within '
                          f"{float(self.get_parameter('timeout').value):g} s")
        result = answer.result
        if not result.successful:
            raise Refused(f'/{name} rejected {what}: {result.reason}')

    # ------------------------------------------------------- the analyses
    def _client(self, name: str) -> AsyncParameterClient:
        if name not in self.clients_:
            self.clients_[name] = AsyncParameterClient(self, name)
        return self.clients_[name]

    def _ask(self, name: str, send):
        """
        Send one parameter request to node ``name`` and wait ``timeout`` s for the answer.

        ``send(client, callback)`` makes the request; returns its response, or
        None when none came in time.
        """
        done = threading.Event()
        future = send(self._client(name), lambda _f: done.set())
        if not done.wait(float(self.get_parameter('timeout').value)):
            return None
        return future.result()

    def read_controller(self) -> dict:
        name = self.get_parameter('controller_node').value
        timeout = float(self.get_parameter('timeout').value)
        if not self._client(name).wait_for_services(timeout_sec=timeout):
            raise RuntimeError(f'controller node /{name} does not answer parameter requests')
        answer = self._ask(name, lambda client, done: client.get_parameters(READ, callback=done))
        if answer is None:
            raise RuntimeError(f'no answer from /{name} within {timeout:g} s')
        values = answer.values
        from rclpy.parameter import parameter_value_to_python

        got = dict(zip(READ, (parameter_value_to_python(v) for v in values)))
        return {'N': [float(v) for v in got['N']], 'L': [float(v) for v in got['L']],
                'compensation': got['compensation'],
                'model': {k.split('.', 1)[1]: float(got[k])
                          for k in READ if k.startswith('model.')}}

    @staticmethod
    def live_spec(live: dict) -> ModelSpec:
        """Return the controller's loop (its model as the arm's) from :meth:`read_controller`."""
        return ModelSpec(arm=ArmParams.from_mapping(live['model']),
                         gains=Gains(N=live['N'], L=live['L']),
                         compensation=live['compensation'])

    def compute(self, service: str, spec: ModelSpec) -> dict:
        """Return ``service``'s result for ``spec`` (cached), or {"error": why} if it failed."""
        settings = self.settings(service)
        with self.lock:
            cached = self.cache.get((service, spec, settings))
        if cached is None:
            try:
                cached = self.pool.submit(SERVICES[service], spec, *settings).result()
            except Exception as err:  # noqa: BLE001
                return {'error': f'analysis failed: {err}'}
            with self.lock:
                self.cache[(service, spec, settings)] = cached
        return cached

    def _answer(self, service: str, response):
        t0 = time.perf_counter()
        try:
            live = self.read_controller()
        except Exception as err:  # noqa: BLE001 - answer with the reason
            response.success = False
            response.message = json.dumps({'error': str(err)})
            return response
        spec = self.live_spec(live)
        result = {'gains': {'N': live['N'], 'L': live['L']},
                  'controller_poles': list(spec.controller_poles),
                  'observer_poles': list(spec.observer_poles),
                  'compensation': live['compensation'], 'model': live['model'],
                  **self.compute(service, spec)}
        result['elapsed'] = time.perf_counter() - t0
        response.success = 'error' not in result
        response.message = json.dumps(result)
        if response.success and service == 'analyze':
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
        self.publish_status('friction_arm: limit cycle', level, message, values)

    def run(self) -> int:
        while not self.stop:
            self.executor_.spin_once(timeout_sec=common.SPIN_TIMEOUT)
        return 0

    def close(self) -> None:
        if self.watch is not None:
            self.tap.destroy_node()
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.executor_.shutdown(timeout_sec=1.0)


def main(args=None) -> int:
    return common.run(AnalyzerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
