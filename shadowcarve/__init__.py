"""shadowcarve: 3D shape from binary shadow masks.

Importing the package has no side effects: nothing here selects a Dr.Jit
variant. Call :func:`shadowcarve.backend.init` once before using anything that
builds Dr.Jit arrays (the CLI does this for you).
"""

__version__ = "0.1.0"
