"""The public API's docstrings: numpydoc sections where they apply, and examples that run.

Walked: every name in ``oism.__all__`` and in the ``__all__`` of the submodules in MODULES,
and the public methods and properties of the public classes. Required (numpydoc headings, a
title underlined with dashes):

- functions: ``Parameters`` if it takes arguments, ``Returns`` unless it returns None (the
  annotation of the Python function or of its stub in ``_oism.pyi``), ``Raises`` if it takes
  arguments (every argument is checked), ``Examples``;
- classes: ``Parameters`` and ``Raises`` if the constructor takes arguments, ``Examples``;
  a dataclass lists every field under ``Parameters`` or ``Attributes``;
- methods: as functions, without ``Examples``; properties: a docstring.

Every ``Examples`` section of the walked objects runs as a doctest (one namespace per class,
with ``oism`` and ``np`` imported, in a temporary directory).
"""

from __future__ import annotations

import ast
import dataclasses
import doctest
import importlib
import inspect
import re
from pathlib import Path
from typing import Any, Iterator, List, Tuple

import numpy as np
import pytest

import oism

MODULES = ["oism", "oism.examples", "oism.montecarlo", "oism.config", "oism.studies", "oism.frames", "oism.plots"]
STUB = Path(oism.__file__).with_name("_oism.pyi")


def _stub_returns() -> dict:
    """``name`` / ``Class.method`` -> the return annotation's source text, from the stub."""
    tree = ast.parse(STUB.read_text(encoding="utf-8"))
    out = {}

    def visit(body: list, prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.ClassDef):
                visit(node.body, f"{prefix}{node.name}.")
            elif isinstance(node, ast.FunctionDef) and node.returns is not None:
                out[prefix + node.name] = ast.unparse(node.returns)

    visit(tree.body, "")
    return out


STUB_RETURNS = _stub_returns()


def _doc(obj: Any) -> str:
    return inspect.cleandoc(getattr(obj, "__doc__", None) or "")


def _sections(doc: str) -> set:
    return set(re.findall(r"^(\w[\w ]*)\n-{3,}$", doc, re.M))


