"""Writing a plan's files (SPEC section 4) into a directory, and replacing a directory
atomically (:func:`atomic_dir`)."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .pipeline import PlanResult


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sweep_stale(parent: Path, name: str) -> None:
    """Remove the temporary directories (new output being written, old output being
    replaced) that a killed run (SIGKILL, power loss) left beside ``name``; their names carry
    the writer's pid, so a live concurrent run's are kept."""
    for kind in ("tmp", "old"):
        for d in parent.glob(f".{name}.{kind}-*-*"):
            pid_text = d.name[len(f".{name}.{kind}-"):].split("-", 1)[0]
            if d.is_dir() and pid_text.isdigit() and not _pid_alive(int(pid_text)):
                shutil.rmtree(d, ignore_errors=True)


@contextlib.contextmanager
def atomic_dir(out: Path, *,
               on_commit: Callable[[Path], None] | None = None) -> Iterator[Path]:
    """Yield a temporary directory beside ``out``; on success it replaces ``out``, otherwise
    (an error or Ctrl-C) it is removed and ``out`` is left exactly as it was.

    ``on_commit(out)`` is called once the new directory is in place, also when an exception
    (a Ctrl-C) lands between the rename and the return, so it must be idempotent: whether the
    rename happened is read from the file system (the temporary directory is gone), not from
    a flag that the exception could skip.
    """
    out = out.absolute()
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        _sweep_stale(parent, out.name)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-{os.getpid()}-", dir=parent))
    except OSError as exc:
        raise InputError(f"cannot create the output directory: {exc.strerror}",
                         file=str(out)) from None
    backup: Path | None = None
    try:
        yield tmp
        if out.exists() and not out.is_dir():
            raise InputError("exists and is not a directory", file=str(out))
        if out.exists():
            backup = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-",
                                           dir=parent))
            backup.rmdir()
            os.replace(out, backup)
        os.replace(tmp, out)
        if on_commit is not None:
            on_commit(out)
    except BaseException:
        if tmp.exists():  # not renamed: the old directory goes back where it was
            shutil.rmtree(tmp, ignore_errors=True)
            if backup is not None and backup.exists() and not out.exists():
                os.replace(backup, out)
        elif on_commit is not None:  # renamed already: the new output is complete
            on_commit(out)
        raise
    finally:
        if backup is not None and out.exists():
            shutil.rmtree(backup, ignore_errors=True)


def fields_arrays(result: PlanResult) -> dict[str, Any]:
    """The arrays of fields.npz, named as SPEC section 4 names them; ``transform`` in the
    coordinates of ``crs_wkt``."""
    w = result.world
    n = len(w.risk.radars)
    rows, cols = w.terrain.shape
    visible = np.zeros((n, rows, cols), dtype=bool)
    for i in range(n):
        visible[i] = w.risk.visible(i)
    return {
        "elevation_m": w.terrain.elevation_m,
        "flyable": w.flyable,
        "rho": w.risk.rho,
        "visible": visible,
        "transform": np.array(w.terrain.crs_transform, dtype=np.float64),
        "crs_wkt": np.array(w.terrain.frame.crs_wkt),
    }


def fields_bands(result: PlanResult) -> list[tuple[str, str, np.ndarray]]:
    """The layers of fields.tif: (description, unit, rows x cols array), in band order."""
    f = fields_arrays(result)
    bands = [("elevation_m", "m", f["elevation_m"]), ("flyable", "", f["flyable"]),
             ("rho", "", f["rho"])]
    for i, radar in enumerate(result.world.risk.radars):
        bands.append((f"visible {i}: {radar.name}", "", f["visible"][i]))
    return bands


def write_fields_geotiff(path: Path, result: PlanResult) -> None:
    """fields.tif: the fields.npz layers as one float32 GeoTIFF in the planning grid's CRS
    (elevation_m, flyable 0/1, rho, then each radar's visibility 0/1), with band
    descriptions and units; NaN is nodata (elevation where the DEM has none)."""
    import rasterio
    from rasterio.crs import CRS
    from rasterio.transform import Affine

    terrain = result.world.terrain
    rows, cols = terrain.shape
    bands = fields_bands(result)
    tiled = rows >= 256 and cols >= 256
    with rasterio.open(
        path, "w", driver="GTiff", width=cols, height=rows, count=len(bands),
        dtype="float32", crs=CRS.from_wkt(terrain.frame.crs_wkt),
        transform=Affine.from_gdal(*terrain.crs_transform), nodata=float("nan"),
        compress="deflate", predictor=3, tiled=tiled, BIGTIFF="IF_SAFER",
        **({"blockxsize": 256, "blockysize": 256} if tiled else {}),
    ) as ds:
        for k, (name, unit, arr) in enumerate(bands, start=1):
            ds.write(np.asarray(arr, dtype=np.float32), k)
            ds.set_band_description(k, name)
            if unit:
                ds.set_band_unit(k, unit)


def write_plan_outputs(result: PlanResult, out: Path, *, save_fields: bool = False,
                       plot: bool = True, kml: bool = False,
                       on_file: Callable[[Path], None] | None = None,
                       on_note: Callable[[str], None] | None = None) -> list[Path]:
    """Write mission.waypoints, mission.plan, path.geojson, report.json, plot.png (and
    fields.npz with fields.tif, the fence file, mission.kml when asked) into ``out``; returns
    the paths. ``on_file(path)`` is called after each file is written, ``on_note(line)``
    with what the user should know of one (a mosaic's fields: which cells are at full
    resolution)."""
    from .formats import geojson, plan, waypoints

    w = result.world
    written: list[Path] = []

    def done(p: Path) -> None:
        written.append(p)
        if on_file is not None:
            on_file(p)

    p = out / "mission.waypoints"
    waypoints.write(p, result.mission)
    done(p)
    if result.mission.fence:
        p = out / "mission.fence.waypoints"
        waypoints.write_fence(p, result.mission)
        done(p)
    p = out / "mission.plan"
    plan.write(p, result.mission)
    done(p)

    spline_xy = result.trajectory.sample(max(w.terrain.cell_size_m / 4.0, 1.0))
    p = out / "path.geojson"
    geojson.write(p, path_layers(result, spline_xy))
    done(p)

    p = out / "report.json"
    p.write_text(result.report.to_json())
    done(p)
    if plot:
        from .plot import plot_plan

        p = out / "plot.png"
        share = None
        if result.ensemble is not None and result.nominal_world is not None:
            share = result.ensemble.seen_share(result.nominal_world.risk)
        plot_plan(p, world=w, grid_xy_m=result.grid_path.xy_m, spline_xy_m=spline_xy,
                  waypoints_xy_m=result.waypoints_xy_m[1:], detection=result.detection,
                  seen_share=share)
        done(p)
    if save_fields:
        from .formats.fields_cog import levelled, write_levelled_fields

        lv = levelled(result)
        if lv is not None:  # a mosaic: the corridor at full resolution, elsewhere its blocks
            tif, npz, says = write_levelled_fields(out, result, *lv)
            if on_note is not None:
                on_note(f"fields.tif, fields.npz: {says}")
            done(npz)
            done(tif)
        else:
            p = out / "fields.npz"
            np.savez_compressed(p, **fields_arrays(result))
            done(p)
            p = out / "fields.tif"
            write_fields_geotiff(p, result)
            done(p)
    if layers_gpkg_available():
        from .formats import gpkg

        p = out / "layers.gpkg"
        gpkg.write(p, path_layers(result, spline_xy),
                   holds=gpkg.holds_of(result.mission.items))
        done(p)
    if kml:
        from .formats import kml as kml_format

        p = out / "mission.kml"
        kml_format.write(p, path_layers(result, spline_xy))
        done(p)
    return written


def layers_gpkg_available() -> bool:
    """Whether DIR/layers.gpkg can be written (pyogrio, with GDAL's GPKG driver)."""
    try:
        import pyogrio
    except ImportError:
        return False
    return "GPKG" in pyogrio.list_drivers(write=True)


def _latlon(frame: Any, xy: np.ndarray) -> np.ndarray:
    lat, lon = frame.to_wgs84(xy[:, 0], xy[:, 1])
    return np.column_stack([lat, lon])


def path_layers(result: PlanResult, spline_xy_m: np.ndarray) -> Any:
    """What path.geojson (and mission.kml) show, in WGS84."""
    from .formats.geojson import PathLayers, RadarMark
    w = result.world
    frame = w.terrain.frame
    nav = result.mission.nav_waypoints
    return PathLayers(
        name=w.scenario.name,
        grid_path_latlon=_latlon(frame, result.grid_path.xy_m),
        spline_latlon=_latlon(frame, spline_xy_m),
        waypoints_latlon=np.array([[it.lat_deg, it.lon_deg] for it in nav]).reshape(-1, 2),
        waypoint_seq=tuple(it.seq for it in nav),
        waypoint_alt_m=tuple(it.alt_m for it in nav),
        waypoint_frame=nav[0].frame if nav else 0,
        start_latlon=frame.point_to_wgs84(*w.start_xy_m),
        goal_latlon=frame.point_to_wgs84(*w.goal_xy_m),
        radars=tuple(RadarMark(*frame.point_to_wgs84(r.x_m, r.y_m), range_m=r.range_m,
                               name=r.name) for r in w.risk.radars),
        high_risk_polygons_latlon=tuple(_latlon(frame, q) for q in result.fence_polygons_xy_m),
        zones=zone_marks(result),
    )


def zone_marks(result: PlanResult) -> tuple[Any, ...]:
    """The plan's no-fly zones as map marks (WGS84; a circle as a 72-gon on it)."""
    from .formats.geojson import ZoneMark

    frame = result.world.terrain.frame
    out = []
    for z in result.world.zones:
        if z.ring_xy_m is not None:
            ring = z.ring_xy_m
        else:
            assert z.centre_xy_m is not None
            a = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
            ring = np.column_stack([z.centre_xy_m[0] + z.radius_m * np.cos(a),
                                    z.centre_xy_m[1] + z.radius_m * np.sin(a)])
        out.append(ZoneMark(z.name, _latlon(frame, ring), z.spec.floor_m, z.spec.ceiling_m,
                            z.spec.source))
    return tuple(out)
