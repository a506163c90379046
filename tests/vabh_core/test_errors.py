"""Every error class of vabh derives from :class:`vabh_core.errors.VabhError`.

Every module of vabh_core and vabh_ros is imported (importing a node imports rclpy,
it starts nothing) and every exception class it defines is checked: a caller catches
all of vabh's failures, and only them, with one ``except VabhError``."""

import importlib
import inspect
import pkgutil

import pytest

import vabh_core
import vabh_ros
from vabh_core.errors import RecordError, VabhError
from vabh_core.records import bags, mcap_fast, mcap_scan

NOT_MODULES = {"vabh_ros.setup"}  # colcon's setup script: running it is building


def _modules() -> list[str]:
    names = []
    for pkg in (vabh_core, vabh_ros):
        names.append(pkg.__name__)
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")
                  if m.name not in NOT_MODULES]
    return sorted(names)


MODULES = _modules()


def _exceptions(name: str) -> list[type[BaseException]]:
    """The exception classes module ``name`` defines (not those it imports); warnings
    are no errors."""
    mod = importlib.import_module(name)
    return [c for _, c in inspect.getmembers(mod, inspect.isclass)
            if c.__module__ == name and issubclass(c, BaseException)
            and not issubclass(c, Warning)]


def test_the_walk_sees_every_layer():
    """The walk itself: it reaches the subpackages, so an empty walk cannot pass."""
    for layer in ("records", "model", "control", "signals", "rt", "workflows"):
        assert f"vabh_core.{layer}" in MODULES
    assert {"vabh_ros.rig.runs", "vabh_ros.tools.replay", "vabh_ros.parameters"} <= set(MODULES)
    assert mcap_fast.NotIndexedError in _exceptions("vabh_core.records.mcap_fast")


@pytest.mark.parametrize("name", MODULES)
def test_every_exception_derives_from_vabh_error(name):
    for cls in _exceptions(name):
        assert issubclass(cls, VabhError), f"{name}.{cls.__name__} does not derive from VabhError"


def test_records_have_one_base():
    for cls in (bags.BagError, mcap_fast.NotIndexedError, mcap_scan.TruncatedError):
        assert issubclass(cls, RecordError)
