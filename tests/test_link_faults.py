"""The link's transfers through a simulated radio and vehicle, in virtual time (tests/sim_radio.py).

Every fault of issue 13 at both of MAVSDK's timeouts, many seeds, in milliseconds of real
time. Each success is checked against what the simulated vehicle holds: nothing may be
reported as uploaded that the vehicle does not hold exactly. The resend and restart counts
are asserted, not only the outcome. tests/test_link.py keeps the runs against the real
MAVSDK vehicle.
"""

from __future__ import annotations

import pytest

from mavplan.link import (
    FENCE,
    MISSION,
    RALLY,
    LinkError,
    LinkSettings,
    MissionLink,
    RetryPolicy,
    from_wire,
    mavlink,
    to_wire,
    upload_mission,
)
from mavplan.mission import MissionItem

from .sim_radio import GCS, Channel, SimRadio, SimVehicle

ITEMS = [MissionItem(0, 0, 16, lat_deg=11.8, lon_deg=108.5, alt_m=1000.0)] + [
    MissionItem(i, 3, 16, lat_deg=11.8 + 0.001 * i, lon_deg=108.5 + 0.002 * i, alt_m=100.0 + i) for i in range(1, 9)
]
FENCE_ITEMS = [MissionItem(i, 0, 5004, param1=400.0 + i, lat_deg=11.81 + 0.01 * i, lon_deg=108.51) for i in range(5)]


class ClearingVehicle(SimVehicle):
    """:class:`SimVehicle` that also answers MISSION_CLEAR_ALL as MAVSDK's server does (measured):
    when idle, it holds none of that type and ACKs it ACCEPTED; mid-transfer it ignores it. Every
    upload clears the rally list of a mission without rally points."""

    def handle(self, msg, now: float) -> list:
        if msg.get_type() != "MISSION_CLEAR_ALL" or self.down_until > now:
            return super().handle(msg, now)
        if self.state != "idle":
            return []
        self.held[msg.mission_type] = []
        return [mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)]


def link_over(radio: SimRadio) -> MissionLink:
    return MissionLink(radio, policy=RetryPolicy(clock=radio.clock))


def held(vehicle: SimVehicle, mission_type: int) -> list[MissionItem]:
    return [from_wire(m) for m in vehicle.held.get(mission_type, [])]


def same(a: list[MissionItem], b: list[MissionItem]) -> bool:
    fields = ("seq", "frame", "command", "param1", "lat_deg", "lon_deg", "alt_m")
    return len(a) == len(b) and all(
        all(abs(getattr(x, f) - getattr(y, f)) < 1e-6 for f in fields) for x, y in zip(a, b)
    )


def transfer(up: Channel, down: Channel, seed: int, vehicle_timeout_s: float = 1.5, **vehicle):
    v = ClearingVehicle(timeout_s=vehicle_timeout_s)
    for k, val in vehicle.items():
        setattr(v, k, val)
    radio = SimRadio(v, up, down, seed=seed)
    with link_over(radio) as link:
        t0 = radio.clock()
        report = upload_mission(link, ITEMS, fence=FENCE_ITEMS)
        elapsed = radio.clock() - t0
    # success is reported only for what the vehicle holds, item for item
    assert same(held(v, MISSION)[1:], ITEMS[1:]) and same(held(v, FENCE), FENCE_ITEMS) and held(v, RALLY) == []
    return report, elapsed, radio, v


@pytest.mark.parametrize("vehicle_timeout_s", [0.5, 1.5])
@pytest.mark.parametrize("loss", [0.2, 0.3])
def test_lossy_radio_every_seed_succeeds(loss, vehicle_timeout_s):
    resends = 0
    for seed in range(10):
        r, elapsed, radio, _ = transfer(Channel(loss=loss), Channel(loss=loss), seed, vehicle_timeout_s)
        resends += r.mission.resent + r.fence.resent + r.verify.resent
        assert radio.stats.lost["up"] + radio.stats.lost["down"] > 0
        assert r.mission.restarts + r.fence.restarts + r.verify.restarts <= 3 * 4  # bounded by the policy
    assert resends > 10  # the losses were repaired by our resends, not only by the vehicle's


