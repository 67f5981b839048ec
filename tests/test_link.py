"""Upload and download against real peers: MAVSDK's vehicle-side mission server and MAVProxy."""

from __future__ import annotations

import re
import subprocess
import sys
import time

import pytest

from mavplan.formats import read_wpl, write_mission
from mavplan.link import FENCE, LinkError, MissionLink, compare_missions, upload_mission
from mavplan.planner import PlanSettings, plan_mission
from mavplan.scenario import load_scenario

from .conftest import SCENARIOS, invoke
from .peers import MAVProxy, Relay, Vehicle, VehiclePool

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
QUICK = PlanSettings(swarm_size=20, iterations=20, waypoints=5)


@pytest.fixture(scope="module")
def vehicles():
    pool = VehiclePool()
    yield pool
    pool.close()


@pytest.fixture
def vehicle(vehicles):
    v = vehicles.take()
    yield v
    v.close()


@pytest.fixture(scope="module")
def missions(tmp_path_factory, dems):
    """One planned mission file per shipped scenario (small budget: the link is what is tested)."""
    out = {}
    for path in SCENARIOS:
        sc = load_scenario(path)
        plan = plan_mission(sc.dem_paths, sc.start, sc.goal, sc.zones, QUICK.updated(**sc.settings))
        f = tmp_path_factory.mktemp("m") / f"{path.stem}.waypoints"
        write_mission(plan.items, f)
        out[path.stem] = (f, sc)
    return out


def mavplan(*args, timeout_s: float = 120, process: bool = False):
    """The CLI: (exit code, stdout, stderr, seconds). In this process (its errors and exit
    codes are the same, and it saves a second an interpreter start), or with ``process``
    in its own, as a user runs it."""
    t0 = time.monotonic()
    if not process:
        r = invoke(*args)
        return r.exit_code, r.stdout, r.stderr, time.monotonic() - t0
    p = subprocess.run(
        [sys.executable, "-m", "mavplan", *map(str, args)], capture_output=True, text=True, timeout=timeout_s
    )
    return p.returncode, p.stdout, p.stderr, time.monotonic() - t0


# the largest shipped mission; the others travel in the tests below and in the fault suite
@pytest.mark.parametrize("name", ["dakrong"])
def test_upload_delivers_the_file_and_download_reads_it_back(name, missions, vehicle, tmp_path):
    path, _ = missions[name]
    items = read_wpl(path)
    code, out, err, _ = mavplan("upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{vehicle.port}")
    assert code == 0, err
    assert "verified: the vehicle holds exactly this mission and no rally points" in out
    result, held, rows = vehicle.next_mission()
    assert compare_missions(items, held, home_position=True) == []
    # on the wire: _INT frames and round(deg * 1e7)
    assert {r[1] for r in rows} <= {5, 6, 11}
    assert [r[9] for r in rows] == [round(it.lat_deg * 1e7) for it in items]
    assert [r[10] for r in rows] == [round(it.lon_deg * 1e7) for it in items]

    back = tmp_path / "back.waypoints"
    code, out, err, _ = mavplan("download", "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--out", back)
    assert code == 0, err
    assert compare_missions(items, read_wpl(back), home_position=True) == []
    assert [it.frame for it in read_wpl(back)] == [it.frame for it in items]  # file frames again
    assert "rally points" not in out and not (tmp_path / "back.rally.waypoints").exists()  # none held: nothing extra


