"""A MAVLink autopilot for tests: MAVSDK's C++ MissionRawServer (vehicle side of the mission protocol).

    python tests/mavsdk_vehicle.py PORT [TIMEOUT_S]

Listens on udpin://127.0.0.1:PORT, prints ``ready`` and then one JSON line per mission it
receives: ``{"result": ..., "items": [[seq, frame, command, current, autocontinue, p1, p2,
p3, p4, x, y, z, mission_type], ...]}``. Runs until stdin closes. It is a separate process
so that the C++ library's threads never share a process with the tests.
"""

from __future__ import annotations

import ctypes
import json
import sys

from mavsdk.component_type import ComponentType
from mavsdk.mavsdk import Configuration, Mavsdk
from mavsdk.plugins.mission_raw_server.mission_raw_server import MissionRawServer

TIMEOUT_S = 1.5


def main() -> None:
    port = int(sys.argv[1])
    timeout_s = float(sys.argv[2]) if len(sys.argv) > 2 else TIMEOUT_S
    config = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    # an autopilot sends its HEARTBEAT from power-on, not only once a ground station spoke
    config._lib.mavsdk_configuration_set_always_send_heartbeats.argtypes = [ctypes.c_void_p, ctypes.c_int]
    config._lib.mavsdk_configuration_set_always_send_heartbeats(config._handle, 1)
    mavsdk = Mavsdk(config)
    # MAVSDK's mission timeout defaults to 0.5 s; by default give it the MAVLink protocol's
    # 1.5 s, as an autopilot has (the C API has the setter, the Python wrapper does not expose it).
    mavsdk._lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
    mavsdk._lib.mavsdk_set_timeout_s(mavsdk._handle, timeout_s)
    result = mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    server = MissionRawServer(mavsdk.server_component())

    def incoming(res, plan, _user_data) -> None:
        items = [
            [
                i.seq,
                i.frame,
                i.command,
                i.current,
                i.autocontinue,
                i.param1,
                i.param2,
                i.param3,
                i.param4,
                i.x,
                i.y,
                i.z,
                i.mission_type,
            ]
            for i in plan.mission_items
        ]
        print(json.dumps({"result": str(res), "items": items}), flush=True)

    server.subscribe_incoming_mission(incoming)
    print(f"ready {result}", flush=True)
    sys.stdin.read()  # until the test closes our stdin
    mavsdk.destroy()


if __name__ == "__main__":
    main()