def test_a_clean_link_sends_each_message_once():
    r, elapsed, radio, _ = transfer(Channel(), Channel(), 0)
    assert (r.mission.resent, r.fence.resent, r.verify.resent) == (0, 0, 0)
    assert r.mission.restarts == r.verify.restarts == 0 and elapsed < 0.1
    assert radio.sent_types.count("MISSION_ITEM_INT") == len(ITEMS) + len(FENCE_ITEMS)


def test_a_slow_radio_gets_no_spurious_resend():
    """200 ms each way and no loss: the PING sent while the vehicle was looked for timed the
    0.4 s round trip, and every timeout follows it with room to spare."""
    for seed in range(5):
        r, elapsed, radio, _ = transfer(Channel(delay_s=0.2, jitter_s=0.01), Channel(delay_s=0.2, jitter_s=0.01), seed)
        assert (r.mission.resent, r.fence.resent, r.rally.resent, r.verify.resent) == (0, 0, 0, 0)
        assert radio.sent_types.count("MISSION_COUNT") == 2 and radio.sent_types.count("MISSION_CLEAR_ALL") == 1


def test_duplicated_and_reordered_datagrams_do_not_corrupt_the_transfer():
    for seed in range(10):
        ch = Channel(duplicate=0.1, jitter_s=0.004, loss=0.05)
        r, _, radio, v = transfer(ch, Channel(duplicate=0.1, jitter_s=0.004, loss=0.05), seed)
        assert v.counts_received >= 2


def test_garbage_bytes_on_the_radio_are_ignored():
    for seed in range(5):
        # (into our parser: how the vehicle's own parser copes is the vehicle's business)
        r, _, _, _ = transfer(Channel(), Channel(garbage=0.3), seed)
        # (a request garbled on every try for two protocol timeouts looks like a vehicle gone
        # silent: at most one restart, and the read-back in transfer() confirms the result)
        assert r.mission.restarts + r.fence.restarts <= 1 and r.verify.restarts == 0


def test_a_vehicle_that_reboots_mid_upload_gets_the_whole_mission():
    """Silent for 2 s from 4 ms into the upload, then idle with nothing held: the upload is
    started again (a restart counted), and the read-back confirms it."""
    r, _, radio, v = transfer(Channel(delay_s=0.001), Channel(delay_s=0.001), 0, reboot_at=0.056, down_s=2.0)
    assert v.boots == 1 and r.mission.restarts >= 1


def test_a_vehicle_that_never_answers_fails_within_the_window():
    v = SimVehicle()
    radio = SimRadio(v, Channel(), Channel(loss=0.0), seed=0)
    with link_over(radio) as link:
        v.handle = lambda msg, now: []  # it sends heartbeats, and nothing else
        t0 = radio.clock()
        with pytest.raises(LinkError, match="did not answer MISSION_COUNT after 5 resends"):
            link.upload(ITEMS)
        # the protocol's whole window (6 x 1.5 s), no restarts: a vehicle that never answered is not there
        assert 9.0 <= radio.clock() - t0 < 11.0
        assert radio.sent_types.count("MISSION_COUNT") == 6 and radio.sent_types[-1] == "MISSION_ACK"


def test_no_vehicle_at_all_ends_at_the_heartbeat_timeout():
    v = SimVehicle()
    radio = SimRadio(v, Channel(loss=1.0), Channel(loss=1.0), seed=0)
    with pytest.raises(LinkError, match="no heartbeat from a vehicle"):
        MissionLink(radio, LinkSettings(heartbeat_timeout_s=3.0), policy=RetryPolicy(clock=radio.clock))
    assert 3.0 <= radio.clock() < 3.3


