"""Every code block of README.md and docs/*.md, run exactly as printed after the README's install.

The rules (what a reader can rely on):

- ```` ```python ```` blocks of one file run in order, in one interpreter and one namespace, in a
  fresh temporary directory. A block may import only what the plain ``pip install .`` installs,
  plus the packages of the extras that the text just before it names as ``pip install '.[X]'``
  (the other extras' packages are made unimportable while it runs).
- ```` ```bash ```` / ```` ```sh ```` blocks: every command (a line, split at ``&&``) is run by
  bash in a temporary directory holding a copy of ``examples/``, and must exit with 0 — except
  ``pip install …`` (this test runs after the install) and ``bash .ci/run`` (it runs this test).
  Any other command must be an ``oism …`` or ``python -m oism …`` command.
- ```` ```rust ```` blocks are the exact text of a file under ``crates/*/examples/`` that a
  ``crates/*/tests`` test includes and runs (``cargo test --workspace``).
- ```` ```toml ```` blocks are loaded with :func:`oism.config.loads` (a valid configuration).
- ```` ```text ```` blocks are output transcripts and long cargo studies; their cargo targets
  must exist. ```` ```bibtex ```` is not code.

A fence of any other language fails the test, so no block goes unchecked by accident.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Iterator, List, NamedTuple

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LANGS = {"python", "bash", "sh", "rust", "toml", "text", "bibtex"}
FENCE = re.compile(r"^```([A-Za-z0-9_+-]*)[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
EXTRA = re.compile(r"pip install '\.\[([a-z,]+)\]'")
SKIPPED = (re.compile(r"^pip install\b"), re.compile(r"^bash \.ci/run$"))
RUNNABLE = re.compile(r"^(oism|python -m oism)( |$)")


class Block(NamedTuple):
    file: Path
    line: int
    lang: str
    code: str
    before: str  # the text between the previous block (or the file's start) and this one


def blocks(path: Path) -> List[Block]:
    text = path.read_text(encoding="utf-8")
    out, prev = [], 0
    for m in FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        out.append(Block(path, line, m.group(1), m.group(2), text[prev:m.start()]))
        prev = m.end()
    return out


def _ids(bs: List[Block]) -> List[str]:
    return [f"{b.file.name}:{b.line}" for b in bs]


ALL = [b for p in DOCS for b in blocks(p)]


def _pyproject() -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib  # type: ignore[no-redef]
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]


def _modules(reqs: List[str]) -> set:
    """Top-level import names of requirements (all of oism's are their distribution names;
    ``dask[distributed]`` brings ``distributed``)."""
    out = set()
    for r in reqs:
        m = re.match(r"([A-Za-z0-9_.-]+)(?:\[([a-z,]+)\])?", r)
        assert m, r
        out.add(m.group(1).replace("-", "_").lower())
        if m.group(2):
            out.update(m.group(2).split(","))
    return out


def _extras() -> dict:
    project = _pyproject()
    core = _modules(project["dependencies"])
    return {name: _modules(reqs) - core for name, reqs in project["optional-dependencies"].items()}


def _granted(before: str) -> List[str]:
    # only the paragraph just before the block counts
    para = before.strip().split("\n\n")[-1]
    return sorted({x for m in EXTRA.finditer(para) for x in m.group(1).split(",")})


def test_every_fence_has_a_known_language() -> None:
    assert ALL, "no code blocks found"
    bad = [f"{b.file.name}:{b.line} ```{b.lang}" for b in ALL if b.lang not in LANGS]
    assert not bad, f"code blocks of a language this test does not check: {bad}"


def test_extras_named_in_the_docs_exist() -> None:
    extras = _extras()
    for path in [*DOCS, *sorted((ROOT / "python" / "oism").glob("*.py"))]:
        for m in EXTRA.finditer(path.read_text(encoding="utf-8")):
            for x in m.group(1).split(","):
                assert x in extras, f"{path.name} names pip install '.[{x}]', not an extra of pyproject.toml"


# Runs the python blocks of one file; each block's allowed extras come first as a JSON list.
_RUNNER = r"""
import importlib.abc, json, sys
blocked_all = set(json.loads(sys.argv[1]))
chunks = json.loads(sys.stdin.read())
allowed = set()

