"""``mavplan batch`` and the schedulers: routes files, resumable reruns, the process pool
against a real Dask ``LocalCluster`` (identical outputs, a worker killed mid-batch)."""

from __future__ import annotations

import csv
import json
import os
import signal
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavplan.batch import BadRoute, Route, plan_route, read_routes, run_batch
from mavplan.check_dem import check_against_dem
from mavplan.errors import InputError
from mavplan.executors import Scheduler, parse_scheduler
from mavplan.formats import read_wpl

from .conftest import invoke
from .raw_pixels import raw_pixel_margins
from .route_sets import write_routes

HEADER = "id,start_lat,start_lon,goal_lat,goal_lon"


def summary_rows(folder) -> list[dict]:
    with (folder / "summary.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def outputs(folder) -> dict[str, bytes]:
    """Every file a batch wrote, by name; the summaries without their run times (a measurement)."""
    files = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    rows = summary_rows(folder)
    files["summary.csv"] = json.dumps([{k: v for k, v in r.items() if k != "seconds"} for r in rows]).encode()
    doc = json.loads(files["summary.geojson"])
    for f in doc["features"]:
        f["properties"].pop("seconds")
    files["summary.geojson"] = json.dumps(doc).encode()
    return files


# ----------------------------------------------------------------------------- routes files


def test_a_csv_and_a_geojson_of_the_same_routes_read_alike(tmp_path):
    (tmp_path / "z.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    (tmp_path / "r.csv").write_text(
        f"{HEADER},start_alt,zones,clearance_m,waypoints,flyable,algorithm\n"
        "a,13.21,108.005,13.262,108.105,600,z.geojson,80,4,true,PSO\n"
        "b,13.22,108.01,13.25,108.09,,,,auto,,\n"
    )
    (tmp_path / "r.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[108.005, 13.21], [108.05, 13.23],
                                                                               [108.105, 13.262]]},
         "properties": {"id": "a", "start_alt": 600, "zones": "z.geojson", "clearance_m": 80, "waypoints": 4,
                        "flyable": True, "algorithm": "pso"}},
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[108.01, 13.22], [108.09, 13.25]]},
         "properties": {"id": "b", "waypoints": "auto"}},
    ]}))  # fmt: skip
    a, b = read_routes(tmp_path / "r.csv"), read_routes(tmp_path / "r.geojson")
    assert a == b and all(isinstance(r, Route) for r in a)
    (tmp_path / "bom.csv").write_text("\ufeff" + (tmp_path / "r.csv").read_text())  # as a spreadsheet saves it
    assert read_routes(tmp_path / "bom.csv") == a
    assert a[0].start.alt_m == 600.0 and a[0].goal.alt_m is None and a[0].zones == str(tmp_path / "z.geojson")
    assert a[0].settings == {"clearance_m": 80.0, "waypoints": 4, "flyable": True, "algorithm": "pso"}
    assert a[1].settings == {"waypoints": "auto"}


@pytest.mark.parametrize(
    "row, reason",
    [
        ("a,nan,108.0,13.2,108.1", "start_lat must be a finite number"),
        ("a,13.2,inf,13.2,108.1", "start_lon must be a finite number"),
        ("a,95,108.0,13.2,108.1", "out of range"),
        ("a,13.2,108.0,,108.1", "goal_lat and goal_lon are required"),
        ("../up,13.2,108.0,13.3,108.1", "names a file"),
        ("a,13.2,108.0,13.3,108.1,extra", "the wrong number of columns"),
    ],
)
def test_a_bad_row_is_a_bad_route_with_its_reason_and_the_others_stand(tmp_path, row, reason):
    f = tmp_path / "r.csv"
    f.write_text(f"{HEADER}\nok,13.21,108.005,13.262,108.105\n{row}\n")
    good, bad = read_routes(f)
    assert isinstance(good, Route) and good.id == "ok"
    assert isinstance(bad, BadRoute) and reason in bad.reason and "r.csv: line 3" in bad.reason


