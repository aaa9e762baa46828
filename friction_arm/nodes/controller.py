"""
``controller``: the observer-based controller with friction compensation.

For every ``/arm/joint_states`` sample it publishes the torque
(``/arm/joint_command``, effort [u], stamped with the sample's time: the
sample it answers) computed from its estimate, with the reference it
regulated to (position [y_d rad], velocity [dy_d/dt rad/s]), and the
estimate itself (``/arm/state_estimate``, stamped the same), then advances the
observer with the sample (:class:`friction_arm.model.controller.DiscreteController`,
exact ZOH discretisation for ``sample_rate``).

Where the arm goes: the reference x_d(t) (:class:`friction_arm.model.reference.Reference`),
evaluated at each sample's stamp (in seconds: the stamp [ns] / 1e9, on the
samples' clock: simulated time in lockstep, wall-clock seconds in realtime).
It starts as the parameter ``setpoint`` [rad] (0), held. Setting ``setpoint``
at runtime holds the new value from the next sample on (a step). A
``trajectory_msgs/JointTrajectory`` on ``/arm/joint_trajectory`` replaces the
running reference as ros2_controllers' joint_trajectory_controller takes one:
``joint_names`` must be ``["arm"]`` (a joint it does not move is refused, as
joint_trajectory_controller refuses one); ``header.stamp`` 0 means "start
now", points then count from the next sample the controller computes,
another stamp is a time on the samples' clock that the points count from;
``time_from_start`` strictly increasing; position-only points are joined by
straight lines, points with velocities by cubic splines; the trajectory
starts from the reference in force at the next sample (no jump, unless a
point lies at that sample itself), points already past are dropped
(joint_trajectory_controller would jump onto the segment in progress
instead), and after the last point its position is held (a
trajectory with velocities must end at rest). It takes over at the next
sample; one that arrives before that replaces the one waiting. Refused,
the reference in force kept, each with a one-line reason on the log (WARN)
and on ``/diagnostics`` (status "friction_arm: reference", level WARN, the
reason in its message): no points, times that do not increase, a NaN or an
infinite value, a joint other than ``arm``, a position outside the parameter
``position_limits`` ([lo, hi] rad, read only, default [-inf, inf]: none) at a
point or between points (a cubic's overshoot),
velocities on some points only, a last velocity other than 0, accelerations
or efforts (not followed), and a trajectory that ends before it would start;
a ``setpoint`` that is NaN, infinite or outside the limits is rejected
likewise (and the parameter keeps its value). An accepted trajectory or set
point gets the status at level OK, with ``source`` (trajectory or setpoint),
``start`` (the sample it takes over at [s]), ``end`` (its last point's time
[s]) and ``points``; ``friction-arm goto`` and ``friction-arm trajectory``
wait on it. A new run (sample time going back) holds ``setpoint`` again.
``position_limits`` is read only: it belongs to how the rig is set up, and a
change under a running trajectory would leave that outside. Per sample the
reference costs a look at the waiting slot and one
:meth:`~friction_arm.model.reference.Reference.at` (a bisection over the
pieces left: those that ended are dropped when a trajectory takes over).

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
from trajectory_msgs.msg import JointTrajectory
import yaml

from . import common, wire
from ..bags import contract
from ..model.controller import (
    ControllerSettings, DiscreteController, GAIN_KEYS, MODEL_KEYS, RateCheck, RUNTIME_KEYS
)
from ..model.gains import controller_gain, controller_poles, observer_gain, observer_poles
from ..model.params import ModelError
from ..model.reference import check_setpoint, Point, position_limits, Reference

POLE_FORMS = (('controller_poles', 'N', controller_gain, controller_poles),
              ('observer_poles', 'L', observer_gain, observer_poles))
RATE_STATUS = 'friction_arm: sample rate'     # its name on /diagnostics
RATE_REPEAT = 1.0         # s (wall) between repeats of the ERROR status while it lasts


def trajectory_points(msg: JointTrajectory) -> tuple[Point, ...]:
    """
    Return the points of a JointTrajectory for joint "arm": (time_from_start [s], rad, rad/s).

    No points: none (refused as empty when checked). ModelError (one line):
    ``joint_names`` other than ["arm"] (a joint this controller does not move,
    refused as joint_trajectory_controller refuses one), a point without one
    position (and, if any, one velocity), accelerations or efforts (not
    followed).
    """
    if not msg.points:
        return ()
    names = list(msg.joint_names)
    unknown = [name for name in names if name != contract.JOINT_NAME]
    if unknown or not names:
        raise ModelError(f'unknown joint(s) {unknown or names}: this controller moves the joint '
                         f"'{contract.JOINT_NAME}' alone")
    points = []
    for k, p in enumerate(msg.points):
        if len(p.positions) != 1 or len(p.velocities) not in (0, 1):
            raise ModelError(f'point {k}: {len(p.positions)} position(s) and '
                             f'{len(p.velocities)} velocities for the one joint')
        if len(p.accelerations) or len(p.effort):
            raise ModelError(f'point {k}: accelerations and efforts are not followed (give '
                             f'positions, or positions and velocities)')
        points.append(Point(p.time_from_start.sec + p.time_from_start.nanosec / 1e9,
                            p.positions[0], p.velocities[0] if len(p.velocities) else None))
    return tuple(points)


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
        self.declare_parameter('setpoint', 0.0, d('the angle held [rad]; set at runtime: a step '
                                                  'to it at the next sample'))
        self.declare_parameter('position_limits', [-math.inf, math.inf],
                               d('[lo, hi] rad that set points and trajectories must keep '
                                 'within', True))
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
        self.period_ns = round(1e9 / self.settings.sample_rate)
        self.lockstep = bool(self.get_parameter('use_sim_time').value)
        self.limits = position_limits(self.get_parameter('position_limits').value)
        setpoint = check_setpoint(self.get_parameter('setpoint').value, self.limits)
        self.reference = Reference.hold(setpoint)
        self.target = (setpoint, 0.0)   # the reference of the last sample [rad, rad/s]
        # (source, points, stamp [s] or None, reference, start [ns]): waits for the next sample
        self.queued = None

        self.torque_pub = self.create_publisher(JointState, contract.COMMAND, common.DATA_QOS)
        self.estimate_pub = self.create_publisher(JointState, contract.ESTIMATE, common.DATA_QOS)
        self.config_pub = self.create_publisher(String, contract.CONFIG, common.CONFIG_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.create_subscription(JointTrajectory, contract.TRAJECTORY, self._on_trajectory, 10)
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
            elif p.name == 'setpoint':
                try:
                    check_setpoint(p.value, self.limits)
                except ModelError as err:
                    self.derived = set()
                    self.refuse('setpoint', str(err))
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
            elif p.name == 'setpoint':
                self.queue('setpoint', (Point(0.0, p.value),), None)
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

    # ------------------------------------------------------------------ the reference
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        # [s], as the samples' stamps are taken: ns / 1e9 (the same time, the same float)
        stamp = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) / 1e9
        try:
            points = trajectory_points(msg)
        except ModelError as err:
            self.refuse('trajectory', str(err))
            return
        self.queue('trajectory', points, stamp or None)

    def next_ns(self, stamp: float | None) -> int:
        """Return the stamp [ns] of the next sample (before the first: ``stamp`` [s], or 0)."""
        if self.last_ns is not None:
            return self.last_ns + self.period_ns
        return round((stamp or 0.0) * 1e9)

    def queue(self, source: str, points, stamp: float | None) -> None:
        """
        Check ``points`` from ``stamp`` [s] (None: the next sample) and queue them, or refuse.

        Either way the verdict goes out at once (:meth:`report`); the queued
        trajectory takes over at the next sample (:meth:`take_queued`).
        """
        start_ns = self.next_ns(stamp)
        start = start_ns / 1e9
        try:
            reference = self.reference.replaced(points, start, stamp, self.limits)
        except ModelError as err:
            self.refuse(source, str(err))
            return
        self.queued = (source, points, stamp, reference, start_ns)
        end = max(start, (start if stamp is None else stamp) + points[-1].time)
        when = 'the first sample' if self.last_ns is None else f't = {start:.15g} s'
        if source == 'setpoint':
            text = f'setpoint {points[0].position:g} rad from {when}'
        else:
            text = (f'trajectory of {len(points)} point(s) accepted: from {when} to '
                    f'{end:.15g} s')
        self.get_logger().info(text)
        self.report(DiagnosticStatus.OK, text, {'source': source, 'start': f'{start:.15g}',
                                                'end': f'{end:.15g}', 'points': len(points)})

    def refuse(self, source: str, reason: str) -> None:
        """Say on the log (WARN) and on /diagnostics that a reference was refused, and why."""
        text = f'{source} refused: {reason}; the reference in force stays'
        self.get_logger().warning(text)
        self.report(DiagnosticStatus.WARN, text, {'source': source})

    def report(self, level: bytes, message: str, values: dict) -> None:
        self.diag_pub.publish(common.diagnostic(self, contract.REFERENCE_STATUS, level, message,
                                                values))

    def take_queued(self, stamp: int) -> None:
        """
        Let the queued trajectory take over at the sample stamped ``stamp`` [ns].

        It was checked from the sample expected then; from another one (the
        first of a run, say) it is made again from there, and refused if it
        now ends before it starts.
        """
        source, points, origin, reference, start_ns = self.queued
        self.queued = None
        if stamp != start_ns:
            try:
                reference = self.reference.replaced(points, stamp / 1e9, origin, self.limits)
            except ModelError as err:
                self.refuse(source, str(err))
                return
        self.reference = reference.since(stamp / 1e9)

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
                f' a new run, the observer starts again from initial_estimate and the '
                f'reference holds setpoint')
            self.core.reset(self.initial_estimate)
            self.rate.restart()
            self.reference = Reference.hold(self.get_parameter('setpoint').value)
        elif self.last_ns is not None and self.rate.spacing(stamp - self.last_ns):
            self.rate_judged()
        if not math.isfinite(x1):
            self.get_logger().warning('sample without a finite position: ignored')
            return
        if self.queued is not None:
            self.take_queued(stamp)
        target = self.reference.at(stamp / 1e9)
        u, xhat1, xhat2 = self.core.update(x1, self.hold, target)
        reply = wire.command(stamp, u, *target)
        if self.reply_delay > 0 and not self.lockstep:
            self.delayed.append((time.perf_counter() + self.reply_delay, reply))
        else:
            self.torque_pub.publish(reply)
        self.estimate_pub.publish(wire.estimate(stamp, xhat1, xhat2))
        self.last_ns, self.last_reply, self.target = stamp, reply, target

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
                self.torque_pub.publish(wire.command(self.last_ns, 0.0, *self.target))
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
