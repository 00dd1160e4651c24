"""A field flight's record, georeferenced: the flown track as GeoJSON and KML, the
as-applied map (GeoJSON cells in L/ha, and a PNG over the field) and its figures
(covered against planned area, gaps, overlaps, uniformity CV) for the summary.

Read from what the record holds (``summary["field"]``: the field's rings and the
local frame's geodetic origin, the planned lines; ``flight.csv``: the track, the
pump and the estimated flow), so ``offboard report`` draws the same again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
import shapely
from shapely.geometry import LineString, mapping

from offboard.missions.fields import Field, LocalField
from offboard.missions.fields.as_applied import AsApplied, as_applied, target_rate_l_per_ha
from offboard.missions.fields.coverage import FieldMission

FILES = ("track.geojson", "track.kml", "as_applied.geojson", "as_applied.png")
# the GeoJSON map's cells: the computation's merged to about this size (fewer features)
GEOJSON_CELL_M = 1.0


def _field(summary: dict[str, Any]) -> tuple[LocalField, FieldMission, dict[str, Any]] | None:
    info = summary.get("field")
    values = (summary.get("profile_values") or {}).get("mission", {}).get("field")
    if not info or not values:
        return None
    field = Field(
        name=str(info["name"]),
        boundary=tuple(tuple(p) for p in info["boundary_lat_lon_deg"]),
        exclusions=tuple(tuple(tuple(p) for p in zone) for zone in info["exclusions_lat_lon_deg"]),
        source=str(info.get("file", "<record>")),
    )
    origin = info["origin_lat_lon_deg"]
    offset = info["origin_enu_m"]
    local = field.local(origin=(origin[0], origin[1]), offset_en_m=(offset[0], offset[1]))
    return local, FieldMission.model_validate(values), info


def _columns(
    rows: list[tuple[Any, ...]], columns: tuple[str, ...], *names: str
) -> list[np.ndarray]:
    index = [columns.index(n) for n in names]
    return [np.array([float(r[i]) for r in rows], dtype=float) for i in index]


# a chain of refill stops followed back at most this far
MAX_RESUMED = 20


def _track(
    summary: dict[str, Any], rows: list[tuple[Any, ...]], columns: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(track xy (N, 2), volume per step (N - 1), pump on (N,)) in the record's frame."""
    t, x, y, pump, rate = _columns(
        rows, columns, "t_s", "x_m", "y_m", "pump_cmd", "liquid_mass_rate_est_kgps"
    )
    keep = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    t, x, y, pump, rate = t[keep], x[keep], y[keep], pump[keep], rate[keep]
    if len(t) < 2:
        return None
    tank = (summary.get("profile_values") or {}).get("tank", {})
    density = float(tank.get("density_kg_per_l", 1.0))
    flow_lpm = float(tank.get("pump_flow_lpm", 0.0))
    # the flow the estimator carried (the stack's pump model), else the profile's
    flow_lps = np.where(np.isfinite(rate), np.clip(-rate, 0.0, None) / density, flow_lpm / 60.0)
    on = np.nan_to_num(pump) > 0.5
    volume = np.where(on[:-1], flow_lps[:-1] * np.clip(np.diff(t), 0.0, None), 0.0)
    return np.column_stack([x, y]), volume, on


def _earlier_loads(
    summary: dict[str, Any], columns: tuple[str, ...], local: LocalField
) -> tuple[np.ndarray, np.ndarray, list[list[float]]] | None:
    """A resumed flight: the earlier tank loads' tracks (in this flight's frame, joined
    pump off) and the first load's planned lines, from the records it resumed."""
    from offboard.app.record import FlightRecorder

    xy_parts: list[np.ndarray] = []
    volume_parts: list[np.ndarray] = []
    lines: list[list[float]] = []
    previous = summary.get("resumed_from")
    for _ in range(MAX_RESUMED):
        if not previous:
            break
        try:
            earlier = FlightRecorder.load(Path(previous))
        except (OSError, ValueError):
            break
        found = _field(earlier.summary)
        track = _track(earlier.summary, earlier.rows, columns)
        if found is None or track is None:
            break
        their_local, _config, info = found
        xy, volume, _on = track
        lat, lon = their_local.to_geodetic(xy[:, 0], xy[:, 1])
        east, north = local.projection.to_local(lat, lon)
        dx, dy = local.offset_en_m
        xy_parts.insert(0, np.column_stack([east + dx, north + dy]))
        volume_parts.insert(0, np.append(volume, 0.0))  # to the next load: pump off
        lines = _lines_into(info.get("lines", []), their_local, local)
        previous = earlier.summary.get("resumed_from")
    if not xy_parts:
        return None
    return np.concatenate(xy_parts), np.concatenate(volume_parts), lines