def test_upload_checks_the_mission_first_and_sends_only_a_safe_one(missions, vehicle, tmp_path):
    """``upload`` checks against the DEM, zones and aircraft before it connects: the planned
    mission goes through; one waypoint put 141 m below the ground is refused (exit 1, the
    problem named, the vehicle never contacted: it still holds the first mission)."""
    import dataclasses
    import json

    import rasterio

    from mavplan.zones import zones_to_geojson

    path, sc = missions["daklak"]
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(zones_to_geojson(sc.zones)))
    check = ("--dem", sc.dem_paths[0], "--zones", zones)
    code, out, err, _ = mavplan("upload", path, *check, "--connect", f"udpout:127.0.0.1:{vehicle.port}")
    assert code == 0, err
    assert out.startswith("checked: clears the terrain by ") and "verified" in out, out
    assert "failsafe RTL (to home)" in err, err  # judged: to home, with no rally points
    _, held, _ = vehicle.next_mission()
    assert compare_missions(read_wpl(path), held, home_position=True) == []

    items = read_wpl(path)
    k, wp = next((k, it) for k, it in enumerate(items) if k > 1 and it.command == 16)
    with rasterio.open(sc.dem_paths[0]) as ds:
        ground = float(next(ds.sample([(wp.lon_deg, wp.lat_deg)]))[0])
    low = tmp_path / "low.waypoints"
    write_mission([*items[:k], dataclasses.replace(wp, frame=0, alt_m=ground - 141.0), *items[k + 1 :]], low)
    code, out, err, _ = mavplan("upload", low, *check, "--connect", f"udpout:127.0.0.1:{vehicle.port}")
    assert code == 1 and re.search(r"leg \d+ passes -1\d\d\.\d m above terrain", err), err
    assert err.strip().splitlines()[-1].startswith("mavplan: error: not uploaded: the mission fails the check"), err
    assert "vehicle" not in out and vehicle.missions.empty()  # refused before any connection

    code, _, err, _ = mavplan("upload", low, "--connect", f"udpout:127.0.0.1:{vehicle.port}")
    assert code == 2 and "give --dem" in err and "--no-check" in err, err


def test_mavproxy_delivers_the_same_items_as_our_uploader(missions, vehicle, tmp_path):
    path, _ = missions["daklak"]
    assert mavplan("upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{vehicle.port}")[0] == 0
    _, ours, _ = vehicle.next_mission()
    gcs = MAVProxy(vehicle.port, tmp_path)
    try:
        assert gcs.wait_for("online system"), "".join(gcs.lines)
        time.sleep(1.0)  # let MAVProxy finish fetching what the vehicle holds
        gcs.command(f"wp load {path}")
        _, theirs, _ = vehicle.next_mission()
    finally:
        gcs.close()
    assert len(theirs) == len(ours)
    for a, b in zip(ours, theirs):
        assert (a.seq, a.command, a.current, a.autocontinue, a.params) == (
            b.seq,
            b.command,
            b.current,
            b.autocontinue,
            b.params,
        )
        assert a.frame in (5, 6, 11) and b.frame in (0, 3, 10) and a.frame == {0: 5, 3: 6, 10: 11}[b.frame]
        # MAVProxy truncates deg * 1e7 where we round: at most one unit apart
        assert abs(a.lat_deg - b.lat_deg) <= 1.01e-7 and abs(a.lon_deg - b.lon_deg) <= 1.01e-7
        assert a.alt_m == b.alt_m


def test_upload_survives_20_percent_loss_each_way(missions, vehicle):
    path, _ = missions["daklak"]
    relay = Relay(vehicle.port, loss=0.2, seed=1)
    try:
        code, out, err, seconds = mavplan("upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{relay.port}")
    finally:
        relay.close()
    assert code == 0, err
    assert "verified" in out
    assert relay.dropped["up"] > 0 and relay.dropped["down"] > 0
    retries = re.findall(r"(\d+) resends, (\d+) restarts", out)
    assert len(retries) == 2
    print(f"20 % loss: {seconds:.1f} s, dropped {relay.dropped}, (resends, restarts) upload/verify {retries}")


def test_legacy_mission_request_is_answered(missions, vehicle):
    path, _ = missions["langco"]
    relay = Relay(vehicle.port, legacy_requests=True)
    try:
        code, out, err, _ = mavplan("upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{relay.port}")
    finally:
        relay.close()
    assert code == 0, err
    assert compare_missions(read_wpl(path), vehicle.next_mission()[1], home_position=True) == []


def test_no_vehicle_fails_in_bounded_time(missions, vehicle):
    path, sc = missions["daklak"]
    relay = Relay(vehicle.port, loss=1.0)
    try:
        code, out, err, seconds = mavplan(
            "upload",
            path,
            "--no-check",
            "--connect",
            f"udpout:127.0.0.1:{relay.port}",
            "--heartbeat-timeout",
            1,
            process=True,
        )
    finally:
        relay.close()
    assert code == 1
    assert err.strip().splitlines()[-1] == (
        f"mavplan: error: no heartbeat from a vehicle on udpout:127.0.0.1:{relay.port} within 1 s"
    )
    assert seconds < 5


