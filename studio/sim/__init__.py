"""The simulated world: scene files and families, the PyBullet world, the scripted expert."""
