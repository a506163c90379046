"""``vabh lifecycle get|set|list NODE [TRANSITION]``: a managed node's state and
transitions through its standard services, shaped like ``ros2 lifecycle`` (which
PyPI lacks): ``get`` prints the state, ``list`` the transitions available from
it, ``set`` makes one (``configure``, ``activate``, ``deactivate``, ``cleanup``,
``shutdown``) and prints the new state, or why it failed (exit 1). A node that
publishes its own status on ``/diagnostics`` (vabh_rt) has it added to the state
when it is not plain ok: ``active [3], waiting for 1 subscriber (0 matched) on
/acceleration``.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

from ..clients import answered, cli_node

TRANSITIONS = {"configure": Transition.TRANSITION_CONFIGURE,
               "cleanup": Transition.TRANSITION_CLEANUP,
               "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE}
TIMEOUT_S = 10.0
DIAG_S = 10.0  # longest wait for the node's own diagnostics (it publishes them each second)


class _Status:
    """The node's own statuses on ``/diagnostics`` (named as the node), as they come."""

    def __init__(self, node, name: str) -> None:
        self.name = name.lstrip("/")
        self.got: list[tuple[float, str, bytes]] = []  # (arrival, message, level)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._cb, 10)

    def _cb(self, m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name == self.name:
                self.got.append((time.monotonic(), st.message, st.level))

    def detail(self, node, ex, since: float, *, state: str, stale: str = "") -> str:
        """The latest status message of the node heard after ``since``, once one is
        (``""`` when it is ok, when the node publishes no diagnostics, or none came
        within DIAG_S). Not its answer: a message equal to ``stale`` (what it said
        before the transition), or one that names a lifecycle state other than
        ``state`` (sent before the transition, it can arrive after the answer on a
        loaded machine)."""
        end = time.monotonic() + DIAG_S
        while time.monotonic() < end:
            new = [msg for t, msg, _ in self.got
                   if t >= since and msg != stale and _state_of(msg) in (None, state)]
            if new:
                return "" if new[-1] == "ok" else new[-1]
            if time.monotonic() - since > 1.5 and not self._publishes(node):
                return ""  # a node without diagnostics of its own: the state alone
            ex.spin_once(timeout_sec=0.05)
        return ""

    def _publishes(self, node) -> bool:
        """The graph shows the node publishing /diagnostics (True while it is not known)."""
        try:
            topics = node.get_publisher_names_and_types_by_node(self.name, "/")
        except Exception:  # NodeNameNonExistentError: not in this node's graph yet
            return True
        return "/diagnostics" in {t for t, _ in topics}


STATES = ("unconfigured", "inactive", "active", "finalized")


def _state_of(message: str) -> str | None:
    """The lifecycle state a status message starts with (``inactive: configured, ...``;
    a plain ``ok`` is said only while active and running)."""
    if message == "ok":
        return "active"
    head = message.split(":")[0].split(",")[0].strip()
    return head if head in STATES else None


def _with_detail(label: str, detail: str) -> str:
    """``active, waiting for ...`` said once: the detail without its own state word."""
    return detail.removeprefix(label).lstrip(",: ") if detail else ""


def _call(node, ex, srv_type, name: str, request, *, read: bool = True):
    """The service's answer. A read (get_state, get_available_transitions) is asked again
    while unanswered (clients.answered); a transition, once only."""
    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=TIMEOUT_S):
        raise TimeoutError(f"no service {name} (is the node running, and a lifecycle node, in "
                           "this network namespace and ROS domain?)")
    r = answered(ex, lambda: client.call_async(request), timeout_s=30.0,
                 retry_s=1.0 if read else 30.0)  # asked once when retry_s >= timeout_s
    if r is None:
        raise TimeoutError(f"{name}: no answer in 30 s")
    return r


def main(action: str, node_name: str, transition: str | None) -> int:
    try:
        with cli_node("vabh_lifecycle") as (node, ex):
            return _run(node, ex, action, "/" + node_name.lstrip("/"), transition)
    except TimeoutError as exc:
        print(f"vabh: error: {exc}", file=sys.stderr)
        return 2


def _run(node, ex, action: str, target: str, transition: str | None) -> int:
    status = _Status(node, target)
    t0 = time.monotonic()
    if action == "get":
        st = _call(node, ex, GetState, f"{target}/get_state", GetState.Request())
        label = st.current_state.label
        more = _with_detail(label, status.detail(node, ex, t0, state=label))
        print(f"{label} [{st.current_state.id}]" + (f", {more}" if more else ""))
        return 0
    if action == "list":
        r = _call(node, ex, GetAvailableTransitions, f"{target}/get_available_transitions",
                  GetAvailableTransitions.Request())
        for t in r.available_transitions:
            print(f"- {t.transition.label} [{t.transition.id}]: {t.start_state.label} -> "
                  f"{t.goal_state.label}")
        return 0
    if transition is None:
        print(f"vabh: error: set needs a TRANSITION ({', '.join(TRANSITIONS)}, shutdown)",
              file=sys.stderr)
        return 2
    req = ChangeState.Request()
    # a read first: the node has then seen this client (its transition's answer is not lost)
    label = _call(node, ex, GetState, f"{target}/get_state",
                  GetState.Request()).current_state.label
    if transition == "shutdown":
        req.transition.label = "shutdown"
        req.transition.id = {"unconfigured": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
                             "inactive": Transition.TRANSITION_INACTIVE_SHUTDOWN,
                             "active": Transition.TRANSITION_ACTIVE_SHUTDOWN}.get(label, 0)
    elif transition in TRANSITIONS:
        req.transition.id = TRANSITIONS[transition]
    else:
        print(f"vabh: error: unknown transition {transition!r} ({', '.join(TRANSITIONS)}, "
              "shutdown)", file=sys.stderr)
        return 2
    ok = _call(node, ex, ChangeState, f"{target}/change_state", req, read=False).success
    # what the node says from its answer on: a status sent before it (its state before the
    # transition, on a loaded machine) may still arrive after the request was made
    t_set = time.monotonic()
    st = _call(node, ex, GetState, f"{target}/get_state", GetState.Request())
    if not ok:  # the node's own reason when its diagnostics give one
        why = status.detail(node, ex, t_set, state=st.current_state.label,
                            stale=label) or "the node's log says why"
        print(f"refused: {transition} from {st.current_state.label} ({why})")
        return 1
    label = st.current_state.label
    more = _with_detail(label, status.detail(node, ex, t_set, state=label)) \
        if label in ("active", "inactive") else ""
    print(f"{transition}: now {label}" + (f", {more}" if more else ""))
    return 0
