"""Node parameters from vabh_core's ``Spec`` tables: declared with their ranges and
units, checked, refused with a reason; the command line's ``-p`` and params-file
sections as overrides."""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
import rclpy
import rclpy.exceptions
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from vabh_core import params as vp
from vabh_core.errors import VabhError

from .qos import QOS_PREFIX


class StartupError(VabhError):
    """A node cannot start with the parameters it was given."""


def descriptor(name: str, spec: vp.Spec) -> ParameterDescriptor:
    """ROS parameter descriptor (range, unit, description) from a vabh_core Spec."""
    d = ParameterDescriptor(name=name, description=f"{spec.description}"
                            + (f" [{spec.unit}]" if spec.unit else ""))
    if isinstance(spec.default, bool | str | list):
        return d
    if isinstance(spec.default, int):
        lo = int(spec.lo) if spec.lo is not None else -(2**63)
        hi = int(spec.hi) if spec.hi is not None else 2**63 - 1
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
    else:
        f_lo = float(spec.lo) if spec.lo is not None else -float("inf")
        f_hi = float(spec.hi) if spec.hi is not None else float("inf")
        d.floating_point_range = [FloatingPointRange(from_value=f_lo, to_value=f_hi, step=0.0)]
    return d


def declare(node: Node, specs: dict[str, vp.Spec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their validated values.

    Raises StartupError naming the key for an override of an unknown name or a bad value.
    """
    overrides = node._parameter_overrides
    for name, spec in specs.items():
        ov = overrides.get(name)
        if ov is not None and isinstance(spec.default, float) and type(ov.value) is int:
            overrides[name] = Parameter(name, value=float(ov.value))  # -p x:=2 for a double
        # an empty list has no ROS type of its own: declare it a double array, unset
        default = Parameter.Type.DOUBLE_ARRAY if spec.default == [] else spec.default
        try:
            node.declare_parameter(name, default, descriptor(name, spec))
        except (rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException) as exc:
            raise StartupError(f"{node.get_name()}: {name}: {exc}") from exc
    values = {}
    for name, spec in specs.items():
        try:
            v = node.get_parameter(name).value
        except rclpy.exceptions.ParameterUninitializedException:
            v = spec.default
        try:
            values[name] = spec.check(name, list(v) if isinstance(v, tuple | list | np.ndarray)
                                      else v)
        except vp.ParamsError as exc:
            raise StartupError(f"{node.get_name()}: {exc}") from exc
    return values


def check_overrides(node: Node, known: set[str]) -> None:
    """Refuse parameter overrides (params file, -p) that no spec declares."""
    unknown = sorted(k for k in set(node._parameter_overrides) - known - {"use_sim_time"}
                     if not k.startswith(QOS_PREFIX))
    if unknown:
        raise StartupError(f"{node.get_name()}: unknown parameter(s) {', '.join(unknown)}")


def io_overrides(node: Node) -> list[Parameter]:
    """The overrides a helper node of ``node`` (its message path) must share with it:
    the QoS overrides of the topics it holds, and ``use_sim_time``."""
    return [p for name, p in node._parameter_overrides.items()
            if name.startswith(QOS_PREFIX) or name == "use_sim_time"]


def refused(node: Node, exc: Exception, flat: dict, changes: dict) -> Any:
    """A refused parameter change: logged, and its reason for the caller; an unstable
    loop names the settings it was computed with."""
    from rcl_interfaces.msg import SetParametersResult

    from vabh_core.errors import MarginError, UnstableLoopError

    reason = str(exc)
    if isinstance(exc, UnstableLoopError | MarginError):
        reason = f"{exc} {vp.settings_text(flat, changes)}"
    node.get_logger().warn(f"parameter change refused: {reason}")
    return SetParametersResult(successful=False, reason=reason)


def disabled(node: Node, reason: str) -> None:
    """A controller node's divergence guard has turned its configuration off: the reason
    logged as an error, and the ``enabled`` parameter set to False to follow, from a
    thread of its own (the caller may be the node's own callback), so that enabling again
    is an ordinary change."""
    node.get_logger().error(reason)
    threading.Thread(target=lambda: node.set_parameters([Parameter("enabled", value=False)]),
                     daemon=True).start()



def command_line_overrides(node_name: str, argv: Sequence[str] | None = None
                           ) -> list[Parameter]:
    """The ``-p NAME:=VALUE`` (or ``-p NODE:NAME:=VALUE``) of the command line's ROS args.

    ROS 2's rule is that these override every params file, but rcl keeps them as
    ``/**`` entries, so a node-specific key of a params file beats them. Handing
    them to the node as its own ``parameter_overrides`` restores the rule. Values
    are read as YAML, as rcl reads them.
    """
    import yaml

    argv = list(sys.argv if argv is None else argv)
    out: dict[str, Parameter] = {}
    inside = False
    for i, a in enumerate(argv):
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside and a in ("-p", "--param") and i + 1 < len(argv) and ":=" in argv[i + 1]:
            key, text = argv[i + 1].split(":=", 1)
            node, _, name = key.rpartition(":")
            if node and node.lstrip("/") != node_name:
                continue
            try:
                value = yaml.safe_load(text) if text else ""
            except yaml.YAMLError:
                value = text
            out[name] = Parameter(name, value=value)
    return list(out.values())


def section_overrides(argv: Sequence[str], sections: Sequence[str], specs: dict
                      ) -> list[Parameter]:
    """The ``sections`` of the params files on the command line (``--params-file``), as
    overrides of this node's own names in ``specs``, later sections winning: a node that
    reads another node's section (vabh_rt the controller's, the monitor the excitation's)
    with the same file the loop runs on."""
    from pathlib import Path

    import yaml

    argv = list(argv)
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]
    out: dict[str, Any] = {}
    for section in sections:
        for f in files:
            try:
                doc = yaml.safe_load(Path(f).read_text()) or {}
            except (OSError, yaml.YAMLError):
                continue  # rcl reports an unreadable file itself
            body = (doc.get(section) or doc.get("/" + section) or {}).get("ros__parameters")
            for k, v in vp.flatten(body or {}).items():
                if k in specs:
                    out[k] = v
    return [Parameter(k, value=v) for k, v in out.items()]
