"""The hostile-input suite behind ``scripts/hostile.py`` (issue 20's acceptance run).

* :mod:`.core`: cases, the ``mavplan`` process runner (own process group, hard timeout,
  signals), snapshots of a case's folder, and the judgements;
* :mod:`.truth`: the independent reference: DEM pixels read with rasterio/numpy as the file
  means them, mission files parsed here, legs sampled with pyproj's geodesics;
* :mod:`.rasters`: synthetic and cropped DEMs written at run time;
* :mod:`.servers`: sockets that accept and never answer, closed ports, UDP sinks;
* ``cases_*``: the cases, one module per class (dem, batch, check, link, signals).

Nothing here imports mavplan: the judge must not share the code it judges.
"""
