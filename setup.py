"""The package list, which pyproject.toml's static tables cannot express: every package
under aligner/ by setuptools' discovery (a new subpackage is picked up without an edit
here), plus three folders outside aligner/ mapped in:

    aligner.generated    <- generated/python   the numpy / CasADi code derive/ emits
    aligner.csrc         <- c/                 the C runtime's sources (package data)
    aligner.generated_c  <- generated/c        the C code derive/ emits (package data)

The C sources travel in the wheel so that aligner.runtime.c_backend can compile them on first
use (into a per-user cache) from an installed package as from a checkout. Everything
else about the project is in pyproject.toml.
"""
from setuptools import find_packages, setup

MAPPED = {"aligner.generated": "generated/python", "aligner.csrc": "c", "aligner.generated_c": "generated/c"}
C_FILES = ["*.c", "*.h"]

setup(
    packages=find_packages(include=["aligner", "aligner.*"]) + list(MAPPED),
    package_dir=MAPPED,
    package_data={"aligner.csrc": C_FILES, "aligner.generated_c": C_FILES},
)
