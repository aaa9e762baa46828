"""
``plant``: the true arm, integrated exactly between samples, sampled by its encoder.

Publishes ``/arm/joint_states`` (position = the encoder angle, quantised to
``effects.encoder_resolution``; effort = the torque that acted on the arm over the
sample before) at ``sample_rate`` and applies the latest ``/arm/joint_command``,
held constant.

Two clock modes (``clock_mode``):

- ``lockstep``: simulated time. The plant publishes sample k (and ``/clock``
  every ``clock_period`` of simulated time, at most every MIN_CLOCK_PERIOD of wall
  time), waits for the torque reply, steps
  the arm one sample under it, publishes sample k+1, and so on: one sample per
  torque received, so a run is deterministic and goes as fast as the loop
  can. Before the first sample it waits for ``wait_subscribers`` subscribers
  of the samples and a torque publisher. The torques are subscribed best
  effort and polled (``busy_poll``); if a reply does not come within a second
  the plant sends the same sample again and drops the duplicate answers (the
  controller answers a repeated sample with the same torque). ``pause_at``
  lists simulated times at which the plant stops before
  publishing the sample at that time and sets its parameter ``paused``;
  setting ``paused`` to false goes on. This is how the experiment command
  makes a gain change take effect at an exact sample. ``held`` does the same
  for another node that must decide before the loop goes on (the analyzer
  while it asks the model and cures): true stops before the next sample,
  false goes on; it is no scheduled stop, so ``paused`` stays as it is.
- ``realtime``: wall-clock time. Sample k is taken at start + k / sample_rate
  (and stamped so, on the ROS clock); a command takes effect when it arrives
  (DDS received it: when the plant is busy meanwhile, it catches up as of
  then; the arm is integrated up to that instant under the torque before),
  as on the rig (one that answers a sample older than the command held is
  stale and dropped), and the effort published with a sample is the mean torque on the
  arm over the sample period before it. The plant measures how late it
  publishes each sample and how late each command comes after the sample it
  answers (its ``header.stamp``), against ``late_limit`` and
  ``late_fraction``, and publishes the figures on ``/diagnostics`` (status
  "friction_arm: realtime"; every second for that second, at the end for the
  run; :mod:`friction_arm.bags.timing` says what they mean). No command for
  ``command_timeout`` seconds of run time and the plant applies zero torque,
  as a drive does, and says so (ERROR on its log and on ``/diagnostics``)
  until commands come again.

``duration`` [s] ends the run (0: run until stopped); the node then exits by
itself. ``stats_file`` names a JSON file for the loop rate and the reply
latencies, written at exit.
"""

from __future__ import annotations

import json
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from . import common, wire
from ..bags import contract
from ..bags.timing import COMMAND_TIMEOUT, Figures, LATE_FRACTION, LATE_LIMIT, Limits, STATUS
from ..bags.timing import TimingLog
from ..model.effects import Effects
from ..model.params import ArmParams, ModelError
from ..model.spec import load_model, ModelSpec
from ..sim.sampled import SampledArm
from ..sim.warmup import warm_up_arm

MODES = ('lockstep', 'realtime')
RESEND_AFTER = 1.0        # lockstep: s without a reply before the sample is sent again
REPORT_PERIOD = 1.0       # realtime: s (wall) between timing reports on /diagnostics
# /clock: often enough for rclpy timers under use_sim_time, rarely enough that a polling
# loop (common.Inbox) keeps up with it with one executor turn per SERVICE_PERIOD: every
# CLOCK_PERIOD of simulated time, and at most every MIN_CLOCK_PERIOD of wall time (a lockstep
# loop at 1 kHz runs 5-8 times faster than real time; /clock faster than the controller's
# executor turns queued its parameter and trajectory requests behind it)
CLOCK_PERIOD = 0.01       # s of simulated time
MIN_CLOCK_PERIOD = 2.5 * common.SERVICE_PERIOD


