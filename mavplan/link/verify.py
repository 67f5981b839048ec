"""Uploading a mission (and a fence) and verifying it: success only when the read-back matches.

:func:`upload_mission` runs over a link already open; :func:`send_mission` is the whole
workflow a command runs: check the items, connect, upload, read back. Both validate the
mission and its fence (:func:`~mavplan.mission.validate_items`, once each) before anything is
sent; :meth:`MissionLink.upload <mavplan.link.session.MissionLink.upload>` validates what it is
given directly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..mission import MissionItem, fence_items, validate_items
from .codec import FENCE, MISSION, compare_missions
from .errors import MissionMismatch, VehicleRefused
from .session import MissionLink
from .settings import LinkSettings
from .transfers import TransferStats


@dataclass
class UploadReport:
    """Transfers of one upload: the mission, the fence, and the read-back verification."""

    mission: TransferStats
    fence: TransferStats | None = None
    verify: TransferStats | None = None


def upload_mission(
    link: MissionLink,
    items: Sequence[MissionItem],
    *,
    fence: Sequence[MissionItem] = (),
    verify: bool = True,
    deadline_s: float | None = None,
) -> UploadReport:
    """Upload a mission (and a fence), then read both back and compare them item by item.

    Success is reported only when the read-back matches: a vehicle that holds anything else
    raises :class:`MissionMismatch`. Both are validated before anything is sent.

    Raises:
        InputError: items MAVLink cannot carry.
        LinkError: a failed transfer; :class:`MissionMismatch` when the vehicle holds
            something else than what was sent.
    """
    _validate(items, fence)
    return _upload_and_verify(link, items, fence, verify, deadline_s)


def send_mission(
    settings: LinkSettings,
    items: Sequence[MissionItem],
    *,
    fence_zones: Sequence = (),
    verify: bool = True,
    progress: Callable[[int, int], None] | None = None,
    connected: Callable[[MissionLink], None] | None = None,
) -> UploadReport:
    """Connect to the vehicle ``settings`` names, upload ``items`` (and ``fence_zones``, danger
    zones, as exclusion circles) and, unless not ``verify``, read both back (:func:`upload_mission`).

    Both are validated before any connection is made. ``connected(link)`` is told the link
    once the vehicle is found, before anything is sent; ``progress`` is the link's.

    Raises:
        InputError: bad settings, or items MAVLink cannot carry (nothing is opened).
        LinkError: as :func:`upload_mission`.
    """
    fence = fence_items(fence_zones)
    _validate(items, fence)
    with MissionLink.connect(settings, progress=progress) as link:
        if connected is not None:
            connected(link)
        return _upload_and_verify(link, items, fence, verify, None)


def _validate(items: Sequence[MissionItem], fence: Sequence[MissionItem]) -> None:
    validate_items(items, "the mission to upload")
    validate_items(fence, "the fence to upload")


def _upload_and_verify(link: MissionLink, items: Sequence[MissionItem], fence: Sequence[MissionItem], verify: bool,
                       deadline_s: float | None) -> UploadReport:  # fmt: skip
    """:func:`upload_mission` of items already validated."""
    # with a read-back to come, an upload whose ACK was lost need not be sent again first
    report = UploadReport(link._upload(items, MISSION, deadline_s, unconfirmed_ok=verify))
    if fence:
        report.fence = link._upload(fence, FENCE, deadline_s, unconfirmed_ok=verify)
    if not verify:
        return report
    report.verify = TransferStats()
    for sent, mission_type, upload_stats, home in ((items, MISSION, report.mission, False),
                                                   (fence, FENCE, report.fence, True)):  # fmt: skip
        if not sent:
            continue
        try:
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare_missions(sent, held, home_position=home)
        except VehicleRefused:
            if upload_stats.confirmed:
                raise
            differences = ["the vehicle refused the read-back"]  # ArduPilot, still receiving: DENIED
        if differences and not upload_stats.confirmed:  # it never arrived whole: send it again, then judge
            upload_stats.add(link._upload(sent, mission_type, deadline_s))
            held, stats = link.download(mission_type, deadline_s)
            report.verify.add(stats)
            differences = compare_missions(sent, held, home_position=home)
        if differences:
            raise MissionMismatch("mission" if mission_type == MISSION else "fence", differences)
    return report