def test_silent_vehicle_times_out_after_five_resends(missions, vehicle):
    """The real vehicle behind a relay that passes only heartbeats up. With a 0.2 s protocol
    timeout the window is 1.2 s (tests/test_link_faults.py has the 1.5 s one in virtual time)."""
    path, _ = missions["daklak"]
    relay = Relay(vehicle.port, only_heartbeats_up=True)
    try:
        with MissionLink.connect(f"udpout:127.0.0.1:{relay.port}", timeout_s=0.2) as link:
            t0 = time.monotonic()
            with pytest.raises(LinkError, match="did not answer MISSION_COUNT after 5 resends"):
                link.upload(read_wpl(path))
            seconds = time.monotonic() - t0
    finally:
        relay.close()
    assert 6 * 0.2 - 0.05 < seconds < 3  # the window, then it gives up: no restart of what never began
    assert relay.dropped["up"] >= 6


def test_nack_is_reported_by_name(missions, vehicle):
    path, _ = missions["daklak"]
    relay = Relay(vehicle.port, nack=4)  # MAV_MISSION_NO_SPACE
    try:
        code, _, err, _ = mavplan("upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{relay.port}")
    finally:
        relay.close()
    assert code == 1
    assert err.strip().splitlines()[-1] == "mavplan: error: the vehicle refused the mission: MAV_MISSION_NO_SPACE"


def test_fence_upload_holds_the_zones(missions, vehicle, tmp_path):
    import json

    from mavplan.zones import zones_to_geojson

    path, sc = missions["daklak"]
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(zones_to_geojson(sc.zones)))
    code, out, err, _ = mavplan(
        "upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--fence", "--zones", zones
    )
    assert code == 0, err
    assert f"uploaded {len(sc.zones)} fence circles" in out and "this mission, fence and no rally points" in out
    with MissionLink.connect(f"udpout:127.0.0.1:{vehicle.port}") as link:
        fence, _ = link.download(FENCE)
    assert [(f.command, f.param1) for f in fence] == [(5004, pytest.approx(z.radius_m)) for z in sc.zones]
    assert [(round(f.lat_deg, 7), round(f.lon_deg, 7)) for f in fence] == [(z.lat_deg, z.lon_deg) for z in sc.zones]


def test_plan_then_upload(vehicle, tmp_path, dems):
    out = tmp_path / "m.waypoints"
    code, stdout, err, _ = mavplan(
        "plan", "--scenario", SCENARIOS[0], "--out", out, "--upload", f"udpout:127.0.0.1:{vehicle.port}"
    )
    assert code == 0, err
    assert "verified" in stdout
    assert compare_missions(read_wpl(out), vehicle.next_mission()[1], home_position=True) == []


def test_unreadable_mission_file(tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t0\n")
    code, _, err, _ = mavplan("upload", bad, "--no-check", "--connect", "udpout:127.0.0.1:9")
    assert code == 2 and err.strip().splitlines() == [
        "mavplan: error: bad.waypoints: line 2 has 3 columns, expected 12"
    ]


def test_a_nack_for_another_ground_station_is_ignored(missions, vehicle):
    path, _ = missions["daklak"]
    relay = Relay(vehicle.port, nack=4, nack_component=230)  # NO_SPACE addressed to MAVProxy's component
    try:
        code, out, err, _ = mavplan("upload", path, "--no-check", "--connect", f"udpout:127.0.0.1:{relay.port}")
    finally:
        relay.close()
    assert code == 0, err
    assert "verified" in out


def test_a_refused_download_is_reported_at_once(vehicle, tmp_path):
    relay = Relay(vehicle.port, nack=3, nack_on="MISSION_REQUEST_LIST")  # MAV_MISSION_UNSUPPORTED
    try:
        code, _, err, seconds = mavplan(
            "download", "--connect", f"udpout:127.0.0.1:{relay.port}", "--out", tmp_path / "m.waypoints"
        )
    finally:
        relay.close()
    assert code == 1 and err.strip() == "mavplan: error: the vehicle refused the download: MAV_MISSION_UNSUPPORTED"
    assert seconds < 5 and not (tmp_path / "m.waypoints").exists()


def test_connecting_to_a_regular_file_is_bad_input(missions):
    path, _ = missions["daklak"]
    code, _, err, _ = mavplan("upload", path, "--no-check", "--connect", path, "--heartbeat-timeout", 1)
    assert code == 2 and err.strip().splitlines() == [f"mavplan: error: connection '{path}' is not a serial device"]


def test_compare_treats_nan_as_different_from_a_number():
    from mavplan.mission import MissionItem

    a = [MissionItem(0, 0, 16), MissionItem(1, 3, 16, param4=float("nan"), lat_deg=1.0, lon_deg=2.0, alt_m=100.0)]
    b = [MissionItem(0, 0, 16), MissionItem(1, 6, 16, param4=90.0, lat_deg=1.0, lon_deg=2.0, alt_m=100.0)]
    assert compare_missions(a, b) == ["item 1: param4 nan != 90"]
    assert compare_missions(a, a) == []


def test_a_tcp_peer_that_closes_or_refuses_is_one_line(missions):
    import socket
    import threading

    path, sc = missions["daklak"]
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]

    def accept_and_close():
        conn, _ = server.accept()
        time.sleep(0.3)
        conn.close()

    threading.Thread(target=accept_and_close, daemon=True).start()
    code, out, err, seconds = mavplan(
        "upload", path, "--dem", sc.dem_paths[0], "--connect", f"tcp:127.0.0.1:{port}", "--heartbeat-timeout", 3
    )
    assert code == 1, err
    assert err.splitlines()[-1] == f"mavplan: error: the vehicle closed the connection tcp:127.0.0.1:{port}"
    assert all(line.startswith("mavplan: warning: a failsafe RTL") for line in err.splitlines()[:-1]), err
    assert out.startswith("checked: ") and len(out.splitlines()) == 1 and seconds < 10
    server.close()
    code, _, err, _ = mavplan("upload", path, "--dem", sc.dem_paths[0], "--connect", f"tcp:127.0.0.1:{port}")
    assert code == 1 and err.splitlines()[-1].startswith("mavplan: error: cannot open"), err
    assert all(line.startswith("mavplan: warning: a failsafe RTL") for line in err.splitlines()[:-1]), err


