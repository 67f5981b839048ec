"""The one validation of mission items, and that every reader, writer and the link apply it."""

from __future__ import annotations

import json
import math
import struct
from dataclasses import replace

import pytest

from mavplan.errors import InputError
from mavplan.formats import mission_text, parse_wpl
from mavplan.formats.qgcplan import parse_plan, plan_text
from mavplan.link import from_wire, mavlink, to_wire, upload_mission
from mavplan.mission import FLOAT32_MAX, MAX_ITEMS, MissionItem, validate_items

HOME = MissionItem(0, 0, 16, lat_deg=13.2, lon_deg=108.0, alt_m=400.0, current=1)
WP = MissionItem(1, 3, 16, lat_deg=13.21, lon_deg=108.01, alt_m=100.0)


def good():
    return [HOME, WP]


@pytest.mark.parametrize(
    "change, message",
    [
        ({"lat_deg": 300.0}, "latitude 300 is outside -90..90"),
        ({"lat_deg": math.nan}, "latitude nan"),
        ({"lon_deg": -180.5}, "longitude -180.5 is outside"),
        ({"alt_m": math.inf}, "altitude inf is not a finite float32"),
        ({"alt_m": 1e39}, "altitude 1e\\+39 is not a finite float32"),
        ({"param1": 1e39}, "param1 1e\\+39 is out of float32 range"),
        ({"param3": -math.inf}, "param3 -inf is out of float32 range"),
        ({"seq": 5}, "item 1 has seq 5; items must be numbered 0..1 in order"),
        ({"command": 70000}, "command 70000 is not a MAVLink command"),
        ({"frame": 300}, "frame 300 is not a MAVLink frame"),
        ({"frame": -1}, "frame -1"),
        ({"current": 2}, "current must be 0 or 1"),
        ({"autocontinue": 7}, "autocontinue must be 0 or 1"),
        ({"frame": 3.7}, "frame must be an integer"),
        ({"alt_m": True}, "alt_m must be a number"),
    ],
)
def test_each_field_is_held_to_what_mavlink_carries(change, message):
    with pytest.raises(InputError, match=message):
        validate_items([HOME, replace(WP, **change)])


def test_nan_params_are_unset_not_invalid_and_raw_xy_must_be_int32():
    validate_items([HOME, replace(WP, param4=math.nan)])
    digicam = MissionItem(1, 2, 203, param1=1.0, lat_deg=1.0, lon_deg=0.0)  # x = shooting command
    validate_items([HOME, digicam])
    with pytest.raises(InputError, match="param5 \\(x\\) of DO_DIGICAM_CONTROL must be an int32"):
        validate_items([HOME, replace(digicam, lat_deg=0.5)])


def test_too_many_items():
    many = [replace(WP, seq=i) for i in range(MAX_ITEMS + 1)]
    with pytest.raises(InputError, match="65536 items; a MAVLink mission holds at most 65535"):
        validate_items(many)


def test_readers_apply_it():
    text = mission_text(good(), "wpl").replace("13.21000000", "300.00000000")
    with pytest.raises(InputError, match="item 1: latitude 300"):
        parse_wpl(text)
    doc = json.loads(plan_text(good()))
    doc["mission"]["items"][0]["frame"] = 300
    with pytest.raises(InputError, match="frame must be from 0 to 255"):
        parse_plan(doc)


@pytest.mark.parametrize("fmt", ["wpl", "plan", "geojson", "kml"])
def test_every_writer_applies_it(fmt):
    with pytest.raises(InputError, match="latitude 300"):
        mission_text([HOME, replace(WP, lat_deg=300.0)], fmt)


def test_a_plan_keeps_null_params_null_and_never_writes_nan():
    items = [HOME, replace(WP, param4=math.nan)]
    text = plan_text(items)
    assert "NaN" not in text and json.loads(text)["mission"]["items"][0]["params"][3] is None
    back = parse_plan(json.loads(text))
    assert math.isnan(back[1].param4) and back[1].params[:3] == (0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="param4 is unset"):  # Mission Planner refuses nan in WPL
        mission_text(items, "wpl")


class NoLink:
    """Any attempt to send fails the test: validation must come first."""

    def upload(self, *a, **k):
        raise AssertionError("sent before validating")

    download = upload


@pytest.mark.parametrize(
    "bad",
    [
        replace(WP, lat_deg=300.0),
        replace(WP, lat_deg=math.nan),
        replace(WP, alt_m=1e39),
        replace(WP, param2=1e39),
        replace(WP, seq=70000),
        replace(WP, command=70000),
        replace(WP, frame=300),
    ],
)
def test_the_link_refuses_before_sending(bad):
    with pytest.raises(InputError):
        upload_mission(NoLink(), [HOME, bad])
    # and had it not, the encoder would have crashed mid-transfer (the red team's struct.error)
    with pytest.raises((struct.error, OverflowError, ValueError)):
        mavlink.MAVLink(None).mission_item_int_encode(1, 1, **to_wire(bad)).pack(mavlink.MAVLink(None))


def test_wire_scaling_follows_ardupilot():
    wp = to_wire(WP)
    assert (wp["x"], wp["y"], wp["frame"]) == (132100000, 1080100000, 6)
    digicam = MissionItem(1, 2, 203, param1=1.0, lat_deg=1.0)  # DIGICAM_CONTROL's x is a raw integer
    assert to_wire(digicam)["x"] == 1
    enc = mavlink.MAVLink(None)
    for it in (WP, digicam):
        msg = enc.mission_item_int_encode(1, 1, **to_wire(it))
        back = from_wire(enc.decode(bytearray(msg.pack(enc))))
        assert (back.lat_deg, back.lon_deg) == pytest.approx((it.lat_deg, it.lon_deg), abs=1e-9)


def test_float32_limit_is_the_real_one():
    struct.pack("<f", FLOAT32_MAX)
    with pytest.raises(OverflowError):
        struct.pack("<f", FLOAT32_MAX * 1.0000001)