def _lines_into(
    lines: list[list[float]], source: LocalField, target: LocalField
) -> list[list[float]]:
    moved = []
    dx, dy = target.offset_en_m
    for line in lines:
        lat, lon = source.to_geodetic([line[0], line[2]], [line[1], line[3]])
        east, north = target.projection.to_local(lat, lon)
        moved.append([east[0] + dx, north[0] + dy, east[1] + dx, north[1] + dy])
    return moved


def compute(
    summary: dict[str, Any], rows: list[tuple[Any, ...]], columns: tuple[str, ...]
) -> tuple[AsApplied, LocalField, FieldMission, np.ndarray, np.ndarray] | None:
    """(map, field, config, track xy (N, 2), pump on (N,)) from a record, or None. A
    resumed flight's map holds every tank load so far, against the whole plan."""
    found = _field(summary)
    if found is None or not rows:
        return None
    local, config, info = found
    track = _track(summary, rows, columns)
    if track is None:
        return None
    xy, volume, on = track
    planned_lines = info.get("lines", [])
    earlier = _earlier_loads(summary, columns, local)
    if earlier is not None:
        earlier_xy, earlier_volume, planned_lines = earlier
        xy = np.concatenate([earlier_xy, xy])
        volume = np.concatenate([earlier_volume, volume])
        on = np.concatenate([np.zeros(len(earlier_xy), dtype=bool), on])
    tank = (summary.get("profile_values") or {}).get("tank", {})
    flow_lpm = float(tank.get("pump_flow_lpm", 0.0))
    half = config.swath_m / 2
    strips = [
        LineString([line[0:2], line[2:4]]).buffer(half, cap_style="flat") for line in planned_lines
    ]
    planned = shapely.union_all(strips) if strips else shapely.Polygon()
    result = as_applied(
        local.boundary,
        local.sprayable(config.headland_m, config.exclusion_buffer_m),
        planned,
        local.keep_out(0.0),
        xy,
        volume,
        swath_m=config.swath_m,
        pattern=config.nozzle_pattern,
        target_l_per_ha=target_rate_l_per_ha(flow_lpm, config.speed_mps, config.swath_m),
        cell_m=config.as_applied_cell_m,
    )
    return result, local, config, xy, on


def _lon_lat(local: LocalField, xy: np.ndarray) -> list[list[float]]:
    lat, lon = local.to_geodetic(xy[:, 0], xy[:, 1])
    return [[round(float(o), 8), round(float(a), 8)] for a, o in zip(lat, lon, strict=True)]


def _geo(local: LocalField, geometry: Any) -> dict[str, Any]:
    """A local shapely geometry as GeoJSON in longitude / latitude."""
    transformed = shapely.transform(
        geometry,
        lambda xy: np.array(
            [[p[1], p[0]] for p in zip(*local.to_geodetic(xy[:, 0], xy[:, 1]), strict=True)]
        ),
    )
    return dict(mapping(transformed))


