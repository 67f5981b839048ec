"""The red team's cases (issue 10), kept as regressions: each ends in exit 0, 1 or 2 with one line.

No traceback, no hang past its deadline, no stray file. The hostile inputs are made at test
time from the real DEMs and from a mission planned here.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mavplan.fileio import OutputSet

from .conftest import DEMS, MISSIONS, invoke
from .peers import ScriptedVehicle, Vehicle

DAKLAK = ["--start", "13.21,108.005", "--goal", "13.262,108.105"]
#: what an upload checks the planned Daklak mission against
CHECKED = ["--dem", DEMS / "daklak.tif"]
QUICK = ["--swarm-size", "20", "--iterations", "20", "--waypoints", "3", "--quiet"]


def one_line(r, code: int, fragment: str = "") -> str:
    """Assert the exit code and a single stderr line (no traceback) containing ``fragment``."""
    err = r.stderr.strip().splitlines()
    assert r.exit_code == code, (r.exit_code, r.stdout, r.stderr)
    assert "Traceback" not in r.output + r.stderr
    assert len(err) == 1 and err[0].startswith("mavplan: "), err
    assert fragment in err[0], err[0]
    return err[0]


def error_after_warnings(r, code: int, fragment: str) -> str:
    """:func:`one_line` for a command that may warn first (an ``upload``'s check prints what a pilot
    must know, such as an unsafe failsafe RTL): its last stderr line is the one error, every line
    before it a ``mavplan: warning:``."""
    err = r.stderr.strip().splitlines()
    assert r.exit_code == code, (r.exit_code, r.stdout, r.stderr)
    assert "Traceback" not in r.output + r.stderr
    assert err and all(line.startswith("mavplan: warning: ") for line in err[:-1]), err
    assert err[-1].startswith("mavplan: error: ") and fragment in err[-1], err[-1]
    return err[-1]


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def planned(tmp_path_factory, dems):
    """A good mission on Daklak (WPL and .plan), to break in many ways."""
    folder = tmp_path_factory.mktemp("planned")
    wpl = folder / "m.waypoints"
    r = invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, *QUICK, "--out", wpl)
    assert r.exit_code == 0, r.output
    assert invoke("convert", wpl, folder / "m.plan").exit_code == 0
    return wpl, folder / "m.plan"


def edited_wpl(tmp_path, planned, name, row: int, column: int, value: str) -> Path:
    lines = planned[0].read_text().splitlines()
    cols = lines[row].split("\t")
    cols[column] = value
    lines[row] = "\t".join(cols)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def param(doc: dict, k: int, value) -> None:
    """Set param ``k + 1`` of the first waypoint after the takeoff in a .plan document."""
    doc["mission"]["items"][1]["params"][k] = value


def edited_plan(tmp_path, planned, name, edit) -> Path:
    doc = json.loads(planned[1].read_text())
    edit(doc)
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


# ----------------------------------------------------------------------------- hostile files


def test_nested_json_and_toml(tmp_path, dems):
    deep = tmp_path / "deep.geojson"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    one_line(invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, "--zones", deep, "--out", tmp_path / "m.txt"), 2,
             "JSON nested more than 64 levels")  # fmt: skip
    toml = tmp_path / "deep.toml"
    toml.write_text("a = " + "[" * 100_000 + "]" * 100_000)
    one_line(invoke("plan", "--scenario", toml, "--out", tmp_path / "m.txt"), 2, "nested too deeply")
    assert leftovers(tmp_path) == ["deep.geojson", "deep.toml"]


def test_huge_integers(tmp_path, dems, planned):
    zones = tmp_path / "z.geojson"
    zones.write_text(
        '{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"Point",'
        '"coordinates":[108.05,13.23]},"properties":{"radius_m":' + "9" * 400 + "}}]}"
    )
    one_line(invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, "--zones", zones, "--out", tmp_path / "m.txt"), 2,
             "radius_m is too large")  # fmt: skip
    big = edited_plan(tmp_path, planned, "big.plan", lambda d: param(d, 0, 10**400))
    one_line(invoke("check", big, "--dem", dems / "daklak.tif"), 2, "param1 is too large")


@pytest.mark.parametrize(
    "name, edit, fragment",
    [
        ("null_item", lambda d: d["mission"]["items"].__setitem__(1, None), "item 2 is not a SimpleItem"),
        ("null_items", lambda d: d["mission"].__setitem__("items", None), "mission.items must be a list"),
        ("bool_home", lambda d: d["mission"]["plannedHomePosition"].__setitem__(0, True), "must be a number, got True"),
        ("frame_3.7", lambda d: d["mission"]["items"][1].__setitem__("frame", 3.7), "frame must be an integer"),
        ("lat_300", lambda d: d["mission"]["items"][1]["params"].__setitem__(4, 300), "latitude 300 is outside"),
    ],
)
def test_hostile_plan_files(tmp_path, dems, planned, name, edit, fragment):
    path = edited_plan(tmp_path, planned, f"{name}.plan", edit)
    one_line(invoke("check", path, "--dem", dems / "daklak.tif"), 2, fragment)
    one_line(invoke("convert", path, tmp_path / "out.waypoints"), 2, fragment)
    one_line(invoke("upload", path, "--no-check", "--connect", "udpout:127.0.0.1:9"), 2, fragment)
    assert not (tmp_path / "out.waypoints").exists()


def test_a_command_of_infinity(tmp_path, dems, planned):
    path = tmp_path / "inf.plan"
    path.write_text(planned[1].read_text().replace('"command": 16', '"command": Infinity', 1))
    one_line(invoke("check", path, "--dem", dems / "daklak.tif"), 2, "Infinity is not a JSON number")


@pytest.mark.parametrize(
    "name, row, column, value, fragment",
    [
        ("lat300", 3, 8, "300.0", "latitude 300 is outside -90..90"),
        ("nanlat", 3, 8, "nan", "'nan' is not a finite number"),
        ("bigalt", 3, 10, "1e39", "altitude 1e+39 is not a finite float32"),
        ("bigparam", 3, 5, "1e39", "param2 1e+39 is out of float32 range"),
        ("bigseq", 3, 0, "70000", "has seq 70000"),
        ("bigcommand", 3, 3, "70000", "command 70000 is not a MAVLink command"),
        ("bigframe", 3, 2, "300", "frame 300 is not a MAVLink frame"),
        ("dupseq", 3, 0, "1", "item 2 has seq 1; items must be numbered 0..6 in order"),
        ("underscore", 3, 10, "5_00.0", "'5_00.0' is not a finite number"),
        ("infcommand", 3, 3, "inf", "'inf' is not an integer"),
    ],
)
def test_values_mavlink_cannot_carry_are_refused_by_every_reader(tmp_path, dems, planned, name, row, column, value,
                                                                 fragment):  # fmt: skip
    path = edited_wpl(tmp_path, planned, f"{name}.waypoints", row, column, value)
    t0 = time.monotonic()
    one_line(invoke("check", path, "--dem", dems / "daklak.tif"), 2, fragment)
    one_line(invoke("convert", path, tmp_path / "out.plan"), 2, fragment)
    # refused before any connection is made: no 10 s wait for a heartbeat, nothing sent
    one_line(invoke("upload", path, "--no-check", "--connect", "udpout:127.0.0.1:9"), 2, fragment)
    assert time.monotonic() - t0 < 5 and not (tmp_path / "out.plan").exists()


def test_more_than_65535_items(tmp_path, planned):
    lines = planned[0].read_text().splitlines()
    row = lines[3].split("\t")
    body = ["\t".join([str(i), *row[1:]]) for i in range(65537)]
    path = tmp_path / "huge.waypoints"
    path.write_text("\n".join([lines[0], *body]) + "\n")
    one_line(
        invoke("upload", path, "--no-check", "--connect", "udpout:127.0.0.1:9"),
        2,
        "65537 items; a MAVLink mission holds at most",
    )


def test_devices_and_huge_files_are_not_read(tmp_path, dems, planned):
    t0 = time.monotonic()
    one_line(invoke("check", "/dev/zero", "--dem", dems / "daklak.tif"), 2, "not a regular file")
    base = ["plan", "--dem", dems / "daklak.tif", *DAKLAK, "--out", tmp_path / "m.waypoints"]
    one_line(invoke(*base, "--zones", "/dev/zero"), 2, "zones file /dev/zero is not a regular file")
    one_line(invoke(*base, "--params", "/dev/zero"), 2, "parameter file /dev/zero is not a regular file")
    sparse = tmp_path / "ten_gb.waypoints"
    with open(sparse, "wb") as f:
        f.truncate(10 * 2**30)  # sparse: 10 GB long, no disk used
    one_line(invoke("check", sparse, "--dem", dems / "daklak.tif"), 2, "is 10240.0 MB; at most 32.0 MB is read")
    assert time.monotonic() - t0 < 10
    sparse.unlink()
    assert leftovers(tmp_path) == []


def test_json_with_many_quotes_is_judged_in_linear_time(tmp_path, dems):
    """A regex that rescans from every quote took minutes on this (the review's evil.plan)."""
    evil = tmp_path / "evil.plan"
    evil.write_text('"' + '\\"' * 400_000)  # 800 kB
    t0 = time.monotonic()
    one_line(invoke("check", evil, "--dem", dems / "daklak.tif"), 2, "not valid JSON")
    assert time.monotonic() - t0 < 5


def test_too_many_zones(tmp_path, dems):
    feature = {
        "type": "Feature",
        "geometry": {"type": "Point", "coordinates": [108.05, 13.23]},
        "properties": {"radius_m": 9},
    }
    zones = tmp_path / "z.geojson"
    zones.write_text(json.dumps({"type": "FeatureCollection", "features": [feature] * 1001}))
    one_line(invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, "--zones", zones, "--out", tmp_path / "m.txt"), 2,
             "1001 zones; at most 1000")  # fmt: skip


