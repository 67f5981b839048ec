"""A flown track: the aircraft sampled over time, from the simulator or a vehicle's telemetry.

:class:`TrackRecorder` collects samples (:meth:`TrackRecorder.add`) and :meth:`TrackRecorder.track`
returns the columns as numpy arrays in a :class:`Track`. Times are seconds from the launch
(the simulator) or from the first sample (a vehicle); ``seq`` is the mission item active at
each sample (MISSION_CURRENT). ``gaps`` lists the stretches with no sample for longer than
:data:`GAP_S`, which a judge must report rather than pass over.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .state import AircraftState

#: the judge's sampling: at least this often (Hz), and a stretch longer than GAP_S with no sample is a gap
SAMPLE_HZ = 10.0
GAP_S = 1.0

#: the columns of a track, in order (every one is a float array, ``seq`` an int array)
COLUMNS = (
    "t_s", "lat_deg", "lon_deg", "alt_m", "roll_rad", "pitch_rad", "heading_rad",
    "eas_mps", "tas_mps", "ground_speed_mps", "climb_mps", "throttle", "seq",
)  # fmt: skip


@dataclass
class Track:
    """The samples of one flight, as columns (see :data:`COLUMNS`), and what happened on the way."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    heading_rad: np.ndarray
    eas_mps: np.ndarray
    tas_mps: np.ndarray
    ground_speed_mps: np.ndarray
    climb_mps: np.ndarray
    throttle: np.ndarray
    seq: np.ndarray
    #: (t_s, text): items reached, jumps, RTL, flare, touchdown, link events
    events: list[tuple[float, str]] = field(default_factory=list)
    #: (t0_s, t1_s): no sample between them for longer than GAP_S
    gaps: list[tuple[float, float]] = field(default_factory=list)
    #: how the flight ended: 'end of mission', 'landed', 'crashed', 'timeout', 'interrupted', 'link lost'
    ending: str = ""

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0


class TrackRecorder:
    """Collects samples one at a time; :meth:`track` returns them as a :class:`Track`."""

    def __init__(self) -> None:
        self._rows: list[tuple] = []
        self.events: list[tuple[float, str]] = []

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, t_s: float, s: AircraftState, seq: int) -> None:
        """One sample: the state at ``t_s`` with item ``seq`` active."""
        self._rows.append(
            (t_s, s.lat_deg, s.lon_deg, s.alt_m, s.roll_rad, s.pitch_rad, s.heading_rad, s.eas_mps, s.tas_mps,
             s.ground_speed_mps, s.climb_mps, s.throttle, seq)
        )  # fmt: skip

    def event(self, t_s: float, text: str) -> None:
        self.events.append((t_s, text))

    def track(self, ending: str = "") -> Track:
        """The samples so far (a copy: recording may go on)."""
        cols = list(zip(*self._rows)) if self._rows else [()] * len(COLUMNS)
        arrays = {name: np.asarray(c, dtype=np.int64 if name == "seq" else float) for name, c in zip(COLUMNS, cols)}
        t = arrays["t_s"]
        gaps = [(float(a), float(b)) for a, b in zip(t[:-1], t[1:]) if b - a > GAP_S]
        return Track(**arrays, events=list(self.events), gaps=gaps, ending=ending)


#: track formats by extension
TRACK_FORMATS = {".csv": "csv", ".geojson": "geojson", ".json": "geojson", ".kml": "kml"}


def track_format(path) -> str:
    """The format of a track file from its extension (``.csv``, ``.geojson``, ``.kml``).

    Raises:
        InputError: any other extension.
    """
    from pathlib import Path

    from ..errors import InputError

    ext = Path(path).suffix.lower()
    if ext not in TRACK_FORMATS:
        raise InputError(f"--out {path}: a track is written as .csv, .geojson or .kml, not {ext or 'no extension'!r}")
    return TRACK_FORMATS[ext]


def track_text(track: Track, fmt: str, name: str = "track") -> str:
    """A track as CSV (one row per sample, every column), GeoJSON (a 3D LineString, AMSL, and its events as
    Points) or KML (an absolute-altitude LineString and the events as placemarks)."""
    import json
    from xml.sax.saxutils import escape

    if fmt == "csv":
        head = ",".join(COLUMNS)
        rows = []
        for k in range(len(track)):
            vals = [getattr(track, c)[k] for c in COLUMNS]
            rows.append(",".join(str(int(v)) if c == "seq" else f"{v:.7f}" if c in ("lat_deg", "lon_deg")
                                 else f"{v:.3f}" for c, v in zip(COLUMNS, vals)))  # fmt: skip
        return "\n".join([head, *rows]) + "\n"
    coords = [[round(float(lo), 7), round(float(la), 7), round(float(a), 2)]
              for la, lo, a in zip(track.lat_deg, track.lon_deg, track.alt_m)]  # fmt: skip

    def where(t_s: float) -> list[float]:
        k = min(int(np.searchsorted(track.t_s, t_s)), len(track) - 1)
        return coords[k]

    if fmt == "geojson":
        features = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                     "properties": {"name": name, "altitude": "AMSL (m)", "samples": len(track),
                                    "duration_s": round(track.duration_s, 2), "ending": track.ending}}]  # fmt: skip
        features += [{"type": "Feature", "geometry": {"type": "Point", "coordinates": where(t)},
                      "properties": {"t_s": round(t, 2), "event": text}} for t, text in track.events]  # fmt: skip
        return json.dumps({"type": "FeatureCollection", "features": features}, indent=1) + "\n"
    if fmt == "kml":
        line = " ".join(f"{lo},{la},{a}" for lo, la, a in coords)
        marks = "".join(
            f"<Placemark><name>{escape(text)}</name><description>t {t:.1f} s</description><Point>"
            f"<altitudeMode>absolute</altitudeMode><coordinates>{','.join(map(str, where(t)))}</coordinates>"
            "</Point></Placemark>"
            for t, text in track.events
        )
        return (
            '<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{escape(name)}</name><Placemark><name>{escape(name)}</name><LineString>"
            f"<altitudeMode>absolute</altitudeMode><coordinates>{line}</coordinates></LineString></Placemark>"
            f"{marks}</Document></kml>\n"
        )
    raise ValueError(fmt)


def write_track(track: Track, path, outputs=None, name: str = "track") -> None:
    """Write a track in the format of its extension, atomically (staged in ``outputs`` if given)."""
    from ..fileio import OutputSet

    text = track_text(track, track_format(path), name)
    if outputs is not None:
        outputs.add_text(path, text)
        return
    with OutputSet() as out:
        out.add_text(path, text)
        out.commit()
