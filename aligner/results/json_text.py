"""The result JSON's text: json.dumps(obj, indent=2, allow_nan=False) byte for byte, with the lists of numbers joined at C speed.

With an indent, json.dumps runs its pure-Python encoder, one generator step per
element: a differential result's per-epoch misalignment series (thousands of numbers)
took most of the time of writing the result. :func:`dumps` writes the same text: the
same separators (",", ": "), newlines and indentation, strings by
json.encoder.encode_basestring_ascii (ensure_ascii), numbers by float.__repr__ and
int.__repr__ as json's encoder calls them, a non-finite float refused as json refuses it.
Anything else json would take differently (a dict key that is not a string, a type that
is not JSON-native) goes to json.dumps itself, so the text, or the error, is json's.
"""
from __future__ import annotations

import itertools
import json
import math
import operator
from json.encoder import encode_basestring_ascii

#: the one indent the result files use (aligner.results.result.EstimateResult.to_json)
INDENT = 2


class _NotPlain(Exception):
    """A value json.dumps must judge itself (a key that is not a string, a non-native type)."""


def dumps(obj, indent: int = INDENT) -> str:
    """json.dumps(obj, indent=indent, allow_nan=False), the same text; ValueError for a
    non-finite float, TypeError for a value JSON cannot hold (json's own messages)."""
    try:
        return _encode(obj, indent, 0)
    except (_NotPlain, RecursionError):      # RecursionError: a circular reference, json's to name
        return json.dumps(obj, indent=indent, allow_nan=False)


def _float(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError("Out of range float values are not JSON compliant: " + repr(x))
    return float.__repr__(x)


def _leaf_list(items) -> list[str] | None:
    """The items' texts when every one is a float (not a bool) or every one an int, else None."""
    kinds = set(map(type, items))
    if kinds == {float}:
        if not math.isfinite(sum(items)):       # a finite sum: every item finite (NaN, inf propagate)
            for v in items:
                _float(v)                       # the first non-finite one refused, as json does
        return list(map(float.__repr__, items))
    if kinds == {int}:
        return list(map(int.__repr__, items))
    return None


def _list_text(x: list, indent: int, level: int) -> str:
    """_encode of a list, its numbers joined in one step (a row of a series: most of a result's lists)."""
    parts = _leaf_list(x) if x else None
    if parts is None:
        return _encode(x, indent, level)
    inner = "\n" + " " * (indent * (level + 1))
    return "[" + inner + ("," + inner).join(parts) + "\n" + " " * (indent * level) + "]"


def _rows_text(x: list | tuple, indent: int, level: int) -> str | None:
    """_encode of a list of rows (lists) of floats, all of one length (a series of vectors:
    the misalignment series), every number's text and separator made in one pass each;
    None when x is not that (another shape takes the general path)."""
    if set(map(type, x)) != {list}:
        return None
    lengths = set(map(len, x))
    n = len(x[0])
    if n == 0 or len(lengths) != 1:
        return None
    flat = list(itertools.chain.from_iterable(x))
    if set(map(type, flat)) != {float}:
        return None
    if not math.isfinite(sum(flat)):            # a finite sum: every item finite (NaN, inf propagate)
        for v in flat:
            _float(v)                           # the first non-finite one refused, as json does
    outer = "\n" + " " * (indent * (level + 1))
    inner = "\n" + " " * (indent * (level + 2))
    # after each number: the next in its row, or the row's end and the next row's start
    seps = (["," + inner] * (n - 1) + ["\n" + " " * (indent * (level + 1)) + "]," + outer + "[" + inner]) * len(x)
    seps[-1] = "\n" + " " * (indent * (level + 1)) + "]" + "\n" + " " * (indent * level) + "]"
    return "[" + outer + "[" + inner + "".join(map(operator.add, map(float.__repr__, flat), seps))


def _encode(x, indent: int, level: int) -> str:
    if isinstance(x, str):
        return encode_basestring_ascii(x)
    if x is None:
        return "null"
    if x is True:
        return "true"
    if x is False:
        return "false"
    if isinstance(x, int):
        return int.__repr__(x)
    if isinstance(x, float):
        return _float(x)
    inner = "\n" + " " * (indent * (level + 1))
    if isinstance(x, (list, tuple)):
        if not x:
            return "[]"
        parts = _leaf_list(x)
        if parts is None:
            rows = _rows_text(x, indent, level) if type(x[0]) is list else None
            if rows is not None:
                return rows
            parts = [_list_text(v, indent, level + 1) if type(v) is list else _encode(v, indent, level + 1)
                     for v in x]
        return "[" + inner + ("," + inner).join(parts) + "\n" + " " * (indent * level) + "]"
    if isinstance(x, dict):
        if not x:
            return "{}"
        items = []
        for k, v in x.items():
            if not isinstance(k, str):
                raise _NotPlain
            items.append(encode_basestring_ascii(k) + ": " + _encode(v, indent, level + 1))
        return "{" + inner + ("," + inner).join(items) + "\n" + " " * (indent * level) + "}"
    raise _NotPlain
