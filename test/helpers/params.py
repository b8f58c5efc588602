"""Parameters of a running node over DDS, as `ros2 param set/get` reach them: its
``/<node>/set_parameters`` and ``get_parameters`` services, called from a client node."""

from __future__ import annotations

from typing import Any

from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python


def _call(ros, client_node, srv, name: str, request, timeout: float = 30.0):
    client = client_node.create_client(srv, name)
    try:
        assert ros.spin_until(lambda: client.service_is_ready(), timeout=timeout), name
        future = client.call_async(request)
        assert ros.spin_until(future.done, timeout=timeout), f"{name}: no response"
        return future.result()
    finally:
        client_node.destroy_client(client)


def set_remote(ros, client_node, node: str, **values: Any):
    """``SetParameters`` on ``/<node>``: one result (successful, reason) per parameter."""
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                            for k, v in values.items()])
    return _call(ros, client_node, SetParameters, f"/{node}/set_parameters", req).results


def get_remote(ros, client_node, node: str, *names: str) -> list[Any]:
    """The values of ``names`` on ``/<node>``."""
    req = GetParameters.Request(names=list(names))
    res = _call(ros, client_node, GetParameters, f"/{node}/get_parameters", req)
    return [parameter_value_to_python(v) for v in res.values]
