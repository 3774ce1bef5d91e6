"""Emit C99, numpy and CasADi-Python code from sympy expressions.

A derivation returns a `Family`: a file stem, a description and the `GenFunction`s it
holds; `derive_family` runs it and finds who built what; `emit_family` turns it into

    generated/c/aligner_<family>.h, generated/c/aligner_<family>.c   (C99, no allocation,
        every symbol prefixed aligner_, double throughout)
    generated/python/<family>.py                                     (numpy, vectorised
        over leading axes)
    generated/python/<family>_casadi.py                              (only if asked: the same
        expressions over CasADi symbols)

Each file starts with a banner naming the derivation function and, for every output, the
derive function that built it (module:function:line) with the docs/formulation.md section it
cites: found by running the derivation (derive_family) and read off the code by inspect,
never typed. Output is deterministic: common subexpressions are eliminated by sympy.cse
in canonical order, floats are printed as the shortest string that round-trips the
double (so C and Python see the same constants), and `python -m derive` runs with
PYTHONHASHSEED=0.
"""
from __future__ import annotations

import functools
import inspect
import re
import sys
from dataclasses import dataclass, field

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from .symbolic import CONSTANT_VALUES

PREFIX = "aligner_"


@dataclass
class Arg:
    """One argument: `value` is a sympy Symbol/expression (scalar) or a Matrix (vector
    (n, 1) or matrix (r, c), flattened row-major in C). For inputs, the entries must be
    distinct Symbols."""

    name: str
    value: object
    doc: str

    @property
    def shape(self) -> tuple[int, ...]:
        if isinstance(self.value, sp.MatrixBase):
            r, c = self.value.shape
            return (r,) if c == 1 else (r, c)
        return ()

    @property
    def size(self) -> int:
        n = 1
        for s in self.shape:
            n *= s
        return n

    def flat(self) -> list:
        if isinstance(self.value, sp.MatrixBase):
            return list(self.value)  # row-major
        return [self.value]


@dataclass
class GenFunction:
    name: str
    doc: str
    inputs: list[Arg]
    outputs: list[Arg]

    def output_exprs(self) -> list:
        """All output entries, constants substituted by their WGS-84 values."""
        return [sp.sympify(e).xreplace(CONSTANT_VALUES) for a in self.outputs for e in a.flat()]


@dataclass
class Family:
    """What one derivation function returns. Who built it and each of its expressions is
    not typed here: derive_family() finds it out (Builder)."""

    name: str
    doc: str
    functions: list[GenFunction]
    casadi: bool = False
    notes: list[str] = field(default_factory=list)
    #: the derivation as once typed ("derive/<file>.py:<function>()"); optional, and if
    #: given it must agree with what derive_family() finds
    source: str | None = None
    #: set by derive_family(): the derivation function, and per (function, output) name
    #: the derive functions that built that output
    derivation: Builder | None = None
    builders: dict[tuple[str, str], tuple[Builder, ...]] = field(default_factory=dict)
    layout: "StateLayout | None" = None
    #: set by derive_family(): the derive function that built the layout
    layout_builder: Builder | None = None


@dataclass
class StateLayout:
    """A state vector's layout, emitted as generated/python/<name>.py and
    generated/c/aligner_<name>.h (offsets and sizes, as PX4 generates its state.h).
    blocks, noise: (NAME, size, unit, description, entry names) in order; sizes:
    (SIZE_NAME, names of the blocks that state size keeps); groups: (NAME, first block,
    last block) of consecutive blocks named together; core, options: the blocks every
    configuration keeps and (OPTION, blocks it adds, the settings flag that asks for
    it): the layout then lists, per configuration (a bit mask over options), each
    block's offset in the reduced state and the reduced size."""

    name: str
    doc: str
    blocks: list
    sizes: list
    noise: list = field(default_factory=list)
    groups: list = field(default_factory=list)
    core: list = field(default_factory=list)
    options: list = field(default_factory=list)


