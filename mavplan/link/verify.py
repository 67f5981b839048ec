"""Uploading a mission (its fence, its rally points) and verifying it; reading one back.

:func:`upload_mission` runs over a link already open; :func:`send_mission` is the whole
workflow a command runs: check the items, connect, upload, read back. Both validate the
mission, its fence (:func:`~mavplan.mission.validate_items`) and its rally points
(:func:`~mavplan.mission.validate_rally`) before anything is sent;
:meth:`MissionLink.upload <mavplan.link.session.MissionLink.upload>` validates what it is
given directly.

Every upload sets the vehicle's rally list: a mission's failsafe was judged with exactly the
rally points that go with it (none: RTL home), so an upload without any clears the list
(MISSION_CLEAR_ALL of the rally type: MAVSDK's MissionRawServer, measured, takes a
MISSION_COUNT 0 once and then answers no upload again), removing what an earlier one left,
and reads it back (``[]``) like the rest. A vehicle that refuses rally lists
(MAV_MISSION_UNSUPPORTED) keeps none: that is fine for a mission without rally points
(:attr:`UploadReport.rally_refused` says so), a :class:`VehicleRefused` for one with some.
Any other refusal of the rally list is an error too (a vehicle busy with another ground
station's transfer may still hold old rally points).

:func:`download_mission` (over an open link) and :func:`fetch_mission` (the command's
workflow) read the mission and the rally list back, the same rule applied.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from ..errors import InputError
from ..mission import MissionItem, fence_items, validate_items, validate_rally
from .codec import FENCE, MISSION, RALLY, compare_missions, mavlink, result_name
from .errors import LinkError, MissionMismatch, VehicleRefused
from .session import MissionLink
from .settings import LinkSettings
from .transfers import TransferStats

#: the refusal of a vehicle that keeps no rally points (ArduPilot without them, MAVSDK without a
#: server for them): ArduPilot's answer to a mission type it has no protocol for
UNSUPPORTED = result_name(mavlink.MAV_MISSION_UNSUPPORTED)


@dataclass
class UploadReport:
    """Transfers of one upload: the mission, the fence, the rally list and the read-back."""

    mission: TransferStats
    fence: TransferStats | None = None
    #: the rally list's upload (its clearing, for a mission without rally points); None when the
    #: vehicle refused to clear it (:attr:`rally_refused`)
    rally: TransferStats | None = None
    verify: TransferStats | None = None
    #: :data:`UNSUPPORTED` when the vehicle refused to clear the rally list (it keeps no rally
    #: points: a failsafe RTL goes home, as judged); else None
    rally_refused: str | None = None


class MissionDownload(NamedTuple):
    """What :func:`download_mission` read: the mission, the rally list (``[]`` when the vehicle
    keeps none), both downloads' stats together, and :data:`UNSUPPORTED` when the vehicle
    refused the rally download (it keeps no rally points), else None."""

    items: list[MissionItem]
    rally: list[MissionItem]
    stats: TransferStats
    rally_refused: str | None = None


def rally_differences(sent: Sequence[MissionItem], held: Sequence[MissionItem]) -> list[str]:
    """Differences between the rally list sent and the one the vehicle holds (empty: the same).

    :func:`~mavplan.link.compare_missions` as for a fence, every item compared in full (item 0
    is no home here) and frames by family (ArduPilot gives back frame 3 for the 6 sent), but
    current and autocontinue not compared (ArduPilot keeps neither for a rally point and gives
    back 0)."""
    kept = [dataclasses.replace(b, current=a.current, autocontinue=a.autocontinue) for a, b in zip(sent, held)]
    return compare_missions(sent, kept + list(held[len(sent) :]), home_position=True)


def upload_mission(
    link: MissionLink,
    items: Sequence[MissionItem],
    *,
    fence: Sequence[MissionItem] = (),
    rally: Sequence[MissionItem] = (),
    verify: bool = True,
    deadline_s: float | None = None,
) -> UploadReport:
    """Upload a mission (and a fence), then its rally list (``rally``; none: the list cleared),
    and read each back and compare it item by item (:func:`compare_missions`,
    :func:`rally_differences`).

    Success is reported only when the read-back matches: a vehicle that holds anything else
    raises :class:`MissionMismatch`. All three are validated before anything is sent.

    Raises:
        InputError: items MAVLink cannot carry, or rally items that are not rally points.
        LinkError: a failed transfer; :class:`VehicleRefused` for rally points a vehicle
            refuses (or their clearing refused otherwise than as unsupported);
            :class:`MissionMismatch` when the vehicle holds something else than what was sent.
    """
    _validate(items, fence, rally)
    return _upload_and_verify(link, items, fence, rally, verify, deadline_s)


def send_mission(
    settings: LinkSettings,
    items: Sequence[MissionItem],
    *,
    fence_zones: Sequence = (),
    rally: Sequence[MissionItem] = (),
    verify: bool = True,
    progress: Callable[[int, int], None] | None = None,
    connected: Callable[[MissionLink], None] | None = None,
) -> UploadReport:
    """Connect to the vehicle ``settings`` names, upload ``items`` (and ``fence_zones``, danger
    zones, as exclusion circles), then the ``rally`` list, and unless not ``verify`` read them
    back (:func:`upload_mission`).

    All are validated before any connection is made. ``connected(link)`` is told the link
    once the vehicle is found, before anything is sent; ``progress`` is the link's.

    Raises:
        InputError: bad settings, or items MAVLink cannot carry (nothing is opened).
        LinkError: as :func:`upload_mission`.
    """
    fence = fence_items(fence_zones)
    _validate(items, fence, rally)
    with MissionLink.connect(settings, progress=progress) as link:
        if connected is not None:
            connected(link)
        return _upload_and_verify(link, items, fence, rally, verify, None)


def download_mission(link: MissionLink, *, deadline_s: float | None = None) -> MissionDownload:
    """Read the vehicle's mission, then its rally list, over an open link.

    A vehicle that refuses the rally download as MAV_MISSION_UNSUPPORTED keeps no rally points:
    ``rally`` is then ``[]`` and ``rally_refused`` :data:`UNSUPPORTED`.

    Raises:
        LinkError: a failed download (of the rally list, any refusal but that one), or a rally
            list holding anything but rally points.
    """
    items, stats = link.download(MISSION, deadline_s)
    try:
        rally, rally_stats = link.download(RALLY, deadline_s)
    except VehicleRefused as exc:
        if not _unsupported(exc):
            raise
        return MissionDownload(items, [], stats, UNSUPPORTED)
    try:
        validate_rally(rally, "the vehicle's rally list")
    except InputError as exc:
        raise LinkError(str(exc)) from None
    stats.add(rally_stats)
    return MissionDownload(items, rally, stats)


def fetch_mission(
    settings: LinkSettings,
    *,
    progress: Callable[[int, int], None] | None = None,
    connected: Callable[[MissionLink], None] | None = None,
) -> MissionDownload:
    """Connect to the vehicle ``settings`` names and read its mission and rally list
    (:func:`download_mission`); ``connected`` and ``progress`` as :func:`send_mission`'s.

    Raises:
        InputError: bad settings (nothing is opened).
        LinkError: as :func:`download_mission`.
    """
    with MissionLink.connect(settings, progress=progress) as link:
        if connected is not None:
            connected(link)
        return download_mission(link)


def _validate(items: Sequence[MissionItem], fence: Sequence[MissionItem], rally: Sequence[MissionItem]) -> None:
    validate_items(items, "the mission to upload")
    validate_items(fence, "the fence to upload")
    validate_rally(rally, "the rally points to upload")


def _unsupported(exc: VehicleRefused) -> bool:
    """Whether a refusal is MAV_MISSION_UNSUPPORTED (its MAV_MISSION_RESULT ends the message)."""
    return str(exc).endswith(UNSUPPORTED)


#: how each read-back is compared with what was sent, and its name in a mismatch
_COMPARE = {
    MISSION: ("mission", compare_missions),
    FENCE: ("fence", lambda sent, held: compare_missions(sent, held, home_position=True)),
    RALLY: ("rally list", rally_differences),
}


def _upload_and_verify(link: MissionLink, items: Sequence[MissionItem], fence: Sequence[MissionItem],
                       rally: Sequence[MissionItem], verify: bool,
                       deadline_s: float | None) -> UploadReport:  # fmt: skip
    """:func:`upload_mission` of items already validated."""
    # with a read-back to come, an upload whose ACK was lost need not be sent again first
    report = UploadReport(link._upload(items, MISSION, deadline_s, unconfirmed_ok=verify))
    if fence:
        report.fence = link._upload(fence, FENCE, deadline_s, unconfirmed_ok=verify)
    try:
        if rally:
            report.rally = link._upload(rally, RALLY, deadline_s, unconfirmed_ok=verify)
        else:
            report.rally = link.clear(RALLY, deadline_s)
    except VehicleRefused as exc:
        if rally or not _unsupported(exc):
            raise
        report.rally_refused = UNSUPPORTED  # it keeps no rally points: RTL goes home, as judged
    if not verify:
        return report
    report.verify = TransferStats()
    for sent, mission_type, upload_stats in ((items, MISSION, report.mission), (fence, FENCE, report.fence),
                                             (rally, RALLY, report.rally)):  # fmt: skip
        if upload_stats is None:  # no fence; no rally list on a vehicle that keeps none
            continue
        what, compare = _COMPARE[mission_type]
        try:
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare(sent, held)
        except VehicleRefused:
            if upload_stats.confirmed:
                raise
            differences = ["the vehicle refused the read-back"]  # ArduPilot, still receiving: DENIED
        if differences and not upload_stats.confirmed:  # it never arrived whole: send it again, then judge
            upload_stats.add(link._upload(sent, mission_type, deadline_s))
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare(sent, held)
        if differences:
            raise MissionMismatch(what, differences)
    return report
