"""OmniGuide Studio: the PyBullet world, the bundled policy, benchmarks and the CLI."""

import studio.sim.pybullet_import  # noqa: F401  (pybullet without its banner, before anything imports it)