class PlantNode(Node):
    def __init__(self, stop):
        super().__init__('plant')
        self.stop = stop
        d = common.descriptor
        common.declare_model(self, read_only=True)
        self.declare_parameter('initial_state', [3.1, 0.0],
                               d('x(0) = [angle rad, velocity rad/s]', read_only=True))
        self.declare_parameter('sample_rate', 5000.0, d('encoder sample rate [Hz]', True))
        self.declare_parameter('clock_mode', 'lockstep', d('lockstep or realtime', True))
        self.declare_parameter('clock_period', CLOCK_PERIOD,
                               d(f'lockstep: /clock published every this much simulated time '
                                 f'[s], at least {MIN_CLOCK_PERIOD:g}', True))
        self.declare_parameter('start_time', 0.0, d('lockstep: simulated time of sample 0 [s]',
                                                    True))
        self.declare_parameter('duration', 0.0, d('length of the run [s]; 0: until stopped',
                                                  True))
        self.declare_parameter('pause_at', Parameter.Type.DOUBLE_ARRAY,
                               d('lockstep: simulated times [s] to pause at', True))
        self.declare_parameter('paused', False, d('lockstep: paused (set false to go on)'))
        self.declare_parameter('held', False, d('lockstep: held by another node while it '
                                                'decides (set false to go on)'))
        self.declare_parameter('wait_subscribers', 1,
                               d('subscribers of /arm/joint_states to wait for before the '
                                 'first sample', True))
        self.declare_parameter('start_timeout', 60.0,
                               d('s to wait for subscribers before giving up', True))
        self.declare_parameter('busy_poll', True,
                               d('poll for the torque instead of sleeping (faster loop, one '
                                 'core busy)', True))
        self.declare_parameter('stats_file', '', d('JSON file for loop statistics at exit', True))
        self.declare_parameter('late_limit', LATE_LIMIT,
                               d('realtime: a sample published, or a command arriving, later '
                                 'than this after its sample time is late [s]', True))
        self.declare_parameter('late_fraction', LATE_FRACTION,
                               d('realtime: realtime is kept when at most this share of samples '
                                 'and of commands is late (and no command timed out)', True))
        self.declare_parameter('command_timeout', COMMAND_TIMEOUT,
                               d('realtime: s of run time without a command after which the '
                                 'plant applies zero torque', True))
        self.declare_parameter('model_file', '',
                               d('model file (model: and effects:, as explain-gap writes it) '
                                 'giving the arm and its effects instead of model.* and '
                                 'effects.*', True))
        for name, value in Effects().as_dict().items():
            self.declare_parameter(f'effects.{name}', value, d(Effects.description(name), True))
        common.refuse_unknown_parameters(self)

        self.params, self.effects = self._true_arm()
        x0 = list(self.get_parameter('initial_state').value)
        self.rate = common.finite_positive('sample_rate', self.get_parameter('sample_rate').value)
        self.dt = 1.0 / self.rate
        self.mode = self.get_parameter('clock_mode').value
        if self.mode not in MODES:
            raise ModelError(f'clock_mode must be lockstep or realtime, got {self.mode!r}')
        if self.mode == 'realtime' and (self.effects.transport_latency or
                                        self.effects.latency_jitter):
            raise ModelError('effects.transport_latency and latency_jitter act in lockstep; in '
                             "realtime the loop's own latency acts (the bag measures it)")
        clock_period = float(self.get_parameter('clock_period').value)
        if not clock_period >= MIN_CLOCK_PERIOD:
            raise ModelError(f'clock_period must be at least {MIN_CLOCK_PERIOD:g} s, got '
                             f'{clock_period}')
        self.clock_every = max(1, round(clock_period * self.rate))
        self.clock_wall = -math.inf         # perf_counter time [s] of the last /clock
        self.duration = float(self.get_parameter('duration').value)
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise ModelError(f'duration must be >= 0 s, got {self.duration}')
        self.last_k = round(self.duration * self.rate) if self.duration > 0 else None
        pause_at = common.optional_array(self, 'pause_at') or []
        self.pauses = sorted(float(t) for t in pause_at)
        self.wait_subscribers = int(self.get_parameter('wait_subscribers').value)
        self.start_timeout = float(self.get_parameter('start_timeout').value)
        self.stats_file = self.get_parameter('stats_file').value
        self.busy_poll = bool(self.get_parameter('busy_poll').value)
        try:
            limits = Limits(*(float(self.get_parameter(name).value) for name in
                              ('late_limit', 'late_fraction', 'command_timeout')))
        except ValueError as err:
            raise ModelError(str(err)) from None
        self.timing = TimingLog(limits, self.dt)
        warm_up_arm()                            # compile or load the kernels before the loop
        self.arm = SampledArm(ModelSpec(arm=self.params, effects=self.effects), x0)
        self.start_ns = round(float(self.get_parameter('start_time').value) * 1e9)

        self.pub = self.create_publisher(JointState, contract.JOINT_STATES, common.DATA_QOS)
        self.clock_pub = (self.create_publisher(Clock, common.CLOCK, common.CLOCK_QOS)
                          if self.mode == 'lockstep' else None)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.inbox = common.Inbox(self, JointState, contract.COMMAND, self._on_command,
                                  lockstep=self.mode == 'lockstep', busy_poll=self.busy_poll)
        self.add_on_set_parameters_callback(self._on_set)
        self.executor_ = common.events_executor(self)

        self.k = 0                 # index of the sample published last (or about to be)
        self.applied = 0.0         # torque on the arm over the sample before sample k
        self.u_hold = 0.0          # realtime: torque the actuator delivers now
        self.commanded_at = 0.0    # realtime: run time [s] of the last command's arrival
        self.command_stamp = -1    # realtime: the stamp of the sample it answered [ns]
        self.timed_out = False     # realtime: zero torque for want of commands
        self.impulse = 0.0         # realtime: integral of the torque on the arm since the sample
        self.sample = b''          # the sample published last (serialized)
        self.sent_wall = 0.0       # wall time it was published (perf_counter)
        self.replies = []          # lockstep, phase "wait": answers to the sample published last
        self.phase = 'start'       # start -> (wait <-> run) -> done
        self.paused = False
        self.held = False
        self.t_wall0 = None
        self.t_wall1 = None
        if self.effects.active():
            self.get_logger().info(f"plant effects on: {', '.join(self.effects.active())}")

    # ------------------------------------------------------------------ helpers
    def _true_arm(self) -> tuple:
        """
        Return (ArmParams, Effects) of the arm: from ``model_file``, or the parameters.

        With a model file, a model.* or effects.* parameter set to other than
        its default is refused (the shipped config/plant.yaml sets the defaults).
        """
        path = self.get_parameter('model_file').value
        if not path:
            return common.model_from(self), Effects.from_mapping(
                {name: self.get_parameter(f'effects.{name}').value
                 for name in Effects().as_dict()})
        defaults = {**{f'model.{k}': v for k, v in ArmParams().as_dict().items()},
                    **{f'effects.{k}': v for k, v in Effects().as_dict().items()}}
        given = sorted(n for n in defaults if self.get_parameter(n).value != defaults[n])
        if given:
            raise ModelError(f'model_file {path} gives the arm and its effects; do not set '
                             f'{given[0]} too')
        spec = load_model(path)
        return spec.arm, spec.effects

    def stamp_ns(self, k: int) -> int:
        return self.start_ns + round(k * 1e9 / self.rate)

    def publish_sample(self) -> None:
        t_ns = self.stamp_ns(self.k)
        self.sample = wire.sample(t_ns, self.arm.measure(), self.applied)
        self.pub.publish(self.sample)
        self.sent_wall = time.perf_counter()
        if (self.clock_pub is not None and self.k % self.clock_every == 0
                and self.sent_wall >= self.clock_wall + MIN_CLOCK_PERIOD):
            self.clock_pub.publish(Clock(clock=common.ns_to_stamp(t_ns)))
            self.clock_wall = self.sent_wall

    def _on_set(self, params):
        for p in params:
            if p.name in ('paused', 'held'):
                if self.mode != 'lockstep':
                    return common.reject(f'{p.name} applies to lockstep mode only')
                stopped = self.paused or self.held
                setattr(self, p.name, bool(p.value))
                if stopped and not (self.paused or self.held) and self.phase == 'run':
                    self.get_logger().info(f'resuming at t = {self.stamp_ns(self.k) * 1e-9:.6g} s')
                    self.publish_sample()
        return common.accept()

    # ------------------------------------------------------------------ commands
    def _on_command(self, data, received: float | None = None) -> None:
        """Take a command, received at perf_counter time ``received`` [s] (None: now)."""
        now = time.perf_counter() if received is None else min(received, time.perf_counter())
        try:
            stamp, u = wire.read_command(data)
        except ValueError as err:
            self.get_logger().warning(f'ignoring a command: {err}', throttle_duration_sec=1.0)
            return
        if not math.isfinite(u):
            self.get_logger().warning(f'ignoring a non-finite torque {u}')
            u = 0.0
        if self.mode == 'realtime':
            if self.phase == 'run':
                self.timing.reply(now - self.t_wall0 - (stamp - self.start_ns) * 1e-9)
                self.take_samples(now)
                if stamp < self.command_stamp:
                    return            # overtaken by the answer to a later sample: stale
                self.command_stamp = stamp
                self.advance_to(now)
                self.command(u)
            return
        if stamp != self.stamp_ns(self.k):
            return                    # the answer to a sample before, sent twice
        if self.phase == 'wait':
            self.replies.append(u)
            return
        if self.phase != 'run' or self.paused or self.held:
            return
        self.timing.reply(now - self.sent_wall)
        self.step_lockstep(u)

    def step_lockstep(self, u: float) -> None:
        if self.last_k is not None and self.k >= self.last_k:
            self.phase = 'done'
            return
        self.applied = self.arm.step(u, self.dt)
        self.k += 1
        t = self.stamp_ns(self.k) * 1e-9 - self.start_ns * 1e-9
        if self.pauses and t >= self.pauses[0] - 0.25 * self.dt:
            while self.pauses and t >= self.pauses[0] - 0.25 * self.dt:
                self.pauses.pop(0)
            self.paused = True
            self.set_parameters([Parameter('paused', value=True)])
            self.get_logger().info(f'paused at t = {t:.6g} s')
            return
        self.publish_sample()

    # ------------------------------------------------------------------ realtime
    def command(self, u: float) -> None:
        """Take command u [N m], arrived now (the arm is integrated up to now)."""
        self.u_hold = self.arm.actuate(u)
        self.commanded_at = self.arm.stepper.t
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info(f'commands again at t = {self.commanded_at:.6g} s after '
                                   f'{self.timing.timeouts[-1]:.3g} s of zero torque')

    def hold(self, delivered: float, h: float) -> None:
        """Advance the arm h [s] under the delivered torque [N m], adding to the impulse."""
        self.impulse += self.arm.hold(delivered, h) * h

    def advance_to(self, wall: float) -> None:
        """
        Integrate the arm up to wall time ``wall`` under the torque delivered.

        Past ``command_timeout`` after the last command the delivered torque
        is zero (from that instant of run time on) until a command comes.
        """
        target = wall - self.t_wall0
        t = self.arm.stepper.t
        if target - t <= 1e-9:
            return
        if not self.timed_out:
            cutoff = self.commanded_at + self.timing.limits.command_timeout
            if cutoff >= target:
                self.hold(self.u_hold, target - t)
                return
            if cutoff - t > 1e-9:
                self.hold(self.u_hold, cutoff - t)
            self.time_out(max(cutoff, t))
            t = self.arm.stepper.t
        self.hold(0.0, target - t)
        self.timing.extend_timeout(target - t)

    def time_out(self, t: float) -> None:
        """No command for command_timeout: zero torque from run time t [s] on, and say so."""
        self.timed_out = True
        self.u_hold = 0.0
        self.timing.timeout(0.0)
        text = (f'no command for {self.timing.limits.command_timeout * 1e3:g} ms at t = '
                f'{t:.6g} s: applying zero torque until commands come again')
        self.get_logger().error(text)
        self.report(self.timing.figures(time.perf_counter() - self.report_wall, window=True),
                    text)

    def report(self, figures: Figures, message: str | None = None) -> None:
        """Publish ``figures`` on /diagnostics (status STATUS, at their level)."""
        self.diag_pub.publish(common.diagnostic(self, STATUS, bytes([figures.level]),
                                                message or figures.message(),
                                                figures.as_values()))

    def take_samples(self, now: float) -> None:
        """
        Take and publish every sample due at or before wall time ``now`` (perf_counter).

        Each is measured at its own time, the arm integrated up to it under
        the torque delivered; its effort is the mean torque on the arm over
        the period before. A plant that fell behind catches up here, before
        a command that came meanwhile takes effect.
        """
        while self.phase == 'run':
            due = self.t_wall0 + self.k * self.dt
            if now < due:
                return
            self.advance_to(due)
            self.applied = self.impulse / self.dt if self.k else self.arm.on_arm(self.u_hold)
            self.impulse = 0.0
            self.publish_sample()
            self.timing.sample(self.sent_wall - due)
            if self.last_k is not None and self.k >= self.last_k:
                self.phase = 'done'
                return
            self.k += 1

    def run_realtime(self) -> int:
        ex = self.executor_
        if not self.wait_for_peers():
            return 0 if self.stop else 1
        self.get_logger().info(f'realtime at {self.rate:g} Hz from x = {self.arm.x.tolist()}')
        self.t_wall0 = time.perf_counter()
        self.start_ns = self.get_clock().now().nanoseconds
        self.report_wall = self.t_wall0
        self.phase = 'run'
        while not self.stop and self.phase == 'run':
            while self.inbox.serve(ex, 0.0):
                pass                  # what came meanwhile acts from when it was received
            now = time.perf_counter()
            self.take_samples(now)
            if now - self.report_wall >= REPORT_PERIOD:
                self.report(self.timing.figures(now - self.report_wall, window=True))
                self.timing.mark()
                self.report_wall = now
            due = self.t_wall0 + self.k * self.dt
            self.inbox.serve(ex, max(0.0, min(due - time.perf_counter(), common.SPIN_TIMEOUT)))
        self.t_wall1 = time.perf_counter()
        figures = self.timing.figures(self.t_wall1 - self.t_wall0)
        (self.get_logger().info if figures.kept else self.get_logger().error)(figures.message())
        self.report(figures)
        return 0

    # ------------------------------------------------------------------ lockstep
    def wait_for_peers(self) -> bool:
        ex = self.executor_
        t0 = time.monotonic()
        while not self.stop:
            if (self.pub.get_subscription_count() >= self.wait_subscribers
                    and self.inbox.get_publisher_count() >= 1):
                break
            if time.monotonic() - t0 > self.start_timeout:
                self.get_logger().error(
                    f'gave up after {self.start_timeout:g} s: {self.pub.get_subscription_count()} '
                    f'of {self.wait_subscribers} subscribers, '
                    f'{self.inbox.get_publisher_count()} torque publishers')
                return False
            ex.spin_once(timeout_sec=common.SPIN_TIMEOUT)
        settle = time.monotonic() + 0.2          # let the other side match us too
        while not self.stop and time.monotonic() < settle:
            ex.spin_once(timeout_sec=common.SPIN_TIMEOUT)
        return not self.stop

    def send_again(self) -> None:
        """Publish the last sample again, the same bytes: its torque did not come."""
        self.get_logger().warning(f'no torque for the sample at t = '
                                  f'{self.stamp_ns(self.k) * 1e-9:.6g} s: sending it again')
        self.pub.publish(self.sample)
        self.sent_wall = time.perf_counter()

    def reply(self, resend: bool) -> float | None:
        """
        Return the torque answering the sample published last (None if stopped first).

        The sample is sent again right away if ``resend``, and every
        RESEND_AFTER s without an answer: the loop's subscriptions are best
        effort, so a lost message must not stall it. The controller answers a
        repeated sample again; answers whose stamp is not the sample's are
        dropped (:meth:`_on_command`).
        """
        ex = self.executor_
        self.phase = 'wait'
        self.replies = []
        if resend:
            self.send_again()
        while not self.stop and not self.replies:
            if time.perf_counter() - self.sent_wall > RESEND_AFTER:
                self.send_again()
            self.inbox.serve(ex, common.SPIN_TIMEOUT)
        self.phase = 'run'
        return None if self.stop else self.replies[0]

    def run_lockstep(self) -> int:
        ex = self.executor_
        if not self.wait_for_peers():
            return 0 if self.stop else 1
        self.get_logger().info(f'lockstep at {self.rate:g} Hz from x = {self.arm.x.tolist()}')
        self.publish_sample()
        u = self.reply(resend=False)
        if u is None:
            return 0
        self.t_wall0 = time.perf_counter()
        self.step_lockstep(u)
        while not self.stop and self.phase == 'run':
            self.inbox.serve(ex, common.SPIN_TIMEOUT)
            if (not (self.paused or self.held) and self.phase == 'run'
                    and time.perf_counter() - self.sent_wall > RESEND_AFTER):
                u = self.reply(resend=True)
                if u is not None:
                    self.step_lockstep(u)
        self.t_wall1 = time.perf_counter()
        return 0

    def run(self) -> int:
        code = self.run_realtime() if self.mode == 'realtime' else self.run_lockstep()
        if self.phase == 'done' or (self.mode == 'realtime' and not self.stop):
            self.get_logger().info(f'done: {self.k + 1} samples, t = '
                                   f'{(self.stamp_ns(self.k) - self.start_ns) * 1e-9:.6g} s')
        return code

    def stats(self) -> dict:
        """Return the loop's figures for ``stats_file`` (latencies in us)."""
        wall = (self.t_wall1 or time.perf_counter()) - (self.t_wall0 or time.perf_counter())
        samples = self.k
        lat = np.array(self.timing.latency) * 1e6
        out = {'clock_mode': self.mode, 'sample_rate': self.rate, 'samples': samples,
               'wall_time': wall, 'samples_per_second': samples / wall if wall > 0 else None,
               'real_time_factor': samples / self.rate / wall if wall > 0 else None,
               'replies': int(lat.size)}
        if self.mode == 'realtime' and wall > 0:
            figures = self.timing.figures(wall)
            out.update(late_samples=figures.late_samples, late_replies=figures.late_replies,
                       command_timeouts=figures.command_timeouts, realtime_kept=figures.kept,
                       verdict=figures.message())
        if lat.size:
            out['latency_us'] = {f'p{q}': float(np.percentile(lat, q)) for q in (50, 90, 99, 99.9)}
            out['latency_us']['max'] = float(lat.max())
            out['latency_us']['mean'] = float(lat.mean())
        return out

    def close(self) -> None:
        common.linger(self, (self.pub, self.diag_pub))
        if self.stats_file:
            with open(self.stats_file, 'w') as fh:
                json.dump(self.stats(), fh, indent=1)
        self.inbox.destroy()


def main(args=None) -> int:
    return common.run(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
