"""Write ``src/wifislam/data/datasets.json``, the registry ``wifislam data fetch`` checks against.

The upstream repositories publish no checksums, so the registry's are computed from a reference
copy in the fetch layout (the project's ``../shared/data``): for each file its size and SHA-256,
of the bytes for files kept as they are upstream, of the kept lines (uncompressed) for the walk
files. The filters are :data:`wifislam.data.datasets.FILTERS`; this script checks that they
reproduce the reference copy where it also has complete upstream files (``ilc2_site2_F4/raw/``).

    python docs/make_dataset_registry.py              # rewrite the registry
    python docs/make_dataset_registry.py --check      # exit 1 if it is stale
    python docs/make_dataset_registry.py --data DIR   # another reference copy
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from wifislam.data.datasets import REGISTRY, content_sha256, filter_lines

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT / ".." / "shared" / "data"

ILC_HOME = "https://github.com/location-competition/indoor-location-competition-20"
ILC = {
    "homepage": ILC_HOME,
    "base_url": "https://raw.githubusercontent.com/location-competition/"
                "indoor-location-competition-20/master",
    "licence": "MIT licence for the repository (location-competition/"
               "indoor-location-competition-20); no separate data licence is stated",
    "citation": "Indoor Location Competition 2.0 sample data, Microsoft Research; GitHub "
                "location-competition/indoor-location-competition-20",
}
IPIN_COMMIT = "fc18f2b6c7845082903ccc37e125bcc837f6eb6a"
IPIN = {
    "homepage": "https://github.com/Kenny5269/2023_IPIN_Competition_Track03 (a re-upload of "
                "doi:10.5281/zenodo.8362205)",
    "base_url": "https://raw.githubusercontent.com/Kenny5269/2023_IPIN_Competition_Track03/"
                + IPIN_COMMIT,
    "licence": "no licence stated in the re-upload; the terms are the Zenodo record's "
               "(doi:10.5281/zenodo.8362205)",
    "citation": "J. Torres-Sospedra et al., Datasets and Supporting Materials for the IPIN 2023 "
                "Competition Track 3 (Smartphone-based, off-site), Zenodo 2023, "
                "doi:10.5281/zenodo.8362205",
}
IPIN_LOGS = "01 Logfiles/01 IPIN2023_T3_TrainingTrials (training)"

#: name -> (title, shared metadata, walk folder, upstream folder of the walks, filter, extra files)
SETS = {
    "ilc2_site2_F4": ("ILC 2.0, site 2 (a shopping mall), floor F4", ILC, "imu_wifi",
                      "data/site2/F4/path_data_files", "ilc2",
                      {"floor_info.json": "data/site2/F4/floor_info.json",
                       "geojson_map.json": "data/site2/F4/geojson_map.json"}),
    "ilc2_site2_F5": ("ILC 2.0, site 2, floor F5", ILC, "imu_wifi",
                      "data/site2/F5/path_data_files", "ilc2",
                      {"floor_info.json": "data/site2/F5/floor_info.json",
                       "geojson_map.json": "data/site2/F5/geojson_map.json"}),
    "ilc1_site1_F1": ("ILC 2.0, site 1 (a dense shopping mall), floor F1", ILC, "imu_wifi",
                      "data/site1/F1/path_data_files", "ilc2",
                      {"floor_info.json": "data/site1/F1/floor_info.json",
                       "geojson_map.json": "data/site1/F1/geojson_map.json"}),
    "ilc1_site1_F2": ("ILC 2.0, site 1, floor F2", ILC, "imu_wifi",
                      "data/site1/F2/path_data_files", "ilc2",
                      {"floor_info.json": "data/site1/F2/floor_info.json",
                       "geojson_map.json": "data/site1/F2/geojson_map.json"}),
    "ipin2023_track3": ("IPIN 2023 Track 3 (smartphone, off-site), Nuremberg: 7 routes x 4 walks",
                        IPIN, "logfiles", IPIN_LOGS, "ipin",
                        {"floormap_references.csv":
                         "02 Supplementary Materials/01 - Calibration Floormaps/references.csv"}),
}


def build(data: Path) -> dict:
    out = []
    for name, (title, meta, walks, upstream, kind, extra) in SETS.items():
        folder = data / name
        files = []
        for path in sorted((folder / walks).glob("*.txt.gz")):
            sha, size = content_sha256(path, compressed=True)
            stem = path.name[:-len(".gz")]
            files.append({"path": f"{walks}/{path.name}", "source": f"{upstream}/{stem}",
                          "sha256": sha, "size": size, "filter": kind})
        if not files:
            raise SystemExit(f"{folder / walks}: no walk files")
        for rel, src in extra.items():
            sha, size = content_sha256(folder / rel, compressed=False)
            files.append({"path": rel, "source": src, "sha256": sha, "size": size,
                          "filter": None})
        out.append({"name": name, "title": title, **meta, "files": files})
    return {"comment": "written by docs/make_dataset_registry.py; sha256 of the bytes (filter "
                       "null) or of the kept lines, uncompressed (filter ilc2/ipin)",
            "datasets": out}


def check_filters(data: Path) -> None:
    """The ILC filter reproduces the reference walks from the complete upstream files."""
    raw = sorted((data / "ilc2_site2_F4" / "raw").glob("*.txt"))
    for path in raw:
        with open(path, "rb") as fh:
            kept = b"".join(filter_lines(fh, "ilc2"))
        ref = content_sha256(data / "ilc2_site2_F4" / "imu_wifi" / (path.name + ".gz"), True)[0]
        if hashlib.sha256(kept).hexdigest() != ref:
            raise SystemExit(f"the ilc2 filter does not reproduce imu_wifi/{path.name}.gz")
    print(f"the ilc2 filter reproduces {len(raw)} reference walks from their upstream files",
          file=sys.stderr)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    check_filters(args.data)
    text = json.dumps(build(args.data), indent=1) + "\n"
    if args.check:
        stale = REGISTRY.read_text(encoding="utf-8") != text
        print(f"{REGISTRY}: {'stale' if stale else 'up to date'}")
        return int(stale)
    REGISTRY.write_text(text, encoding="utf-8")
    print(f"wrote {REGISTRY}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
