"""The differentiable forward model: density grid, ray marching, shadow tests."""
