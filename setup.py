"""The compiled kernels of the ``.dpomdp`` reader (project metadata: pyproject.toml).

``rhodec_mav.domains._dpomdp_kernels`` converts lines of numbers and codes keys in C. It is
optional: where no C compiler is found the install goes on without it, and the reader's
numpy paths give the same answers (rhodec_mav/domains/dpomdp_kernels.py)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "rhodec_mav.domains._dpomdp_kernels",
            ["rhodec_mav/domains/_dpomdp_kernels.c", "rhodec_mav/domains/_dpomdp_tokens.c"],
            depends=["rhodec_mav/domains/_dpomdp_tokens.h"],
            optional=True,
        )
    ]
)
