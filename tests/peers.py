"""Real MAVLink peers for the tests: a MAVSDK vehicle process, MAVProxy, and a lossy UDP relay.

Everything listens on 127.0.0.1 only, and every loop is bounded in time.
"""

from __future__ import annotations

import heapq
import json
import os
import queue
import random
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from mavplan.link import mavlink  # the MAVLink 2 dialect

os.environ["MAVLINK20"] = "1"  # the scripted peers' pymavlink connections speak MAVLink 2, as ours do
from mavplan.mission import MissionItem

HERE = Path(__file__).resolve().parent


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Vehicle:
    """MAVSDK's MissionRawServer as an autopilot on ``udpin://127.0.0.1:port``, in its own process."""

    def __init__(self, port: int | None = None, timeout_s: float = 1.5):
        self.port = port or free_udp_port()
        self.proc = subprocess.Popen(
            [sys.executable, str(HERE / "mavsdk_vehicle.py"), str(self.port), str(timeout_s)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.missions: queue.Queue = queue.Queue()
        ready = self.proc.stdout.readline()
        if not ready.startswith("ready 0"):
            self.close()
            raise RuntimeError(f"MAVSDK vehicle did not start: {ready!r}")
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.missions.put(json.loads(line))

    def next_mission(self, timeout_s: float = 20.0) -> tuple[str, list[MissionItem], list[list]]:
        """The next mission the vehicle received: its result, items (file frames kept as sent), raw rows."""
        got = self.missions.get(timeout=timeout_s)
        rows = got["items"]
        items = [
            MissionItem(r[0], r[1], r[2], r[5], r[6], r[7], r[8], r[9] * 1e-7, r[10] * 1e-7, r[11], r[3], r[4])
            for r in rows
        ]
        return got["result"], items, rows

    def close(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=5)
        except Exception:
            self.proc.kill()
            self.proc.wait(timeout=5)


class VehiclePool:
    """Each :meth:`take` gives a vehicle started while the previous test ran.

    It has been up for a while, as an autopilot is before a ground station connects: its
    HEARTBEAT comes at a random point of its 1 s period, not a full second after start.
    """

    def __init__(self, **kwargs):
        self.kwargs = kwargs
        self._next = self._start()

    def _start(self) -> tuple[threading.Thread, list]:
        box: list = []
        thread = threading.Thread(target=lambda: box.append(Vehicle(**self.kwargs)), daemon=True)
        thread.start()
        return thread, box

    def _join(self) -> Vehicle:
        thread, box = self._next
        thread.join(timeout=30)
        if not box:
            raise RuntimeError("MAVSDK vehicle did not start")
        return box[0]

    def take(self) -> Vehicle:
        vehicle = self._join()
        self._next = self._start()
        return vehicle

    def close(self) -> None:
        self._join().close()


class Relay:
    """A UDP relay between a ground station and a vehicle that can lose or answer messages.

    The ground station connects to ``udpout:127.0.0.1:<relay.port>``. ``loss`` is the chance
    that a datagram is dropped, each way, drawn from ``random.Random(seed)``. ``nack``: answer
    ``nack_on`` (MISSION_COUNT) with a MISSION_ACK of that MAV_MISSION_RESULT instead of passing
    it on, or, with ``nack_component``, send that NACK to another component and pass it on.
    ``only_heartbeats_up``: drop every message to the vehicle except HEARTBEAT.
    ``legacy_requests``: turn the vehicle's MISSION_REQUEST_INT into the legacy
    MISSION_REQUEST, as ArduPilot sends.
    """

    def __init__(
        self,
        vehicle_port: int,
        *,
        loss: float = 0.0,
        seed: int = 0,
        nack: int | None = None,
        nack_on: str = "MISSION_COUNT",
        nack_component: int | None = None,
        only_heartbeats_up: bool = False,
        legacy_requests: bool = False,
        duplicate: float = 0.0,
        delay_s: float = 0.0,
        jitter_s: float = 0.0,
        garbage: float = 0.0,
        max_s: float = 120.0,
    ):
        self.vehicle = ("127.0.0.1", vehicle_port)
        # the radio's other faults, each way: duplicated, delayed (and reordered) and garbled datagrams
        self.duplicate, self.delay_s, self.jitter_s, self.garbage = duplicate, delay_s, jitter_s, garbage
        self.pending: list = []  # (due, order, socket, data, address) of delayed datagrams
        self.order = 0
        self.loss, self.rng = loss, random.Random(seed)
        self.nack, self.only_heartbeats_up, self.legacy = nack, only_heartbeats_up, legacy_requests
        self.nack_on, self.nack_component = nack_on, nack_component
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.client = None
        self.dropped = {"up": 0, "down": 0}
        self.passed = {"up": 0, "down": 0}
        self.stop = threading.Event()
        self.deadline = time.monotonic() + max_s
        self.up_parser = mavlink.MAVLink(None)
        self.down_parser = mavlink.MAVLink(None)
        self.encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _messages(self, parser, data: bytes):
        try:
            return parser.parse_buffer(data) or []
        except mavlink.MAVError:
            return []

    def _lost(self, way: str) -> bool:
        if self.loss and self.rng.random() < self.loss:
            self.dropped[way] += 1
            return True
        self.passed[way] += 1
        return False

    def _pass(self, sock, data: bytes, address) -> None:
        """Send ``data`` on with the radio's faults: perhaps garbage first, twice, later."""
        for _ in range(2 if self.rng.random() < self.duplicate else 1):
            if self.rng.random() < self.garbage:
                sock.sendto(bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, 40))), address)
            delay = self.delay_s + self.rng.random() * self.jitter_s
            if delay <= 0:
                sock.sendto(data, address)
            else:
                self.order += 1
                heapq.heappush(self.pending, (time.monotonic() + delay, self.order, sock, data, address))

    def _loop(self) -> None:
        while not self.stop.is_set() and time.monotonic() < self.deadline:
            while self.pending and self.pending[0][0] <= time.monotonic():
                _, _, sock, data, address = heapq.heappop(self.pending)
                sock.sendto(data, address)
            wait = min(0.05, max(0.0, self.pending[0][0] - time.monotonic())) if self.pending else 0.05
            ready, _, _ = select.select([self.front, self.back], [], [], wait)
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is self.front:
                    self.client = addr
                    msgs = self._messages(self.up_parser, data)
                    if self.only_heartbeats_up and not all(m.get_type() == "HEARTBEAT" for m in msgs):
                        self.dropped["up"] += 1
                        continue
                    hit = next((m for m in msgs if m.get_type() == self.nack_on), None)
                    if self.nack is not None and hit is not None:
                        component = hit.get_srcComponent() if self.nack_component is None else self.nack_component
                        ack = self.encoder.mission_ack_encode(
                            hit.get_srcSystem(), component, self.nack, getattr(hit, "mission_type", 0)
                        )
                        self.front.sendto(ack.pack(self.encoder), self.client)
                        if self.nack_component is None:
                            continue  # answered instead of the vehicle; a NACK to another GCS passes on
                    if not self._lost("up"):
                        self._pass(self.back, data, self.vehicle)
                elif self.client is not None:
                    if self.legacy:
                        data = b"".join(self._legacy(m) for m in self._messages(self.down_parser, data)) or data
                    if not self._lost("down"):
                        self._pass(self.front, data, self.client)

    def _legacy(self, m) -> bytes:
        if m.get_type() == "MISSION_REQUEST_INT":
            legacy = self.encoder.mission_request_encode(m.target_system, m.target_component, m.seq, m.mission_type)
            return legacy.pack(self.encoder)
        return m.get_msgbuf()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.front.close()
        self.back.close()