def test_bad_settings_duplicates_and_headers(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text(f"{HEADER},swarm_size,flyable\na,13.2,108.0,13.3,108.1,ten,\nb,13.2,108.0,13.3,108.1,,maybe\n"
                 "c,13.2,108.0,13.3,108.1,0,\nc,13.2,108.0,13.3,108.1,,\n")  # fmt: skip
    a, b, c, c2 = read_routes(f)
    assert "swarm_size must be an integer" in a.reason and "flyable must be true or false" in b.reason
    assert "swarm" in c.reason and "from 1" in c.reason  # the planner's own range check
    assert isinstance(c2, BadRoute) and "used twice" in c2.reason
    f.write_text("id,start_lat,start_lon,goal_lat\n")
    with pytest.raises(InputError, match="the header lacks goal_lon"):
        read_routes(f)
    f.write_text(f"{HEADER},swarmsize\n")
    with pytest.raises(InputError, match="unknown column.*'swarmsize'"):
        read_routes(f)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=st.text(alphabet=st.sampled_from(list('0123456789.,-+eEnaif"\n\r ab_')), max_size=300))
def test_any_csv_gives_routes_or_one_input_error(tmp_path, body):
    f = tmp_path / "r.csv"
    f.write_text(f"{HEADER},seed,clearance_m\n{body}", newline="")
    try:
        routes = read_routes(f)
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    for r in routes:
        assert isinstance(r, Route | BadRoute)
        if isinstance(r, Route):
            assert -90 <= r.start.lat_deg <= 90 and -180 <= r.goal.lon_deg <= 180


_VALUE = (st.none() | st.booleans() | st.integers() | st.integers(min_value=10**18, max_value=10**400)
          | st.floats() | st.text(max_size=8) | st.lists(st.integers(), max_size=3))  # fmt: skip
_COORD = st.lists(st.floats() | st.integers(min_value=-(10**400), max_value=10**400) | st.text(max_size=3), max_size=4)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    coords=st.lists(_COORD | _VALUE, max_size=4),
    props=st.dictionaries(st.sampled_from(["id", "start_alt", "goal_alt", "zones", "seed", "clearance_m",
                                           "waypoints", "flyable", "algorithm", "swarm_size", "end", "bogus"]),
                          _VALUE, max_size=5),
    junk=st.recursive(_VALUE, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
        st.sampled_from(["type", "features", "geometry", "coordinates", "properties"]), inner, max_size=3),
        max_leaves=10),
)  # fmt: skip
def test_any_geojson_gives_routes_or_one_input_error(tmp_path, coords, props, junk):
    """Well-formed collections whose coordinates and properties are anything (huge integers,
    infinities, strings, lists), and junk documents: each route is a Route or a BadRoute,
    the file a list of them or one InputError; never another exception."""
    f = tmp_path / "r.geojson"
    feature = {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords}, "properties": props}
    for doc in ({"type": "FeatureCollection", "features": [feature, junk]}, junk):
        f.write_text(json.dumps(doc))
        try:
            routes = read_routes(f)
        except InputError as exc:
            assert str(exc) and "\n" not in str(exc)
            continue
        for r in routes:
            assert isinstance(r, Route | BadRoute)
            if isinstance(r, BadRoute):
                assert r.reason and "\n" not in r.reason


def test_hostile_geojson_values_are_bad_routes(tmp_path):
    def route(coords, **props):
        return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                "properties": {"id": "x", **props}}  # fmt: skip

    f = tmp_path / "r.geojson"
    for feature, reason in (
        (route([[10**400, 13.2], [108.1, 13.3]]), "start_lon must be a finite number"),
        (route([[108.0, 13.2], [108.1, 13.3]], clearance_m=10**400), "clearance_m must be a finite number"),
        (route([[108.0, 13.2], [108.1, 13.3]], seed=10**30), "seed"),
        (route([[108.0, 13.2], [108.1, 13.3]], waypoints=[3]), "waypoints must be a single value"),
        (route([[108.0, 13.2], [108.1, 13.3]], flyable="yes"), "flyable"),
    ):
        f.write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
        (bad,) = read_routes(f)
        assert isinstance(bad, BadRoute) and reason in bad.reason, bad