@pytest.mark.parametrize(
    "row, column, value",
    [(3, 3, "１６"), (3, 3, "١٦"), (3, 10, "٥٠٠")],
)
def test_only_ascii_digits_are_numbers(tmp_path, dems, planned, row, column, value):
    path = edited_wpl(tmp_path, planned, "unicode.waypoints", row, column, value)
    one_line(invoke("check", path, "--dem", dems / "daklak.tif"), 2, "is not")


@pytest.mark.parametrize("separator", ["\u2003", "\u00a0", "\u2028"])
def test_only_tabs_and_spaces_separate_columns(tmp_path, dems, planned, separator):
    lines = planned[0].read_text().splitlines()
    lines[3] = lines[3].replace("\t", separator, 2)
    path = tmp_path / "spaces.waypoints"
    path.write_text("\n".join(lines) + "\n")
    one_line(invoke("check", path, "--dem", dems / "daklak.tif"), 2, "line 4")


def test_a_utf8_bom_is_read(tmp_path, dems, planned):
    path = tmp_path / "bom.waypoints"
    path.write_bytes(b"\xef\xbb\xbf" + planned[0].read_bytes())
    r = invoke("check", path, "--dem", dems / "daklak.tif")
    assert r.exit_code == 0 and "PASS" in r.output


