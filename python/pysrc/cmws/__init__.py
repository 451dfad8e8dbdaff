"""cmws from Python: the coronagraphic Modal Wavefront Sensor's designs, sensors and frame
reconstruction, from the same Rust core as the `cmws` command.

    >>> import cmws
    >>> sensor = cmws.Design.load("data/designs/cmws-zernike6-app180.toml").build()
    >>> pipe = cmws.Pipeline.load("pipelines/ncpa-ideal.toml")
    >>> coeffs = pipe.reconstruct(cmws.read_cube("archive/seeing.fits"))  # (n, modes), rad RMS

Heavy calls release the GIL and run on rayon (``threads=`` picks the pool's size). Bad input
raises :class:`InputError`, a :class:`ValueError` whose message names the file, key and value
as the command line's does.
"""

from ._cmws import (
    Design,
    InputError,
    Pipeline,
    Sensor,
    __version__,
    read_cube,
    read_table,
)

__all__ = [
    "Design",
    "InputError",
    "Pipeline",
    "Sensor",
    "__version__",
    "read_cube",
    "read_table",
]