def test_ids_that_would_share_a_file_are_refused(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text(f"{HEADER}\nRidge,13.2,108.0,13.3,108.1\nridge,13.2,108.0,13.3,108.1\nsummary,13.2,108.0,13.3,108.1\n")
    a, b, c = read_routes(f)
    assert isinstance(a, Route) and "used twice (ignoring case)" in b.reason and "summary" in c.reason


def test_schedulers_are_parsed_or_refused():
    assert parse_scheduler(None) == Scheduler()
    assert parse_scheduler("local:3") == Scheduler("local", workers=3)
    assert parse_scheduler("tcp://10.0.0.5:8786") == Scheduler("dask", address="tcp://10.0.0.5:8786")
    for bad in ("local:0", "local:x", "local:\u00b2", "dask", "http://host:8786", "tcp://host"):
        with pytest.raises(InputError, match="--scheduler"):
            parse_scheduler(bad)


# ----------------------------------------------------------------------------- batches


@pytest.fixture(scope="module")
def fifty(tmp_path_factory, dems):
    """A batch of 50 routes over the three shipped DEMs, 4 of them to a goal shut in by zones,
    planned once by the process pool (2 workers)."""
    folder = tmp_path_factory.mktemp("fifty")
    routes = write_routes(folder, 50, unsolvable=4)
    out = folder / "out"
    r = invoke("batch", routes, "--dem", dems, "--out-dir", out, "--jobs", 2)
    return routes, out, r


def test_a_batch_of_50_routes_writes_a_checked_mission_for_each_solvable_one(fifty, dems):
    routes, out, r = fifty
    assert r.exit_code == 1, r.output  # some routes have no mission
    # (two short routes low over Da Nang's coast had no safe path once climbs were judged as flown behind their
    # line, until the seed started a first leg that climbs high enough for its lag: issue 23)
    assert "50 routes (46 ok, 4 no path): 50 planned, 0 unchanged" in r.stdout, r.output
    assert r.stderr.strip().splitlines()[-1].startswith("mavplan: error: 4 of 50 routes have no mission")
    rows = summary_rows(out)
    assert [row["id"] for row in rows] == [row["id"] for row in csv.DictReader(routes.open())]  # file order
    checked: set = set()
    for row in rows:
        mission = out / f"{row['id']}.waypoints"
        if row["id"].startswith("ringed"):
            assert row["status"] == "no path" and "shut in by danger zones" in row["reason"]
            assert row["written"] == "no" and not mission.exists()
            continue
        assert row["status"] == "ok" and row["written"] == "yes" and mission.is_file()
        assert float(row["min_clearance_m"]) >= 50.0 - 1e-6 and float(row["length_km"]) > 2.5
        items = read_wpl(mission)
        dem = dems / f"{row['id'].split('-')[0]}.tif"
        if dem not in checked:  # mavplan's check, the DEM read afresh (once a DEM: it is slow)
            checked.add(dem)
            assert check_against_dem(items, [dem])[0].ok
        lowest_m, _ = raw_pixel_margins(items, dem)  # every mission: the raw pixels, independently of mavplan
        assert lowest_m >= 50.0
    doc = json.loads((out / "summary.geojson").read_text())
    assert len(doc["features"]) == 50
    assert sum(f["geometry"] is not None for f in doc["features"]) == 46  # every route with a path
    assert not [p for p in out.rglob("*") if ".tmp" in p.name or p.name.startswith(".mavplan-tmp")]


def test_a_rerun_does_no_work_and_a_changed_route_is_replanned(fifty, dems, tmp_path):
    routes, out, _ = fifty
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.glob("*.waypoints")}
    r = invoke("batch", routes, "--dem", dems, "--out-dir", out, "--jobs", 2)
    assert "0 planned, 50 unchanged" in r.stdout, r.output
    assert {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in out.glob("*.waypoints")} == before

    lines = routes.read_text().splitlines()
    first = lines[1].split(",")
    # the first route's goal (west of its start) moves 300 m further west: a longer route, with
    # more room for its climb (300 m east it is "no path": it must climb 1 m more than its 5.6 km
    # allow at the design climb, and no loiter over home clears the terrain)
    first[4] = f"{float(first[4]) - 0.003:.5f}"
    changed = tmp_path / "routes.csv"
    changed.write_text("\n".join([lines[0], ",".join(first), *lines[2:]]) + "\n")
    (tmp_path / "ringed.geojson").write_text((routes.parent / "ringed.geojson").read_text())
    r = invoke("batch", changed, "--dem", dems, "--out-dir", out, "--jobs", 2)
    assert "1 planned, 49 unchanged" in r.stdout, r.output
    after = {p.name: p.read_bytes() for p in out.glob("*.waypoints")}
    name = f"{first[0]}.waypoints"
    assert after[name] != before[name][1]
    assert {k: v for k, v in after.items() if k != name} == {k: v[1] for k, v in before.items() if k != name}


