"""The MAVLink link to an autopilot: mission, fence and rally upload, download, clear and verification.

Speaks the MAVLink mission protocol (https://mavlink.io/en/services/mission.html) over any
pymavlink connection string (``udpout:127.0.0.1:14550``, ``tcp:127.0.0.1:5760``,
``udpin:0.0.0.0:14550``, ``/dev/ttyACM0``), always as MAVLink 2. Its modules, bottom up:

* :mod:`~mavplan.link.settings`: :class:`~mavplan.link.settings.LinkSettings`, what a link is
  told (where the vehicle is, the ids, the timeouts), each default written once;
* :mod:`~mavplan.link.codec`: mission items to MAVLink messages and back;
* :mod:`~mavplan.link.transport`: where messages go (a pymavlink connection, or a simulated
  radio in the tests);
* :mod:`~mavplan.link.transfers`: one state machine per transfer, driven by
  :func:`~mavplan.link.driver.run_transfer` under one :class:`~mavplan.link.retry.RetryPolicy`
  (resends that follow the measured round trip, restarts, an overall deadline);
* :mod:`~mavplan.link.probe`: finding the vehicle by its HEARTBEAT, timing the round trip;
* :mod:`~mavplan.link.session`: :class:`~mavplan.link.session.MissionLink`, one vehicle's link;
* :mod:`~mavplan.link.verify`: upload and read-back of a mission with its fence and rally list
  (:func:`~mavplan.link.verify.upload_mission`, and the whole workflow of a command,
  :func:`~mavplan.link.verify.send_mission`), and reading both back
  (:func:`~mavplan.link.verify.download_mission`, :func:`~mavplan.link.verify.fetch_mission`).

Nothing is sent unless it passes :func:`~mavplan.mission.validate_items` (a rally list
:func:`~mavplan.mission.validate_rally`); a NACK names its MAV_MISSION_RESULT; success is
reported only when the vehicle's read-back matches. Every upload sets the rally list (an
empty one for a mission without rally points).

The names below are imported on first use: the command line reads :class:`LinkSettings`'s
defaults without loading pymavlink.
"""

#: public name -> the module that defines it
_EXPORTS = {
    "FENCE": "codec",
    "MISSION": "codec",
    "RALLY": "codec",
    "compare_missions": "codec",
    "from_wire": "codec",
    "mavlink": "codec",
    "result_name": "codec",
    "to_wire": "codec",
    "DeadlineExceeded": "errors",
    "LinkError": "errors",
    "LinkTimeout": "errors",
    "MissionMismatch": "errors",
    "VehicleRefused": "errors",
    "RETRIES": "retry",
    "TIMEOUT_S": "retry",
    "RetryPolicy": "retry",
    "LinkSettings": "settings",
    "check_link_settings": "settings",
    "parse_connection": "settings",
    "TransferStats": "transfers",
    "PymavlinkTransport": "transport",
    "run_transfer": "driver",
    "transfer_deadline_s": "driver",
    "MissionLink": "session",
    "MissionDownload": "verify",
    "UploadReport": "verify",
    "download_mission": "verify",
    "fetch_mission": "verify",
    "rally_differences": "verify",
    "send_mission": "verify",
    "upload_mission": "verify",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'mavplan.link' has no attribute {name!r}")