class MAVProxy:
    """MAVProxy as a ground station on ``udpout:127.0.0.1:port``, driven through its command prompt."""

    def __init__(self, port: int, workdir: Path):
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}", "--mav20"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=workdir,
        )
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_for(self, text: str, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in line for line in self.lines):
                return True
            time.sleep(0.05)
        return False

    def command(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=5)


class ScriptedVehicle:
    """A misbehaving vehicle on ``udpin:127.0.0.1:port`` (pymavlink, in a thread), for fault cases.

    It sends HEARTBEATs and, to each MISSION_COUNT, answers as ``behaviour`` says:

    * ``"loop"``: requests items 0, 1, 2, 0, 1, 2, ... and never accepts;
    * ``"out_of_range"``: requests item ``count + 5``;
    * ``"slow"``: requests the items in order, one every ``delay_s``, then accepts;
    * ``"wrong_items"`` (for downloads): answers MISSION_REQUEST_LIST with a count of 5 and
      every MISSION_REQUEST_INT with item 99.

    ``acks`` collects the MISSION_ACK types the ground station sent (a cancel is 15).
    """

    def __init__(self, behaviour: str, delay_s: float = 0.4, max_s: float = 60.0):
        from pymavlink import mavutil

        self.port = free_udp_port()
        self.behaviour, self.delay_s = behaviour, delay_s
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.port}", source_system=1, source_component=1, dialect="ardupilotmega"
        )
        self.acks: list[int] = []
        self.requests_sent = 0
        self.stop = threading.Event()
        self.deadline = time.monotonic() + max_s
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        next_beat, plan, count = 0.0, [], 0
        while not self.stop.is_set() and time.monotonic() < self.deadline:
            now = time.monotonic()
            if now >= next_beat:
                try:
                    plane, ardupilot = mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
                    self.conn.mav.heartbeat_send(plane, ardupilot, 0, 0, 0)
                except OSError:
                    pass  # no ground station address yet
                next_beat = now + 0.5
            if plan and now >= plan[0][0]:
                _, send = plan.pop(0)
                send()
                continue
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "MISSION_ACK":
                self.acks.append(msg.type)
                plan.clear()
            elif kind == "MISSION_COUNT":
                count, plan = msg.count, self._answers(msg.count, now)
            elif kind == "MISSION_REQUEST_LIST" and self.behaviour == "wrong_items":
                self.conn.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 5, msg.mission_type)
            elif kind == "MISSION_REQUEST_INT" and self.behaviour == "wrong_items":
                self.conn.mav.mission_item_int_send(
                    msg.get_srcSystem(), msg.get_srcComponent(), 99, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0, msg.mission_type
                )
            elif kind == "MISSION_ITEM_INT" and self.behaviour == "slow" and msg.seq == count - 1:
                self.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)

    def _request(self, seq: int):
        def send() -> None:
            self.requests_sent += 1
            self.conn.mav.mission_request_int_send(255, 190, seq, 0)

        return send

    def _answers(self, count: int, now: float) -> list:
        if self.behaviour == "loop":
            return [(now + 0.01 * k, self._request(k % min(count, 3))) for k in range(2000)]
        if self.behaviour == "out_of_range":
            return [(now, self._request(count + 5))]
        if self.behaviour == "slow":
            return [(now + self.delay_s * k, self._request(k)) for k in range(count)]
        return []

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.conn.close()
