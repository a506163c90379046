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


def test_core_messages_name_the_argument_not_a_command_line_option():
    """The core says what an error is about in its own words (``about``); the CLI puts its
    option there (tests/vabh/test_cli.py's bad inputs show ``--delay-s``, ``--free``)."""
    from vabh_core import params
    from vabh_core.control.design import delay_samples_of
    from vabh_core.errors import ParamsError
    from vabh_core.workflows import study
    from vabh_core.workflows.optimize import parse_free

    cfg = params.defaults()
    for call, about in ((lambda: delay_samples_of(cfg, -1.0), "delay_s"),
                        (lambda: delay_samples_of(cfg, 1e9), "delay_s"),
                        (lambda: parse_free("bogus"), "free"),
                        (lambda: parse_free("gain=a:b"), "free"),
                        (lambda: study.run(cfg, "bogus", [1.0], None, progress=False), "param")):
        with pytest.raises(ParamsError) as err:
            call()
        text = str(err.value)
        assert err.value.about == about and text.startswith(about) and "--" not in text, text
