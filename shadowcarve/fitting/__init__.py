"""``shadowcarve fit``: carving, coarse-to-fine optimisation, meshes, metrics, report."""
