"""The `mavplan plan` command end to end on the shipped scenarios, and its handling of bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import rasterio

from mavplan.cli import main
from mavplan.errors import InputError
from mavplan.formats import read_wpl
from mavplan.scenario import load_scenario

from .conftest import DEMS, MISSIONS, ROOT, SCENARIOS, invoke, write_without_crs

QUICK = ["--swarm-size", "20", "--iterations", "30", "--waypoints", "3"]


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenarios_meet_the_spec(scenario, dems):
    """4-8 zones of 0.8-3 km; the straight line crosses two or more and goes under terrain."""
    from mavplan.cost import PathCost
    from mavplan.problem import build_problem

    from .reference_cost import zone_fractions

    sc = load_scenario(scenario)
    assert 4 <= len(sc.zones) <= 8
    assert all(800 <= z.diameter_m <= 3000 for z in sc.zones)
    p = build_problem(sc.dem_paths, sc.start, sc.goal, sc.zones)
    line = np.linspace(p.start_m, p.goal_m, 3)[None]
    crossed = zone_fractions(line[0, :1, :2], line[0, -1:, :2], p.zones_m)[0] > 0
    assert crossed.sum() >= 2
    assert PathCost(p).terms(line).collision[0] >= 3.0
    assert np.hypot(*(p.goal_m[:2] - p.start_m[:2])) > 0.6 * np.hypot(*p.terrain.shape) * p.terrain.cell_m / 2


@pytest.mark.parametrize("start", [["--waypoints", "8"], ["--no-seed"]], ids=["seeded", "unseeded"])
def test_same_seed_same_mission_other_seed_other_mission(tmp_path, start):
    sc = MISSIONS / "daklak.toml"
    a, b, c = tmp_path / "a.waypoints", tmp_path / "b.waypoints", tmp_path / "c.waypoints"
    for out, seed in ((a, 7), (b, 7), (c, 8)):
        assert (
            invoke("plan", "--scenario", sc, "--out", out, "--seed", seed, *start, catch_exceptions=False).exit_code
            == 0
        )
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_frames_and_end_actions(tmp_path, dems):
    sc = MISSIONS / "daklak.toml"
    files = {}
    for frame in ("amsl", "relative", "terrain"):
        files[frame] = tmp_path / f"{frame}.waypoints"
        assert (
            invoke(
                "plan", "--scenario", sc, "--out", files[frame], "--frame", frame, *QUICK, catch_exceptions=False
            ).exit_code
            == 0
        )
    amsl, rel, ter = (read_wpl(files[f]) for f in ("amsl", "relative", "terrain"))
    home = amsl[0].alt_m
    assert {it.frame for it in rel[1:]} == {3} and {it.frame for it in ter[2:]} == {10}
    # ArduPlane reads NAV_TAKEOFF's altitude as above home: a terrain-frame mission takes off in frame 3
    assert ter[1].command == 22 and ter[1].frame == 3 and ter[1].alt_m == pytest.approx(rel[1].alt_m)
    assert rel[0].frame == 0 and rel[0].alt_m == home
    for a, r in zip(amsl[1:], rel[1:]):
        assert r.alt_m == pytest.approx(a.alt_m - home, abs=1e-5)
    with rasterio.open(dems / "daklak.tif") as ds:
        for a, t in zip(amsl[2:], ter[2:]):
            ground = next(ds.sample([(a.lon_deg, a.lat_deg)]))[0]
            assert 0 < t.alt_m < a.alt_m - ground + 31  # above terrain, within a cell's relief of the DEM
            assert a.alt_m - t.alt_m == pytest.approx(ground, abs=30)

    # RTL flies straight home at 100 m above it: across this scenario's ridge and zones, so refused
    out = tmp_path / "refused.waypoints"
    r = invoke("plan", "--scenario", sc, "--out", out, "--end", "rtl", *QUICK, catch_exceptions=False)
    assert r.exit_code == 1 and "the RTL return" in r.output and not out.exists()
    for end, cmd in (("rtl", 20), ("land", 21)):
        out = tmp_path / f"{end}.waypoints"
        # (no flyable landing exists here: one second of further runs is as good as ten)
        r = invoke(
            "plan",
            "--scenario",
            sc,
            "--out",
            out,
            "--end",
            end,
            "--force",
            "--time-limit",
            1,
            *QUICK,
            catch_exceptions=False,
        )
        assert r.exit_code == 0
        last = read_wpl(out)[-1]
        assert last.command == cmd
        if end == "land":
            assert last.alt_m == pytest.approx(amsl[0].alt_m, abs=200)  # the ground, not the cruise altitude
            assert last.alt_m < read_wpl(out)[-2].alt_m - 40


def test_demo_runs_without_a_dem(tmp_path):
    import tempfile

    out = tmp_path / "demo.waypoints"
    before = set(Path(tempfile.gettempdir()).glob("mavplan-*"))
    r = invoke("plan", "--out", out, catch_exceptions=False)
    assert r.exit_code == 0, r.output
    # the demo DEM lives in memory (/vsimem/): no temporary folder is made, none can be left
    assert set(Path(tempfile.gettempdir()).glob("mavplan-*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.waypoints"]
    assert "demo" in r.output and "Jacksboro" in r.output
    items = read_wpl(out)
    assert 36.4 < items[0].lat_deg < 36.8 and -84.5 < items[0].lon_deg < -84.0


def test_command_line_points_and_zones_file(tmp_path, dems):
    zones = tmp_path / "zones.geojson"
    zones.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "geometry": {"type": "Point", "coordinates": [108.055, 13.236]},
                        "properties": {"radius_m": 800},
                    },
                ],
            }
        )
    )
    out = tmp_path / "m.waypoints"
    r = invoke(
        "plan",
        "--dem",
        dems / "daklak.tif",
        "--start",
        "13.21,108.005",
        "--goal",
        "13.262,108.105,700",
        "--zones",
        zones,
        "--out",
        out,
        *QUICK,
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    items = read_wpl(out)
    assert items[-2].alt_m == pytest.approx(700.0)
    for t in ("length", "altitude", "collision", "danger", "min clearance", "plan time"):
        assert t in r.output


def bad_zones(tmp_path, text):
    p = tmp_path / "z.geojson"
    p.write_text(text)
    return p


BAD = {
    "missing DEM": (["--dem", "nowhere.tif"], "DEM file not found"),
    "unreadable DEM": (["--dem", "{tmp}/junk.tif"], "cannot read DEM"),
    "start off the DEM": (["--start", "14.5,108.0"], "outside the DEM"),
    "goal off the DEM": (["--goal", "13.262,109.5"], "outside the DEM"),
    "ALT below terrain": (["--start", "13.21,108.005,100"], "below the terrain"),
    "malformed point": (["--start", "13.21;108.005"], "LAT,LON"),
    "zones not JSON": (["--zones", "{tmp}/broken.geojson"], "not valid JSON"),
    "zone without radius": (["--zones", "{tmp}/noradius.geojson"], "radius_m or diameter_m"),
    "start in a zone": (["--zones", "{tmp}/onstart.geojson"], "inside danger zone"),
    "scenario not TOML": (["--scenario", "{tmp}/bad.toml"], "not valid TOML"),
    "scenario missing goal": (
        ["--scenario", "{tmp}/nogoal.toml"],
        "no goal: give --goal (or put 'goal' in nogoal.toml)",
    ),
    "negative clearance": (["--clearance", "-5"], "clearance"),
    "DEM without CRS": (["--dem", "{tmp}/nocrs.tif"], "no CRS"),
    "output folder missing": (["--out", "{tmp}/no/such/m.waypoints"], "does not exist"),
    "goal in a zone": (["--zones", "{tmp}/ongoal.geojson"], "goal 13.262000,108.105000 is inside"),
    "start at the DEM's edge": (["--start", "13.2005,108.05"], "of where the DEM has no data"),
    "truncated DEM": (["--dem", "{tmp}/truncated.tif"], "cannot read DEM"),
    "output is a device": (["--out", "/dev/null"], "not a regular file"),
    "garbage --dem-crs": (["--dem", "{tmp}/nocrs.tif", "--dem-crs", "EPSG:nope"], "is not a CRS"),
    "wrong type in scenario": (
        ["--scenario", "{tmp}/badtype.toml"],
        "--paper (corridor in a scenario) must be true or false",
    ),
    "list for a choice": (["--scenario", "{tmp}/badframe.toml"], "--frame (frame in a scenario) must be one of"),
}


#: cases run as a process of their own: GDAL and PROJ print from C, which only a real process shows
IN_A_PROCESS = {"truncated DEM", "garbage --dem-crs", "unreadable DEM"}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_exit_2_and_no_file(case, tmp_path, dems):
    (tmp_path / "junk.tif").write_text("not a raster")
    (tmp_path / "broken.geojson").write_text("{ nope")
    bad_zones(tmp_path, "x")
    (tmp_path / "noradius.geojson").write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {"type": "Feature", "geometry": {"type": "Point", "coordinates": [108.06, 13.23]}, "properties": {}}
                ],
            }
        )
    )
    (tmp_path / "onstart.geojson").write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "geometry": {"type": "Point", "coordinates": [108.005, 13.21]},
                        "properties": {"diameter_m": 1000},
                    }
                ],
            }
        )
    )
    (tmp_path / "ongoal.geojson").write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "geometry": {"type": "Point", "coordinates": [108.106, 13.262]},
                        "properties": {"radius_m": 400},
                    }
                ],
            }
        )
    )
    write_without_crs(dems / "daklak.tif", tmp_path / "nocrs.tif")
    (tmp_path / "truncated.tif").write_bytes((dems / "daklak.tif").read_bytes()[:100_000])
    common = f'dem = "{dems}/daklak.tif"\nstart = [13.21, 108.005]\ngoal = [13.262, 108.105]\n[planner]\n'
    (tmp_path / "badtype.toml").write_text(common + 'corridor = "false"\n')
    (tmp_path / "badframe.toml").write_text(common + 'frame = ["amsl"]\n')
    (tmp_path / "bad.toml").write_text("name = [unclosed")
    (tmp_path / "nogoal.toml").write_text(f'dem = "{dems}/daklak.tif"\nstart = [13.21, 108.005]\n')
    args, message = BAD[case]
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    base = {"--dem": str(dems / "daklak.tif"), "--start": "13.21,108.005", "--goal": "13.262,108.105"}
    if "--scenario" in args:
        base = {}
    for k, v in base.items():
        if k not in args:
            args += [k, v]
    out = tmp_path / "m.waypoints"
    if "--out" not in args:
        args += ["--out", str(out)]
    if case in IN_A_PROCESS:  # where GDAL's own printing could add lines: the whole process, as a user runs it
        proc = subprocess.run(
            [sys.executable, "-m", "mavplan", "plan", *args, *QUICK], capture_output=True, text=True, timeout=120
        )
        code, stderr = proc.returncode, proc.stderr
    else:  # in process: the same handling of errors, a second each faster
        r = invoke("plan", *args, *QUICK)
        code, stderr = r.exit_code, r.stderr
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavplan: error:"), stderr
    assert message in lines[0]
    assert "Traceback" not in stderr
    assert not out.exists()
    assert not list(tmp_path.glob(".m.waypoints*"))
    assert Path("/dev/null").is_char_device()


def test_infeasible_plan_exits_1_writes_nothing_unless_forced(tmp_path, dems):
    from mavplan.planner import PlanSettings, plan_mission
    from mavplan.problem import GeoPoint

    # one random particle and no iterations: find a seed whose path hits terrain
    args = dict(swarm_size=1, iterations=0, waypoints=5, seeded=False)
    start, goal = GeoPoint(11.835, 108.560), GeoPoint(11.800, 108.770)
    seed = next(
        s
        for s in range(50)
        if not plan_mission([dems / "ngoanmuc.tif"], start, goal, settings=PlanSettings(seed=s, **args)).feasible
    )
    out = tmp_path / "m.waypoints"
    out.write_text("previous mission\n")
    cli = [
        "plan",
        "--dem",
        dems / "ngoanmuc.tif",
        "--start",
        "11.835,108.560",
        "--goal",
        "11.800,108.770",
        "--swarm-size",
        1,
        "--iterations",
        0,
        "--waypoints",
        5,
        "--no-seed",
        "--seed",
        seed,
        "--out",
        out,
    ]
    r = invoke(*cli, catch_exceptions=False)
    assert r.exit_code == 1
    assert "no safe path found" in r.output
    assert out.read_text() == "previous mission\n"  # left as it was
    r = invoke(*cli, "--force", catch_exceptions=False)
    assert r.exit_code == 0
    assert "UNSAFE" in r.output
    assert out.read_text().startswith("QGC WPL 110")


def test_output_keeps_permissions_follows_symlinks(tmp_path):
    sc = MISSIONS / "daklak.toml"
    target = tmp_path / "real.waypoints"
    target.write_text("old\n")
    target.chmod(0o640)
    link = tmp_path / "link.waypoints"
    link.symlink_to(target)
    assert invoke("plan", "--scenario", sc, "--out", link, *QUICK, catch_exceptions=False).exit_code == 0
    assert link.is_symlink() and target.read_text().startswith("QGC WPL 110")
    assert target.stat().st_mode & 0o777 == 0o640
    fresh = tmp_path / "new.waypoints"
    old = os.umask(0o022)
    try:
        assert invoke("plan", "--scenario", sc, "--out", fresh, *QUICK, catch_exceptions=False).exit_code == 0
    finally:
        os.umask(old)
    assert fresh.stat().st_mode & 0o777 == 0o644


def test_warnings_for_land_and_an_unneeded_dem_crs(tmp_path, dems):
    out = tmp_path / "m.waypoints"
    r = invoke(
        "plan",
        "--scenario",
        MISSIONS / "daklak.toml",
        "--out",
        out,
        "--end",
        "land",
        "--time-limit",
        1,
        *QUICK,
        catch_exceptions=False,
    )
    # NAV_LAND right after the goal's waypoint is a vertical drop: the check refuses it
    assert r.exit_code == 1 and "mavplan: warning: --end land" in r.output and not out.exists()
    assert "the landing approach (leg" in r.output and "sinks at inf %" in r.output
    r = invoke(
        "plan",
        "--dem",
        dems / "daklak.tif",
        "--dem-crs",
        "EPSG:3857",
        "--start",
        "13.21,108.005",
        "--goal",
        "13.262,108.105",
        "--out",
        out,
        *QUICK,
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    assert "has its own CRS" in r.output


@pytest.mark.parametrize("algorithm", ["ga", "pso", "apso", "de"])
def test_plan_with_each_algorithm_and_an_evaluation_budget(algorithm, tmp_path):
    out = tmp_path / "m.waypoints"
    r = invoke(
        "plan",
        "--scenario",
        MISSIONS / "daklak.toml",
        "--out",
        out,
        "--algorithm",
        algorithm,
        "--evaluations",
        1200,
        "--swarm-size",
        30,
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    assert f"{algorithm} (from the grid search's path" in r.output
    evaluations = int(r.output.split(" evaluations")[0].rsplit(" ", 1)[-1])
    waypoints = int(r.output.split(" waypoints)")[0].rsplit(" ", 1)[-1])
    # the budget is spent, to within a generation (DE's population is a multiple of the dimension)
    generation = 3 * waypoints * max(1, 30 // (3 * waypoints)) if algorithm == "de" else 30
    assert 1200 - 2 * generation <= evaluations <= 1200
    assert read_wpl(out)[-1].command == 17


def test_the_readme_example_runs_with_the_files_that_ship(tmp_path, dems, monkeypatch):
    """README's first example, from the project folder: its zones and parameter files ship."""
    import re
    import shlex

    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Using it", 1)[1].split("```", 2)[1]
    first = block.strip().split("\n\n")[0].splitlines()
    cmd = " ".join(line.rstrip("\\").strip() for line in first[:2])
    args = shlex.split(cmd)[1:]
    assert args[0] == "plan" and "missions/zones.geojson" in args and "missions/plane.parm" in args, args
    args = [a.replace("../shared/dems", str(dems)) for a in args]
    monkeypatch.chdir(ROOT)
    out = tmp_path / "mission.waypoints"
    args[args.index("--out") + 1] = str(out)
    r = invoke(*args, catch_exceptions=False)
    assert r.exit_code == 0 and "feasible: yes" in r.output, r.output
    checked = invoke("check", out, "--dem", dems / "daklak.tif", "--zones", "missions/zones.geojson",
                  "--params", "missions/plane.parm", catch_exceptions=False)  # fmt: skip
    assert checked.exit_code == 0 and re.search(r"PASS: clears the terrain by 5\d\.\d m", checked.output)


def test_options_fill_what_a_scenario_lacks(tmp_path, dems):
    """A scenario without a goal plans with --goal (options win over and fill the scenario);
    without one, the message names the option and the file."""
    text = (MISSIONS / "daklak.toml").read_text()
    lacking = tmp_path / "nogoal.toml"
    lines = [line for line in text.splitlines() if not line.startswith("goal")]
    lacking.write_text("\n".join(lines).replace("../../shared/dems", str(dems)) + "\n")
    sc = load_scenario(MISSIONS / "daklak.toml")
    goal = f"{sc.goal.lat_deg},{sc.goal.lon_deg}"
    r = invoke("plan", "--scenario", lacking, "--goal", goal, "--out", tmp_path / "m.waypoints", *QUICK, "--quiet")
    assert r.exit_code == 0, r.output
    r = invoke("plan", "--scenario", lacking, "--out", tmp_path / "n.waypoints")
    assert r.exit_code == 2 and "no goal: give --goal (or put 'goal' in nogoal.toml)" in r.output, r.output


def test_help_is_even():
    """Every command's summary is whole in the command list, every default is written one way
    ("[default X]", never click's "[default: X]"), and every option says what it is for."""
    top = invoke("--help", catch_exceptions=False).output
    listed = top.split("Commands:", 1)[1]
    assert "..." not in listed and len([line for line in listed.splitlines() if line.strip()]) == len(main.commands)
    for name, command in main.commands.items():
        text = invoke(name, "--help", catch_exceptions=False).output
        assert "[default: " not in text, name
        for param in command.params:
            if isinstance(param, __import__("click").Option):
                assert param.help, f"{name} {param.opts[0]} has no help"


def test_settings_resolve_in_one_rule():
    """Defaults, then the scenario, then the options; --paper's model over both but for a
    clearance given as an option; --no-seed only unseeds."""
    from mavplan.planner import PlanSettings

    sc = {"clearance_m": 80.0, "swarm_size": 40, "seed": 3}
    s = PlanSettings.resolve(sc, {"swarm_size": 30, "seed": None})
    assert (s.clearance_m, s.swarm_size, s.seed, s.seeded, s.corridor) == (80.0, 30, 3, True, True)
    p = PlanSettings.resolve(sc, {"swarm_size": None}, paper=True)
    assert (p.clearance_m, p.swarm_size, p.seed, p.seeded, p.corridor, p.flyable) == (0.0, 40, 3, False, False, False)
    assert PlanSettings.resolve(sc, {"clearance_m": 20.0}, paper=True).clearance_m == 20.0
    n = PlanSettings.resolve(sc, {}, no_seed=True)
    assert (n.seeded, n.corridor, n.clearance_m) == (False, True, 80.0)
    assert PlanSettings.paper() == PlanSettings.resolve({}, {}, paper=True)


def test_choices_come_from_the_registries_and_ignore_case(tmp_path):
    """Every algorithm, format, frame and end action the library registers is offered, in any case."""
    from mavplan.experiment import parse_algorithms
    from mavplan.formats import FORMATS
    from mavplan.mission import END_ACTIONS, FRAMES
    from mavplan.optimisers import ALGORITHMS

    out = tmp_path / "m.plan"
    r = invoke("plan", "--scenario", MISSIONS / "daklak.toml", "--out", out, "--algorithm", "MPSO", "--format", "PLAN",
            "--frame", "Relative", "--end", "LOITER", *QUICK, catch_exceptions=False)  # fmt: skip
    assert r.exit_code == 0, r.output
    assert {it["frame"] for it in json.loads(out.read_text())["mission"]["items"][1:]} == {3}
    for option, names in (("--algorithm", ALGORITHMS), ("--frame", FRAMES), ("--end", END_ACTIONS)):
        r = invoke("plan", option, "nonesuch", "--out", tmp_path / "x.waypoints")
        assert r.exit_code == 2 and len(r.stderr.splitlines()) == 1, r.stderr
        assert all(f"'{name}'" in r.stderr for name in names) and f"'{option}'" in r.stderr
    r = invoke("convert", out, tmp_path / "x.txt", "--format", "gpx")
    assert r.exit_code == 2 and all(f"'{name}'" in r.stderr for name in FORMATS), r.stderr
    batch_format = next(p for p in main.commands["batch"].params if p.name == "out_format")
    assert tuple(batch_format.type.choices) == FORMATS and not batch_format.type.case_sensitive
    r = invoke("batch", tmp_path / "r.csv", "--dem", tmp_path, "--out-dir", tmp_path / "fleet", "--format", "gpx")
    assert r.exit_code == 2 and all(f"'{name}'" in r.stderr for name in FORMATS), r.stderr
    assert parse_algorithms("GA, mpso+SEED") == ["ga", "mpso+seed"]
    with pytest.raises(InputError, match=r"unknown algorithm\(s\) sa in --algorithms; choose from mpso, apso"):
        parse_algorithms("ga,sa")


def test_altitudes_below_home_are_said(tmp_path):
    """Dakrong descends from its ridge: above-home altitudes go far below zero, which a pilot must
    be told (the mission moves with wherever the aircraft arms). The line names the lowest item,
    read back from the file; the same mission in AMSL says nothing."""
    rel, amsl = tmp_path / "rel.waypoints", tmp_path / "amsl.waypoints"
    r = invoke(
        "plan",
        "--scenario",
        MISSIONS / "dakrong.toml",
        "--out",
        rel,
        "--frame",
        "relative",
        "--quiet",
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    items = read_wpl(rel)
    lowest = min((it for it in items[1:] if it.frame == 3 and it.command != 20), key=lambda it: it.alt_m)
    assert lowest.alt_m < -1000
    said = f"altitudes go down to {lowest.alt_m:.0f} m (item {lowest.seq})"
    assert said in r.output
    checked = invoke("check", rel, "--dem", DEMS / "ngoanmuc.tif", catch_exceptions=False)
    assert checked.exit_code == 0 and f"warning: above-home (frame 3) {said}" in checked.output
    r = invoke("plan", "--scenario", MISSIONS / "dakrong.toml", "--out", amsl, "--quiet", catch_exceptions=False)
    assert r.exit_code == 0 and "above-home" not in r.output and "go down to" not in r.output


COMMAND_IMPORTS = textwrap.dedent(
    """
    import sys
    from mavplan.cli import main
    try:
        main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
    heavy = {"matplotlib", "pymavlink", "dask", "mavsdk"}
    print(code, sorted(heavy & {m.split(".")[0] for m in sys.modules}))
    """
)


def test_a_command_imports_only_what_it_uses(tmp_path, default_plan):
    """No figures, no link: ``plan`` and ``check`` load neither matplotlib nor pymavlink (their
    imports are a fifth of a second of every run); ``plan --plot`` does load matplotlib.

    Each command runs in an interpreter of its own, all three at once (the check reads the
    session's default Daklak mission, the file the first command writes)."""
    _, planned = default_plan(MISSIONS / "daklak.toml")
    commands = {
        "plan": ["plan", "--scenario", MISSIONS / "daklak.toml", "--out", tmp_path / "a.waypoints", "--quiet"],
        "check": ["check", planned, "--dem", DEMS / "daklak.tif"],
        "plot": ["plan", "--scenario", MISSIONS / "daklak.toml", "--out", tmp_path / "b.waypoints", "--plot", tmp_path,
                 "--quiet"],
    }  # fmt: skip
    runs = {
        name: subprocess.Popen([sys.executable, "-c", COMMAND_IMPORTS, *map(str, args)], stdout=subprocess.PIPE,
                               stderr=subprocess.DEVNULL, text=True, cwd=tmp_path)
        for name, args in commands.items()
    }  # fmt: skip

    def imports(name):
        code, _, heavy = runs[name].communicate(timeout=120)[0].strip().splitlines()[-1].partition(" ")
        return int(code), heavy

    try:
        assert imports("plan") == (0, "[]")
        assert imports("check") == (0, "[]")
        assert imports("plot") == (0, "['matplotlib']")
    finally:
        for p in runs.values():
            p.kill()
            p.wait()