def test_the_round_trip_is_timed_before_the_first_transfer():
    """The PING that goes out with our first HEARTBEAT times the round trip (on a 200 ms radio
    its answer comes after the HEARTBEAT, while the first MISSION_COUNT is out): that lost
    count is resent after 1.25 x 0.4 s, not the protocol's 1.5 s. A vehicle that answers no
    PING leaves the protocol's timeout in force."""
    slow = Channel(delay_s=0.2)
    radio = SimRadio(SimVehicle(), slow, slow, seed=0, drop_once=("MISSION_COUNT",))
    counts = []
    send = radio.send
    radio.send = lambda m: (counts.append(radio.clock()) if m.get_type() == "MISSION_COUNT" else None, send(m))
    with link_over(radio) as link:
        stats = link.upload(ITEMS)  # (the PING's answer comes while MISSION_COUNT is out)
        assert link.policy.samples >= 1 and link.policy.srtt_s == pytest.approx(0.4, abs=0.01)
    assert len(counts) == 2 and stats.resent >= 1
    # one sample: 1.25 x 0.4 s + 4 x half of it (TCP's first variation), not the protocol's 1.5 s
    assert counts[1] - counts[0] == pytest.approx(1.3, abs=0.06)

    with link_over(SimRadio(SimVehicle(), Channel(), Channel(), seed=0)) as link:
        assert link.policy.srtt_s == pytest.approx(0.001, abs=1e-4)  # a fast radio: known on connecting
        assert link.policy.rto_s() == 0.1  # the floor, from the first message on
    v = SimVehicle()
    real = v.handle
    v.handle = lambda msg, now: [] if msg.get_type() == "PING" else real(msg, now)
    with link_over(SimRadio(v, Channel(), Channel(), seed=0)) as link:
        assert link.policy.srtt_s is None and link.policy.rto_s() == 1.5


def test_a_lost_count_of_a_download_costs_a_resend_not_the_vehicles_timeout():
    """MAVSDK's server, its MISSION_COUNT lost, ignores another MISSION_REQUEST_LIST until its own
    timeout resends the count (1.5 s). The resent request goes after a cancel, a moment apart,
    which ends that download: done well before the vehicle's timeout."""
    v = SimVehicle(timeout_s=1.5)
    v.held[MISSION] = [
        mavlink.MAVLink_mission_item_int_message(*GCS, **{**to_wire(it), "mission_type": MISSION}) for it in ITEMS
    ]
    radio = SimRadio(v, Channel(), Channel(), seed=0, drop_once=("MISSION_COUNT",))
    with link_over(radio) as link:
        t0 = radio.clock()
        items, stats = link.download()
    assert radio.clock() - t0 < 0.3 and stats.resent == 1 and stats.restarts == 0
    assert same(items[1:], ITEMS[1:])
    first = radio.sent_types.index("MISSION_REQUEST_LIST")
    assert radio.sent_types[first + 1 : first + 3] == ["MISSION_ACK", "MISSION_REQUEST_LIST"]


def test_the_policy_follows_the_round_trip_and_ignores_late_answers():
    p = RetryPolicy(clock=lambda: 0.0)
    assert p.rto_s() == 1.5  # the protocol's, before a sample
    for _ in range(10):
        p.sample(0.4)
    assert p.rto_s() == pytest.approx(0.5)  # 1.25 x the median, no variation
    assert p.rto_s(1) == pytest.approx(0.75) and p.rto_s(5) == 1.5  # back-off, capped
    for late in (1.5, 1.5, 1.5):  # answers that came on the vehicle's own timer
        p.sample(late)
    assert p.rto_s() < 0.7
    q = RetryPolicy(clock=lambda: 0.0)
    for _ in range(5):
        q.sample(0.001)
    assert q.rto_s() == 0.1  # the floor
    assert q.window_s() == 9.0


