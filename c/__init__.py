"""The C runtime's sources, installed as the package aligner.csrc (setup.py) so that
aligner.runtime.c_backend finds them through importlib.resources in a wheel as in a checkout.
No Python lives here."""