# --------------------------------------------------------------------------------------
# provenance: which derive function built each generated expression

#: building blocks (rotations, skew, trig_reduce; the code printers): used by every
#: derivation, never named as the builder of an expression
HELPER_MODULES = frozenset({"derive.codegen", "derive.symbolic", "derive.__main__"})
_SECTION = re.compile(r"formulation\.md\s+section\s+(\d+(?:\.\d+)*)")


@dataclass(frozen=True)
class Builder:
    """A derive function as inspect locates it: module, qualified name, the line of its
    `def`, and the docs/formulation.md section that its docstring cites (else its module's
    docstring; None if neither does)."""

    module: str
    function: str
    line: int
    section: str | None

    @classmethod
    def of(cls, fn) -> Builder:
        fn = inspect.unwrap(fn)                      # through functools.lru_cache
        lines, start = inspect.getsourcelines(fn)
        skip = next(i for i, l in enumerate(lines) if l.lstrip().startswith(("def ", "async def ")))
        module = inspect.getmodule(fn)
        cited = [_SECTION.search(d or "") for d in (inspect.getdoc(fn), inspect.getdoc(module))]
        section = next((m.group(1) for m in cited if m), None)
        return cls(module.__name__, fn.__qualname__, start + skip, section)

    def __str__(self) -> str:
        where = f"{self.module}:{self.function}:{self.line}"
        return where + (f" (docs/formulation.md section {self.section})" if self.section else "")


def _is_builder(obj) -> bool:
    fn = inspect.unwrap(obj) if callable(obj) else None
    return (inspect.isfunction(fn) and fn.__module__.startswith("derive.")
            and fn.__module__ not in HELPER_MODULES)


def _parts(value, depth: int = 3):
    """value and what it holds, through tuples, lists and dict values (not into matrices)."""
    yield value
    if depth and isinstance(value, (tuple, list)):
        for v in value:
            yield from _parts(v, depth - 1)
    elif depth and isinstance(value, dict):
        for v in value.values():
            yield from _parts(v, depth - 1)


def derive_family(fn) -> Family:
    """fn() (a derivation returning a Family), with its provenance found by running it:
    while it runs, every function of the derive modules (HELPER_MODULES aside) is
    wrapped to record what it returned; afterwards each output expression is attributed
    to the innermost of them whose return value was that very object (or, for a matrix
    assembled from returned entries, to those entries' builders), else to fn itself.
    The names, lines and sections come from inspect (Builder.of): nothing is typed."""
    returned: list[tuple[object, object]] = []      # (original function, return value), in return order
    wrappers: dict[int, object] = {}

    def wrap(orig):
        @functools.wraps(orig)
        def recorder(*args, **kwargs):
            out = orig(*args, **kwargs)
            returned.append((orig, out))
            return out
        return recorder

    patched = []
    for mod in [m for name, m in sorted(sys.modules.items()) if name.startswith("derive.") and m is not None]:
        if mod.__name__ in HELPER_MODULES:
            continue
        for attr, obj in list(vars(mod).items()):
            if _is_builder(obj):
                w = wrappers.setdefault(id(obj), wrap(obj))
                patched.append((mod, attr, obj))
                setattr(mod, attr, w)
    try:
        family = fn()
    finally:
        for mod, attr, obj in patched:
            setattr(mod, attr, obj)

    first: dict[int, object] = {}
    for orig, out in returned:                       # innermost (earliest to return) first
        for part in _parts(out):
            first.setdefault(id(part), orig)
    derivation = Builder.of(fn)
    if family.source is not None:
        typed = f"{derivation.module.replace('.', '/')}.py:{derivation.function}()"
        if family.source != typed:
            raise ValueError(f"Family {family.name!r}: source={family.source!r} but it is built by {typed}")
    family.derivation = derivation
    if family.layout is not None:
        family.layout_builder = Builder.of(first[id(family.layout)]) if id(family.layout) in first else derivation
    for g in family.functions:
        for a in g.outputs:
            if id(a.value) in first:
                found = [first[id(a.value)]]
            else:
                found = list(dict.fromkeys(first[id(e)] for e in a.flat()
                                           if id(e) in first and not getattr(e, "is_Number", False)))
            family.builders[(g.name, a.name)] = tuple(Builder.of(f) for f in found) or (derivation,)
    return family


