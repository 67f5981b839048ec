"""Mission items to MAVLink messages and back, with no connection: the link's codec.

On the wire the file frames 0/3/10 become their ``_INT`` twins 5/6/11, and latitude and
longitude are ``round(deg * 1e7)`` (for the few commands whose x/y are not a position,
:data:`~mavplan.mission.RAW_XY_COMMANDS`, they go as they are, as ArduPilot expects).
The messages are pymavlink's MAVLink 2 ``ardupilotmega`` classes, built here and sent by
a :mod:`~mavplan.link.transport`.
"""

from __future__ import annotations

from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..mission import Frame, MissionItem, x_is_degrees

MISSION, FENCE, RALLY = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
#: file frame -> wire frame; the inverse maps both back to the file's
TO_INT_FRAME = {
    Frame.GLOBAL: Frame.GLOBAL_INT,
    Frame.GLOBAL_RELATIVE_ALT: Frame.GLOBAL_RELATIVE_ALT_INT,
    Frame.GLOBAL_TERRAIN_ALT: Frame.GLOBAL_TERRAIN_ALT_INT,
}
FROM_INT_FRAME = {int(v): int(k) for k, v in TO_INT_FRAME.items()}
#: what each transfer waits for, by message name
REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")  # ArduPilot still sends the legacy one
ITEMS = ("MISSION_ITEM_INT", "MISSION_ITEM")


#: ArduPlane's flight-mode numbers (the HEARTBEAT's custom_mode; ArduPlane's FLTMODE list)
PLANE_MODES = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB", 7: "CRUISE",
    8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 14: "AVOID_ADSB", 15: "GUIDED",
    16: "INITIALISING", 17: "QSTABILIZE", 18: "QHOVER", 19: "QLOITER", 20: "QLAND", 21: "QRTL", 22: "QAUTOTUNE",
    23: "QACRO", 24: "THERMAL", 25: "LOITERALTQLAND",
}  # fmt: skip


def result_name(code: int) -> str:
    """The MAV_MISSION_RESULT name of a MISSION_ACK type (e.g. ``MAV_MISSION_NO_SPACE``)."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry else f"MAV_MISSION_RESULT {code}"


def type_name(mission_type: int) -> str:
    return {MISSION: "mission", FENCE: "fence", RALLY: "rally points"}.get(mission_type, f"type {mission_type}")


def frame_family(frame: int) -> int:
    """The file frame of a wire or file frame (5 -> 0, 6 -> 3, 11 -> 10)."""
    return FROM_INT_FRAME.get(int(frame), int(frame))


def to_wire(item: MissionItem, mission_type: int = MISSION) -> dict:
    """The fields of MISSION_ITEM_INT for a (validated) mission item."""
    scale = 1e7 if x_is_degrees(item.command) else 1.0
    return dict(
        seq=item.seq,
        frame=int(TO_INT_FRAME.get(item.frame, item.frame)),
        command=int(item.command),
        current=int(item.current),
        autocontinue=int(item.autocontinue),
        param1=item.param1,
        param2=item.param2,
        param3=item.param3,
        param4=item.param4,
        x=round(item.lat_deg * scale),
        y=round(item.lon_deg * scale),
        z=item.alt_m,
        mission_type=mission_type,
    )


def from_wire(msg) -> MissionItem:
    """A mission item (file frame, degrees) from MISSION_ITEM_INT or legacy MISSION_ITEM."""
    scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" and x_is_degrees(msg.command) else 1.0
    return MissionItem(
        msg.seq,
        frame_family(msg.frame),
        msg.command,
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        msg.x * scale,
        msg.y * scale,
        msg.z,
        msg.current,
        msg.autocontinue,
    )


# ----------------------------------------------------------------------------- messages


def heartbeat_message():
    """Our HEARTBEAT, as a ground station: sent every second while the link is in use (a vehicle
    learns our address from it, and a rebooted one finds us again)."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def ping_message(seq: int, time_usec: int):
    """A PING request (to every system): MAVSDK and PX4 answer it with the same seq."""
    return mavlink.MAVLink_ping_message(time_usec, seq, 0, 0)


def timesync_message(ts1: int):
    """A TIMESYNC request (tc1 0): ArduPilot and PX4 answer it with our ts1 and theirs in tc1."""
    return mavlink.MAVLink_timesync_message(0, ts1)


def count_message(target: tuple[int, int], count: int, mission_type: int):
    return mavlink.MAVLink_mission_count_message(*target, count, mission_type)


def item_message(target: tuple[int, int], wire: dict):
    return mavlink.MAVLink_mission_item_int_message(*target, **wire)


def request_message(target: tuple[int, int], seq: int, mission_type: int):
    return mavlink.MAVLink_mission_request_int_message(*target, seq, mission_type)


def request_list_message(target: tuple[int, int], mission_type: int):
    return mavlink.MAVLink_mission_request_list_message(*target, mission_type)


def clear_all_message(target: tuple[int, int], mission_type: int):
    return mavlink.MAVLink_mission_clear_all_message(*target, mission_type)


def ack_message(target: tuple[int, int], result: int, mission_type: int):
    return mavlink.MAVLink_mission_ack_message(*target, result, mission_type)


def cancel_message(target: tuple[int, int], mission_type: int):
    """MISSION_ACK MAV_MISSION_OPERATION_CANCELLED: the protocol's way to end a transfer early."""
    return ack_message(target, mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type)


# ----------------------------------------------------------------------------- comparing


def _close(a: float, b: float, tol: float) -> bool:
    """Within ``tol``; two NaNs are equal (MAVLink's "unset"), a NaN and a number are not."""
    if a != a or b != b:
        return a != a and b != b
    return abs(a - b) <= tol


def compare_missions(
    sent: Sequence[MissionItem], held: Sequence[MissionItem], *, home_position: bool = False
) -> list[str]:
    """Differences between two missions, item by item; empty when they are the same.

    Commands, frame families, lat/lon to 1e-7 deg, altitude to 0.01 m, params to float32
    precision. Item 0 is home: an autopilot replaces it with its own home position, so
    only its command is compared unless ``home_position``.
    """
    if len(sent) != len(held):
        return [f"the vehicle holds {len(held)} items, the file has {len(sent)}"]
    diffs = []
    for a, b in zip(sent, held):
        what = []
        if a.command != b.command:
            what.append(f"command {a.command} != {b.command}")
        if a.seq == 0 and not home_position:
            if what:
                diffs.append(f"item 0: {', '.join(what)}")
            continue
        if frame_family(a.frame) != frame_family(b.frame):
            what.append(f"frame {a.frame} != {b.frame}")
        if round(a.lat_deg * 1e7) != round(b.lat_deg * 1e7) or round(a.lon_deg * 1e7) != round(b.lon_deg * 1e7):
            what.append(f"position {a.lat_deg:.7f},{a.lon_deg:.7f} != {b.lat_deg:.7f},{b.lon_deg:.7f}")
        if not _close(a.alt_m, b.alt_m, 0.01):
            what.append(f"altitude {a.alt_m:.2f} != {b.alt_m:.2f}")
        for i, (p, q) in enumerate(zip(a.params, b.params), start=1):
            if not _close(p, q, 1e-6 * max(1.0, abs(p)) if p == p else 0.0):
                what.append(f"param{i} {p:g} != {q:g}")
        if a.current != b.current or a.autocontinue != b.autocontinue:
            what.append("current/autocontinue differ")
        if what:
            diffs.append(f"item {a.seq}: {', '.join(what)}")
    return diffs