class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top in blocked_all and top not in allowed:
            raise ModuleNotFoundError(f"No module named {top!r} (not installed by the README's install)", name=top)
        return None

sys.meta_path.insert(0, Blocker())
ns = {"__name__": "__main__"}
for where, extra_modules, code in chunks:
    allowed = set(extra_modules)
    print(f"== {where}", flush=True)
    exec(compile(code, where, "exec"), ns)
"""


def _python_files() -> List[Path]:
    return [p for p in DOCS if any(b.lang == "python" for b in blocks(p))]


@pytest.mark.parametrize("path", _python_files(), ids=lambda p: p.name)
def test_python_blocks_run_as_printed(path: Path, tmp_path: Path) -> None:
    extras = _extras()
    blocked = set().union(*extras.values())
    chunks = []
    for b in blocks(path):
        if b.lang != "python":
            continue
        names = _granted(b.before)
        mods = set().union(*(extras[x] for x in names)) if names else set()
        chunks.append([f"{b.file.name}:{b.line}", sorted(mods), b.code])
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run(
        [sys.executable, "-c", _RUNNER, json.dumps(sorted(blocked))],
        input=json.dumps(chunks), capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600,
    )
    assert r.returncode == 0, f"{path.name}: a python block failed\n{r.stdout}\n{r.stderr}"


def _commands(b: Block) -> Iterator[str]:
    for raw in b.code.splitlines():
        line = raw.split("  #")[0].strip()
        if not line or line.startswith("#"):
            continue
        for cmd in line.split("&&"):
            yield cmd.strip()


SHELL = [b for b in ALL if b.lang in ("bash", "sh")]


@pytest.mark.parametrize("block", SHELL, ids=_ids(SHELL))
def test_shell_blocks_run_as_printed(block: Block, tmp_path: Path) -> None:
    shutil.copytree(ROOT / "examples", tmp_path / "examples", ignore=shutil.ignore_patterns("*.py"))
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"  # the venv's `oism`
    ran = 0
    for cmd in _commands(block):
        if any(p.search(cmd) for p in SKIPPED):
            continue
        assert RUNNABLE.search(cmd), f"{block.file.name}:{block.line}: `{cmd}` is neither oism nor a skipped set-up command"
        cmd = re.sub(r"^python ", f"{sys.executable} ", cmd)
        r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
        assert r.returncode == 0, f"`{cmd}` exited {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        ran += 1
    if block.code.strip() != "bash .ci/run":
        assert ran, f"{block.file.name}:{block.line}: nothing to run"


def test_readme_setup_is_two_commands() -> None:
    readme = [b for b in blocks(ROOT / "README.md") if b.lang in ("bash", "sh")]
    setup = [c for b in readme for c in _commands(b) if any(p.search(c) for p in SKIPPED)]
    assert setup == ["pip install .", "bash .ci/run"], setup


RUST = [b for b in ALL if b.lang == "rust"]


@pytest.mark.parametrize("block", RUST, ids=_ids(RUST))
def test_rust_blocks_are_compiled_examples(block: Block) -> None:
    examples = sorted(ROOT.glob("crates/*/examples/*.rs"))
    same = [p for p in examples if p.read_text(encoding="utf-8").strip() == block.code.strip()]
    assert same, f"{block.file.name}:{block.line}: the rust block is not the text of any crates/*/examples/*.rs"
    # ... and a cargo test runs it (not only builds it)
    rel = f"../examples/{same[0].name}"
    runners = [t for t in same[0].parents[1].glob("tests/*.rs") if rel in t.read_text(encoding="utf-8")]
    assert runners, f"no test in {same[0].parents[1]}/tests includes {rel}"


TOML = [b for b in ALL if b.lang == "toml"]


@pytest.mark.parametrize("block", TOML, ids=_ids(TOML))
def test_toml_blocks_are_valid_configs(block: Block) -> None:
    import oism.config

    cfg = oism.config.loads(block.code, path=f"{block.file.name}:{block.line}")
    assert cfg.N >= 1


TEXT = [b for b in ALL if b.lang == "text"]


@pytest.mark.parametrize("block", TEXT, ids=_ids(TEXT))
def test_text_blocks_name_existing_cargo_targets(block: Block) -> None:
    for m in re.finditer(r"cargo (?:test|run)[^\n]*?-p ([\w-]+)[^\n]*?--(example|test) ([\w-]+)", block.code):
        crate, kind, name = m.groups()
        d = ROOT / "crates" / crate / ("examples" if kind == "example" else "tests")
        assert (d / f"{name}.rs").is_file(), f"{block.file.name}:{block.line}: no {d / name}.rs"


# docs/config.md shows what `oism run` prints for three broken configs: each line is reproduced
# from examples/paper.toml broken as the line says (a new line needs its recipe here).
_BREAK = {
    "plants[1].B": ("B = [[0], [0], [1.5]]", "B = [[0], [1.5]]"),
    "controller.q": ("\nq = 1.0 ", "\nq = 0.5 "),
    "controller.muu": ("\nmu = 2.0", "\nmuu = 2.0"),
}


def test_config_error_transcript_is_what_oism_prints(tmp_path: Path) -> None:
    (block,) = [b for b in blocks(ROOT / "docs" / "config.md") if b.lang == "text" and "config error" in b.code]
    paper = (ROOT / "examples" / "paper.toml").read_text(encoding="utf-8")
    env = dict(os.environ, MPLBACKEND="Agg")
    lines = block.code.strip().splitlines()
    assert len(lines) == len(_BREAK)
    for line in lines:
        key = line.split(": ")[3]
        old, new = _BREAK[key]
        assert old in paper, old
        (tmp_path / "bad.toml").write_text(paper.replace(old, new), encoding="utf-8")
        r = subprocess.run([sys.executable, "-m", "oism", "run", "bad.toml"], capture_output=True, text=True,
                           cwd=tmp_path, env=env, timeout=300)
        assert r.returncode == 2 and r.stderr.strip() == line, (line, r.returncode, r.stderr)


def test_one_example_one_mu() -> None:
    """The paper's example has one q, μ, dt everywhere: oism.examples.paper(), examples/paper.toml,
    `oism demo` (config.from_example), the README's Python and Rust, the Rust constants and the
    Rust `run_saved --write-example`."""
    import oism
    import oism.config

    ex = oism.examples.paper()
    # A3 holds for the nominal x(0) of every plant
    offs = ex.system.x_offsets
    assert max(np.linalg.norm(ex.x0[a:b]) for a, b in zip(offs, offs[1:])) <= ex.mu
    toml = oism.config.load(ROOT / "examples" / "paper.toml")
    demo = oism.config.from_example(ex)
    assert (toml.q, toml.mu, toml.dt) == (demo.q, demo.mu, demo.dt) == (ex.q, ex.mu, ex.dt) == (1.0, 2.0, 1e-4)
    readme = blocks(ROOT / "README.md")
    py = next(b.code for b in readme if b.lang == "python")
    assert "dt=1e-4, q=1.0, mu=2.0" in py
    rust = next(b.code for b in readme if b.lang == "rust")
    assert "ControllerSpec::new(Bound::Constant(1.0), 2.0, 1e-4)" in rust
    consts = (ROOT / "crates/oism-design/src/examples.rs").read_text(encoding="utf-8")
    for line in ("pub const PAPER_Q: f64 = 1.0;", "pub const PAPER_MU: f64 = 2.0;", "pub const PAPER_DT: f64 = 1e-4;"):
        assert line in consts
    saved = (ROOT / "crates/oism-design/examples/run_saved.rs").read_text(encoding="utf-8")
    assert "ControllerSpec::new(Bound::Constant(PAPER_Q), PAPER_MU, PAPER_DT)" in saved