# --------------------------------------------------------------------------------------
# printers

def _float_literal(x) -> str:
    return repr(float(x))


class _PowMixin:
    """Small integer powers as products, half-integer powers through sqrt."""

    _sqrt = "sqrt"

    def _print_Pow(self, expr):
        b, e = expr.base, expr.exp
        pb = self.parenthesize(b, 100)  # always parenthesised unless atomic
        if e.is_Integer and 1 < int(e) <= 4:
            return "(" + "*".join([pb] * int(e)) + ")"
        if e.is_Integer and -4 <= int(e) < 0:
            return "(1.0/(" + "*".join([pb] * -int(e)) + "))"
        if e == sp.Rational(1, 2):
            return f"{self._sqrt}({self._print(b)})"
        if e == -sp.Rational(1, 2):
            return f"(1.0/{self._sqrt}({self._print(b)}))"
        if e == sp.Rational(3, 2):
            return f"({pb}*{self._sqrt}({self._print(b)}))"
        if e == -sp.Rational(3, 2):
            return f"(1.0/({pb}*{self._sqrt}({self._print(b)})))"
        return self._pow_general(b, e)

    def _print_Float(self, expr):
        return _float_literal(expr)

    def _print_Rational(self, expr):
        return f"({_float_literal(expr.p)}/{_float_literal(expr.q)})"

    def _print_Integer(self, expr):
        return str(int(expr))


class CPrinter(_PowMixin, C99CodePrinter):
    def _pow_general(self, b, e):
        return f"pow({self._print(b)}, {self._print(e)})"

    def _print_Integer(self, expr):
        return _float_literal(int(expr)) if abs(int(expr)) > 2**31 else str(int(expr))


class NumpyPrinter(_PowMixin, NumPyPrinter):
    _sqrt = "numpy.sqrt"

    def _pow_general(self, b, e):
        return f"numpy.power({self._print(b)}, {self._print(e)})"

    def _print_Piecewise(self, expr):
        # nested numpy.where; both branches are evaluated (callers silence 0/0 warnings).
        (e0, c0), rest = expr.args[0], expr.args[1:]
        if c0 == sp.true:
            return self._print(e0)
        other = self._print(sp.Piecewise(*rest)) if rest else "numpy.nan"
        return f"numpy.where({self._print(c0)}, {self._print(e0)}, {other})"


class CasadiPrinter(_PowMixin, PythonCodePrinter):
    _sqrt = "ca.sqrt"
    _fn = {"sin": "ca.sin", "cos": "ca.cos", "tan": "ca.tan", "atan2": "ca.atan2",
           "asin": "ca.asin", "acos": "ca.acos", "atan": "ca.atan", "exp": "ca.exp",
           "log": "ca.log", "Abs": "ca.fabs"}

    def _pow_general(self, b, e):
        return f"({self._print(b)})**({self._print(e)})"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name not in self._fn:
            raise NotImplementedError(f"no CasADi function for {name}")
        return f"{self._fn[name]}({', '.join(self._print(a) for a in expr.args)})"

    _print_sin = _print_cos = _print_tan = _print_atan2 = _print_Function
    _print_asin = _print_acos = _print_atan = _print_exp = _print_log = _print_Function

    def _print_Abs(self, expr):
        return f"ca.fabs({self._print(expr.args[0])})"

    def _print_Piecewise(self, expr):
        (e0, c0), rest = expr.args[0], expr.args[1:]
        if c0 == sp.true:
            return self._print(e0)
        return f"ca.if_else({self._print(c0)}, {self._print(e0)}, {self._print(sp.Piecewise(*rest))})"

    def _print_StrictLessThan(self, expr):
        return f"({self._print(expr.lhs)} < {self._print(expr.rhs)})"


