"""shadowcarve: 3D shape from binary shadow masks.

The Python API (docs/api.md)::

    import shadowcarve
    result = shadowcarve.fitting("scenes/bunny.xml", preset="quick")
    result.mesh.export("bunny.ply")

Importing the package has no side effects: nothing here selects a Dr.Jit variant.
The API functions select the CPU variant on their first call unless
:func:`shadowcarve.backend.init` selected one before.
"""

from .api import FitResult, fit, load_dataset, synth

__version__ = "0.1.0"
__all__ = ["FitResult", "fit", "load_dataset", "synth", "import_capture"]


def import_capture(poses, config, out, progress=None):
    """Posed photos (``shadowcarve.data.capture.read_colmap`` / ``read_nerfstudio``) to a
    shadow dataset in ``out``; see :func:`shadowcarve.data.importer.import_capture`."""
    from .api import _ensure_backend
    from .data.importer import import_capture as run

    _ensure_backend()
    return run(poses, config, out, progress=progress)