def test_a_plan_file_with_an_unset_param_goes_up_and_comes_back_as_plan(missions, vehicle, tmp_path):
    """A .plan goes up and comes back as .plan with the same items. QGroundControl writes an
    unset param (e.g. a waypoint's yaw) as null: it travels as NaN and stays unset."""
    import dataclasses
    import json
    import math

    path, _ = missions["daklak"]
    plan = tmp_path / "m.plan"
    assert mavplan("convert", path, plan)[0] == 0
    doc = json.loads(plan.read_text())
    doc["mission"]["items"][1]["params"][3] = None  # the first waypoint's yaw
    plan.write_text(json.dumps(doc))
    code, out, err, _ = mavplan("upload", plan, "--no-check", "--connect", f"udpout:127.0.0.1:{vehicle.port}")
    assert code == 0 and "verified" in out, err
    _, held, _ = vehicle.next_mission()
    assert math.isnan(held[2].param4) and held[2].param1 == 0.0
    back = tmp_path / "back.plan"
    assert mavplan("download", "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--out", back)[0] == 0
    text = back.read_text()
    assert "NaN" not in text and json.loads(text)["mission"]["items"][1]["params"][3] is None
    from mavplan.formats import read_mission

    sent = read_wpl(path)
    assert compare_missions([*sent[:2], dataclasses.replace(sent[2], param4=math.nan), *sent[3:]],
                            read_mission(back), home_position=True) == []  # fmt: skip


def test_a_vehicle_restarted_mid_upload_ends_up_holding_the_mission(missions):
    """The MAVSDK vehicle is stopped 0.15 s into a 9-item upload (40 ms round trips) and a new
    one started on its port: the mission is sent again, and success is reported only after the
    new vehicle's read-back matches the file."""
    import threading

    path, _ = missions["daklak"]
    items = read_wpl(path)
    first = Vehicle()
    relay = Relay(first.port, delay_s=0.02)
    second: list[Vehicle] = []

    def restart() -> None:
        time.sleep(0.15)
        first.close()
        second.append(Vehicle(port=first.port))

    try:
        with MissionLink.connect(f"udpout:127.0.0.1:{relay.port}") as link:
            thread = threading.Thread(target=restart)
            thread.start()
            report = upload_mission(link, items)
            thread.join()
        # recovered one of two ways: the upload started again, or (its items all sent into the
        # gap, no ACK) judged by a read-back that found the new vehicle empty and sent it again
        m = report.mission
        assert m.restarts >= 1 or (not m.confirmed and m.sent > 2 * len(items)), m
        assert report.verify is not None
        result, held, _ = second[0].next_mission()
        assert compare_missions(items, held) == []
    finally:
        relay.close()
        for v in second:
            v.close()


