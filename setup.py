"""The one compiled part: the steady mapping frame (puppet/live/_frame.c). Optional: where it cannot be built
(no C compiler), the install goes on and the generated Python computes the same frames."""

import sys

from setuptools import Extension, setup

# no fused multiply-add: the C must round as the Python it stands in for does
args = [] if sys.platform == "win32" else ["-O2", "-ffp-contract=off", "-fno-fast-math"]
frame = Extension("puppet.live._frame", ["puppet/live/_frame.c"], extra_compile_args=args, optional=True)
setup(ext_modules=[frame])
