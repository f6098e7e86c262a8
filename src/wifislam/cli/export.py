"""``wifislam export``: a run's map as GeoJSON, signal-map grids and a floor-plan overlay."""

from __future__ import annotations

from pathlib import Path

from ..errors import WifiSlamError
from ._common import WarningsToStderr, int_at_least, say, writing_into_run

EXAMPLES_EXPORT = """
        examples:
          wifislam export runs/museum --geojson museum.geojson
          wifislam export runs/f4 --geojson f4.geojson --origin 30.7,104.1
          wifislam export runs/museum --geojson m.geojson --floor-plan plan.geojson
          wifislam export runs/f4 --geojson f4.geojson --floor-plan plan_m.geojson --plan-frame map
          wifislam export runs/uw --signal-maps runs/uw/grids --ap 00:0f:04:02:07:f0

        Frames. --geojson writes one LineString per walk and one Point per scan in the map's
        frame. RFC 7946 GeoJSON is WGS-84 longitude/latitude: that is written when the map
        (in metres) has a known geographic origin: --origin LAT,LON (the map's x east, y north
        metres from there; inverse of the IPIN loader's equirectangular projection), or, by
        default, for a run fitted on IPIN logfiles with --anchors at their landmarks (the
        loader's own origin). Otherwise the coordinates are the map's own x, y (metres, or
        latent units for a WiFi-only map) and the top-level "frame" member says so (crs
        "local" or "latent"): a GIS will not place them. --origin local never converts.

        Floor plan (--floor-plan, with --geojson): its polygons are drawn under the walks in
        OUT_plan.png. Supported frames only: WGS-84 lon/lat (--plan-frame wgs84; the map must be
        georeferenced as above), already in the map's metres (--plan-frame map), or the plan's
        own floor frame (--plan-frame floor, the default for a run fitted with 'fit
        --floor-plan', whose map is in that frame). No fitting of a plan onto a map here: a
        warning says when the two do not overlap.

        --signal-maps DIR (bgplvm, dglvm): per AP map_<AP>.csv (x,y,mean_dbm,sd_dbm per cell)
        and map_<AP>.png, and signal_maps.npz (x (gx,), y (gy,), mean, sd (n_aps, gy, gx),
        ap_ids) over the map plane, in the map's x, y. Existing files: --force replaces them."""


def cmd_export(args):
    from ..workflow.export import export_geojson, export_signal_maps, plan_path_for

    if not (args.geojson or args.signal_maps):
        raise WifiSlamError("nothing to export: give --geojson OUT.geojson and/or "
                            "--signal-maps DIR")
    if args.floor_plan and not args.geojson:
        raise WifiSlamError("--floor-plan draws under the exported trajectory: give --geojson "
                            "OUT.geojson too (the figure is OUT_plan.png)")
    if args.ap and not args.signal_maps:
        raise WifiSlamError("--ap picks the signal maps to export: give --signal-maps DIR")
    run = Path(args.run)
    if not (run / "latent.csv").is_file():
        raise WifiSlamError(f"{run} is not a run folder (no latent.csv; written by 'wifislam "
                            "fit')")
    done = []
    with WarningsToStderr():
        if args.geojson:
            out = Path(args.geojson)
            extra = [plan_path_for(out)] if args.floor_plan else []
            with writing_into_run(run, out, *extra):
                export_geojson(run, out, origin=args.origin, floor_plan=args.floor_plan,
                               plan_frame=args.plan_frame, force=args.force)
            done += [str(out)] + [str(p) for p in extra]
        if args.signal_maps:
            from ._common import jax_ready

            jax_ready()
            out_dir = Path(args.signal_maps)
            with writing_into_run(run, out_dir):
                paths = export_signal_maps(run, out_dir, aps=args.ap,
                                           resolution=args.resolution, force=args.force)
            done.append(f"{len(paths)} signal-map files into {out_dir}")
    say(args, "wrote " + ", ".join(done))
    return 0


def register(add) -> None:
    """Add this module's subcommand (``add(name, help, func, examples)`` makes one)."""
    p = add("export", "export a run's map: GeoJSON trajectory, signal-map grids, plan overlay",
            cmd_export, EXAMPLES_EXPORT)
    p.add_argument("run", metavar="RUN", help="run folder written by 'wifislam fit'")
    p.add_argument("--geojson", metavar="OUT.geojson",
                   help="write the walks (LineStrings) and scans (Points) as GeoJSON")
    p.add_argument("--origin", metavar="LAT,LON",
                   help="geographic origin of the map's x-east, y-north metre frame: write "
                        "WGS-84 lon/lat. Default auto (WGS-84 for IPIN logfiles anchored at "
                        "their landmarks, else the map's frame); 'ipin': the IPIN loader's "
                        "origin of the input logfiles; 'local': never convert. A southern or "
                        "western origin: --origin=-33.87,151.21")
    p.add_argument("--floor-plan", metavar="PLAN.geojson",
                   help="draw this plan's polygons under the trajectory in OUT_plan.png")
    p.add_argument("--plan-frame", choices=["wgs84", "map", "floor"], default=None,
                   help="the plan's coordinates: wgs84 lon/lat (needs a georeferenced map), map "
                        "(the map's metre frame) or floor (the plan's own floor frame, that of a "
                        "run fitted with --floor-plan); default floor for such a run, else wgs84")
    p.add_argument("--signal-maps", metavar="DIR",
                   help="write each AP's signal map as CSV + PNG, and all in one NPZ, into DIR")
    p.add_argument("--ap", nargs="+", action="extend", metavar="ID",
                   help="only these APs' signal maps (default every AP of the model)")
    p.add_argument("--resolution", type=int_at_least(2), default=60,
                   help="signal-map grid points per axis (default 60)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")
