"""The Python package against the CLI's own products, and its error paths."""

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import cmws
from conftest import ROOT, run_cli

DESIGN = ROOT / "data" / "designs" / "hmws-zernike6.toml"
PIPELINE = ROOT / "pipelines" / "ncpa-ideal.toml"


@pytest.fixture(scope="module")
def sensor() -> cmws.Sensor:
    return cmws.Design.load(DESIGN).build()


def test_a_built_sensor_has_the_clis_response(sensor: cmws.Sensor, tmp_path: Path) -> None:
    out = tmp_path / "z6"
    run_cli("design", "build", str(DESIGN), "--out", str(out))
    summary = json.loads((out / "summary.json").read_text())
    design = cmws.Design.load(DESIGN)
    assert design.modes == ["4", "5", "6", "7", "8", "9"]
    assert sensor.modes == design.modes
    g = sensor.response_matrix
    assert g.shape == (6, 6) and g.dtype == np.float64
    # the same build and calibration as the CLI's: the same number, to its JSON digits
    assert sensor.condition_number == pytest.approx(
        summary["response_condition_number"], rel=1e-12
    )
    np.testing.assert_allclose(
        sensor.singular_values, summary["response_singular_values"], rtol=1e-12
    )
    # G's singular values: their ratio is the condition number
    s = np.linalg.svd(g, compute_uv=False)
    assert s[0] / s[-1] == pytest.approx(sensor.condition_number, rel=1e-9)
    assert sensor.copy_positions.shape == (12, 2)
    assert len(sensor.copy_labels) == 12 and sensor.copy_labels[0].startswith("Z4")
    assert sensor.mean_contrast is None, "no APP in this design"


def test_psf_is_the_design_builds_and_reads_a_known_wavefront(
    sensor: cmws.Sensor, tmp_path: Path
) -> None:
    out = tmp_path / "z6"
    run_cli("design", "build", str(DESIGN), "--out", str(out))
    psf = sensor.psf()
    built = cmws.read_cube(out / "psf.fits")
    assert built.shape == (1, *psf.shape)
    # the same propagation as `design build`'s psf.fits, which stores it in float32
    np.testing.assert_allclose(psf, built[0], rtol=0, atol=1e-7 * psf.max())
    q, (x0, y0) = sensor.psf_grid
    n = sensor.pupil_shape
    assert sensor.aperture.shape == n and sensor.aperture.max() == pytest.approx(1.0)
    # a wavefront given as coefficients or as the pupil phase they make: the same image
    c = np.array([0.0, 0.1, 0.0, -0.05, 0.0, 0.0])
    np.testing.assert_array_equal(sensor.psf(c), sensor.psf(phase=sensor.mode_phase(c)))
    # the modal wavefront sensor's physics: a mode's aberration of the opposite sign to a
    # copy's bias brightens that copy's core, the other darkens (0.15 rad, first order)
    def core(image: np.ndarray, label: str) -> float:
        u, v = sensor.copy_positions[sensor.copy_labels.index(label)]
        x, y = int(round(x0 + u * q)), int(round(y0 + v * q))
        return float(image[y - 1 : y + 2, x - 1 : x + 2].sum())

    for k, mode in enumerate(sensor.modes):
        for a in (0.15, -0.15):
            coefficients = np.zeros(len(sensor.modes))
            coefficients[k] = a
            image = sensor.psf(coefficients)
            difference = core(image, f"Z{mode}-") - core(image, f"Z{mode}+")
            assert np.sign(difference) == np.sign(a), (mode, a, difference)
            # and by more than the unaberrated copies differ (their asymmetry, if any)
            assert abs(difference) > 10 * abs(core(psf, f"Z{mode}-") - core(psf, f"Z{mode}+"))
    bare = sensor.psf(optics="none")
    assert bare[y0, x0] == pytest.approx(1.0, rel=1e-9), "the bare aperture's peak is 1"
    with pytest.raises(cmws.InputError, match="5 values for the sensor's 6 modes"):
        sensor.psf([0.1] * 5)
    with pytest.raises(cmws.InputError, match=r"shape \(64, 64\).*pupil grid"):
        sensor.psf(phase=np.zeros((64, 64)))
    with pytest.raises(cmws.InputError, match="NaN.*finite"):
        sensor.psf(phase=np.full(n, np.nan))
    with pytest.raises(cmws.InputError, match='optics = "app"'):
        sensor.psf(optics="app")  # type: ignore[arg-type]


def test_reconstruct_equals_cmws_reduce_frame_by_frame(
    ncpa_archive: Path, ncpa_reduction: Path
) -> None:
    cube = cmws.read_cube(ncpa_archive / "seeing.fits")
    assert cube.dtype == np.uint16 and cube.shape == (12, 256, 256)
    coeffs, flags = cmws.Pipeline.load(PIPELINE).reconstruct(cube, flags=True)
    table = cmws.read_table(ncpa_reduction / "frames.parquet")
    assert coeffs.shape == (12, 6)
    assert flags == [None] * 12
    for k, mode in enumerate(["4", "5", "6", "7", "8", "9"]):
        cli = np.asarray(table[f"a_{mode}"])
        # the same stages on the same pixels: equal to rounding (1e-12 rad)
        np.testing.assert_allclose(coeffs[:, k], cli, rtol=0, atol=1e-12)
    # and they read the scenario's aberration, not zeros: Noll 4 is 0.25 rad there
    assert abs(coeffs[:, 0].mean() - 0.25) < 0.1


