"""Build steps: copy the shipped scenes and recordings into the wheel as studio/data/, and
compile the fused step's C loops (energies/fused_kernel.c) when a C compiler is there.

The top-level scenes/ and recordings/ stay the sources (an editable install reads them there,
see studio/paths.py); a built package carries copies under studio/data/scenes and
studio/data/recordings. Everything else is configured in pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.command.build_py import build_py
from setuptools.errors import CompileError, LinkError

ROOT = Path(__file__).resolve().parent
SHIPPED = {"scenes": ("*.json", "*.ply"), "recordings": ("*.json",)}


class BuildPyWithData(build_py):
    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the top-level folders themselves
            return
        for folder, patterns in SHIPPED.items():
            target = Path(self.build_lib) / "studio" / "data" / folder
            shutil.rmtree(target, ignore_errors=True)  # no stale copies from an earlier build
            self.mkpath(str(target))
            for pattern in patterns:
                for source in sorted((ROOT / folder).glob(pattern)):
                    self.copy_file(str(source), str(target / source.name))


class BuildExtWithOpenMP(build_ext):
    """Builds the kernel with OpenMP (its loops over configurations and points run on torch's
    thread count, on the libgomp torch loads), and without it where the compiler has none."""

    def build_extension(self, ext: Extension) -> None:
        flags = (ext.extra_compile_args, ext.extra_link_args)
        ext.extra_compile_args = [*flags[0], "-fopenmp"]
        ext.extra_link_args = [*flags[1], "-fopenmp"]
        try:
            super().build_extension(ext)
        except (CompileError, LinkError):  # no OpenMP (e.g. Apple clang): loops on one thread
            ext.extra_compile_args, ext.extra_link_args = list(flags[0]), list(flags[1])
            super().build_extension(ext)


# A plain shared library (no Python C API) that energies/fused_native.py loads with ctypes.
# optional: without a compiler the install still succeeds and the
# fused step runs its NumPy loops (energies/fused_numpy.py).
KERNEL = Extension(
    "energies._fused_kernel",
    ["energies/fused_kernel.c"],
    extra_compile_args=["-O3", "-ffp-contract=off"],  # no fused multiply-adds: NumPy's bits
    libraries=["m"],
    optional=True,
)

setup(cmdclass={"build_py": BuildPyWithData, "build_ext": BuildExtWithOpenMP}, ext_modules=[KERNEL])
