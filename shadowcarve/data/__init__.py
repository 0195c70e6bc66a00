"""Datasets: the ``transforms.json`` format and its images."""