def test_link_settings_are_the_one_source_of_the_link_defaults():
    """Our ids are a ground station's MAV_COMP_ID_MISSIONPLANNER (written as a number in
    LinkSettings, so that the command line need not load pymavlink), and every command's link
    options default to LinkSettings' fields."""
    import dataclasses

    from mavplan.cli import main
    from mavplan.link import LinkSettings, mavlink

    assert (LinkSettings.source_system, LinkSettings.source_component) == (255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    fields = {f.name: f.default for f in dataclasses.fields(LinkSettings)}
    for command in ("upload", "download", "plan"):
        params = {p.name: p.default for p in main.commands[command].params}
        given = {name for name, default in fields.items() if default is not None} & params.keys()
        assert "baud" in given and {n: params[n] for n in given} == {n: fields[n] for n in given}, command


# ----------------------------------------------------------------------------- rally points


def _two_rally_points(items):
    """Two rally points 2-3 km from home, 113 m and 80 m above it (frame 3, 5100)."""
    from mavplan.mission import MissionItem

    home = items[0]
    return [
        MissionItem(0, 3, 5100, lat_deg=round(home.lat_deg + 0.0212345, 7), lon_deg=round(home.lon_deg + 0.0123456, 7),
                    alt_m=113),
        MissionItem(1, 3, 5100, lat_deg=round(home.lat_deg - 0.015, 7), lon_deg=round(home.lon_deg + 0.02, 7),
                    alt_m=80),
    ]  # fmt: skip


def _rally_rows(rally):
    """The rows the vehicle must print for ``rally``: MISSION_ITEM_INT 5100 in frame 6, 1e7 ints, mission_type 2."""
    return [(r.seq, 6, 5100, round(r.lat_deg * 1e7), round(r.lon_deg * 1e7), r.alt_m, 2) for r in rally]


def test_upload_sends_the_rally_points_after_the_mission_and_download_writes_them(missions, vehicle, tmp_path):
    """The rally points beside a .waypoints mission (its sidecar, found by default) go up after it as
    the rally list (mission_type 2) and are verified; ``download`` writes them back, into a .plan or
    into the sidecar of a .waypoints."""
    import shutil

    from mavplan.formats import read_mission, read_rally

    src, _ = missions["daklak"]
    items = read_wpl(src)
    rally = _two_rally_points(items)
    mission = tmp_path / "m.waypoints"
    write_mission(items, mission, rally=rally)
    assert mission.read_text() == src.read_text() and (tmp_path / "m.rally.waypoints").is_file()
    code, out, err, _ = mavplan("upload", mission, "--no-check", "--connect", f"udpout:127.0.0.1:{vehicle.port}")
    assert code == 0, err
    assert "uploaded 2 rally points" in out
    assert "verified: the vehicle holds exactly this mission and rally points" in out
    assert re.search(r"note: 2 rally point\(s\) \(\S+/m\.rally\.waypoints\) are uploaded after the mission", err), err
    _, held, rows = vehicle.next_mission()
    assert {r[12] for r in rows} == {0} and compare_missions(items, held, home_position=True) == []
    _, _, rows = vehicle.next_mission()  # then the rally list, by itself
    assert [(r[0], r[1], r[2], r[9], r[10], r[11], r[12]) for r in rows] == _rally_rows(rally)
    assert rows[0][9:11] == [round((items[0].lat_deg + 0.0212345) * 1e7), round((items[0].lon_deg + 0.0123456) * 1e7)]

    back = tmp_path / "back.plan"
    code, out, err, _ = mavplan("download", "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--out", back)
    assert code == 0, err
    assert f"downloaded {len(items)} items and 2 rally points" in out
    assert compare_missions(items, read_mission(back, rally_ok=True), home_position=True) == []
    got = read_rally(back)
    assert [(g.frame, g.command, round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), g.alt_m) for g in got] == [
        (3, 5100, round(r.lat_deg * 1e7), round(r.lon_deg * 1e7), r.alt_m) for r in rally
    ]
    wpl = tmp_path / "back.waypoints"
    assert mavplan("download", "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--out", wpl)[0] == 0
    assert read_rally(tmp_path / "back.rally.waypoints") == rally  # 8 decimals: the same floats
    assert compare_missions(items, read_wpl(wpl), home_position=True) == []

    # the next mission goes up without rally points: the vehicle's list is emptied (its failsafe was judged to
    # home), and a download into a folder holding an old sidecar removes that sidecar with the write
    shutil.copyfile(src, tmp_path / "plain.waypoints")
    code, out, err, _ = mavplan("upload", tmp_path / "plain.waypoints", "--no-check", "--connect",
                                f"udpout:127.0.0.1:{vehicle.port}")  # fmt: skip
    assert code == 0 and "this mission and no rally points" in out and "rally point(s)" not in err, err
    vehicle.next_mission()  # (a cleared list is no incoming mission to MAVSDK's server)
    with MissionLink.connect(f"udpout:127.0.0.1:{vehicle.port}") as link:
        from mavplan.link import RALLY

        assert link.download(RALLY)[0] == []
    shutil.copyfile(tmp_path / "back.rally.waypoints", tmp_path / "old.rally.waypoints")
    (tmp_path / "old.waypoints").write_text("QGC WPL 110\n")
    code, out, err, _ = mavplan("download", "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--out",
                                tmp_path / "old.waypoints")  # fmt: skip
    assert code == 0 and "rally points" not in out, err
    assert f"note: removed {tmp_path / 'old.rally.waypoints'}: the vehicle holds no rally points" in err, err
    assert not (tmp_path / "old.rally.waypoints").exists()
    assert compare_missions(items, read_wpl(tmp_path / "old.waypoints"), home_position=True) == []