def write_outputs(
    folder: Path,
    summary: dict[str, Any],
    rows: list[tuple[Any, ...]],
    columns: tuple[str, ...],
    png: bool = True,
) -> dict[str, Any] | None:
    """Write the georeferenced files into ``folder``; the figures for the summary."""
    computed = compute(summary, rows, columns)
    if computed is None:
        return None
    result, local, _config, xy, on = computed
    track = _lon_lat(local, xy[:: max(1, len(xy) // 5000)])
    sprayed = []
    start = None
    for k, flag in enumerate([*on, False]):
        if flag and start is None:
            start = k
        elif not flag and start is not None:
            if k - start >= 2:
                sprayed.append(_lon_lat(local, xy[start:k:5] if k - start > 10 else xy[start:k]))
            start = None
    features = [
        {"type": "Feature", "properties": {"role": "track", "name": "flown"},
         "geometry": {"type": "LineString", "coordinates": track}},
        {"type": "Feature", "properties": {"role": "sprayed", "name": "pump on"},
         "geometry": {"type": "MultiLineString", "coordinates": sprayed}},
        {"type": "Feature", "properties": {"role": "boundary", "name": local.name},
         "geometry": _geo(local, local.boundary)},
    ]  # fmt: skip
    for k, zone in enumerate(local.exclusions):
        features.append(
            {
                "type": "Feature",
                "properties": {"role": "exclusion", "name": f"exclusion zone {k + 1}"},
                "geometry": _geo(local, zone),
            }
        )
    (folder / "track.geojson").write_text(
        json.dumps({"type": "FeatureCollection", "features": features})
    )
    (folder / "track.kml").write_text(_kml(local.name, track))
    (folder / "as_applied.geojson").write_text(json.dumps(_map_geojson(result, local)))
    figures: dict[str, Any] = dict(result.summary())
    figures["files"] = [f for f in FILES if f != "as_applied.png" or png]
    if png:
        draw_map(folder / "as_applied.png", result, local, xy, on, summary)
    return figures


def _kml(name: str, track: list[list[float]]) -> str:
    coordinates = " ".join(f"{lon:.8f},{lat:.8f},0" for lon, lat in track)
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        f"<name>{escape(name)} flown</name><Placemark><name>track</name>"
        f"<LineString><tessellate>1</tessellate><coordinates>{coordinates}</coordinates>"
        "</LineString></Placemark></Document></kml>\n"
    )


def _map_geojson(result: AsApplied, local: LocalField) -> dict[str, Any]:
    grid = result.grid
    merge = max(1, round(GEOJSON_CELL_M / grid.cell_m))
    dose = result.dose_l_per_ha
    # every cell corner projected once
    rows = range(0, grid.ny + merge, merge)
    cols = range(0, grid.nx + merge, merge)
    xs = np.array([grid.x0 + j * grid.cell_m for j in cols])
    ys = np.array([grid.y0 + i * grid.cell_m for i in rows])
    gx, gy = np.meshgrid(xs, ys)
    lat, lon = local.to_geodetic(gx.ravel(), gy.ravel())
    lat, lon = lat.reshape(gx.shape), lon.reshape(gx.shape)

    def corner(r: int, c: int) -> list[float]:
        return [round(float(lon[r, c]), 8), round(float(lat[r, c]), 8)]

    features = []
    for r, i in enumerate(range(0, grid.ny, merge)):
        for c, j in enumerate(range(0, grid.nx, merge)):
            block = dose[i : i + merge, j : j + merge]
            if not np.any(np.isfinite(block)):
                continue
            ring = [corner(r, c), corner(r, c + 1), corner(r + 1, c + 1), corner(r + 1, c)]
            features.append(
                {
                    "type": "Feature",
                    "properties": {"l_per_ha": round(float(np.nanmean(block)), 2)},
                    "geometry": {"type": "Polygon", "coordinates": [[*ring, ring[0]]]},
                }
            )
    return {
        "type": "FeatureCollection",
        "properties": {**result.summary(), "cell_m": grid.cell_m * merge},
        "features": features,
    }


def draw_map(
    path: Path,
    result: AsApplied,
    local: LocalField,
    xy: np.ndarray,
    on: np.ndarray,
    summary: dict[str, Any],
) -> Path:
    """The as-applied map over the field: dose per cell, boundary, exclusion zones,
    fence, the flown track."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = result.grid
    fig, ax = plt.subplots(figsize=(10, 8))
    xs = grid.x0 + np.arange(grid.nx + 1) * grid.cell_m
    ys = grid.y0 + np.arange(grid.ny + 1) * grid.cell_m
    target = result.target_l_per_ha
    mesh = ax.pcolormesh(
        xs, ys, result.dose_l_per_ha, cmap="viridis", vmin=0.0, vmax=2.0 * target, shading="flat"
    )
    fig.colorbar(mesh, ax=ax, label="applied [L/ha]")
    ax.plot(*local.boundary.exterior.xy, "k", lw=1.5, label="boundary")
    for k, zone in enumerate(local.exclusions):
        ax.plot(*zone.exterior.xy, "r", lw=1.5, label="exclusion zone" if k == 0 else None)
    ax.plot(xy[:, 0], xy[:, 1], "w", lw=0.4, alpha=0.7, label="flown")
    margin = (summary.get("field") or {}).get("fence_margin_m")
    if margin is not None:
        fence = local.boundary.buffer(float(margin), join_style="mitre")
        ax.plot(*fence.exterior.xy, "k--", lw=0.8, label="fence")
    ax.set_aspect("equal")
    ax.set_xlabel("east x [m]")
    ax.set_ylabel("north y [m]")
    figures = result.summary()
    ax.set_title(
        f"{local.name}: target {target:.0f} L/ha, mean {figures['mean_l_per_ha']:.0f} L/ha, "
        f"CV {100 * figures['cv']:.1f} %\n"
        f"covered {figures['covered_m2']:.0f} m^2 of {figures['planned_m2']:.0f} planned "
        f"({100 * figures['covered_vs_planned']:.1f} %), gaps {figures['gap_m2']:.0f} m^2, "
        f"overlaps {figures['overlap_m2']:.0f} m^2"
    )
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
