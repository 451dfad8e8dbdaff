"""A reduction's products read back by the tools astronomers use: the registered co-add by
astropy (its header, units and WCS), the tables' units by pyarrow, the processing log."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq  # type: ignore[import-untyped]
from astropy.io import fits  # type: ignore[import-untyped]
from astropy.wcs import WCS  # type: ignore[import-untyped]


def test_the_coadd_reads_in_astropy_with_units_and_a_wcs_about_the_star(
    scan_reduction: Path,
) -> None:
    frames = pq.read_table(scan_reduction / "frames.parquet").to_pydict()
    used = sum(1 for s in frames["status"] if s == "used")
    assert frames["rejected"] == [s != "used" for s in frames["status"]]
    geometry = json.loads((scan_reduction / "geometry.json").read_text())
    with fits.open(scan_reduction / "coadd.fits") as hdul:
        header = hdul[0].header
        image = np.asarray(hdul[0].data, dtype=float)
    assert header["BUNIT"] == "ADU"
    assert header["NCOMBINE"] == used
    assert image.shape == (geometry["frame_px"][1], geometry["frame_px"][0])
    wcs = WCS(header)
    # the star's pixel is the world's origin, one pixel is 1/scale lambda0/D
    x, y = header["CRPIX1"] - 1.0, header["CRPIX2"] - 1.0
    u, v = wcs.pixel_to_world_values(x, y)
    assert abs(u) < 1e-9 and abs(v) < 1e-9
    u1, v1 = wcs.pixel_to_world_values(x + geometry["scale_px_per_lod"], y)
    assert abs(np.hypot(u1, v1) - 1.0) < 1e-9
    # the brightest pixel, the zeroth order, lies within half a lambda0/D of the origin
    py, px = np.unravel_index(int(np.argmax(image)), image.shape)
    up, vp = wcs.pixel_to_world_values(float(px), float(py))
    assert np.hypot(up, vp) < 0.5


def test_the_tables_carry_their_units_for_pyarrow(scan_reduction: Path) -> None:
    for name, column, unit in [
        ("frames.parquet", "flux", "ADU"),
        ("frames.parquet", "a_4", "rad RMS"),
        ("stacks.parquet", "sem_4", "rad RMS"),
    ]:
        meta = pq.read_metadata(scan_reduction / name).metadata
        assert meta is not None
        units = json.loads(meta[b"cmws.units"])
        assert units[column] == unit, (name, units)


def test_the_processing_log_says_what_made_the_product(scan_reduction: Path) -> None:
    log = json.loads((scan_reduction / "log.json").read_text())
    assert log["product"] == "reduction"
    assert "reduce" in log["command"]
    assert log["run_s"] > 0 and log["threads"] >= 1
    assert log["started_utc"] <= log["finished_utc"]
