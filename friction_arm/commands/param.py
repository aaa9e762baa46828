"""
``friction-arm param get|set|list NODE [NAME] [VALUE]``: a node's parameters at runtime.

The ``ros2 param`` tools are not in the pip wheels; this does the same through
rclpy's :class:`~rclpy.parameter_client.AsyncParameterClient`, on the domain of
``ROS_DOMAIN_ID`` (or ``--domain-id``). VALUE is YAML (``0.5``, ``[-7, 3]``,
``none``, ``true``) and is converted to the parameter's declared type
(integers to doubles, lists to double arrays), so ``param set controller
controller_poles "[-7, 3]"`` works. A rejected change prints the node's
reason and exits with code 2.
"""

from __future__ import annotations

import math
import time

import yaml

from ..cli import CommandError


def _python_value(value):
    from rclpy.parameter import parameter_value_to_python

    v = parameter_value_to_python(value)
    if hasattr(v, 'tolist'):
        v = v.tolist()
    elif isinstance(v, (list, tuple)):
        v = list(v)
    return v


def _format(value) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return '[' + ', '.join(_format(v) for v in value) + ']'
    return str(value)


def coerce(text: str, type_id: int):
    """
    Convert the YAML ``text`` to a value of ROS parameter type ``type_id``.

    Raise CommandError if it cannot be converted.
    """
    from rcl_interfaces.msg import ParameterType as T

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text

    def number(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CommandError(f'{text!r} is not a number')
        return float(v)
    if type_id == T.PARAMETER_DOUBLE:
        if isinstance(value, str) and value.strip().lower() in ('inf', '+inf', '-inf', 'nan'):
            return float(value)
        return number(value)
    if type_id == T.PARAMETER_INTEGER:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CommandError(f'{text!r} is not an integer')
        return value
    if type_id == T.PARAMETER_BOOL:
        if not isinstance(value, bool):
            raise CommandError(f'{text!r} is not true or false')
        return value
    if type_id == T.PARAMETER_STRING:
        return text if not isinstance(value, str) else value
    if type_id == T.PARAMETER_DOUBLE_ARRAY:
        if not isinstance(value, list):
            raise CommandError(f'{text!r} is not a list of numbers, e.g. [-7, 3]')
        out = []
        for v in value:
            if isinstance(v, str) and v.strip().lower() in ('nan', 'inf', '-inf', '.nan'):
                out.append(float(v))
            else:
                out.append(number(v))
        return out
    if type_id == T.PARAMETER_INTEGER_ARRAY:
        if not isinstance(value, list) or not all(isinstance(v, int) and not isinstance(v, bool)
                                                  for v in value):
            raise CommandError(f'{text!r} is not a list of integers')
        return value
    if type_id == T.PARAMETER_STRING_ARRAY:
        if not isinstance(value, list):
            raise CommandError(f'{text!r} is not a list')
        return [str(v) for v in value]
    if type_id == T.PARAMETER_BOOL_ARRAY:
        if not isinstance(value, list) or not all(isinstance(v, bool) for v in value):
            raise CommandError(f'{text!r} is not a list of true/false')
        return value
    return value


class Session:
    """
    A context and node of this command's own on ``domain_id`` (None: ROS_DOMAIN_ID).

    It waits up to ``timeout`` s for node ``node_name``'s parameter services
    (CommandError, one line, when they do not come); ``node`` and ``executor``
    serve any other client too (``friction-arm goto``, ``trajectory``).
    """

    def __init__(self, node_name: str, domain_id, timeout: float):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient

        self.rclpy = rclpy
        self.context = rclpy.Context()
        kwargs = {} if domain_id is None else {'domain_id': int(domain_id)}
        rclpy.init(context=self.context,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO, **kwargs)
        self.node = rclpy.create_node(f'friction_arm_param_{int(time.time() * 1000) % 100000}',
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.timeout = timeout
        self.target = node_name if node_name.startswith('/') else f'/{node_name}'
        self.client = AsyncParameterClient(self.node, self.target)
        domain = self.context.get_domain_id()
        end = time.monotonic() + timeout
        while not self.client.services_are_ready():
            if time.monotonic() > end:
                self.close()
                raise CommandError(f'node {self.target} not found (no parameter services within '
                                   f'{timeout:g} s on ROS domain {domain})')
            self.executor.spin_once(timeout_sec=0.05)

    def wait(self, future):
        end = time.monotonic() + self.timeout
        while not future.done():
            if time.monotonic() > end:
                raise CommandError(f'no answer from {self.target} within {self.timeout:g} s')
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def param_list(session) -> dict:
    names = sorted(session.wait(session.client.list_parameters()).result.names)
    values = session.wait(session.client.get_parameters(names)).values
    return {n: _python_value(v) for n, v in zip(names, values)}


def param_get(session, name):
    from rcl_interfaces.msg import ParameterType

    values = session.wait(session.client.get_parameters([name])).values
    if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
        raise CommandError(f'{session.target} has no parameter {name}')
    return _python_value(values[0])


def param_set(session, name, text):
    from rclpy.parameter import Parameter

    described = session.wait(session.client.describe_parameters([name])).descriptors
    if not described or not described[0].name:
        raise CommandError(f'{session.target} has no parameter {name}')
    value = coerce(text, described[0].type)
    result = session.wait(session.client.set_parameters([Parameter(name, value=value)])).results[0]
    if not result.successful:
        raise CommandError(f'{session.target} rejected {name} = {_format(value)}: '
                           f"{result.reason or 'no reason given'}")
    return value


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        'param', help="get, set or list a running node's parameters",
        description="Runtime parameters of a node (like ros2 param), through rclpy's parameter "
                    'client on ROS_DOMAIN_ID (or --domain-id).')
    parser.add_argument('action', choices=('get', 'set', 'list'))
    parser.add_argument('node', help='node name, e.g. controller')
    parser.add_argument('name', nargs='?', help='parameter (get, set)')
    parser.add_argument('value', nargs='?', help='new value as YAML (set), e.g. "[-7, 3]"')
    parser.add_argument('--domain-id', type=int, help='ROS domain (default: ROS_DOMAIN_ID)')
    parser.add_argument('--timeout', type=float, default=10.0,
                        help='s to wait for the node (10)')
    parser.set_defaults(func=run)


def run(args) -> int:
    if args.action in ('get', 'set') and not args.name:
        raise CommandError(f'param {args.action} needs a parameter NAME')
    if args.action == 'set' and args.value is None:
        raise CommandError('param set needs a VALUE')
    if args.action == 'list' and args.name:
        raise CommandError('param list takes no NAME')
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CommandError(f'--timeout must be positive, got {args.timeout}')
    session = Session(args.node, args.domain_id, args.timeout)
    try:
        if args.action == 'list':
            for name, value in param_list(session).items():
                print(f'{name}: {_format(value)}')
        elif args.action == 'get':
            print(_format(param_get(session, args.name)))
        else:
            value = param_set(session, args.name, args.value)
            print(f'set {session.target} {args.name} = {_format(value)}')
    finally:
        session.close()
    return 0