def _params(obj: Any, bound: bool) -> List[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    names = [p.name for p in sig.parameters.values()]
    if bound and names and names[0] in ("self", "cls", "slf", "_cls"):
        names = names[1:]
    return [n for n in names if n not in ("self", "cls")]


def _returns_none(obj: Any, qualname: str) -> bool:
    if qualname in STUB_RETURNS:
        return STUB_RETURNS[qualname] == "None"
    try:
        ann = inspect.signature(obj).return_annotation
    except (TypeError, ValueError):
        return False
    return ann in (None, "None")


def _is_dataclass_field(cls: type, name: str) -> bool:
    return dataclasses.is_dataclass(cls) and name in {f.name for f in dataclasses.fields(cls)}


def walk() -> Iterator[Tuple[str, str, Any, Any]]:
    """(qualified name, kind, object, owner class or None)."""
    seen = set()
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if name.startswith("__") or inspect.ismodule(obj) or id(obj) in seen:
                continue
            if not (inspect.isclass(obj) or callable(obj)):
                continue  # constants are documented in their module
            seen.add(id(obj))
            if inspect.isclass(obj):
                yield f"{modname}.{name}", "class", obj, None
                if issubclass(obj, BaseException):
                    continue
                for attr, raw in vars(obj).items():
                    if attr.startswith("_") or _is_dataclass_field(obj, attr):
                        continue
                    member = getattr(obj, attr)
                    if isinstance(raw, property) or inspect.isgetsetdescriptor(raw) or inspect.ismemberdescriptor(raw):
                        yield f"{modname}.{name}.{attr}", "property", raw, obj
                    elif callable(member):
                        yield f"{modname}.{name}.{attr}", "method", member, obj
            else:
                yield f"{modname}.{name}", "function", obj, None


API = list(walk())


def _stubname(qual: str, owner: Any) -> str:
    parts = qual.split(".")
    return ".".join(parts[-2:]) if owner is not None else parts[-1]


def missing(qual: str, kind: str, obj: Any, owner: Any) -> List[str]:
    doc = _doc(obj)
    if not doc.strip():
        return ["a docstring"]
    if kind == "property":
        return []
    have = _sections(doc)
    need = []
    if kind == "class":
        if issubclass(obj, BaseException):
            need = ["Parameters", "Examples"]
        else:
            takes = bool(_params(obj, bound=False))
            if dataclasses.is_dataclass(obj):
                # a record: its fields as Parameters or Attributes; Raises if it checks them
                need = [] if "Attributes" in have else ["Parameters"]
                need += (["Raises"] if hasattr(obj, "__post_init__") else []) + ["Examples"]
            else:
                need = (["Parameters", "Raises"] if takes else []) + ["Examples"]
            if dataclasses.is_dataclass(obj):
                names = set()
                for grp in re.findall(r"^(\w+(?:, \w+)*)(?: :.*)?$", doc, re.M):
                    names.update(x.strip() for x in grp.split(","))
                need += [f"field {f.name}" for f in dataclasses.fields(obj)
                         if f.name not in names and not f.name.startswith("_")]
    else:
        args = _params(obj, bound=kind == "method")
        if args:
            need += ["Parameters", "Raises"]
        if not _returns_none(obj, _stubname(qual, owner)):
            need.append("Returns")
        if kind == "function":
            need.append("Examples")
    return [n for n in need if n not in have and not n.startswith("field ")] + [n for n in need if n.startswith("field ")]


def test_public_api_is_walked() -> None:
    names = {q for q, *_ in API}
    for q in ("oism.minmax_lq", "oism.Controller", "oism.Controller.gain", "oism.Trajectory.summary",
              "oism.MinMaxDesign.weights", "oism.SweepResult.summary", "oism.config.load"):
        assert q in names, q
    assert len(API) > 150


@pytest.mark.parametrize("qual,kind,obj,owner", API, ids=[a[0] for a in API])
def test_numpydoc_sections(qual: str, kind: str, obj: Any, owner: Any) -> None:
    gaps = missing(qual, kind, obj, owner)
    assert not gaps, f"{qual} ({kind}): its docstring lacks {', '.join(gaps)}"


def test_help_minmax_lq_is_a_manual() -> None:
    doc = _doc(oism.minmax_lq)
    for word in ("system", "x0", "T", "tol", "MinMaxDesign", "DesignError", ">>>"):
        assert word in doc


# Doctests: the Examples of a class and its members share one namespace (the class's
# example builds what its methods' examples use).
_GROUPS: dict = {}
for _q, _k, _o, _owner in API:
    _key = (_owner.__module__ + "." + _owner.__qualname__) if _owner is not None else _q
    _GROUPS.setdefault(_key, []).append((_q, _o))


@pytest.mark.parametrize("group", sorted(_GROUPS), ids=sorted(_GROUPS))
def test_examples_run(group: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    parser = doctest.DocTestParser()
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    runner = doctest.DocTestRunner(optionflags=flags)
    globs = {"oism": oism, "np": np}
    for qual, obj in _GROUPS[group]:
        doc = getattr(obj, "__doc__", None) or ""
        test = parser.get_doctest(inspect.cleandoc(doc), globs, qual, None, 0)
        if test.examples:
            runner.run(test, clear_globs=False)
    res = runner.summarize(verbose=False)
    assert res.failed == 0, f"{group}: {res.failed} of {res.attempted} doctest examples failed (output above)"


def _auto_imported() -> set:
    """The submodules that a bare ``import oism`` makes attributes (measured in a fresh interpreter)."""
    import subprocess
    import sys

    code = "import oism, types; print(' '.join(k for k, v in vars(oism).items() if isinstance(v, types.ModuleType)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(out.split())


@pytest.mark.parametrize("group", sorted(_GROUPS), ids=sorted(_GROUPS))
def test_examples_import_what_they_use(group: str) -> None:
    # The doctests above share this process, where every submodule is imported already: an
    # example must not rely on that (a user's bare `import oism` lacks oism.config, ...).
    auto = _AUTO
    src = "\n".join(getattr(o, "__doc__", None) or "" for _, o in _GROUPS[group])
    examples = "\n".join(line.strip()[4:] for line in src.splitlines() if line.strip().startswith((">>> ", "... ")))
    for m in re.finditer(r"\boism\.([a-z_]+)\.", examples):
        sub = m.group(1)
        if sub in auto or not (Path(oism.__file__).parent / f"{sub}.py").is_file():
            continue
        before = examples[: m.start()]
        assert f"import oism.{sub}" in before, f"{group}: an example uses oism.{sub} without `import oism.{sub}`"


_AUTO = _auto_imported()
