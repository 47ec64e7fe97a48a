"""``softarm service call | list``, and the service call every ROS verb here makes.

``call`` waits for the server (``--timeout``), sends one request and spins the
node until the answer comes, the timeout passes or Ctrl-C; every way it can
fail is a ``ServiceError`` naming the service.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

from softarm_common.errors import SoftarmError
from softarm_common.ros.command import CommandNode
from softarm_tools.graph import settled
from softarm_tools.request import fill, service_class
from softarm_tools.yamlfmt import message_to_yaml


class ServiceError(SoftarmError):
    """A service is not there, did not answer, or the call was interrupted.

    ``sent``: the request had gone out, so the server may still carry it out.
    """

    def __init__(self, message: str, *, sent: bool = False) -> None:
        super().__init__(message)
        self.sent = sent


class CallInterruptedError(ServiceError):
    """Ctrl-C (or SIGTERM) arrived while waiting."""


def call(ros: CommandNode, srv_type: type, name: str, request: Any, timeout_s: float) -> Any:
    """Call service ``name`` with ``request``; return the response.

    Waits up to ``timeout_s`` for the service to appear and as long again for
    its answer.
    """
    node = ros.node
    name = node.resolve_service_name(name)
    client = node.create_client(srv_type, name)
    try:
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if ros.stop.is_set():
                raise CallInterruptedError(f"service {name}: interrupted while waiting for it")
            if time.monotonic() >= deadline:
                raise ServiceError(f"service {name}: no server answered in {timeout_s:g} s")
            ros.spin(0.05)
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if ros.stop.is_set():
                raise CallInterruptedError(
                    f"service {name}: interrupted while waiting for the answer (the request "
                    "was sent: the server may still carry it out)",
                    sent=True,
                )
            if time.monotonic() >= deadline:
                raise ServiceError(
                    f"service {name}: the server did not answer in {timeout_s:g} s (the "
                    "request was sent: it may still carry it out)",
                    sent=True,
                )
            ros.spin(0.05)
        response = future.result()
        if response is None:
            raise ServiceError(f"service {name}: the call failed ({future.exception()})")
        return response
    finally:
        node.destroy_client(client)


def call_command(
    ros: CommandNode,
    name: str,
    type_name: str,
    request_yaml: str | None,
    timeout_s: float,
    *,
    out: TextIO = sys.stdout,
) -> int:
    """``softarm service call``: print the response as YAML."""
    srv_type = service_class(type_name)
    request = fill(srv_type.Request(), request_yaml)
    response = call(ros, srv_type, name, request, timeout_s)
    out.write(message_to_yaml(response))
    out.flush()
    return 0


def list_services(
    ros: CommandNode, spin_time_s: float, show_types: bool, out: TextIO = sys.stdout
) -> int:
    """``softarm service list``: every discovered service, with its types if asked."""
    own = ros.node.get_fully_qualified_name() + "/"
    found = settled(ros, ros.node.get_service_names_and_types, spin_time_s)
    for name, types in sorted(found):
        if name.startswith(own):
            continue
        print(f"{name} [{', '.join(types)}]" if show_types else name, file=out)
    return 0