def count_then(v: SimVehicle, answer):
    """The vehicle's handler: a count of 2 for MISSION_REQUEST_LIST, ``answer(request)`` for the rest."""
    real = v.handle

    def handle(msg, now):
        gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "MISSION_REQUEST_LIST":
            return [mavlink.MAVLink_mission_count_message(*gcs, 2, 0)]
        return answer(msg, gcs) if msg.get_type() == "MISSION_REQUEST_INT" else real(msg, now)

    return handle


def test_a_download_whose_vehicle_falls_silent_is_restarted_then_fails():
    """A vehicle that gives a count and then never sends an item: after two protocol timeouts
    of silence the download starts again (the vehicle gave it up, or rebooted), three times."""
    v = SimVehicle()
    radio = SimRadio(v, Channel(), Channel(), seed=0)
    with link_over(radio) as link:
        v.handle = count_then(v, lambda msg, gcs: [])
        t0 = radio.clock()
        with pytest.raises(LinkError, match="fell silent during the download"):
            link.download()
        assert 4 * 3.0 <= radio.clock() - t0 < 4 * 3.0 + 1.0
        assert radio.sent_types.count("MISSION_REQUEST_LIST") == 4


def test_a_download_that_never_ends_stops_at_the_deadline_of_its_count():
    """A vehicle that gives a count of 2 and answers every request with item 0: the default
    deadline is 30 s + 2 s an item of the count it gave (34 s), not of the largest mission possible."""
    from mavplan.link import DeadlineExceeded

    v = SimVehicle()
    radio = SimRadio(v, Channel(), Channel(), seed=0)
    item0 = {**to_wire(ITEMS[0]), "mission_type": MISSION}
    with link_over(radio) as link:
        v.handle = count_then(v, lambda msg, gcs: [mavlink.MAVLink_mission_item_int_message(*gcs, **item0)])
        t0 = radio.clock()
        with pytest.raises(DeadlineExceeded, match="deadline of 34 s"):
            link.download()
        assert 34.0 <= radio.clock() - t0 < 34.5


def test_the_probe_counts_only_answers_to_what_it_sent():
    """A PING answer must carry our seq and time and be addressed to us; each counts once per
    sender; a TIMESYNC answer must carry our ts1. Anything else is no sample."""
    from mavplan.link.session import RoundTripProbe

    probe = RoundTripProbe(GCS)
    ping, sync = probe.messages(1.0)

    def reply(msg, src=(1, 1)):
        msg.pack(mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))  # (sets the sender)
        return msg

    for wrong in (
        mavlink.MAVLink_ping_message(ping.time_usec + 1, ping.seq, *GCS),  # our seq, another time
        mavlink.MAVLink_ping_message(ping.time_usec, ping.seq, 255, 1),  # not to us
        mavlink.MAVLink_timesync_message(5, sync.ts1 + 1),  # another ts1
        mavlink.MAVLink_timesync_message(0, sync.ts1),  # a request, not an answer
    ):
        probe.on_message(reply(wrong), 1.2)
    assert probe.samples == []
    probe.on_message(reply(mavlink.MAVLink_ping_message(ping.time_usec, ping.seq, *GCS)), 1.25)
    probe.on_message(reply(mavlink.MAVLink_ping_message(ping.time_usec, ping.seq, *GCS)), 1.3)  # a duplicate
    probe.on_message(reply(mavlink.MAVLink_timesync_message(7, sync.ts1), src=(1, 154)), 1.4)  # a camera
    assert probe.samples == [((1, 1), pytest.approx(0.25)), ((1, 154), pytest.approx(0.4))]
    policy = RetryPolicy(clock=lambda: 0.0)
    assert probe.feed(policy, (1, 1)) == 1 and policy.srtt_s == pytest.approx(0.25)


