"""All four nodes in one process on one executor (ROS 2 composition).

Same nodes, same parameters, same topics as the separate processes; on these
machines several times more blocks a second (no inter-process hops). The
controller's re-synthesis then runs on the shared executor thread, pausing
the lockstep loop while it lasts (simulated time simply waits).
"""

from __future__ import annotations

import sys

import rclpy

from vabh_core import params as vp

from .bag_recorder import BagRecorder
from .excitation_generator import ExcitationGenerator
from .parameters import StartupError, command_line_overrides
from .plant_simulator import PlantSimulator
from .process import init, spin
from .vabh_controller import VabhController


def main() -> int:
    record = "--no-recorder" not in sys.argv
    if not record:
        sys.argv.remove("--no-recorder")
    stopper = init()
    nodes = []
    classes = (BagRecorder, VabhController, PlantSimulator, ExcitationGenerator)
    try:
        for cls in classes if record else classes[1:]:
            nodes.append(cls(parameter_overrides=command_line_overrides(cls.NAME)))
    except (StartupError, vp.ParamsError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
        return 2
    ctrl = next(n for n in nodes if isinstance(n, VabhController))
    try:
        spin([n for n in nodes if n is not ctrl] + [ctrl.io], stopper, background=[ctrl])
    finally:
        for n in nodes:
            if isinstance(n, BagRecorder):
                n.close()
        ctrl.io.destroy_node()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
