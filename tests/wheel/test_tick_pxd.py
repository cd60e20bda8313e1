"""The tick's .pxd files (Cython's declarations beside a compiled module, CMakeLists.txt
HIL_COMPILE_TICK) against their .py: every class they declare exists there as a plain class,
and its declared members are exactly the attributes its methods set on self (a class with
``__slots__``: exactly its slots, and no ``__dict__``, so both builds refuse any other). A member
missing from the .pxd would still work (every other root declares ``__dict__``) but silently
take the slow path again; one the .py no longer sets is stale. A ``cpdef`` method exists and
holds no closure and no zero-argument ``super()`` (Cython has neither there: the second fails
only when called, "super(): __class__ cell not found"). No build needed: the .py and .pxd are read."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from test_compiled_tick import ROOT, tick_modules

# Roots without __dict__ (only their members, as a slotted class): each cpdef call on an instance
# with a dict first looks for a Python override (sim_backend/motor.pxd says why it matters there)
CLOSED = {("sim_backend/motor.pxd", "Device")}
CLASS = re.compile(r"^cdef class (\w+)(?:\((\w+)\))?:\n((?:    .*\n|\n)*)", re.M)
MEMBER = re.compile(r"^    cdef (?:public )?(?:object|dict) (.+)$", re.M)
CPDEF = re.compile(r"^    cpdef (\w+)\(", re.M)


def pxd_files() -> list[Path]:
    return sorted(p for pkg in ("hil", "drivers", "sim_backend") for p in (ROOT / pkg).rglob("*.pxd"))


def declared(pxd: Path) -> dict[str, tuple[str | None, set[str]]]:
    """class -> (its base in the .pxd, its members)"""
    return {name: (base, {n.strip() for line in MEMBER.findall(body) for n in line.split(",")})
            for name, base, body in CLASS.findall(pxd.read_text())}


def cpdefs(pxd: Path) -> dict[str, list[str]]:
    """class -> its methods declared cpdef"""
    return {name: CPDEF.findall(body) for name, _, body in CLASS.findall(pxd.read_text())}


def slots(node: ast.ClassDef) -> set[str] | None:
    for item in node.body:
        if isinstance(item, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__slots__" for t in item.targets):
            return set(ast.literal_eval(item.value))
    return None


def class_names(node: ast.ClassDef) -> set[str]:
    """What the class body itself defines: attributes, methods, properties."""
    out = set()
    for item in node.body:
        if isinstance(item, (ast.Assign, ast.AnnAssign)):
            for t in item.targets if isinstance(item, ast.Assign) else [item.target]:
                out |= {n.id for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.add(item.name)
    return out


def self_stores(node: ast.ClassDef) -> set[str]:
    """The attributes the class's methods assign on ``self``."""
    return {n.attr for item in node.body if isinstance(item, ast.FunctionDef) for n in ast.walk(item)
            if isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store)
            and isinstance(n.value, ast.Name) and n.value.id == "self"}


def test_there_are_declarations_and_each_is_beside_a_compiled_module():
    files = pxd_files()
    assert files, "no .pxd beside the tick's modules"
    modules = set(tick_modules())
    for pxd in files:
        mod = ".".join(pxd.relative_to(ROOT).with_suffix("").parts)
        assert mod in modules, f"{pxd.relative_to(ROOT)}: {mod} is not in CMakeLists.txt HIL_TICK_MODULES (never read)"
        assert pxd.with_suffix(".py").is_file(), f"{pxd.relative_to(ROOT)}: no .py beside it"


def test_each_declared_class_sets_exactly_its_declared_members():
    for pxd in pxd_files():
        where = pxd.relative_to(ROOT)
        decl = declared(pxd)
        assert decl, f"{where}: no cdef class"
        classes = {n.name: n for n in ast.parse(pxd.with_suffix(".py").read_text()).body
                   if isinstance(n, ast.ClassDef)}
        for name, (base, members) in decl.items():
            node = classes.get(name)
            assert node is not None, f"{where}: {name} is not a class of its .py"
            py_bases = [ast.unparse(b) for b in node.bases]
            assert py_bases == ([base] if base else []), f"{where}: {name}'s bases are {py_bases} in the .py"
            assert not node.decorator_list, f"{where}: {name} is decorated in the .py (an extension type cannot be)"
            inherited_class, inherited_members, b = set(), set(), base
            while b:      # the .pxd's base chain (in the same module)
                inherited_class |= class_names(classes[b])
                inherited_members |= decl[b][1]
                b = decl[b][0]
            own = class_names(node) | inherited_class
            public = members - {"__dict__", "__weakref__"}
            slotted = slots(node)
            if slotted is not None:
                assert public == slotted and "__dict__" not in members, \
                    f"{where}: {name}'s members are not its __slots__ alone"
            elif (str(where), name) in CLOSED:
                assert "__dict__" not in members, f"{where}: {name} is in CLOSED and declares __dict__"
            elif base is None:
                assert {"__dict__"} <= members, f"{where}: {name} declares no `cdef dict __dict__`"
            stores = self_stores(node) - own - inherited_members
            assert not stores - public, f"{where}: {name} sets {sorted(stores - public)}, not declared"
            assert not public - stores, f"{where}: {name} declares {sorted(public - stores)}, never set in the .py"
            assert not public & inherited_members, f"{where}: {name} redeclares {sorted(public & inherited_members)}"


def test_each_cpdef_method_is_a_method_of_its_class_without_a_closure_or_bare_super():
    for pxd in pxd_files():
        where = pxd.relative_to(ROOT)
        classes = {n.name: n for n in ast.parse(pxd.with_suffix(".py").read_text()).body
                   if isinstance(n, ast.ClassDef)}
        for name, methods in cpdefs(pxd).items():
            defs = {f.name: f for f in classes[name].body if isinstance(f, ast.FunctionDef)}
            for method in methods:
                assert method in defs, f"{where}: {name}.{method} is declared cpdef but not defined"
                inner = [n for n in ast.walk(defs[method]) if n is not defs[method] and isinstance(
                    n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.GeneratorExp))]
                assert not inner, f"{where}: {name}.{method} is cpdef and holds a closure (line {inner[0].lineno})"
                bare = [n for n in ast.walk(defs[method]) if isinstance(n, ast.Call)
                        and isinstance(n.func, ast.Name) and n.func.id == "super" and not n.args]
                assert not bare, (f"{where}: {name}.{method} is cpdef and calls super() without "
                                  f"arguments (line {bare[0].lineno}): name the base class")
