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
import difflib
import sys
import time
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from vabh_core import params as vp

from ..clients import answered, cli_node

TYPE_NAMES = {ParameterType.PARAMETER_BOOL: "bool", ParameterType.PARAMETER_INTEGER: "integer",
              ParameterType.PARAMETER_DOUBLE: "double", ParameterType.PARAMETER_STRING: "string",
              ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
              ParameterType.PARAMETER_BOOL_ARRAY: "bool array",
              ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
              ParameterType.PARAMETER_DOUBLE_ARRAY: "double array",
              ParameterType.PARAMETER_STRING_ARRAY: "string array"}


SET_TIMEOUT_S = 60.0


def _read(ex: Any, call: Any, timeout_s: float = 10.0) -> Any:
    """A read of the parameter services, asked again while unanswered (clients.answered)."""
    r = answered(ex, call, timeout_s=timeout_s)
    if r is None:
        raise TimeoutError("no answer from the parameter service")
    return r


def _wait(ex: Any, fut: Any, timeout_s: float = 10.0) -> Any:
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


VABH_SPECS = {**vp.CONTROLLER_SPECS, **vp.SAFETY_SPECS, **vp.PLANT_SPECS}
DISCOVERY_S = 10.0  # the longest wait for the graph to show the node
SETTLED_S = 1.0     # the graph unchanged this long, with other nodes in it: it is complete


def find_node(node: Any, ex: Any, name: str) -> tuple[bool, list[str]]:
    """Whether ``name`` is in the ROS graph, and the names seen. Waits for discovery:
    until the node shows, or the graph (with other nodes in it) has not changed for
    ``SETTLED_S``, or ``DISCOVERY_S`` have passed."""
    start = time.monotonic()
    seen: list[str] = []
    changed = start
    while time.monotonic() - start < DISCOVERY_S:
        ex.spin_once(timeout_sec=0.05)
        now = sorted({n for n in node.get_node_names() if n != node.get_name()})
        if name in now:
            return True, now
        if now != seen:
            seen, changed = now, time.monotonic()
        elif seen and time.monotonic() - changed > SETTLED_S:
            break
    return False, seen


def check_value(name: str, v: Any, desc: ParameterDescriptor, *, vabh_node: bool) -> str | None:
    """Why ``v`` would be refused, in the words of a params file, before asking the node.

    vabh's own parameters are checked by their spec (type, range with unit); any
    other node's by its descriptor's type and range.
    """
    spec = VABH_SPECS.get(name) if vabh_node else None
    if spec is not None:
        try:
            spec.check(name, v)
        except vp.ParamsError as exc:
            return str(exc)
        return None
    want = TYPE_NAMES.get(desc.type)
    got = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
           float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}.get(type(v))
    if want and got is not None and got != desc.type and not desc.dynamic_typing:
        return f"{name}: expected a {want}, got {v!r} (a {TYPE_NAMES[got]})"
    for r in (*desc.floating_point_range, *desc.integer_range):
        if isinstance(v, int | float) and not isinstance(v, bool) \
                and not r.from_value <= v <= r.to_value:
            return f"{name}: {v!r} is outside its range {r.from_value:g} .. {r.to_value:g}"
    return None


def main(action: str, node_name: str, name: str | None, value: str | None) -> int:
    try:
        with cli_node("vabh_param") as (node, ex):
            return _run(node, ex, action, node_name, name, value)
    except TimeoutError as exc:
        print(f"vabh: error: {exc}", file=sys.stderr)
        return 2


def _run(node: Any, ex: Any, action: str, node_name: str, name: str | None,
         value: str | None) -> int:
    target = node_name.lstrip("/")
    client = AsyncParameterClient(node, target)
    found, seen = find_node(node, ex, target)
    # the graph can lag behind a busy node's services: ask them before giving up
    if not found and not client.wait_for_services(timeout_sec=2.0):
        near = difflib.get_close_matches(target, seen, n=1)
        hint = f"; did you mean {near[0]}?" if near else ""
        print(f"vabh: error: no node {node_name} in ROS domain "
              f"{_domain()} of this network namespace{hint} "
              f"(nodes seen: {', '.join(seen) or 'none'})", file=sys.stderr)
        return 2
    if not client.wait_for_services(timeout_sec=10.0):
        print(f"vabh: error: node {node_name} has no parameter services",
              file=sys.stderr)
        return 2
    names = sorted(_read(ex, client.list_parameters).result.names)
    if action == "list":
        print("\n".join(names))
        return 0
    if not name:
        print("vabh: error: a parameter NAME is needed", file=sys.stderr)
        return 2
    if name not in names:
        near = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
        near = [n for n in near if difflib.SequenceMatcher(None, name, n).ratio()
                >= difflib.SequenceMatcher(None, name, near[0]).ratio() - 0.1]
        hint = (f"; did you mean {' or '.join(near)}?" if near else
                f" ({len(names)} parameters: vabh param list {node_name})")
        print(f"vabh: error: {node_name} has no parameter {name!r}{hint}", file=sys.stderr)
        return 1
    if action == "get":
        values = _read(ex, lambda: client.get_parameters([name])).values
        print(parameter_value_to_python(values[0]))
        return 0
    desc = _read(ex, lambda: client.describe_parameters([name])).descriptors[0]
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
    why = check_value(name, v, desc, vabh_node=target in vp.NODE_SPECS)
    if why is not None:
        print(f"refused: {why}")
        return 1
    # the set's own reply path answered first (an empty set, asked again like a read:
    # clients.parameters_answer), then the set, once: synthesized and checked by the node
    # before it answers, seconds on a busy core
    _read(ex, lambda: client.set_parameters([]))
    res = _wait(ex, client.set_parameters([Parameter(name, value=v)]),
                timeout_s=SET_TIMEOUT_S).results[0]
    if not res.successful:
        print(f"refused: {res.reason}")
        return 1
    print("set")
    return 0


def _domain() -> str:
    import os

    return os.environ.get("ROS_DOMAIN_ID", "0")
