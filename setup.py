"""The optional C kernel (afrid/_ckernel.c); everything else is in pyproject.toml.

``optional=True``: without a C compiler the build goes on and afrid.simulate uses the numba
kernel instead (docs/dependencies.md).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension("afrid._ckernel", ["src/afrid/_ckernel.c"], optional=True,
                  # no trapping math: lets the clamps vectorise (results unchanged)
                  extra_compile_args=["-O3", "-std=c11", "-fno-trapping-math", "-Wall"]),
    ],
)
