"""
``controller``: the observer-based controller with friction compensation.

For every ``/arm/joint_states`` sample it publishes the torque
(``/arm/joint_command``, effort [u], stamped with the sample's time: the
sample it answers) computed from its estimate, and the estimate itself
(``/arm/state_estimate``, stamped the same), then advances the
observer with the sample (:class:`friction_arm.model.controller.DiscreteController`,
exact ZOH discretisation for ``sample_rate``).

Parameters that may change at runtime: ``controller_poles`` / ``observer_poles``
([re, im] of the pole pair) or ``N`` / ``L`` (setting one form sets the other
to match, in the same atomic update), ``compensation`` (switch or none),
``torque_limit`` [N m] (inf: none) and ``model.*`` (the model the controller
was designed with). Every change is checked by
:meth:`ControllerSettings.updated`; an unstable pole pair, a NaN, a wrong
length or poles that disagree with gains given with them are rejected with
the reason, and the gains in force stay. After every accepted change (and on
start) the controller publishes its configuration on ``/arm/controller/config``
(YAML, the bag contract's document plus ``controller_poles``, ``observer_poles``,
``torque_limit`` and ``stamp``: the time from which it holds, half a sample
after the last sample computed with the settings before).

``reply_delay`` [s] (0 by default; realtime only) holds each reply that
long before publishing it, the samples after it answered meanwhile: a
controller or a bus slower than the model assumes (a transport delay), for
tests and for seeing what a slow computer does to the loop.

If no sample arrives for ``encoder_timeout`` seconds (wall clock) after the
first one, the controller warns and holds zero torque: in realtime mode it
publishes 0 N m (stamped with the last sample's time); in lockstep mode
(``use_sim_time``) the plant is waiting for it anyway and nothing is
published unasked, so the loop stays in step.

The samples must come at ``sample_rate``, the rate the observer is
discretised for. The controller measures their rate from the header stamps
(:class:`friction_arm.model.controller.RateCheck`: the median of every 10
spacings, so from the 11th sample on, and for as long as samples come).
When it differs from ``sample_rate`` by more than 1 %, the controller says
so at once, on its log (error) and on ``/diagnostics``
(``diagnostic_msgs/DiagnosticArray``, status "friction_arm: sample rate",
level ERROR, both rates in the message and in ``measured_rate`` and
``sample_rate``; repeated every second while it lasts), and it holds zero
torque: it answers every sample with 0 N m (the plant in lockstep keeps its
step) and the observer goes on with that zero torque. It does not
re-discretise for the measured rate: a rate that disagrees means a plant
or a launch configured wrong, which someone must see and fix, and a
controller that adapted by itself would run a loop that nobody designed,
that its own ``sample_rate`` and the published config (and so the bag and
its analysis) misstate, and that changes with every jitter of the measured
rate; zero torque is the safe state it already holds when samples stop.
When a window of 10 spacings agrees again (or agrees from the start),
the status goes to OK and control goes on. A new run (sample time going
back) keeps the verdict until its own first window is judged.
"""

from __future__ import annotations

from collections import deque
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
import yaml

from . import common, wire
from ..bags import contract
from ..model.controller import (
    ControllerSettings, DiscreteController, GAIN_KEYS, MODEL_KEYS, RateCheck, RUNTIME_KEYS
)
from ..model.gains import controller_gain, controller_poles, observer_gain, observer_poles
from ..model.params import ModelError

POLE_FORMS = (('controller_poles', 'N', controller_gain, controller_poles),
              ('observer_poles', 'L', observer_gain, observer_poles))
RATE_STATUS = 'friction_arm: sample rate'     # its name on /diagnostics
RATE_REPEAT = 1.0         # s (wall) between repeats of the ERROR status while it lasts