# --------------------------------------------------------------------------------------

def _cse(fn: GenFunction):
    exprs = fn.output_exprs()
    temps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), order="canonical")
    return temps, reduced


def _c_param(arg: Arg, const: bool) -> str:
    q = "const double" if const else "double"
    if const and arg.shape == ():
        return f"const double {arg.name}"
    return f"{q} {arg.name}[{arg.size}]"


def _c_signature(fn: GenFunction) -> str:
    params = [_c_param(a, True) for a in fn.inputs] + [_c_param(a, False) for a in fn.outputs]
    return f"void {PREFIX}{fn.name}({', '.join(params)})"


def _input_c_names(fn: GenFunction) -> dict:
    sub = {}
    for a in fn.inputs:
        if a.shape == ():
            continue
        for i, s in enumerate(a.flat()):
            sub[s] = sp.Symbol(f"{a.name}[{i}]")
    return sub


def _banner(family: Family, comment: str, tool: str) -> str:
    if family.derivation is None:
        raise ValueError(f"Family {family.name!r} has no provenance: emit what derive_family() returns")
    lines = [
        f"Generated by {family.derivation} -- DO NOT EDIT.",
        f"Regenerate with `make derive` (sympy {sp.__version__}).",
        "",
        *family.doc.strip().splitlines(),
        *family.notes,
        "",
        "Each output and the derive function that built it (module:function:line):",
    ]
    for g in family.functions:
        for a in g.outputs:
            lines.append(f"  {g.name} {a.name}: " + ", ".join(map(str, family.builders[(g.name, a.name)])))
    if comment == "c":
        return "/*\n" + "\n".join((" * " + l).rstrip() for l in lines) + "\n */\n"
    return "\n".join(("# " + l).rstrip() for l in lines) + "\n"


def _arg_doc(a: Arg) -> str:
    shape = "scalar" if a.shape == () else "x".join(map(str, a.shape)) + (" row-major" if len(a.shape) == 2 else "")
    return f"{a.name} ({shape}): {a.doc}"


def emit_c(family: Family) -> tuple[str, str]:
    guard = f"ALIGNER_{family.name.upper()}_H"
    h = [_banner(family, "c", "c"), f"#ifndef {guard}", f"#define {guard}", "",
         "#ifdef __cplusplus", 'extern "C" {', "#endif", ""]
    c = [_banner(family, "c", "c"), f'#include "{PREFIX}{family.name}.h"', "", "#include <math.h>", ""]
    printer = CPrinter()
    for fn in family.functions:
        doc = [fn.doc.strip(), "", "inputs:"] + ["  " + _arg_doc(a) for a in fn.inputs] + \
              ["outputs:"] + ["  " + _arg_doc(a) for a in fn.outputs]
        h.append("/*\n" + "\n".join((" * " + l).rstrip() for l in doc) + "\n */")
        h.append(_c_signature(fn) + ";")
        h.append("")
        temps, reduced = _cse(fn)
        names = _input_c_names(fn)
        c.append(_c_signature(fn))
        c.append("{")
        for sym, e in temps:
            c.append(f"    const double {sym} = {printer.doprint(e.xreplace(names))};")
        k = 0
        for a in fn.outputs:
            for i in range(a.size):
                c.append(f"    {a.name}[{i}] = {printer.doprint(reduced[k].xreplace(names))};")
                k += 1
        c.append("}")
        c.append("")
    h += ["#ifdef __cplusplus", "}", "#endif", "", f"#endif /* {guard} */", ""]
    return "\n".join(h), "\n".join(c)