def test_a_vehicle_that_serves_no_fence_fails_in_bounded_time():
    """The mission goes up; the fence's MISSION_COUNT is never answered: its transfer is tried
    three times (the vehicle answered the mission, so it might have been busy) and then fails
    with what went unanswered, before any deadline."""
    v = SimVehicle()
    real = v.handle
    v.handle = lambda msg, now: [] if getattr(msg, "mission_type", 0) == FENCE else real(msg, now)
    radio = SimRadio(v, Channel(), Channel(), seed=0)
    with link_over(radio) as link:
        t0 = radio.clock()
        with pytest.raises(LinkError, match="did not answer MISSION_COUNT after 5 resends"):
            upload_mission(link, ITEMS, fence=FENCE_ITEMS)
        assert 3 * 9.0 <= radio.clock() - t0 < 3 * 9.0 + 2.0
    assert radio.sent_types.count("MISSION_COUNT") == 1 + 3 * 6


def test_a_download_whose_count_is_only_slow_survives_the_cancel():
    """The round trip underestimated (0.25 s known, 0.4 s real): the request is resent after a
    cancel before the count arrives. The vehicle ends the first download on the cancel and
    begins another: the download goes on without a restart or a second window."""
    v = SimVehicle(timeout_s=1.5)
    v.held[MISSION] = [
        mavlink.MAVLink_mission_item_int_message(*GCS, **{**to_wire(it), "mission_type": MISSION}) for it in ITEMS
    ]
    slow = Channel(delay_s=0.2)
    radio = SimRadio(v, slow, slow, seed=0)
    with link_over(radio) as link:
        link.policy.rtts_s[:] = [0.25] * 8
        t0 = radio.clock()
        items, stats = link.download()
    assert same(items[1:], ITEMS[1:]) and stats.restarts == 0 and stats.resent >= 1
    sent = radio.sent_types
    assert "MISSION_ACK" in sent[sent.index("MISSION_REQUEST_LIST") : sent.index("MISSION_REQUEST_INT")]  # a cancel
    assert radio.clock() - t0 < 0.4 * (len(ITEMS) + 2) + 1.0


# ----------------------------------------------------------------------------- the rally list

RALLY_ITEMS = [MissionItem(i, 3, 5100, lat_deg=11.82 + 0.01 * i, lon_deg=108.52, alt_m=150.0 + i) for i in range(3)]


def refusing_rally(v: SimVehicle, result: int) -> None:
    """The vehicle answers every rally transfer (a count, a clear, a request for the list) with ``result``."""
    real = v.handle

    def handle(msg, now):
        kinds = ("MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST_LIST")
        if getattr(msg, "mission_type", 0) == RALLY and msg.get_type() in kinds:
            return [mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, RALLY)]
        return real(msg, now)

    v.handle = handle


def test_every_upload_sets_the_rally_list_and_an_empty_one_clears_it():
    """The rally points go up after the mission and are read back; a later upload without any clears
    the list (MISSION_CLEAR_ALL of the rally type), so the vehicle holds none, and reads that back too."""
    v = ClearingVehicle()
    radio = SimRadio(v, Channel(), Channel(), seed=0)
    with link_over(radio) as link:
        first = upload_mission(link, ITEMS, rally=RALLY_ITEMS)
        assert same(held(v, RALLY), RALLY_ITEMS) and first.rally is not None and first.rally_refused is None
        counts = radio.sent_types.count("MISSION_COUNT")
        second = upload_mission(link, ITEMS)
    assert held(v, RALLY) == [] and same(held(v, MISSION)[1:], ITEMS[1:])
    assert radio.sent_types.count("MISSION_COUNT") == counts + 1  # the mission only: the rally list is cleared
    assert radio.sent_types.count("MISSION_CLEAR_ALL") == 1 and second.rally.sent == 1 and second.rally_refused is None
    # the read-backs: the mission and the rally list each time (three and two items requested, then none)
    assert radio.sent_types.count("MISSION_REQUEST_LIST") == 4