def test_upload_takes_a_plans_own_rally_points_or_the_rally_option(missions, vehicle, tmp_path):
    """A .plan's rallyPoints go up with it by default; --rally FILE (a .plan or a rally .waypoints)
    gives them instead; a mission file given as --rally is refused before any connection."""
    import json

    from mavplan.formats import rally_sidecar

    src, _ = missions["daklak"]
    items = read_wpl(src)
    rally = _two_rally_points(items)
    plan = tmp_path / "m.plan"
    write_mission(items, plan, rally=rally)
    assert len(json.loads(plan.read_text())["rallyPoints"]["points"]) == 2 and not rally_sidecar(plan).exists()
    connect = ("--connect", f"udpout:127.0.0.1:{vehicle.port}")
    code, out, err, _ = mavplan("upload", plan, "--no-check", *connect)
    assert code == 0 and "uploaded 2 rally points" in out and "(the rallyPoints of m.plan)" in err, err
    vehicle.next_mission()
    assert [(r[0], r[1], r[2], r[9], r[10], r[11], r[12]) for r in vehicle.next_mission()[2]] == _rally_rows(rally)

    import dataclasses

    one = tmp_path / "one.plan"
    write_mission(items, one, rally=[dataclasses.replace(rally[1], seq=0)])
    code, out, err, _ = mavplan("upload", src, "--no-check", "--rally", one, *connect)
    assert code == 0 and "uploaded 1 rally points" in out and "verified" in out, err
    vehicle.next_mission()
    rows = vehicle.next_mission()[2]
    assert [(r[0], r[9], r[10], r[11], r[12]) for r in rows] == [(0, *_rally_rows(rally)[1][3:])]
    code, out, err, _ = mavplan("download", *connect, "--out", tmp_path / "view.kml")  # for viewing: no sidecar
    assert code == 0 and "and 1 rally points" in out and "kml holds no rally points" in err, err
    assert not rally_sidecar(tmp_path / "view.kml").exists()

    code, _, err, _ = mavplan("upload", plan, "--no-check", "--rally", src, *connect)
    assert code == 2 and err.strip() == (
        f"mavplan: error: {src.name}: item 0: command 16 is not a rally point (MAV_CMD_NAV_RALLY_POINT, 5100)"
    )
    assert vehicle.missions.empty()