def _py_unpack(fn: GenFunction) -> list[str]:
    out = []
    for a in fn.inputs:
        out.append(f"    {a.name} = numpy.asarray({a.name}, dtype=numpy.float64)")
    leads = []
    for a in fn.inputs:
        nd = len(a.shape)
        leads.append(f"{a.name}.shape[:{a.name}.ndim - {nd}]" if nd else f"{a.name}.shape")
    out.append(f"    lead = numpy.broadcast_shapes({', '.join(leads)})")
    for a in fn.inputs:
        if a.shape == ():
            continue
        for i, s in enumerate(a.flat()):
            idx = i if len(a.shape) == 1 else f"{i // a.shape[1]}, {i % a.shape[1]}"
            out.append(f"    {s} = {a.name}[..., {idx}]")
    return out


def emit_python(family: Family) -> str:
    src = [_banner(family, "py", "py"), '"""' + family.doc.strip().splitlines()[0] + '"""', "",
           "import numpy", ""]
    printer = NumpyPrinter({"fully_qualified_modules": True})
    for fn in family.functions:
        temps, reduced = _cse(fn)
        has_pw = any(e.has(sp.Piecewise) for e in fn.output_exprs())
        args = ", ".join(a.name for a in fn.inputs)
        src.append("")
        src.append(f"def {fn.name}({args}):")
        doc = [fn.doc.strip(), "", "Inputs (leading axes broadcast):"] + \
              ["    " + _arg_doc(a) for a in fn.inputs] + ["", "Returns:"] + \
              ["    " + _arg_doc(a) for a in fn.outputs]
        src.append('    """' + "\n".join(("    " + l).rstrip() if j else l for j, l in enumerate(doc)) + '\n    """')
        src += _py_unpack(fn)
        ind = "    "
        if has_pw:
            src.append('    with numpy.errstate(divide="ignore", invalid="ignore"):  # numpy.where evaluates both branches')
            ind = "        "
        for sym, e in temps:
            src.append(f"{ind}{sym} = {printer.doprint(e)}")
        k = 0
        rets = []
        for a in fn.outputs:
            name = f"out_{a.name}"
            # zero-filled: the entries that are identically zero (most of a sparse F) are not written
            src.append(f"{ind}{name} = numpy.zeros(lead + {a.shape!r})")
            for i in range(a.size):
                idx = "..." if a.shape == () else (f"..., {i}" if len(a.shape) == 1 else f"..., {i // a.shape[1]}, {i % a.shape[1]}")
                if not (reduced[k].is_Number and reduced[k] == 0):
                    src.append(f"{ind}{name}[{idx}] = {printer.doprint(reduced[k])}")
                k += 1
            rets.append(name)
        src.append(f"    return {', '.join(rets)}")
        src.append("")
    return "\n".join(src)


def emit_casadi(family: Family) -> str:
    src = [_banner(family, "py", "py"),
           '"""' + family.doc.strip().splitlines()[0] + ' (CasADi symbols)."""', "",
           "import casadi as ca", ""]
    printer = CasadiPrinter()
    for fn in family.functions:
        temps, reduced = _cse(fn)
        src.append("")
        src.append(f"def {fn.name}({', '.join(a.name for a in fn.inputs)}):")
        doc = [fn.doc.strip(), "",
               "Arguments are CasADi SX/MX (or numbers); vectors as column vectors, matrices",
               "flattened row-major. Returns CasADi column vectors (matrices row-major flattened)."]
        src.append('    """' + "\n".join(("    " + l).rstrip() if j else l for j, l in enumerate(doc)) + '\n    """')
        for a in fn.inputs:
            if a.shape == ():
                continue
            for i, s in enumerate(a.flat()):
                src.append(f"    {s} = {a.name}[{i}]")
        for sym, e in temps:
            src.append(f"    {sym} = {printer.doprint(e)}")
        k = 0
        rets = []
        for a in fn.outputs:
            parts = []
            for _ in range(a.size):
                parts.append(printer.doprint(reduced[k]))
                k += 1
            src.append(f"    out_{a.name} = ca.vertcat({', '.join(parts)})")
            rets.append(f"out_{a.name}")
        src.append(f"    return {', '.join(rets)}")
        src.append("")
    return "\n".join(src)