class ControllerNode(Node):
    def __init__(self, stop):
        super().__init__('controller')
        self.stop = stop
        d = common.descriptor
        common.declare_model(self, read_only=False)
        self.declare_parameter('sample_rate', 5000.0, d('sample rate the observer is '
                                                        'discretised for [Hz]', True))
        for name, text in (('controller_poles', 'controller pole pair [re, im] (re +- im i)'),
                           ('observer_poles', 'observer pole pair [re, im]'),
                           ('N', 'controller gain [n1, n2], ubar = N xhat'),
                           ('L', 'observer gain [l1, l2]')):
            self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, d(text))
        self.declare_parameter('compensation', 'switch', d('friction compensation: switch or '
                                                           'none'))
        self.declare_parameter('torque_limit', math.inf, d('|u| limit [N m]; inf: none'))
        self.declare_parameter('initial_estimate', [3.0, 0.0],
                               d('xhat(0) = [xhat1 rad, xhat2 rad/s]', True))
        self.declare_parameter('busy_poll', True,
                               d('poll for samples instead of sleeping (faster replies, one '
                                 'core busy)', True))
        self.declare_parameter('encoder_timeout', 0.5, d('s without samples before the '
                                                         'controller holds zero torque'))
        self.declare_parameter('reply_delay', 0.0, d('s each reply is held before it is '
                                                     'published (realtime only)', True))
        common.refuse_unknown_parameters(self)

        given = {name: common.optional_array(self, name) for name in GAIN_KEYS}
        given = {k: v for k, v in given.items() if v is not None}
        base = ControllerSettings(params=common.model_from(self),
                                  sample_rate=self.get_parameter('sample_rate').value)
        if not given:
            given = {'N': list(base.gains.N), 'L': list(base.gains.L)}
        self.settings = base.updated({
            **given, 'compensation': self.get_parameter('compensation').value,
            'torque_limit': self.get_parameter('torque_limit').value})
        self.encoder_timeout = common.finite_positive(
            'encoder_timeout', self.get_parameter('encoder_timeout').value)
        self.initial_estimate = list(self.get_parameter('initial_estimate').value)
        self.reply_delay = float(self.get_parameter('reply_delay').value)
        if not (math.isfinite(self.reply_delay) and self.reply_delay >= 0):
            raise ModelError(f'reply_delay must be a finite number of seconds >= 0, got '
                             f'{self.reply_delay}')
        self.delayed = deque()          # (perf_counter time due, reply) held by reply_delay
        self.core = DiscreteController(self.settings, self.initial_estimate)
        self.core.torque()                      # compiles the friction kernel now, not in the loop
        self.set_parameters(self._gain_parameters(self.settings))
        self.half_sample_ns = round(0.5e9 / self.settings.sample_rate)
        self.lockstep = bool(self.get_parameter('use_sim_time').value)

        self.torque_pub = self.create_publisher(JointState, contract.COMMAND, common.DATA_QOS)
        self.estimate_pub = self.create_publisher(JointState, contract.ESTIMATE, common.DATA_QOS)
        self.config_pub = self.create_publisher(String, contract.CONFIG, common.CONFIG_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.rate = RateCheck(self.settings.sample_rate)
        self.hold = False               # the samples' rate disagrees: zero torque
        self.rate_repeat_at = math.inf
        self.inbox = common.Inbox(self, JointState, contract.JOINT_STATES, self._on_sample,
                                  lockstep=self.lockstep,
                                  busy_poll=bool(self.get_parameter('busy_poll').value))
        self.pending = None
        self.derived = set()
        self.add_pre_set_parameters_callback(self._pre_set)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.executor_ = common.events_executor(self)

        self.last_ns = None
        self.last_reply = None
        self.last_wall = None
        self.silent = False
        self.publish_config(stamp_ns=None)
        self.get_logger().info(self.describe())

    # ------------------------------------------------------------------ parameters
    @staticmethod
    def _gain_parameters(settings: ControllerSettings) -> list[Parameter]:
        return [Parameter('N', value=[float(v) for v in settings.gains.N]),
                Parameter('L', value=[float(v) for v in settings.gains.L]),
                Parameter('controller_poles', value=[float(v) for v in settings.controller_poles]),
                Parameter('observer_poles', value=[float(v) for v in settings.observer_poles])]

    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        """Complete a gain change with the other form (poles <-> gains), if it can be computed."""
        names = {p.name for p in params}
        values = {p.name: p.value for p in params}
        try:
            model = self.settings.updated({k: values[k] for k in MODEL_KEYS if k in values}).params
        except (ModelError, TypeError, ValueError):
            return params                       # on_set reports the reason
        out = list(params)
        self.derived = set()
        for poles_key, gain_key, place, poles_of in POLE_FORMS:
            try:
                if poles_key in names and gain_key not in names:
                    derived = Parameter(gain_key, value=[float(v) for v in
                                                         place(values[poles_key], model)])
                elif gain_key in names and poles_key not in names:
                    pair = poles_of([float(v) for v in values[gain_key]], model)
                    derived = Parameter(poles_key, value=[float(v) for v in pair])
                elif not ({poles_key, gain_key} & names) and set(MODEL_KEYS) & names:
                    current = getattr(self.settings.gains, gain_key)
                    derived = Parameter(poles_key, value=[float(v) for v in
                                                          poles_of(current, model)])
                else:
                    continue
            except (ModelError, TypeError, ValueError):
                continue                        # invalid: on_set rejects it with the reason
            out.append(derived)
            self.derived.add(derived.name)
        return out

    def _on_set(self, params: list[Parameter]):
        changes = {p.name: p.value for p in params if p.name in RUNTIME_KEYS}
        for p in params:
            if p.name in ('controller_poles', 'observer_poles', 'N', 'L'):
                if p.type_ != Parameter.Type.DOUBLE_ARRAY:
                    return common.reject(f'{p.name} must be an array of 2 doubles')
                changes[p.name] = list(p.value)
            elif p.name == 'encoder_timeout':
                try:
                    common.finite_positive('encoder_timeout', p.value)
                except ValueError as err:
                    return common.reject(str(err))
        for name in self.derived:          # computed by _pre_set from the other form
            changes.pop(name, None)
        self.derived = set()
        try:
            self.pending = self.settings.updated(changes) if changes else None
        except (ModelError, TypeError, ValueError) as err:
            self.pending = None
            self.derived = set()
            self.get_logger().warning(f'rejected parameter change: {err}')
            return common.reject(str(err))
        return common.accept()

    def _post_set(self, params: list[Parameter]) -> None:
        for p in params:
            if p.name == 'encoder_timeout':
                self.encoder_timeout = float(p.value)
        if self.pending is None:
            return
        self.settings, self.pending = self.pending, None
        self.core.settings = self.settings
        stamp = None if self.last_ns is None else self.last_ns + self.half_sample_ns
        self.publish_config(stamp)
        self.get_logger().info(self.describe(stamp))

    def describe(self, stamp_ns=None) -> str:
        s = self.settings
        cp, op = s.controller_poles, s.observer_poles
        when = '' if stamp_ns is None else f' from t = {stamp_ns * 1e-9:.6g} s'
        return (f'gains{when}: N = [{s.gains.N[0]:.6g}, {s.gains.N[1]:.6g}], '
                f'L = [{s.gains.L[0]:.6g}, {s.gains.L[1]:.6g}] (poles {cp[0]:.4g} +- '
                f'{abs(cp[1]):.4g}i, {op[0]:.4g} +- {abs(op[1]):.4g}i), compensation '
                f'{s.compensation}, torque limit {s.torque_limit:g} N m')

    def publish_config(self, stamp_ns) -> None:
        doc = self.settings.as_config()
        if stamp_ns is not None:
            doc['stamp'] = stamp_ns * 1e-9
        self.config_pub.publish(String(data=yaml.safe_dump(doc, sort_keys=False)))

    # ------------------------------------------------------------------ the loop
    def _on_sample(self, data, _received: float | None = None) -> None:
        try:
            stamp, x1 = wire.read_sample(data)
        except ValueError as err:
            self.get_logger().warning(f'ignoring a sample: {err}', throttle_duration_sec=1.0)
            return
        self.last_wall = time.monotonic()
        if self.silent:
            self.silent = False
            self.get_logger().info('encoder samples are arriving again')
        if self.last_ns is not None and stamp <= self.last_ns:
            if stamp == self.last_ns:
                self.torque_pub.publish(self.last_reply)     # the plant asked again
                return
            self.get_logger().warning(
                f'sample time went back from {self.last_ns * 1e-9:.6g} s to {stamp * 1e-9:.6g} s:'
                f' a new run, the observer starts again from initial_estimate')
            self.core.reset(self.initial_estimate)
            self.rate.restart()
        elif self.last_ns is not None and self.rate.spacing(stamp - self.last_ns):
            self.rate_judged()
        if not math.isfinite(x1):
            self.get_logger().warning('sample without a finite position: ignored')
            return
        u, xhat1, xhat2 = self.core.update(x1, self.hold)
        reply = wire.command(stamp, u)
        if self.reply_delay > 0 and not self.lockstep:
            self.delayed.append((time.perf_counter() + self.reply_delay, reply))
        else:
            self.torque_pub.publish(reply)
        self.estimate_pub.publish(wire.estimate(stamp, xhat1, xhat2))
        self.last_ns, self.last_reply = stamp, reply

    def publish_due(self) -> float:
        """Publish the held replies that are due; return the s until the next one (or a spin)."""
        if not self.delayed:
            return common.SPIN_TIMEOUT
        now = time.perf_counter()
        while self.delayed and self.delayed[0][0] <= now:
            self.torque_pub.publish(self.delayed.popleft()[1])
        return self.delayed[0][0] - now if self.delayed else common.SPIN_TIMEOUT

    def rate_judged(self) -> None:
        """Act on a new verdict on the samples' rate: hold zero torque (ERROR) or go on (OK)."""
        held, self.hold = self.hold, not self.rate.agrees
        if self.hold:
            self.get_logger().error(self.rate_message())
        else:
            self.get_logger().info(self.rate_message() + (': control goes on' if held else ''))
        self.publish_rate_status()

    def rate_message(self) -> str:
        """Return the verdict in words, naming both rates [Hz]."""
        r = self.rate
        if self.hold:
            return (f"samples arrive at {r.measured:.6g} Hz, but sample_rate (the observer's "
                    f'step) is {r.sample_rate:g} Hz: holding zero torque until they agree')
        return f'samples arrive at {r.measured:.6g} Hz, as sample_rate {r.sample_rate:g} Hz says'

    def publish_rate_status(self) -> None:
        """Publish the rate verdict on /diagnostics (ERROR while holding zero torque, else OK)."""
        level = DiagnosticStatus.ERROR if self.hold else DiagnosticStatus.OK
        values = {'measured_rate': f'{self.rate.measured:.6g}',
                  'sample_rate': f'{self.rate.sample_rate:g}', 'holding_zero_torque': self.hold}
        self.diag_pub.publish(common.diagnostic(self, RATE_STATUS, level, self.rate_message(),
                                                values))
        self.rate_repeat_at = time.monotonic() + RATE_REPEAT if self.hold else math.inf

    def check_encoder(self) -> None:
        if self.last_wall is None or self.silent:
            return
        if time.monotonic() - self.last_wall > self.encoder_timeout:
            self.silent = True
            if self.lockstep:
                self.get_logger().warning(
                    f'no encoder samples for {self.encoder_timeout:g} s: holding zero torque '
                    f'(lockstep: the plant is stopped, nothing to send)')
            else:
                self.torque_pub.publish(wire.command(self.last_ns, 0.0))
                self.get_logger().warning(
                    f'no encoder samples for {self.encoder_timeout:g} s: holding zero torque')

    def run(self) -> int:
        while not self.stop:
            self.inbox.serve(self.executor_, min(self.publish_due(), common.SPIN_TIMEOUT))
            self.publish_due()
            self.check_encoder()
            if self.hold and time.monotonic() >= self.rate_repeat_at:
                self.publish_rate_status()
        return 0

    def close(self) -> None:
        common.linger(self, (self.torque_pub, self.estimate_pub, self.config_pub))
        self.inbox.destroy()


def main(args=None) -> int:
    return common.run(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