def test_a_local_cluster_writes_what_the_process_pool_writes(dems, tmp_path):
    routes = write_routes(tmp_path, 8, unsolvable=1, seed=3)
    pool, cluster = tmp_path / "pool", tmp_path / "cluster"
    a = run_batch(routes, [dems], pool, workers=2)
    b = run_batch(routes, [dems], cluster, scheduler=parse_scheduler("local:2"))
    # (one random route launches from a slope no climb-out clears over the take-off surface)
    assert a.planned == b.planned == 8 and a.counts() == b.counts() == {"ok": 6, "no path": 2}
    reasons = sorted(r.reason.split(":")[1].strip()[:19] for r in a.results if r.status == "no path")
    assert reasons == ["no course out of ho", "the goal is shut in"], reasons
    assert outputs(pool) == outputs(cluster)


def test_a_worker_killed_mid_batch_has_its_routes_rerun_and_the_outputs_are_complete(dems, tmp_path):
    """A real LocalCluster of 2 worker processes; one is SIGKILLed after the first route is in.
    Dask reruns its tasks on the other (its nanny restarts it): every route has its result,
    identical to the process pool's."""
    from distributed import Client, LocalCluster

    routes = write_routes(tmp_path, 10, seed=5, budget=(20, 30))
    expected = tmp_path / "pool"
    run_batch(routes, [dems], expected, workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:  # fmt: skip
        pids = list(client.run(os.getpid).values())
        killed: list[int] = []

        def progress(done: int, total: int) -> None:
            if done == 1 and not killed:  # mid-batch: one route in, nine to come
                killed.append(pids[0])
                threading.Thread(target=os.kill, args=(pids[0], signal.SIGKILL)).start()

        out = tmp_path / "cluster"
        t0 = time.monotonic()
        report = run_batch(routes, [dems], out, scheduler=Scheduler("dask", address=cluster.scheduler_address),
                           progress=progress)  # fmt: skip
        assert time.monotonic() - t0 < 120
        with pytest.raises(ProcessLookupError):
            os.kill(killed[0], 0)  # it is dead
    assert report.planned == 10 and report.all_written
    assert outputs(out) == outputs(expected)


def test_experiment_on_a_local_cluster_gives_the_pools_records(dems):
    from mavplan.experiment import run_experiment, summarise, table_csv

    from .conftest import SCENARIOS

    args = ([SCENARIOS[0]], ["pso", "mpso"], range(2))
    a = run_experiment(*args, evaluations=300, population=10, jobs=2)
    b = run_experiment(*args, evaluations=300, population=10, scheduler=parse_scheduler("local:2"))

    def same(r):  # all but the wall time, a measurement
        return (r.scenario, r.algorithm, r.seed, r.cost, r.evaluations, r.feasible, r.history_cost.tolist())

    assert len(a) == 4 and [same(r) for r in a] == [same(r) for r in b]
    no_wall = [line.rsplit(",", 1)[0] for line in table_csv(summarise(a)).splitlines()]
    assert no_wall == [line.rsplit(",", 1)[0] for line in table_csv(summarise(b)).splitlines()]


def test_an_option_beats_a_route_column_which_beats_the_default(tmp_path, dems, monkeypatch):
    """batch follows plan's precedence (``PlanSettings.resolve``): the defaults (the batch's run
    count among them), then a route's column, then the option given for every route."""
    import mavplan.batch.run as batch  # (run_batch calls the job function of its own module)

    seen = {}

    def record(job):  # (one worker: the jobs run in this process)
        seen[job.route.id] = job.settings
        return batch.RouteResult(job.route.id, "no path", job.key, reason="not planned here")

    monkeypatch.setattr(batch, "plan_route", record)
    routes = tmp_path / "r.csv"
    routes.write_text(f"{HEADER},clearance_m,seed,max_runs\na,13.21,108.005,13.262,108.105,80,7,5\n"
                      "b,13.22,108.01,13.25,108.09,,,\n")  # fmt: skip
    common = ("batch", routes, "--dem", dems / "daklak.tif", "--jobs", 1, "--quiet", "--out-dir")
    r = invoke(*common, tmp_path / "o1")
    assert r.exit_code == 1 and "override" not in r.stderr  # (no route has a mission; nothing overridden)
    a, b = seen["a"], seen["b"]
    assert (a.clearance_m, a.seed, a.max_runs) == (80.0, 7, 5)  # a column beats a default
    assert (b.clearance_m, b.seed, b.max_runs) == (50.0, 0, batch.BATCH_MAX_RUNS)  # the defaults
    r = invoke(*common, tmp_path / "o2", "--clearance", 120, "--seed", 3)
    assert r.exit_code == 1
    # the pilot hears which of a route's own settings an option overruled
    warned = [line for line in r.stderr.splitlines() if "override the routes' own columns" in line]
    assert len(warned) == 1 and "clearance_m in 1 route(s) (a: 80.0 -> 120.0)" in warned[0], r.stderr
    assert "seed in 1 route(s) (a: 7 -> 3)" in warned[0]
    a, b = seen["a"], seen["b"]
    assert (a.clearance_m, a.seed) == (b.clearance_m, b.seed) == (120.0, 3)  # an option beats a column
    assert a.max_runs == 5  # where no option is given, the column still stands


def test_batch_bad_input_is_one_line_and_exit_2(tmp_path, dems):
    f = tmp_path / "r.csv"
    f.write_text("id,lat\n")
    for args, message in (
        ((f, "--dem", dems, "--out-dir", tmp_path / "o"), "the header lacks"),
        ((f, "--dem", dems, "--out-dir", tmp_path / "o", "--scheduler", "spark://x"), "--scheduler must be"),
        ((f, "--dem", tmp_path, "--out-dir", tmp_path / "o2"), "holds no raster"),
        ((tmp_path / "missing.csv", "--dem", dems, "--out-dir", tmp_path / "o3"), "missing.csv"),
        ((f, "--dem", tmp_path / "nope.tif", "--out-dir", tmp_path / "o4"), "no such file or folder"),
    ):
        r = invoke("batch", *args)
        assert r.exit_code == 2, r.output
        assert len(r.stderr.strip().splitlines()) == 1 and message in r.stderr, r.stderr


def test_a_route_that_turns_bad_loses_its_old_mission(dems, tmp_path):
    routes = write_routes(tmp_path, 3, seed=7)
    out = tmp_path / "out"
    assert run_batch(routes, [dems], out, workers=1).all_written
    rows = routes.read_text().splitlines()
    cells = rows[1].split(",")
    cells[1] = "95"  # its start latitude, now out of range
    routes.write_text("\n".join([rows[0], ",".join(cells), *rows[2:]]) + "\n")
    report = run_batch(routes, [dems], out, workers=1)
    assert report.counts() == {"bad input": 1, "ok": 2} and report.skipped == 2 and report.planned == 0
    assert not (out / f"{cells[0]}.waypoints").exists() and not (out / ".mavplan-batch" / f"{cells[0]}.json").exists()
    assert summary_rows(out)[0]["written"] == "no"


def test_a_route_that_errored_is_tried_again_on_the_next_run(dems, tmp_path, monkeypatch):
    import mavplan.batch.run as batch

    routes = write_routes(tmp_path, 2, seed=8)
    out = tmp_path / "out"
    real = batch.plan_route

    def flaky(job):  # as a /vsicurl/ read that timed out would leave it
        return batch.RouteResult(job.route.id, "error", job.key, reason="timed out") if job.route.id.endswith(
            "000") else real(job)  # fmt: skip

    monkeypatch.setattr(batch, "plan_route", flaky)
    assert run_batch(routes, [dems], out, workers=1).counts() == {"ok": 1, "error": 1}
    monkeypatch.setattr(batch, "plan_route", real)
    again = run_batch(routes, [dems], out, workers=1)
    assert again.planned == 1 and again.skipped == 1 and again.all_written


def _dies_on_route_002(job):
    """A job function whose worker process dies on one route (picklable: module level)."""
    if job.route.id.endswith("002"):
        os._exit(9)
    return plan_route(job)  # (the real one, imported before any test patched the module)


def test_a_pool_worker_that_dies_fails_its_routes_without_hanging_the_batch(dems, tmp_path, monkeypatch):
    """A route whose worker process dies (out of memory, a crash): the pool breaks, the routes
    still pending are recorded as errors, the summary is complete, and a rerun plans them."""
    import mavplan.batch.run as batch

    routes = write_routes(tmp_path, 6, seed=9)
    out = tmp_path / "out"
    real = batch.plan_route
    monkeypatch.setattr(batch, "plan_route", _dies_on_route_002)
    t0 = time.monotonic()
    report = run_batch(routes, [dems], out, workers=2)
    assert time.monotonic() - t0 < 60 and len(report.results) == 6
    counts = report.counts()
    assert counts.get("error", 0) >= 1 and counts.get("error", 0) + counts.get("ok", 0) == 6
    assert all("worker was lost" in r.reason for r in report.results if r.status == "error")
    monkeypatch.setattr(batch, "plan_route", real)
    again = run_batch(routes, [dems], out, workers=2)
    assert again.planned == counts["error"] and again.all_written
