"""``vabh param list|get|set|describe NODE [NAME [VALUE]]``: the standard
parameter services from the command line, for installs without the ``ros2`` CLI.

VALUE is parsed as YAML (``true``, ``20``, ``2.0e+9``, ``[1, 2]``), as
``ros2 param set`` does, and ``nan``/``inf`` as floats (the node refuses them).
It is converted to the parameter's declared type where that is exact (``60000``
for a double, ``20.0`` for an integer), and the tool says so. An unknown NAME
lists the node's parameters. A refused set prints the node's reason and exits 1.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Any

import rclpy
import rclpy.executors
import yaml
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

TYPE_NAMES = {ParameterType.PARAMETER_BOOL: "bool", ParameterType.PARAMETER_INTEGER: "integer",
              ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_STRING: "string",
              ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
              ParameterType.PARAMETER_BOOL_ARRAY: "bool array",
              ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
              ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
              ParameterType.PARAMETER_STRING_ARRAY: "string array"}


def _wait(ex: rclpy.executors.Executor, fut: Any, timeout_s: float = 10.0) -> Any:
    ex.spin_until_future_complete(fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError("no answer from the parameter service")
    return fut.result()


def convert(value: Any, declared: int) -> tuple[Any, str | None]:
    """``value`` in the declared type where the conversion is exact, and a note if converted.

    Examples
    --------
    >>> convert(60000, ParameterType.PARAMETER_DOUBLE)
    (60000.0, '60000 converted to 60000.0 (double)')
    >>> convert(2.5, ParameterType.PARAMETER_INTEGER)
    (2.5, None)
    """
    new = value
    if declared == ParameterType.PARAMETER_DOUBLE and type(value) is int:
        new = float(value)
    elif (declared == ParameterType.PARAMETER_INTEGER and isinstance(value, float)
          and value.is_integer()):
        new = int(value)
    elif declared == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list) and all(
            type(v) in (int, float) for v in value):
        new = [float(v) for v in value]
    if new is value:
        return value, None
    return new, f"{value!r} converted to {new!r} ({TYPE_NAMES[declared]})"


def describe(d: ParameterDescriptor) -> str:
    """The descriptor as a few readable lines (type, range, read-only, description)."""
    lines = [f"{d.name}", f"  type: {TYPE_NAMES.get(d.type, 'not set')}"]
    if d.description:
        lines.append(f"  description: {d.description}")
    for r in (*d.floating_point_range, *d.integer_range):
        lines.append(f"  range: {r.from_value:g} .. {r.to_value:g}"
                     + (f" step {r.step:g}" if r.step else ""))
    if d.additional_constraints:
        lines.append(f"  constraints: {d.additional_constraints}")
    lines.append(f"  read only: {'yes' if d.read_only else 'no'}")
    return "\n".join(lines)


def main(action: str, node_name: str, name: str | None, value: str | None) -> int:
    rclpy.init()
    node = rclpy.create_node("vabh_param")
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(node)
    client = AsyncParameterClient(node, node_name.lstrip("/"))
    try:
        if not client.wait_for_services(timeout_sec=10.0):
            print(f"vabh: error: node {node_name} not found (no parameter services)",
                  file=sys.stderr)
            return 2
        names = sorted(_wait(ex, client.list_parameters()).result.names)
        if action == "list":
            print("\n".join(names))
            return 0
        if not name:
            print("vabh: error: a parameter NAME is needed", file=sys.stderr)
            return 2
        if name not in names:
            print(f"vabh: error: {node_name} has no parameter {name!r}; its parameters:\n  "
                  + "\n  ".join(names), file=sys.stderr)
            return 1
        if action == "get":
            values = _wait(ex, client.get_parameters([name])).values
            print(parameter_value_to_python(values[0]))
            return 0
        desc = _wait(ex, client.describe_parameters([name])).descriptors[0]
        if action == "describe":
            print(describe(desc))
            return 0
        if value is None:
            print("vabh: error: set needs a VALUE", file=sys.stderr)
            return 2
        v = yaml.safe_load(value)
        if isinstance(v, str):
            with contextlib.suppress(ValueError):  # "nan", "inf": YAML leaves them strings
                v = float(v)
        v, note = convert(v, desc.type)
        if note:
            print(f"note: {note}")
        res = _wait(ex, client.set_parameters([Parameter(name, value=v)])).results[0]
        if not res.successful:
            print(f"refused: {res.reason}")
            return 1
        print("set")
        return 0
    except TimeoutError as exc:
        print(f"vabh: error: {exc}", file=sys.stderr)
        return 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
