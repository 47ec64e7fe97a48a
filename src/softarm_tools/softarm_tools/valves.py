"""``softarm valves enable | disable | vent | status``: the wearer's operator's short verbs.

``enable`` and ``disable`` call the bridge's ``enable`` service (SetBool true or
false), ``vent`` its ``vent`` service (Trigger); each prints the bridge's
answer and then the next ``valve_state``, so the operator sees the effect.
``status`` prints one ``valve_state``. Exit code 0: done; 1: the bridge
refused (its reason is printed).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from std_srvs.srv import SetBool, Trigger

from softarm_common.errors import SoftarmError
from softarm_common.ros import STATE_QOS
from softarm_common.ros.command import CommandNode
from softarm_msgs.msg import ValveState
from softarm_tools.service import CallInterruptedError, ServiceError, call
from softarm_tools.valvefmt import format_answer, format_valve_state

#: After the answer, how long to wait for a valve_state that shows the effect.
_EFFECT_WAIT_S = 1.0


class ValveCommandError(SoftarmError):
    """No bridge answered, or it published no valve_state."""


class _States:
    """The ``valve_state`` messages received, newest last."""

    def __init__(self, ros: CommandNode, topic: str) -> None:
        self.messages: list[Any] = []
        self.topic = topic
        ros.node.create_subscription(ValveState, topic, self.messages.append, STATE_QOS)

    def wait_new(
        self,
        ros: CommandNode,
        after: int,
        timeout_s: float,
        wanted: Callable[[Any], bool] = lambda _m: True,
        patience_s: float = 0.0,
    ) -> Any | None:
        """The first ``wanted`` message past index ``after``.

        After ``patience_s`` with none wanted, the newest message past ``after``
        will do; None when no message at all arrived in ``timeout_s``.
        """
        began = time.monotonic()
        while not ros.stop.is_set():
            fresh = self.messages[after:]
            hits = [m for m in fresh if wanted(m)]
            if hits:
                return hits[0]
            waited = time.monotonic() - began
            if fresh and waited >= patience_s:
                return fresh[-1]
            if waited >= timeout_s:
                return None
            ros.spin(0.02)
        raise CallInterruptedError(f"{self.topic}: interrupted while waiting for valve_state")


def _shows_effect(verb: str, success: bool) -> Callable[[Any], bool]:
    """Whether a valve_state shows what ``verb`` did (anything does after a refusal)."""
    if not success:
        return lambda _m: True
    if verb == "enable":
        return lambda m: bool(m.enabled)
    return lambda m: not m.enabled


def _join(namespace: str, name: str) -> str:
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{namespace}/{name}"


def run(
    ros: CommandNode, verb: str, namespace: str, timeout_s: float, out: TextIO = sys.stdout
) -> int:
    """Do ``verb`` on the bridge in ``namespace``; print its answer and the valves' state."""
    states = _States(ros, _join(namespace, "valve_state"))
    if verb == "status":
        state = states.wait_new(ros, 0, timeout_s)
        if state is None:
            raise ValveCommandError(
                f"no valve_state on {states.topic} in {timeout_s:g} s: is valve_bridge "
                f"running in namespace {namespace} (--namespace)?"
            )
        out.write(format_valve_state(state))
        out.flush()
        return 0
    if verb == "vent":
        srv_type, service, request = Trigger, "vent", Trigger.Request()
    else:
        srv_type, service = SetBool, "enable"
        request = SetBool.Request(data=verb == "enable")
    name = _join(namespace, service)
    try:
        response = call(ros, srv_type, name, request, timeout_s)
    except ServiceError as error:
        if error.sent:
            # The bridge has the request and may still act on it: say so, and what it shows.
            latest = states.messages[-1] if states.messages else None
            shown = "no valve_state seen" if latest is None else format_valve_state(latest)
            message = (
                f"{verb}: {error}; the valves may still {verb}: check with "
                f"`softarm valves status` before you go on. Last valve_state: {shown.strip()}"
            )
            if isinstance(error, CallInterruptedError):
                raise CallInterruptedError(message, sent=True) from None
            raise ValveCommandError(message) from None
        if isinstance(error, CallInterruptedError):
            raise
        raise ValveCommandError(
            f"{verb}: no valve bridge answered on {name} ({error}); "
            f"is valve_bridge running in namespace {namespace} (--namespace)?"
        ) from None
    after = len(states.messages)
    print(format_answer(verb, response.success, response.message), file=out, flush=True)
    effect = _shows_effect(verb, response.success)
    state = states.wait_new(ros, after, timeout_s, effect, patience_s=_EFFECT_WAIT_S)
    if state is None:
        print(f"(no valve_state on {states.topic} within {timeout_s:g} s)", file=out)
    else:
        out.write(format_valve_state(state))
    out.flush()
    return 0 if response.success else 1
