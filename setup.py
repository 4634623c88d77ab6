"""The compiled helper of the ``.dpomdp`` reader (project metadata: pyproject.toml).

``rhodec_mav.domains._number_lines`` converts lines of numbers in C; it is optional: where
no C compiler is found the install goes on without it and the reader's numpy path reads the
same lines (rhodec_mav/domains/dpomdp_numbers.py)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "rhodec_mav.domains._number_lines",
            ["rhodec_mav/domains/_number_lines.c"],
            optional=True,
        )
    ]
)