def test_a_vehicle_that_keeps_no_rally_points():
    """A vehicle that answers rally transfers MAV_MISSION_UNSUPPORTED: a mission without rally points
    goes up and is verified (the report says the vehicle keeps none); one with rally points is refused
    as a LinkError; a download gives no rally points and says why."""
    from mavplan.link import VehicleRefused, download_mission

    v = ClearingVehicle()
    refusing_rally(v, mavlink.MAV_MISSION_UNSUPPORTED)
    radio = SimRadio(v, Channel(), Channel(), seed=0)
    with link_over(radio) as link:
        report = upload_mission(link, ITEMS, fence=FENCE_ITEMS)
        assert report.rally is None and report.rally_refused == "MAV_MISSION_UNSUPPORTED"
        assert report.verify is not None and same(held(v, MISSION)[1:], ITEMS[1:])
        got = download_mission(link)
        assert same(got.items[1:], ITEMS[1:]) and got.rally == [] and got.rally_refused == "MAV_MISSION_UNSUPPORTED"
        with pytest.raises(VehicleRefused, match="the vehicle refused the rally points: MAV_MISSION_UNSUPPORTED"):
            upload_mission(link, ITEMS, rally=RALLY_ITEMS)


def test_any_other_refusal_of_the_rally_list_is_an_error():
    """MAV_MISSION_DENIED (ArduPilot busy with another ground station's transfer) says nothing about
    what the vehicle holds: it may keep old rally points. The upload and the download fail."""
    from mavplan.link import download_mission

    v = ClearingVehicle()
    v.held[RALLY] = [
        mavlink.MAVLink_mission_item_int_message(*GCS, **to_wire(it, RALLY)) for it in RALLY_ITEMS
    ]  # left by an earlier upload
    refusing_rally(v, mavlink.MAV_MISSION_DENIED)
    radio = SimRadio(v, Channel(), Channel(), seed=0)
    with link_over(radio) as link:
        with pytest.raises(LinkError, match="refused to clear the rally points: MAV_MISSION_DENIED"):
            upload_mission(link, ITEMS)
        with pytest.raises(LinkError, match="refused the download: MAV_MISSION_DENIED"):
            download_mission(link)
    assert len(held(v, RALLY)) == 3


def test_a_vehicle_holding_other_rally_points_fails_the_read_back():
    """A vehicle that accepts the rally list but keeps its own (the read-back differs) is a mismatch,
    whether rally points were sent or none."""
    from mavplan.link import MissionMismatch

    for sent in (RALLY_ITEMS, []):
        v = ClearingVehicle()
        real = v.handle
        old = [mavlink.MAVLink_mission_item_int_message(*GCS, **to_wire(it, RALLY)) for it in RALLY_ITEMS[:1]]

        def handle(msg, now, real=real, v=v, old=old):
            out = real(msg, now)
            v.held[RALLY] = list(old)  # whatever arrives, it keeps one point of its own
            return out

        v.handle = handle
        with link_over(SimRadio(v, Channel(), Channel(), seed=0)) as link:
            with pytest.raises(MissionMismatch, match="rally list") as exc:
                upload_mission(link, ITEMS, rally=sent)
        assert exc.value.differences == [f"the vehicle holds 1 items, the file has {len(sent)}"]


@pytest.mark.parametrize("vehicle_timeout_s", [0.5, 1.5])
def test_rally_points_survive_a_lossy_radio(vehicle_timeout_s):
    """30 % loss each way, every seed: the vehicle holds exactly the rally points reported uploaded."""
    for seed in range(8):
        v = ClearingVehicle(timeout_s=vehicle_timeout_s)
        radio = SimRadio(v, Channel(loss=0.3), Channel(loss=0.3), seed=seed)
        with link_over(radio) as link:
            report = upload_mission(link, ITEMS, fence=FENCE_ITEMS, rally=RALLY_ITEMS)
        assert same(held(v, RALLY), RALLY_ITEMS) and same(held(v, MISSION)[1:], ITEMS[1:]), seed
        assert report.rally is not None and report.verify is not None
