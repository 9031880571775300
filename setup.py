"""The optional C extensions; everything else is in pyproject.toml.

``optional=True``: without a C compiler the build goes on and afrid.simulate uses the numba
kernel instead of afrid/_ckernel.c, afrid.numerics scipy.signal's lfilter instead of
afrid/_clinear.c (docs/dependencies.md).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension("afrid._ckernel", ["src/afrid/_ckernel.c"], optional=True,
                  depends=["src/afrid/_cbuffer.h"],
                  # no trapping math: lets the clamps vectorise (results unchanged); FMA
                  # contraction in the AVX2 build (the baseline build and the numba twin have
                  # none: docs/dependencies.md); pthreads for network_recursion
                  extra_compile_args=["-O3", "-std=c11", "-fno-trapping-math",
                                      "-ffp-contract=fast", "-pthread", "-Wall"],
                  extra_link_args=["-pthread"]),
        # scipy.signal.lfilter's arithmetic to the bit: no fused multiply-adds
        Extension("afrid._clinear", ["src/afrid/_clinear.c"], optional=True,
                  depends=["src/afrid/_cbuffer.h"],
                  extra_compile_args=["-O2", "-std=c11", "-ffp-contract=off", "-Wall"]),
    ],
)