def emit_family(family: Family) -> dict[str, str]:
    """Relative path under generated/ -> file text."""
    h, c = emit_c(family)
    files = {
        f"c/{PREFIX}{family.name}.h": h,
        f"c/{PREFIX}{family.name}.c": c,
        f"python/{family.name}.py": emit_python(family),
    }
    if family.casadi:
        files[f"python/{family.name}_casadi.py"] = emit_casadi(family)
    if family.layout is not None:
        files.update(emit_layout(family, family.layout))
    return files


def _offsets(blocks) -> list[tuple]:
    out, at = [], 0
    for name, size, unit, what, entries in blocks:
        out.append((name, at, size, unit, what, entries))
        at += size
    return out


def layout_configurations(layout: StateLayout) -> list[tuple[int, list[int]]]:
    """Per configuration (bit mask over layout.options, in order): (the reduced size,
    each block's offset in the reduced state or -1 when the configuration drops it)."""
    optional = {b for _, blocks, _ in layout.options for b in blocks}
    names = [b[0] for b in layout.blocks]
    assert set(layout.core) | optional == set(names) and not set(layout.core) & optional, \
        "every block is core or added by exactly one option"
    out = []
    for mask in range(2 ** len(layout.options)):
        kept = set(layout.core).union(*[blocks for i, (_, blocks, _) in enumerate(layout.options) if mask >> i & 1])
        at, offsets = 0, []
        for name, size, *_ in layout.blocks:
            offsets.append(at if name in kept else -1)
            at += size if name in kept else 0
        out.append((at, offsets))
    return out