def test_every_dtype_and_a_strided_view_give_the_same_coefficients(ncpa_archive: Path) -> None:
    cube = cmws.read_cube(ncpa_archive / "seeing.fits")[:4]
    pipe = cmws.Pipeline.load(PIPELINE)
    want = pipe.reconstruct(cube)
    for same in (cube.astype(np.float32), cube.astype(np.float64)):
        np.testing.assert_array_equal(pipe.reconstruct(same), want)
    # a view into a larger array (strided rows and columns), read in place
    padded = np.zeros((4, 258, 260), dtype=np.uint16)
    padded[:, 1:257, 2:258] = cube
    view = padded[:, 1:257, 2:258]
    assert not view.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(pipe.reconstruct(view), want)
    # one frame is a cube of one
    np.testing.assert_array_equal(pipe.reconstruct(cube[2]), want[2:3])
    # and on one thread as on two
    np.testing.assert_array_equal(pipe.reconstruct(cube, threads=1), want)


def test_reconstruct_releases_the_gil(ncpa_archive: Path) -> None:
    cube = cmws.read_cube(ncpa_archive / "seeing.fits")
    pipe = cmws.Pipeline.load(PIPELINE)
    pipe.reconstruct(cube[:1])  # the set-up
    many = np.concatenate([cube] * 40).astype(np.uint16)  # 480 frames, ~0.2 s on one thread
    ticks = 0
    done = threading.Event()

    def work() -> None:
        pipe.reconstruct(many, threads=1)
        done.set()

    t = threading.Thread(target=work)
    start = time.perf_counter()
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    elapsed = time.perf_counter() - start
    # with the GIL held for the whole call this thread would not run until it ended: a
    # tick a millisecond while it ran (at least a quarter of them, for a loaded machine)
    assert elapsed > 0.05, f"{elapsed} s: too fast to tell"
    assert ticks > 0.25 * elapsed / 0.001, f"{ticks} ticks in {elapsed:.3f} s"


def test_bad_input_raises_input_error_naming_file_key_and_value(
    ncpa_archive: Path, tmp_path: Path
) -> None:
    assert issubclass(cmws.InputError, ValueError)
    with pytest.raises(cmws.InputError, match="no-such.toml"):
        cmws.Design.load(tmp_path / "no-such.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text(DESIGN.read_text().replace("wavelength_nm = 650.0", "wavelength_nm = -5.0"))
    with pytest.raises(cmws.InputError, match="wavelength_nm.*-5"):
        cmws.Design.load(bad)
    with pytest.raises(cmws.InputError, match="contrast"):
        cmws.Pipeline.load(PIPELINE, set={"contrast.zone": "nonsense"})
    with pytest.raises(cmws.InputError, match="stage.key"):
        cmws.Pipeline.load(PIPELINE, set={"nodot": 1})
    pipe = cmws.Pipeline.load(PIPELINE)
    cube = cmws.read_cube(ncpa_archive / "seeing.fits")[:2]
    with pytest.raises(cmws.InputError, match="dtype int32"):
        pipe.reconstruct(cube.astype(np.int32))  # type: ignore[arg-type]
    with pytest.raises(cmws.InputError, match="4 dimensions"):
        pipe.reconstruct(cube[None])
    with pytest.raises(cmws.InputError, match="empty"):
        pipe.reconstruct(cube[:0])
    with pytest.raises(cmws.InputError, match="threads = 0"):
        pipe.reconstruct(cube, threads=0)
    pipe.reconstruct(cube)
    with pytest.raises(cmws.InputError, match="128 x 128 px"):
        pipe.reconstruct(cube[:, :128, :128])
    with pytest.raises(cmws.InputError, match="missing.fits"):
        cmws.read_cube(tmp_path / "missing.fits")
    with pytest.raises(cmws.InputError, match="missing.parquet"):
        cmws.read_table(tmp_path / "missing.parquet")


def test_the_example_runs_and_reads_the_injected_aberration(ncpa_archive: Path) -> None:
    import subprocess
    import sys

    example = ROOT / "python" / "examples" / "coefficients_in_time.py"
    done = subprocess.run(
        [sys.executable, str(example), str(ncpa_archive)],
        check=True,
        capture_output=True,
        text=True,
    )
    assert "12 of 12 frames used" in done.stdout, done.stdout
    # each mode within 0.1 rad of what the scenario injected (the b = 1 rad response
    # bends at these amplitudes; the same reading as test_reconstruct_equals_...)
    for line in done.stdout.splitlines():
        if line.startswith("Z") and "injected" in line:
            got = float(line.split(":")[1].split()[0])
            want = float(line.split("injected")[1].strip(" )"))
            assert abs(got - want) < 0.1, line