def test_mavproxy_loads_our_rally_sidecar_and_we_read_what_it_saves(missions, vehicle, tmp_path):
    """MAVProxy's ``rally load`` sends our sidecar to the vehicle as the same rally list; what its
    ``rally save`` writes back is read as the same points (MAVProxy writes %f: 6 decimals)."""
    from mavplan.formats import read_rally

    src, _ = missions["daklak"]
    items = read_wpl(src)
    rally = _two_rally_points(items)
    write_mission(items, tmp_path / "m.waypoints", rally=rally)
    gcs = MAVProxy(vehicle.port, tmp_path)
    try:
        assert gcs.wait_for("online system"), "".join(gcs.lines)
        time.sleep(1.0)  # let MAVProxy finish fetching what the vehicle holds
        gcs.command(f"rally load {tmp_path / 'm.rally.waypoints'}")
        _, _, rows = vehicle.next_mission()
        gcs.command(f"rally save {tmp_path / 'saved.txt'}")
        assert gcs.wait_for("Saved 2 rally items"), "".join(gcs.lines)
    finally:
        gcs.close()
    # MAVProxy sends MISSION_ITEM_INT in frame 3 and truncates deg * 1e7 where we round
    assert [(r[0], r[1], r[2], r[11], r[12]) for r in rows] == [(r.seq, 3, 5100, r.alt_m, 2) for r in rally]
    assert all(abs(r[9] - round(p.lat_deg * 1e7)) <= 1 and abs(r[10] - round(p.lon_deg * 1e7)) <= 1
               for r, p in zip(rows, rally))  # fmt: skip
    saved = read_rally(tmp_path / "saved.txt")
    assert [(s.frame, s.command, s.alt_m) for s in saved] == [(3, 5100, r.alt_m) for r in rally]
    assert all(abs(s.lat_deg - r.lat_deg) <= 1e-6 and abs(s.lon_deg - r.lon_deg) <= 1e-6 for s, r in zip(saved, rally))


def test_rally_read_back_compares_frame_families_and_ignores_autocontinue():
    """ArduPilot gives a rally point back in frame 3 for the 6 sent, with autocontinue 0; a lower
    altitude or another position is a difference."""
    import dataclasses

    from mavplan.link import rally_differences
    from mavplan.mission import MissionItem

    sent = [MissionItem(0, 3, 5100, lat_deg=13.2, lon_deg=108.0, alt_m=113),
            MissionItem(1, 3, 5100, lat_deg=13.3, lon_deg=108.1, alt_m=80)]  # fmt: skip
    ardupilot = [dataclasses.replace(it, frame=6, autocontinue=0) for it in sent]
    assert rally_differences(sent, ardupilot) == []
    lower = [ardupilot[0], dataclasses.replace(ardupilot[1], alt_m=79.0)]
    assert rally_differences(sent, lower) == ["item 1: altitude 80.00 != 79.00"]
    assert rally_differences(sent, [dataclasses.replace(ardupilot[0], lat_deg=13.2000001), ardupilot[1]]) == [
        "item 0: position 13.2000000,108.0000000 != 13.2000001,108.0000000"
    ]
    assert rally_differences(sent, ardupilot[:1]) == ["the vehicle holds 1 items, the file has 2"]


def test_upload_judges_the_failsafe_with_the_rally_points_it_sends(missions, vehicle, tmp_path):
    """The check before upload judges a failsafe RTL to home or the nearest of the rally points that go
    up with the mission; --strict-failsafe refuses an unsafe one before any connection (daklak's RTL
    hits the terrain 11-13 km out, to home as to these two points near it)."""
    src, sc = missions["daklak"]
    items = read_wpl(src)
    mission = tmp_path / "m.waypoints"
    write_mission(items, mission, rally=_two_rally_points(items))
    connect = ("--connect", f"udpout:127.0.0.1:{vehicle.port}")
    code, out, err, _ = mavplan("upload", mission, "--dem", sc.dem_paths[0], "--strict-failsafe", *connect)
    assert code == 1 and "  - --strict-failsafe: a failsafe RTL (to home or 2 rally point(s)) from " in err, err
    assert "not uploaded" in err.splitlines()[-1] and "vehicle" not in out and vehicle.missions.empty()
    code, out, err, _ = mavplan("upload", mission, "--dem", sc.dem_paths[0], "--failsafe-clearance", 0, *connect)
    assert code == 0 and "mavplan: warning: a failsafe RTL (to home or 2 rally point(s)) from " in err, err
    assert "does not judge" not in err and "this mission and rally points" in out
    assert len(vehicle.next_mission()[1]) == len(items) and len(vehicle.next_mission()[1]) == 2
    code, _, err, _ = mavplan("upload", mission, "--dem", sc.dem_paths[0], "--failsafe-clearance", -5, *connect)
    assert code == 2 and "the failsafe clearance must be a number from 0 to 10000 m, got -5" in err, err
    code, _, err, _ = mavplan("upload", mission, "--no-check", "--strict-failsafe", *connect)
    assert code == 2 and "--strict-failsafe" in err and vehicle.missions.empty()