# ----------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--wind", "1e308"], "wind speed (--wind) must be a number from 0 to 100 m/s"),
        (["--wind", "5@abc"], "--wind must be SPEED or SPEED@FROM_DEG (m/s, degrees), got '5@abc'"),
        (["--wind", "-3"], "--wind must be SPEED or SPEED@FROM_DEG (m/s, degrees), got '-3'"),
        # 30 m/s is over 80 % of the 22 m/s cruise airspeed (17.6 m/s): too little way into it
        (["--wind", "30"], "a 30 m/s wind (--wind) leaves an aircraft at 22 m/s too little speed over the ground"),
        (["--airspeed", "nan"], "airspeed (--airspeed, AIRSPEED_CRUISE) must be a number"),
        (["--clearance", "inf"], "--clearance (clearance_m in a scenario) must be a non-negative number"),
        (["--upload", "udpout:127.0.0.1:99999"], "port 99999 is not 1-65535"),
        (["--bogus", "1"], "No such option '--bogus'"),
        (["--force", "--upload", "udpout:127.0.0.1:14550"], "--force writes an unsafe mission to a file only"),
    ],
)
def test_absurd_options(tmp_path, dems, args, fragment):
    one_line(
        invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, *args, "--out", tmp_path / "m.waypoints"), 2, fragment
    )
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize(
    "connect, fragment",
    [
        ("udpout:127.0.0.1:99999", "port 99999 is not 1-65535"),
        ("127.0.0.1:14550", "say udpin:127.0.0.1:14550 to listen"),
        ("udpout:127.0.0.1", "is not udpin:HOST:PORT"),
        ("/dev/nonexistent_tty", "no such serial device"),
        ("tcp:exa mple:5760", "is not udpin:HOST:PORT"),
    ],
)
def test_malformed_connection_strings_are_bad_input(planned, connect, fragment):
    one_line(invoke("upload", planned[0], "--no-check", "--connect", connect), 2, fragment)


