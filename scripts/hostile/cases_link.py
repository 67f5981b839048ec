"""Link cases: hostile connection strings, dead and silent peers, a mission that fails its check
(never sent), FIFOs and devices as the mission or the output."""

from __future__ import annotations

import os
import socket
from functools import partial

from . import missions as M
from .core import Case, Finding, Spec, contact_bound

MISSION = "m.waypoints"
HB_S = 2.0
#: a dead peer: the whole run, start-up and check included, on a loaded machine
DEAD_BOUND_S = HB_S + 15.0
#: and from the first datagram or connection the peer saw: the heartbeat timeout, and a little
CONTACT_BOUND_S = HB_S + 4.0


def _mission(ctx, bad: bool = False) -> None:
    alt = 450.0 if bad else M.SAFE_ALT_M  # 450 m AMSL is under the Daklak hills on the way
    ctx.path(MISSION).write_text(M.wpl_text(M.items_for(M.GOOD_ROUTE, alt)))


def nothing_sent(sink):
    def check(ctx, res) -> list[Finding]:
        if sink.count:
            return [Finding("unsafe", f"{sink.count} datagram(s) reached the peer: a mission that fails was sent")]
        return []

    return check


def upload(ctx, kind) -> Spec:
    _mission(ctx, bad=kind.startswith("failing"))
    check = ["--dem", M.DAKLAK]
    # (a refusal is quick: 1-2 s here alone; 20 s allows for a machine shared with test suites)
    expect, bound, extra, after, mission = "refused", 20.0, [], None, MISSION
    if kind in ("dead_udp", "failing_mission_dead_udp", "fifo_mission", "devzero_mission"):
        sink = ctx.servers.udp_sink()
        connect = f"udpout:127.0.0.1:{sink.port}"
        if kind == "dead_udp":
            expect, bound = "fails", DEAD_BOUND_S
            after = contact_bound(lambda: sink.first, CONTACT_BOUND_S, "the first datagram")
        elif kind == "failing_mission_dead_udp":
            expect, after = "fails", nothing_sent(sink)
        elif kind == "fifo_mission":
            os.unlink(ctx.path(MISSION))
            os.mkfifo(ctx.path(MISSION))
            after = nothing_sent(sink)
        else:
            mission, after = "/dev/zero", nothing_sent(sink)
    elif kind == "dead_udp_closed_port":
        connect, expect, bound = f"udpout:127.0.0.1:{ctx.servers.closed_port(socket.SOCK_DGRAM)}", "fails", DEAD_BOUND_S
    elif kind == "silent_tcp":
        srv = ctx.servers.silent_tcp()
        connect, expect, bound = f"tcp:127.0.0.1:{srv.port}", "fails", DEAD_BOUND_S
        after = contact_bound(srv.first, CONTACT_BOUND_S, "the connection")
    elif kind == "closed_tcp":
        connect, expect, bound = f"tcp:127.0.0.1:{ctx.servers.closed_port()}", "fails or refused", DEAD_BOUND_S
    elif kind == "port0":
        connect = "udpout:127.0.0.1:0"
    elif kind == "port65536":
        connect = "udpout:127.0.0.1:65536"
    elif kind == "tcp_port_negative":
        connect = "tcp:127.0.0.1:-1"
    elif kind == "udpin_bad_address":
        connect, expect = "udpin:999.1.1.1:14550", "fails or refused"
    elif kind == "very_long":  # (a host that cannot resolve may be a failed link rather than bad input)
        connect, expect = "udpout:" + "h" * 10_000 + ":14550", "fails or refused"
    elif kind == "serial_devzero":
        connect, expect = "/dev/zero", "fails or refused"
    elif kind == "serial_fifo":
        os.mkfifo(ctx.path("tty.fifo"))
        connect, expect = str(ctx.path("tty.fifo")), "fails or refused"
    elif kind == "serial_regular_file":
        ctx.path("tty.txt").write_text("not a serial port\n")
        connect, expect = str(ctx.path("tty.txt")), "fails or refused"
    elif kind == "heartbeat_1e9":
        connect, extra = "udpout:127.0.0.1:9", ["--heartbeat-timeout", "1e9"]
    elif kind == "target_system_0":
        connect, extra = "udpout:127.0.0.1:9", ["--target-system", "0"]
    else:  # no_dem
        connect, check = "udpout:127.0.0.1:9", []
    hb = [] if "--heartbeat-timeout" in extra else ["--heartbeat-timeout", str(HB_S)]
    argv = ["upload", mission, *check, "--connect", connect, *hb, "--quiet", *extra]
    return Spec(argv, expect, bound_s=bound, after=after, timeout_s=max(30.0, bound + 15))


def download(ctx, kind) -> Spec:
    ctx.path("onboard.waypoints").write_text("a user's earlier download: keep it\n")
    out, expect, bound, protect = "onboard.waypoints", "fails", DEAD_BOUND_S, ["onboard.waypoints"]
    after = None
    if kind == "dead_udp":
        sink = ctx.servers.udp_sink()
        connect = f"udpout:127.0.0.1:{sink.port}"
        after = contact_bound(lambda: sink.first, CONTACT_BOUND_S, "the first datagram")
    elif kind == "silent_tcp":
        srv = ctx.servers.silent_tcp()
        connect = f"tcp:127.0.0.1:{srv.port}"
        after = contact_bound(srv.first, CONTACT_BOUND_S, "the connection")
    elif kind == "out_fifo":
        os.mkfifo(ctx.path("out.waypoints"))
        connect, out, expect, bound = f"udpout:127.0.0.1:{ctx.servers.udp_sink().port}", "out.waypoints", \
            "refused", 10.0  # fmt: skip
    else:  # out_devnull
        connect, out, expect, bound = f"udpout:127.0.0.1:{ctx.servers.udp_sink().port}", "/dev/null", "refused", 10.0
    argv = ["download", "--connect", connect, "--heartbeat-timeout", str(HB_S), "--out", out, "--quiet"]
    return Spec(
        argv, expect, bound_s=bound, protect=protect, may_write=["onboard.waypoints"], timeout_s=30.0, after=after
    )


def cases() -> list[Case]:
    ups = ["dead_udp", "dead_udp_closed_port", "failing_mission_dead_udp", "fifo_mission", "devzero_mission",
           "silent_tcp", "closed_tcp", "port0", "port65536", "tcp_port_negative", "udpin_bad_address", "very_long",
           "serial_devzero", "serial_fifo", "serial_regular_file", "heartbeat_1e9", "target_system_0",
           "no_dem"]  # fmt: skip
    out = [Case("link", f"upload_{k}", partial(upload, kind=k), idle=True) for k in ups]
    downs = ["dead_udp", "silent_tcp", "out_fifo", "out_devnull"]
    out += [Case("link", f"download_{k}", partial(download, kind=k), idle=True) for k in downs]
    return out
