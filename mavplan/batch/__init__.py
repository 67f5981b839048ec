"""Many routes over one DEM mosaic: ``mavplan batch``.

A routes file (:func:`read_routes`: CSV or GeoJSON) gives each route's id, start and goal,
and optionally its altitudes, zones and planner settings under their scenario-file names.
:func:`run_batch` plans each one with :func:`plan_route`, the one job function, wherever
:func:`~mavplan.executors.map_jobs` runs it (the process pool or a Dask cluster). A job
carries only paths and numbers: each worker reads the DEM window its route needs from the
paths (local files, or ``/vsicurl/`` and ``/vsis3/`` Cloud-Optimised GeoTIFFs all workers
can reach), so no terrain travels with a task. A job's result depends on the job alone,
so every scheduler writes the same missions.

Each route's outcome is kept in ``DIR/.mavplan-batch/<id>.json`` as it arrives, with the
content hash of its inputs (:func:`route_key`: the bytes of every file the DEM is made of,
:mod:`~mavplan.provenance`), its mission file's own SHA-256 and a seal over the whole record.
A rerun skips a route only when its key, its mission's bytes and the seal all match; a key
that cannot be verified (a remote DEM whose server gives no ETag) has the kept mission
re-checked against the DEM as it now reads before it is trusted. A killed batch resumes
where it stopped. Records are read only as regular files of that folder, never through a
link, and within a size bound.

The batch touches only what it wrote: ``.mavplan-batch/.manifest.json`` lists its files, and
a route whose mission file would replace one of the batch's inputs (the routes file, a zones
file, a file of the DEM) or a file the manifest does not list is that route's error, the
file left alone. Missions and records are written atomically and never through a link. A
route's bad input or failure, or a mission that cannot be written (a full disk), is recorded
and never stops the others. ``summary.csv`` and ``summary.geojson`` are written last, from
every route's result; a record, summary or manifest that cannot be written is in
:attr:`BatchReport.write_errors`.

The package, by job: :mod:`~mavplan.batch.routes` reads the routes file,
:mod:`~mavplan.batch.records` keys, seals and keeps each route's record in the out-dir,
:mod:`~mavplan.batch.run` holds the job (:func:`plan_route`) and the batch (:func:`run_batch`),
and :mod:`~mavplan.batch.summary` writes the summaries.
"""

from .records import (
    DIGESTS,
    MANIFEST,
    MAX_RECORD_BYTES,
    MAX_ZONES_BYTES,
    RECORDS,
    STATUSES,
    RouteResult,
    route_key,
)
from .routes import MAX_ROUTES, OPTIONAL, REQUIRED, RESERVED_IDS, SETTINGS, BadRoute, Route, read_routes
from .run import BATCH_MAX_RUNS, RECHECKABLE, BatchReport, RouteJob, plan_route, run_batch
from .summary import SUMMARIES, SUMMARY_FIELDS, summary_csv_text, summary_geojson_doc, write_summaries

__all__ = [
    "BATCH_MAX_RUNS",
    "DIGESTS",
    "MANIFEST",
    "MAX_RECORD_BYTES",
    "MAX_ROUTES",
    "MAX_ZONES_BYTES",
    "OPTIONAL",
    "RECHECKABLE",
    "RECORDS",
    "REQUIRED",
    "RESERVED_IDS",
    "SETTINGS",
    "STATUSES",
    "SUMMARIES",
    "SUMMARY_FIELDS",
    "BadRoute",
    "BatchReport",
    "Route",
    "RouteJob",
    "RouteResult",
    "plan_route",
    "read_routes",
    "route_key",
    "run_batch",
    "summary_csv_text",
    "summary_geojson_doc",
    "write_summaries",
]