@pytest.mark.parametrize(
    "option, value, fragment",
    [
        ("--heartbeat-timeout", "-5", "--heartbeat-timeout must be a number from 0.01 to 3600"),
        ("--heartbeat-timeout", "nan", "--heartbeat-timeout must be a number"),
        ("--heartbeat-timeout", "inf", "--heartbeat-timeout must be a number"),
        ("--target-system", "999", "--target-system must be an integer from 1 to 255, got 999"),
        ("--target-system", "-1", "--target-system must be an integer from 1 to 255, got -1"),
        ("--target-component", "0", "--target-component must be an integer from 1 to 255"),
        ("--timeout", "nan", "--timeout must be a number"),
    ],
)
def test_link_options_out_of_range(planned, option, value, fragment):
    t0 = time.monotonic()
    one_line(invoke("upload", planned[0], "--no-check", "--connect", "udpout:127.0.0.1:9", option, value), 2, fragment)
    assert time.monotonic() - t0 < 3  # refused before waiting for a heartbeat


# ----------------------------------------------------------------------------- outputs


def test_out_paths_that_cannot_be_written(tmp_path, dems):
    loop = tmp_path / "loop"
    os.symlink(tmp_path / "loop2", loop)
    os.symlink(loop, tmp_path / "loop2")
    base = ["plan", "--dem", dems / "daklak.tif", *DAKLAK, *QUICK]
    one_line(invoke(*base, "--out", loop), 2, "ymlink loop")
    one_line(invoke(*base, "--out", tmp_path / ("a" * 300 + ".waypoints")), 2, "File name too long")
    readonly = tmp_path / "ro.waypoints"
    readonly.write_text("keep me\n")
    readonly.chmod(0o444)
    one_line(invoke(*base, "--out", readonly), 2, "is read-only")
    assert readonly.read_text() == "keep me\n"
    assert leftovers(tmp_path) == ["loop", "loop2", "ro.waypoints"]


def test_a_replaced_file_keeps_its_permissions_but_not_setuid(tmp_path, planned):
    out = tmp_path / "m.plan"
    out.write_text("old\n")
    out.chmod(0o4750)
    assert invoke("convert", planned[0], out).exit_code == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o750 and json.loads(out.read_text())["fileType"] == "Plan"


def test_folders_that_are_files_fail_before_any_work(tmp_path, dems, planned):
    afile = tmp_path / "afile"
    afile.write_text("")
    out = tmp_path / "m.waypoints"
    t0 = time.monotonic()
    one_line(invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, "--out", out, "--plot", afile), 2,
             "--plot folder")  # fmt: skip
    one_line(invoke("plot", planned[0], "--dem", dems / "daklak.tif", "--out-dir", afile), 2, "--out-dir folder")
    one_line(invoke("experiment", "--out", afile, "--runs", 1), 2, "--out folder")
    assert time.monotonic() - t0 < 5 and leftovers(tmp_path) == ["afile"]


