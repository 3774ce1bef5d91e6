"""Symbolic derivations of aligner's equations and the code generator (`make derive`).

One derivation function per generated file family: derive/<family>.py defines
`<family>()` returning the functions it derives; `python -m derive` writes
generated/c/aligner_<family>.{h,c} and generated/python/<family>.py from them.
"""
