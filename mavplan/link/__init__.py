"""The MAVLink link to an autopilot: mission, fence and rally upload, download, clear and verification.

Speaks the MAVLink mission protocol (https://mavlink.io/en/services/mission.html) over any
pymavlink connection string (``udpout:127.0.0.1:14550``, ``tcp:127.0.0.1:5760``,
``udpin:0.0.0.0:14550``, ``/dev/ttyACM0``), always as MAVLink 2. Three layers, each its module:

* :mod:`~mavplan.link.codec`: mission items to MAVLink messages and back;
* :mod:`~mavplan.link.transport`: where messages go (a pymavlink connection, or a simulated
  radio in the tests);
* :mod:`~mavplan.link.transfers`: one state machine per transfer, driven by
  :func:`~mavplan.link.session.run_transfer` under one :class:`~mavplan.link.retry.RetryPolicy`
  (resends that follow the measured round trip, restarts, an overall deadline).

Nothing is sent unless it passes :func:`~mavplan.mission.validate_items`; a NACK names its
MAV_MISSION_RESULT; success is reported only when the vehicle's read-back matches.
"""

from .codec import FENCE, MISSION, RALLY, compare_missions, from_wire, mavlink, result_name, to_wire
from .errors import DeadlineExceeded, LinkError, LinkTimeout, MissionMismatch, VehicleRefused
from .retry import RETRIES, TIMEOUT_S, RetryPolicy
from .session import MissionLink, UploadReport, run_transfer, transfer_deadline_s, upload_mission
from .transfers import TransferStats
from .transport import PymavlinkTransport, check_link_settings, parse_connection

__all__ = [
    "FENCE",
    "MISSION",
    "RALLY",
    "RETRIES",
    "TIMEOUT_S",
    "DeadlineExceeded",
    "LinkError",
    "LinkTimeout",
    "MissionLink",
    "MissionMismatch",
    "PymavlinkTransport",
    "RetryPolicy",
    "TransferStats",
    "UploadReport",
    "VehicleRefused",
    "check_link_settings",
    "compare_missions",
    "from_wire",
    "mavlink",
    "parse_connection",
    "result_name",
    "run_transfer",
    "to_wire",
    "transfer_deadline_s",
    "upload_mission",
]
