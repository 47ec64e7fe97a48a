"""Test node: an ``enable`` service that takes the request and answers only after S seconds.

A valve bridge stalled while it handles a call (``slow_enable.py S``): the operator's
command gives up waiting, though the request has reached the server.
"""

import contextlib
import sys
import time

import rclpy
from std_srvs.srv import SetBool


def main() -> int:
    """Serve ``enable`` slowly until interrupted."""
    delay_s = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("slow_enable")

    def on_enable(request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        print(f"request taken: {request.data}", flush=True)
        time.sleep(delay_s)
        response.success, response.message = True, "enabled late"
        return response

    node.create_service(SetBool, "enable", on_enable)
    print("slow enable ready", flush=True)
    with contextlib.suppress(KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        rclpy.spin(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
