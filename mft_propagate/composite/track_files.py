"""Point tracks written for compositors: CSV (any tool), a Nuke script (Tracker4, and a
CornerPin2D when there are four points) and JSON (Fusion / Resolve, scripts).

Coordinates: the CSV and JSON `x`, `y` are in this package's convention (pixels, x right, y
down, pixel centres at integers). Nuke's are pixels from the bottom-left corner, y up, pixel
centres at .5: (x + 0.5, H - y - 0.5). The JSON's `fusion` pair is Fusion's normalised
coordinates, (0, 0) the bottom-left corner and (1, 1) the top-right: ((x + 0.5) / W, 1 - (y + 0.5) / H).
"""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from ..errors import UsageError
from ..output.atomic import atomic_write
from .points import PointTracks

FORMATS = (".csv", ".nk", ".json")


def nuke_xy(x: float, y: float, height: int) -> tuple[float, float]:
    """A point in this package's pixel convention -> Nuke's (origin bottom-left, y up, centres at .5)."""
    return x + 0.5, height - y - 0.5


def to_csv(tracks: PointTracks) -> str:
    """One row per point and frame: frame, point, x, y, visible (1/0), occlusion, sigma."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["frame", "point", "x", "y", "visible", "occlusion", "sigma"])
    for i, number in enumerate(tracks.frame_numbers):
        for track in tracks.tracks:
            writer.writerow([number, track.name, f"{track.x[i]:.4f}", f"{track.y[i]:.4f}", int(track.visible[i]), f"{track.occlusion[i]:.4f}", f"{track.sigma[i]:.4f}"])
    return out.getvalue()


def to_json(tracks: PointTracks) -> str:
    """The tracks with the shot's size, reference frame and threshold; per frame the position
    (pixels), Fusion's normalised position, visibility, occlusion and sigma (null when unknown)."""
    width, height = tracks.width, tracks.height
    document = {
        "width": width,
        "height": height,
        "reference_frame": tracks.reference_frame,
        "occlusion_threshold": tracks.occlusion_threshold,
        "convention": "x, y: pixels, x right, y down, pixel centres at integers; fusion: normalised, (0, 0) bottom-left",
        "points": [
            {
                "name": track.name,
                "reference": list(track.reference),
                "frames": [
                    {
                        "frame": number,
                        "x": round(float(track.x[i]), 4),
                        "y": round(float(track.y[i]), 4),
                        "fusion": [round((float(track.x[i]) + 0.5) / width, 6), round(1 - (float(track.y[i]) + 0.5) / height, 6)],
                        "visible": bool(track.visible[i]),
                        "occlusion": round(float(track.occlusion[i]), 4),
                        "sigma": round(float(track.sigma[i]), 4) if math.isfinite(track.sigma[i]) else None,
                    }
                    for i, number in enumerate(tracks.frame_numbers)
                ],
            }
            for track in tracks.tracks
        ],
    }
    return json.dumps(document, indent=1) + "\n"


def _curve(frames: list[int], values: list[float]) -> str:
    """A Nuke animation curve keyed at `frames` (ascending): `{curve x10 1.5 2 x14 3}`; a key
    that does not follow the previous frame starts with its frame number."""
    parts, previous = [], None
    for frame, value in zip(frames, values):
        if previous is None or frame != previous + 1:
            parts.append(f"x{frame}")
        parts.append(f"{value:.4f}")
        previous = frame
    return "{curve " + " ".join(parts) + "}" if parts else "{curve 0}"