def test_an_unwritable_plot_folder_leaves_no_mission(tmp_path, dems):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders")
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    out = tmp_path / "m.waypoints"
    one_line(invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, *QUICK, "--out", out, "--plot", folder), 2)
    assert not out.exists()


def test_a_failure_while_writing_figures_leaves_no_mission(tmp_path, dems, monkeypatch):
    """The mission and the figures have one commit point: a figure that fails takes the mission with it."""
    import mavplan.plots

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mavplan.plots, "view_3d", broken)
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, *QUICK, "--out", out, "--plot", tmp_path / "figs")
    one_line(r, 3, "internal error: OSError")
    assert leftovers(tmp_path) == []  # no mission, no figures, no figs/ folder, no temporary file


def test_convert_keeps_null_params_null(tmp_path, planned):
    src = edited_plan(tmp_path, planned, "nullp.plan", lambda d: param(d, 3, None))
    out = tmp_path / "again.plan"
    assert invoke("convert", src, out).exit_code == 0
    text = out.read_text()
    assert "NaN" not in text and json.loads(text)["mission"]["items"][1]["params"][3] is None
    one_line(invoke("convert", src, tmp_path / "x.waypoints"), 2, "param4 is unset (NaN)")


def test_staged_files_vanish_with_a_sigkilled_process(tmp_path):
    """Staged output is anonymous until the commit: a process killed outright leaves nothing."""
    code = textwrap.dedent(
        f"""
        import os, signal
        from mavplan.fileio import OutputSet
        out = OutputSet()
        out.add_text({str(tmp_path / "a.waypoints")!r}, "x" * 100000)
        out.add_text({str(tmp_path / "sub" / "b.plan")!r}, "y")
        print("staged", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == -signal.SIGKILL and "staged" in p.stdout
    assert leftovers(tmp_path) == []


def test_an_output_set_commits_all_or_nothing(tmp_path):
    with OutputSet() as out:
        out.add_text(tmp_path / "a.txt", "a")
        out.add_text(tmp_path / "new" / "deeper" / "b.txt", "b")
        assert leftovers(tmp_path) == []  # staged: nothing to see, not even the new folders
    assert leftovers(tmp_path) == []  # not committed: discarded
    with OutputSet() as out:
        out.add_text(tmp_path / "a.txt", "a")
        out.add_text(tmp_path / "new" / "b.txt", "b")
        out.commit()
    assert (tmp_path / "a.txt").read_text() == "a" and (tmp_path / "new" / "b.txt").read_text() == "b"


def test_an_output_set_without_proc_copies_instead_of_linking(tmp_path, monkeypatch):
    """Where /proc cannot be linked from (no procfs, another file system), the bytes are copied."""
    real_link = os.link

    def no_proc(src, dst, **kw):
        if str(src).startswith("/proc/"):
            raise OSError(18, "Invalid cross-device link")
        return real_link(src, dst, **kw)

    monkeypatch.setattr(os, "link", no_proc)
    with OutputSet() as out:
        out.add_text(tmp_path / "m.waypoints", "x" * 3_000_000)
        out.commit()
    assert (tmp_path / "m.waypoints").read_text() == "x" * 3_000_000 and leftovers(tmp_path) == ["m.waypoints"]


MID_PLAN_SIGNALS = [signal.SIGTERM, signal.SIGINT]


@pytest.fixture(scope="module")
def endless_plans(request, tmp_path_factory, dems):
    """A 100-million-evaluation plan for each signal the test below is run with, all started at once
    (side by side on two cores): ``{signal: (process, its folder, its start)}``."""
    wanted = {it.callspec.params["sig"] for it in request.session.items
              if it.originalname == "test_a_signal_mid_plan_exits_130_and_leaves_nothing"}  # fmt: skip
    runs = {}
    for sig in (s for s in MID_PLAN_SIGNALS if s in wanted):
        folder = tmp_path_factory.mktemp(f"endless-{sig.name}")
        p = subprocess.Popen(
            [sys.executable, "-m", "mavplan", "plan", "--dem", str(dems / "daklak.tif"), *DAKLAK, "--out",
             str(folder / "m.waypoints"), "--evaluations", "100000000", "--plot", str(folder / "figs"), "--quiet"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        runs[sig] = p, folder, time.monotonic()
    yield runs
    for p, _, _ in runs.values():
        p.kill()  # never leave a 100-million-evaluation plan running
        p.wait()


@pytest.mark.parametrize("sig", MID_PLAN_SIGNALS)
def test_a_signal_mid_plan_exits_130_and_leaves_nothing(endless_plans, sig):
    p, folder, started = endless_plans[sig]
    time.sleep(max(0.0, started + 4.0 - time.monotonic()))  # well into the optimisation
    p.send_signal(sig)
    try:
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()  # never leave a 100-million-evaluation plan running
    assert p.returncode == 130 and err.strip().splitlines()[-1] == "mavplan: interrupted", err
    assert "Traceback" not in err and leftovers(folder) == []


def test_ctrl_c_on_an_experiment_stops_its_workers_quietly(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group: workers must not print tracebacks."""
    out = tmp_path / "results"
    p = subprocess.Popen(
        [sys.executable, "-m", "mavplan", "experiment", "--scenario", str(MISSIONS / "daklak.toml"),
         "--algorithms", "ga", "--runs", "4", "--evaluations", "5000000", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    time.sleep(4.0)  # each run takes about a minute: all are under way
    os.killpg(p.pid, signal.SIGINT)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and err == "mavplan: interrupted\n", err
    assert time.monotonic() - t0 < 5 and leftovers(tmp_path) == []  # the runs under way are stopped, not awaited


# ----------------------------------------------------------------------------- the guard


def test_a_signal_a_library_swallowed_still_ends_the_run(tmp_path, dems, monkeypatch):
    """A KeyboardInterrupt raised inside a C callback (GDAL's logger) can be lost: the run must still stop."""
    import mavplan.cli.app
    import mavplan.planner

    real = mavplan.planner.plan_mission

    def plan_then_signal(*a, **k):
        result = real(*a, **k)
        mavplan.cli.app._SIGNALLED.append(signal.SIGTERM)  # as if the handler ran and its exception vanished
        return result

    monkeypatch.setattr(mavplan.planner, "plan_mission", plan_then_signal)
    out = tmp_path / "m.waypoints"
    r = invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, *QUICK, "--out", out, "--plot", tmp_path / "figs")
    assert r.exit_code == 130 and r.stderr == "mavplan: interrupted\n" and leftovers(tmp_path) == []


def test_a_signal_swallowed_during_the_optimisation_stops_it_at_once(tmp_path, dems, monkeypatch):
    """A SIGTERM whose KeyboardInterrupt a library swallowed (numba compiling, GDAL's logger)
    used to leave a --quiet plan of 100 million evaluations running for hours: the planner's
    progress callback now looks at the signal flag after every batch."""
    import mavplan.cli.app
    import mavplan.cost

    real = mavplan.cost.PathCost.terms
    calls = []

    def terms_then_signal(self, paths):
        calls.append(1)
        if len(calls) == 3:
            mavplan.cli.app._SIGNALLED.append(signal.SIGTERM)  # as if the handler ran and its exception vanished
        return real(self, paths)

    monkeypatch.setattr(mavplan.cost.PathCost, "terms", terms_then_signal)
    t0 = time.monotonic()
    r = invoke("plan", "--dem", dems / "daklak.tif", *DAKLAK, "--evaluations", "100000000", "--no-seed", "--quiet",
            "--out", tmp_path / "m.waypoints")  # fmt: skip
    assert r.exit_code == 130 and r.stderr == "mavplan: interrupted\n", r.output
    assert time.monotonic() - t0 < 10 and len(calls) < 10 and leftovers(tmp_path) == []


def test_dems_that_could_block_for_ever_are_refused_or_bounded(tmp_path, dems, monkeypatch):
    import socket
    import threading

    from mavplan.dem import open_dem
    from mavplan.errors import DEMError

    with pytest.raises(DEMError, match="this GDAL virtual file system is not read"):
        open_dem("/vsistdin/")
    # a server that accepts and never answers: GDAL's HTTP timeout ends the wait
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held = []
    threading.Thread(target=lambda: [held.append(server.accept()) for _ in range(8)], daemon=True).start()
    monkeypatch.setenv("GDAL_HTTP_TIMEOUT", "2")
    monkeypatch.setenv("GDAL_HTTP_MAX_RETRY", "0")
    t0 = time.monotonic()
    with pytest.raises(DEMError):
        open_dem(f"/vsicurl/http://127.0.0.1:{server.getsockname()[1]}/dem.tif")
    assert time.monotonic() - t0 < 15
    server.close()


def test_an_unexpected_exception_is_one_line_and_exit_3(tmp_path, dems, monkeypatch):
    import mavplan.planner

    def bug(*a, **k):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(mavplan.planner, "plan_mission", bug)
    args = ["plan", "--dem", dems / "daklak.tif", *DAKLAK, "--out", tmp_path / "m.waypoints"]
    line = one_line(invoke(*args), 3, "mavplan: internal error: ZeroDivisionError: boom")
    assert "--debug" in line
    r = invoke("--debug", *args)
    assert r.exit_code == 3 and "Traceback" in r.stderr and 'raise ZeroDivisionError("boom")' in r.stderr


def test_shipped_scenario_still_plans(tmp_path):
    r = invoke("plan", "--scenario", MISSIONS / "daklak.toml", *QUICK, "--out", tmp_path / "m.waypoints")
    assert r.exit_code == 0 and r.stderr == ""


# ----------------------------------------------------------------------------- bounded links


@pytest.fixture
def scripted(request):
    v = ScriptedVehicle(request.param)
    yield v
    v.close()


@pytest.mark.parametrize("scripted", ["loop"], indirect=True)
def test_a_looping_vehicle_is_given_up_on_and_cancelled(planned, scripted):
    t0 = time.monotonic()
    r = invoke("upload", planned[0], *CHECKED, "--connect", f"udpout:127.0.0.1:{scripted.port}", "--quiet")
    error_after_warnings(r, 1, "times in one transfer; it is looping")
    assert time.monotonic() - t0 < 10
    time.sleep(0.3)
    assert 15 in scripted.acks  # MAV_MISSION_OPERATION_CANCELLED: the vehicle is told to stop


@pytest.mark.parametrize("scripted", ["out_of_range"], indirect=True)
def test_a_request_outside_the_mission_is_an_error_and_cancelled(planned, scripted):
    r = invoke("upload", planned[0], *CHECKED, "--connect", f"udpout:127.0.0.1:{scripted.port}", "--quiet")
    error_after_warnings(r, 1, "the vehicle asked for item 12 of a 7-item mission")  # count + 5
    time.sleep(0.3)
    assert 15 in scripted.acks


@pytest.mark.parametrize("scripted", ["slow"], indirect=True)
def test_the_overall_deadline_bounds_an_upload(planned, scripted):
    t0 = time.monotonic()
    r = invoke(
        "upload",
        planned[0],
        "--dem",
        DEMS / "daklak.tif",
        "--connect",
        f"udpout:127.0.0.1:{scripted.port}",
        "--timeout",
        1.5,
        "--quiet",
    )
    seconds = time.monotonic() - t0
    error_after_warnings(r, 1, "did not finish within its deadline of 1.5 s")
    assert 1.4 < seconds < 5 and scripted.requests_sent < 7  # 7 items at 0.4 s an item need 2.8 s
    time.sleep(0.3)
    assert 15 in scripted.acks


@pytest.mark.parametrize("scripted", ["wrong_items"], indirect=True)
def test_the_overall_deadline_bounds_a_download(tmp_path, scripted):
    t0 = time.monotonic()
    r = invoke("download", "--connect", f"udpout:127.0.0.1:{scripted.port}", "--out", tmp_path / "m.waypoints",
            "--timeout", 2, "--quiet")  # fmt: skip
    one_line(r, 1, "did not finish within its deadline of 2 s")
    assert time.monotonic() - t0 < 6 and leftovers(tmp_path) == []


def test_a_port_that_fails_mid_transfer_is_a_link_error(planned, monkeypatch):
    """An unplugged serial port raises OSError on write: one line, exit 1, not an internal error."""
    from pymavlink import mavutil

    from mavplan.formats import read_wpl
    from mavplan.link import LinkError, MissionLink

    unplugged = {"now": False}
    real_write = mavutil.mavudp.write

    def write(self, buf):
        if unplugged["now"]:
            raise OSError(5, "Input/output error")
        return real_write(self, buf)

    monkeypatch.setattr(mavutil.mavudp, "write", write)
    vehicle = ScriptedVehicle("slow")
    try:
        with MissionLink.connect(f"udpout:127.0.0.1:{vehicle.port}", heartbeat_timeout_s=5) as link:
            unplugged["now"] = True
            with pytest.raises(LinkError, match="cannot send on .*: Input/output error"):
                link.upload(read_wpl(planned[0]))
    finally:
        vehicle.close()


def test_a_refused_upload_leaves_the_vehicle_ready_for_the_next(tmp_path, planned):
    """The red team's sequence: a crash mid-transfer left the vehicle stuck. Now nothing is sent."""
    bad = edited_wpl(tmp_path, planned, "bad.waypoints", 6, 8, "300.0")
    vehicle = Vehicle()
    try:
        one_line(
            invoke("upload", bad, "--no-check", "--connect", f"udpout:127.0.0.1:{vehicle.port}"), 2, "latitude 300"
        )
        r = invoke("upload", planned[0], *CHECKED, "--connect", f"udpout:127.0.0.1:{vehicle.port}", "--quiet")
        assert r.exit_code == 0 and "verified" in r.stdout, r.output
        result, held, _ = vehicle.next_mission()
        assert len(held) == 7
    finally:
        vehicle.close()


# ----------------------------------------------------------------------------- file names and choices


@pytest.mark.parametrize("name", ["m.mission", "m.gpx", "m", "m.WAYPOINTS.bak"])
def test_an_unknown_extension_is_refused_and_nothing_is_written(planned, tmp_path, name):
    """QGroundControl reads ``*.mission`` as its old JSON format and nothing reads WPL in a
    ``.gpx``: writing a mission under a name no ground station opens as it is, is refused."""
    out = tmp_path / name
    err = one_line(invoke("convert", planned[0], out), 2, "unknown extension")
    assert ".waypoints" in err and ".plan" in err and "--format" in err
    r = invoke("plan", "--dem", DEMS / "daklak.tif", *DAKLAK, *QUICK, "--out", out)
    one_line(r, 2, "unknown extension")
    assert leftovers(tmp_path) == []


def test_a_format_that_contradicts_the_extension_is_refused(planned, tmp_path):
    one_line(invoke("convert", planned[0], tmp_path / "m.plan", "--format", "wpl"), 2, "a .plan file holds plan")
    assert invoke("convert", planned[0], tmp_path / "m.mission", "--format", "WPL").exit_code == 0  # asked for by name
    assert (tmp_path / "m.mission").read_text().startswith("QGC WPL 110")


def test_choices_are_case_insensitive(planned, tmp_path):
    r = invoke("plan", "--dem", DEMS / "daklak.tif", *DAKLAK, *QUICK, "--algorithm", "MPSO", "--frame", "AMSL",
            "--out", tmp_path / "m.waypoints")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "mpso (" in r.stdout


def test_a_reader_that_goes_away_ends_the_process_quietly(planned):
    """``mavplan check m.waypoints ... | head -0``: the console entry point's quick exit still
    reports the broken pipe as exit 141 (as Unix tools do), with nothing on stderr."""
    check = [sys.executable, "-m", "mavplan", "check", str(planned[0]), *map(str, CHECKED)]
    gone = subprocess.Popen(check, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    read = subprocess.Popen(check, stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # (both at once)
    gone.stdout.close()  # before it has written a line
    _, err = gone.communicate(timeout=120)
    assert gone.returncode == 141 and err == b"", err
    out, _ = read.communicate(timeout=120)
    assert read.returncode == 0 and out.decode().splitlines()[-1].startswith("PASS")  # flushed before the exit