def emit_layout(family: Family, layout: StateLayout) -> dict[str, str]:
    """The layout as a Python module (slices, sizes, entry names, the configurations'
    offsets) and a C header (#defines and the same tables as static const arrays)."""
    state, noise = _offsets(layout.blocks), _offsets(layout.noise)
    at_of = {b[0]: (b[1], b[2]) for b in state}
    index = {b[0]: i for i, b in enumerate(state)}
    sizes = {size_name: sum(b[1] for b in layout.blocks if b[0] in kept) for size_name, kept in layout.sizes}
    groups = [(g, at_of[first][0], at_of[last][0] + at_of[last][1]) for g, first, last in layout.groups]
    for g, first, last in layout.groups:
        assert index[first] <= index[last], f"group {g}: {first} must come before {last}"
    configs = layout_configurations(layout) if layout.options else []
    n_state, n_noise = sum(b[1] for b in layout.blocks), sum(b[1] for b in layout.noise)
    made_by = f"Layout built by {family.layout_builder or family.derivation}."
    py = [_banner(family, "py", "py"), f'"""{layout.doc}"""', "", f"# {made_by}", "", "#: the state, block by block"]
    for name, at, size, unit, what, _ in state:
        py.append(f"{name} = slice({at}, {at + size})  # {unit}: {what}")
    if groups:
        py += ["#: consecutive blocks named together"]
        py += [f"{g} = slice({a}, {b})" for g, a, b in groups]
    py += ["", f"N_STATE = {n_state}", "#: configurations named for the code that uses them: their sizes"]
    for size_name, n in sizes.items():
        py.append(f"N_{size_name} = {n}")
    py += ["", "#: block name -> slice, in state order",
           "BLOCKS = {" + ", ".join(f'"{b[0]}": {b[0]}' for b in state) + "}",
           "#: entry names, in state order",
           "NAMES = (" + ", ".join(f'"{e}"' for b in state for e in b[5]) + ",)"]
    if configs:
        py += ["", "#: the blocks every configuration keeps",
               "CORE = (" + ", ".join(f'"{c}"' for c in layout.core) + ",)",
               "#: the optional blocks: option -> (its bit in a configuration's mask, the blocks it adds, the "
               "settings flag)",
               "OPTIONS = {"]
        for i, (o, blocks, flag) in enumerate(layout.options):
            py.append(f'    "{o}": ({1 << i}, (' + ", ".join(f'"{b}"' for b in blocks) + f',), "{flag}"),')
        py += ["}", f"N_CONFIGS = {len(configs)}",
               "#: per configuration (index: the mask of its options' bits): the number of states it keeps",
               "CONFIG_N = (" + ", ".join(str(n) for n, _ in configs) + ",)",
               "#: per configuration: each block's offset in the reduced state (-1: not kept), in BLOCKS order",
               "CONFIG_OFFSETS = ("]
        for mask, (_, offs) in enumerate(configs):
            py.append("    (" + ", ".join(map(str, offs)) + f"),  # {mask}")
        py.append(")")
    if noise:
        py += ["", "#: the noise vector w, block by block"]
        for name, at, size, unit, what, _ in noise:
            py.append(f"{name} = slice({at}, {at + size})  # {unit}: {what}")
        py += [f"N_NOISE = {n_noise}"]
    guard = f"ALIGNER_{layout.name.upper()}_H"
    pre = f"ALIGNER_{layout.name.upper()}"
    low = f"aligner_{layout.name}"
    h = [_banner(family, "c", "c"), f"#ifndef {guard}", f"#define {guard}", "",
         f"/* {layout.doc} */", f"/* {made_by} */", "", "/* the state: offset and size of each block */"]
    for name, at, size, unit, what, _ in state:
        h.append(f"#define {pre}_{name} {at} /* {unit}: {what} */")
        h.append(f"#define {pre}_{name}_SIZE {size}")
    for g, a, b in groups:
        h.append(f"#define {pre}_{g} {a} /* consecutive blocks named together */")
        h.append(f"#define {pre}_{g}_SIZE {b - a}")
    h += ["", f"#define {pre}_N {n_state}", "/* configurations named for the code that uses them: their sizes */"]
    for size_name, n in sizes.items():
        h.append(f"#define {pre}_N_{size_name} {n}")
    if configs:
        h += ["", "/* the blocks as numbered in the tables below */"]
        h += [f"#define {pre}_BLOCK_{b[0]} {i}" for i, b in enumerate(state)]
        h += [f"#define {pre}_N_BLOCKS {len(state)}", "",
              "/* the optional blocks: an option's bit in a configuration's mask (the blocks it adds; the settings flag) */"]
        for i, (o, blocks, flag) in enumerate(layout.options):
            h.append(f"#define {pre}_OPT_{o} {1 << i} /* {', '.join(blocks)}; {flag} */")
        h += [f"#define {pre}_N_CONFIGS {len(configs)}", "",
              "/* offset and size of each block in the full state */",
              f"static const int {low}_block_start[{pre}_N_BLOCKS] = {{" + ", ".join(str(b[1]) for b in state) + "};",
              f"static const int {low}_block_size[{pre}_N_BLOCKS] = {{" + ", ".join(str(b[2]) for b in state) + "};",
              "/* per configuration (index: the mask of its options' bits): the number of states it keeps */",
              f"static const int {low}_config_n[{pre}_N_CONFIGS] = {{" + ", ".join(str(n) for n, _ in configs) + "};",
              "/* per configuration: each block's offset in the reduced state (-1: not kept) */",
              f"static const int {low}_config_offset[{pre}_N_CONFIGS][{pre}_N_BLOCKS] = {{"]
        for mask, (_, offs) in enumerate(configs):
            sep = "," if mask < len(configs) - 1 else ""
            h.append("    {" + ", ".join(map(str, offs)) + "}" + sep + f" /* {mask} */")
        h.append("};")
    if noise:
        h += ["", "/* the noise vector w */"]
        for name, at, size, unit, what, _ in noise:
            h.append(f"#define {pre}_{name} {at} /* {unit}: {what} */")
        h.append(f"#define {pre}_N_NOISE {n_noise}")
    h += ["", f"#endif /* {guard} */", ""]
    return {f"python/{layout.name}.py": "\n".join(py) + "\n",
            f"c/{PREFIX}{layout.name}.h": "\n".join(h)}