# Tracker4's `tracks` table: one descriptor per column (kind, flags, width, name, label, 1),
# in the order each track's row gives its values.
_TRACKER_COLUMNS = [
    (5, 1, 20, "enable", "e"), (3, 1, 75, "name", "name"), (2, 1, 58, "track_x", "track_x"), (2, 1, 58, "track_y", "track_y"),
    (2, 1, 63, "offset_x", "offset_x"), (2, 1, 63, "offset_y", "offset_y"), (4, 1, 27, "T", "T"), (4, 1, 27, "R", "R"),
    (4, 1, 27, "S", "S"), (2, 0, 45, "error", "error"), (1, 1, 0, "error_min", "error_min"), (1, 1, 0, "error_max", "error_max"),
    (1, 1, 0, "pattern_x", "pattern_x"), (1, 1, 0, "pattern_y", "pattern_y"), (1, 1, 0, "pattern_r", "pattern_r"), (1, 1, 0, "pattern_t", "pattern_t"),
    (1, 1, 0, "search_x", "search_x"), (1, 1, 0, "search_y", "search_y"), (1, 1, 0, "search_r", "search_r"), (1, 1, 0, "search_t", "search_t"),
    (2, 1, 0, "key_track", "key_track"), (2, 1, 0, "key_search_x", "key_search_x"), (2, 1, 0, "key_search_y", "key_search_y"),
    (2, 1, 0, "key_search_r", "key_search_r"), (2, 1, 0, "key_search_t", "key_search_t"), (2, 1, 0, "key_track_x", "key_track_x"),
    (2, 1, 0, "key_track_y", "key_track_y"), (2, 1, 0, "key_track_r", "key_track_r"), (2, 1, 0, "key_track_t", "key_track_t"),
    (2, 1, 0, "key_centre_offset_x", "key_centre_offset_x"), (2, 1, 0, "key_centre_offset_y", "key_centre_offset_y"),
]


def to_nuke(tracks: PointTracks) -> str:
    """A Nuke script: a Tracker4 with one track per point, keyed on the frames where the point
    is visible (hidden frames have no key, as a tracker leaves them), and, for exactly four
    points, a CornerPin2D from their reference positions (from1..4) to their positions in every
    frame (to1..4, keyed on every frame: a pin needs its corners even where one is hidden)."""
    height, frames = tracks.height, tracks.frame_numbers
    lines = [
        "#! nuke",
        f"# mft-propagate point tracks: frames {frames[0]}-{frames[-1]} numbered as the flows' files, reference frame {tracks.reference_frame};",
        "# positions in Nuke's pixels (origin bottom-left, y up); hidden frames (occlusion above",
        f"# {tracks.occlusion_threshold:g}) carry no tracker key.",
        "version 13.0 v1",
        "Root {",
        " inputs 0",
        f" first_frame {frames[0]}",
        f" last_frame {frames[-1]}",
        f' format "{tracks.width} {height} 0 0 {tracks.width} {height} 1 mft_propagate"',
        "}",
        "Tracker4 {",
        " inputs 0",
        " tracks { { 1 31 " + str(len(tracks.tracks)) + " }",
        " { " + " ".join("{ " + " ".join(str(v) for v in column) + " 1 }" for column in _TRACKER_COLUMNS) + " }",
        " {",
    ]
    for track in tracks.tracks:
        keyed = [i for i in range(len(frames)) if track.visible[i]]
        at = [frames[i] for i in keyed]
        xs, ys = zip(*(nuke_xy(track.x[i], track.y[i], height) for i in keyed)) if keyed else ((), ())
        row = ["{curve K 1}", json.dumps(track.name), _curve(at, list(xs)), _curve(at, list(ys)), "{curve K 0}", "{curve K 0}", "1 0 0", "{curve 0}", "1 0"]
        row += ["-16 -16 16 16", "-32 -32 32 32"] + ["{}"] * 11
        lines.append("  { " + " ".join(row) + " }")
    lines += [" }", " }", f" reference_frame {tracks.reference_frame}", " name MFTPointTracks", "}"]
    if len(tracks.tracks) == 4:
        lines += ["CornerPin2D {", " inputs 0"]
        for k, track in enumerate(tracks.tracks, start=1):
            xs, ys = zip(*(nuke_xy(track.x[i], track.y[i], height) for i in range(len(frames))))
            lines.append(f" to{k} {{{_curve(frames, list(xs))} {_curve(frames, list(ys))}}}")
        for k, track in enumerate(tracks.tracks, start=1):
            fx, fy = nuke_xy(*track.reference, height)
            lines.append(f" from{k} {{{fx:.4f} {fy:.4f}}}")
        lines += [" name MFTCornerPin", "}"]
    return "\n".join(lines) + "\n"


def write_tracks(path: Path, tracks: PointTracks) -> Path:
    """Write the tracks in the format the extension names (.csv, .nk, .json), atomically."""
    path = Path(path)
    writers = {".csv": to_csv, ".nk": to_nuke, ".json": to_json}
    if path.suffix.lower() not in writers:
        raise UsageError(f"--out {path} has no known extension; name a .csv, .nk (Nuke) or .json (Fusion / Resolve) file.")
    data = writers[path.suffix.lower()](tracks).encode()
    return atomic_write(path, lambda temporary: temporary.write_bytes(data))
