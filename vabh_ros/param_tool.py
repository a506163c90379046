"""``vabh param list|get|set NODE [NAME [VALUE]]``: the standard parameter
services from the command line, for installs without the ``ros2`` CLI.

VALUE is parsed as YAML (``true``, ``20``, ``2.0e+9``, ``[1, 2]``), as
``ros2 param set`` does, and ``nan``/``inf`` as floats (the node refuses them).
A refused set prints the node's reason and exits 1.
"""

from __future__ import annotations

import contextlib
import sys

import rclpy
import rclpy.executors
import yaml
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient


def _wait(ex, fut, timeout_s: float = 10.0):
    ex.spin_until_future_complete(fut, timeout_sec=timeout_s)
    if not fut.done():
        raise TimeoutError("no answer from the parameter service")
    return fut.result()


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
        if action == "list":
            names = sorted(_wait(ex, client.list_parameters()).result.names)
            print("\n".join(names))
            return 0
        if not name:
            print("vabh: error: a parameter NAME is needed", file=sys.stderr)
            return 2
        if action == "get":
            values = _wait(ex, client.get_parameters([name])).values
            if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
                print(f"vabh: error: {node_name} has no parameter {name}", file=sys.stderr)
                return 1
            print(parameter_value_to_python(values[0]))
            return 0
        if value is None:
            print("vabh: error: set needs a VALUE", file=sys.stderr)
            return 2
        v = yaml.safe_load(value)
        if isinstance(v, str):
            with contextlib.suppress(ValueError):  # "nan", "inf": YAML leaves them strings
                v = float(v)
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
